"""Checks of ``Simulation``'s inputs shared by its constructor: finite reals, thread counts, and
whether a component is a registered one of a kind (solver.registry)."""
from __future__ import annotations

import math

import numba
import numpy as np

from solver import registry


def _real(name, value, what="a finite number"):
    """``value`` as a float if it is a finite real number (not a bool, str or NaN), else a
    ValueError naming the argument."""
    import numbers

    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def _check_threads(threads):
    """An explicit thread count: an integer in [1, the Numba threads available]."""
    import numbers

    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, numbers.Integral) or not 1 <= threads <= limit:
        raise ValueError(f"threads: expected an integer in [1, {limit}] (the Numba threads available), got {threads!r}")


def _registered(kind: str, component) -> bool:
    """Whether ``component`` is a registered component of ``kind`` (solver.registry)."""
    try:
        return registry.entry_of(component).kind == kind
    except ValueError:
        return False


def _runs_correction_terms(viscosity) -> bool:
    """Whether a viscosity needs the corrected loop's pre-pass (its registry entry says so)."""
    return viscosity is not None and "correction_terms" in registry.entry_of(viscosity).prepasses
