"""Reading the sky back from the tables: ``evaluate`` (the numpy evaluator, the same formulas
the world shader is built from), ``sky_view`` (the sky resampled at the observer's altitude)
and ``spectral_sky`` (spectral reference values from the bake's stages, for the ``sky``
command).
"""
