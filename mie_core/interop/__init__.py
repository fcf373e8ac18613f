"""Other programs' formats: ``cosmoscout`` (CosmoScout VR's scattering-table generator)."""
