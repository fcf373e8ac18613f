"""The one place colour-science is imported (:func:`import_colour`).

colour-science imports its plotting package at ``import colour``; without Matplotlib (which
Mie Sky neither needs nor ships) that issues a ``ColourUsageWarning`` of three lines,
'"Matplotlib" related API features are not available ...', on every CLI call and render.
Mie Sky uses none of colour-science's plotting, so exactly that notice is dropped; every
other warning, colour-science's own included, passes through unchanged.
"""
from __future__ import annotations

import contextlib
import warnings

__all__ = ["import_colour", "quiet_matplotlib_notice"]

#: Start of the notice (colour.utilities.requirements.is_matplotlib_installed, 0.4.x),
#: a regular expression matched against the warning's message.
MATPLOTLIB_NOTICE = r'"Matplotlib" related API features are not available'


@contextlib.contextmanager
def quiet_matplotlib_notice():
    """Within the block, drop colour-science's "Matplotlib ... not available" warning.

    The filter is added on top of the caller's and removed on exit, so the other warnings
    (and this one outside the block) follow the caller's filters.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=MATPLOTLIB_NOTICE)
        yield


def import_colour():
    """``import colour`` without the Matplotlib notice.

    Returns
    -------
    module
        The ``colour`` package. The notice is issued only at its first import, which is
        the one this quiets; later calls return the cached module.
    """
    with quiet_matplotlib_notice():
        import colour
    return colour
