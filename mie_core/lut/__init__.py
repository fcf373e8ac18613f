"""The lookup tables as data: ``texture`` (packing and sampling the 4D tables as 2D images,
as Cycles' Image Texture node filters them) and ``bundle`` (the files of a bake). No physics;
imports only :mod:`mie_core.errors`.
"""
