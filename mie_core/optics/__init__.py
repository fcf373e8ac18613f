"""Particle and molecular optics: every constituent reduced to β_sca(λ), β_abs(λ) and a
phase function P(λ, θ) (:class:`~mie_core.optics.base.ConstituentOptics`).

``base`` (the types, imported by every model), ``models`` (the models presets name),
``registry`` (the table of models and :func:`~mie_core.optics.registry.compute_optics`),
``mie`` (Lorenz-Mie theory for one sphere), ``particles`` (bulk optics of a size
distribution), ``size_distribution``, ``refractive_index``, ``gas`` (Rayleigh gas and air),
``phase_functions`` (parametric phase functions), ``parametric`` (the prior works' optics).
Imports only :mod:`mie_core.color` and :mod:`mie_core.errors` from outside.
"""
