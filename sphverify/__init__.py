"""sphverify: verification and convergence studies for weakly-compressible SPH.

Drives the ``solver`` package: cases (exact solutions and metrics), runs to xarray datasets
with provenance, and the command line (``sphverify --help``).
"""
import os as _os

# One BLAS thread unless the user asks for more, set before numpy loads OpenBLAS: the toolkit's
# matrix products are small, and idle OpenBLAS threads spin on cores other work is using.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
