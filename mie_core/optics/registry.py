"""The table of constituent optics models that presets name, and their evaluation.

:data:`MODELS` maps a preset's ``optics.model`` to its :class:`~mie_core.optics.base.ModelSpec`
(the models themselves are in :mod:`mie_core.optics.models`); :func:`compute_optics`
evaluates one into :class:`~mie_core.optics.base.ConstituentOptics`. The registry imports
the models; no model imports the registry.
"""
from __future__ import annotations

import numpy as np

from mie_core.errors import MieSkyError
from mie_core.optics.base import ConstituentOptics
from mie_core.optics.models import MODELS as _MODELS

__all__ = ["MODELS", "compute_optics"]

#: The models a preset can name in ``optics.model`` (see :mod:`mie_core.optics.models`).
MODELS = _MODELS


def compute_optics(name: str, model: str, params: dict, wavelengths: np.ndarray,
                   theta: np.ndarray) -> ConstituentOptics:
    """Evaluate a registered model into :class:`ConstituentOptics`.

    Parameters
    ----------
    name : str
        Constituent name (for messages and the result).
    model : str
        A key of :data:`MODELS`.
    params : dict
        Model parameters, already validated against the model's ``required``/``optional``.
    wavelengths : ndarray
        Wavelengths [m].
    theta : ndarray
        Scattering angles [rad], from :func:`theta_grid`.
    """
    spec = MODELS[model]
    full = {**spec.optional, **params}
    try:
        beta_sca, beta_abs, phase = spec.resolve()(full, np.asarray(wavelengths, float), theta)
    except MieSkyError as exc:
        raise type(exc)(f"constituent {name!r} (model {model!r}): {exc}") from None
    except (TypeError, ValueError, KeyError, IndexError, ZeroDivisionError, OverflowError,
            AttributeError) as exc:  # a parameter of the wrong type or shape
        raise MieSkyError(f"constituent {name!r} (model {model!r}): bad parameters "
                          f"{params}: {type(exc).__name__}: {exc}") from None
    beta_sca = np.asarray(beta_sca, float)
    beta_abs = np.asarray(beta_abs, float)
    phase = np.asarray(phase, float)
    for label, arr in (("beta_sca", beta_sca), ("beta_abs", beta_abs), ("phase", phase)):
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise MieSkyError(f"constituent {name!r} (model {model!r}) produced a non-finite "
                              f"or negative {label}; check its parameters {params}")
    return ConstituentOptics(name, np.asarray(wavelengths, float), beta_sca, beta_abs,
                             theta, phase, molecular=spec.molecular)
