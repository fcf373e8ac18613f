"""Where the sun is: ``time_scales`` (UTC, TT, ΔT, civil time and ISO parsing),
``spa_tables`` (the NREL SPA's periodic terms), ``sun_earth`` (NREL SPA), ``sun_mars``
(Mars24) and ``sites`` (named places). Imports only :mod:`mie_core.errors` and
:mod:`mie_core.checks`.
"""
