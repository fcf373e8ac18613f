"""Colour: ``spectrum`` (CIE colour matching, solar spectra, spectral → RGB and XYZ)."""
