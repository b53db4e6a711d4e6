"""Verifying another code's particles: the solver-neutral particle format
(``sphverify.external.format``), readers of what codes write (``readers``: netCDF, CSV,
VTK/VTU, a PySPH output folder), ``sphverify score`` (``score``) and the PySPH runner
(``pysph``). docs/particle_format.md and docs/external_codes.md describe them."""
