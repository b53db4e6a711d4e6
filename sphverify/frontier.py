"""Work-precision maths, in one place: the Pareto front of (cost, error) points and the cost at
a given error on the power law through measured points. The work-precision study, the
cross-code comparison and its report page read these."""
from __future__ import annotations

import math

import numpy as np


def pareto_front(cost, error) -> np.ndarray:
    """Boolean mask of the non-dominated points: no other point has ``cost <=`` and
    ``error <=`` with one of them strict. Points with a non-finite cost or error are never on
    the front (and dominate nothing); exact duplicates are both on it."""
    c = np.asarray(cost, float).ravel()
    e = np.asarray(error, float).ravel()
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(c.shape, bool)
    idx = np.flatnonzero(ok)
    cc, ee = c[idx], e[idx]
    le = (cc[None, :] <= cc[:, None]) & (ee[None, :] <= ee[:, None])  # [i, j]: j at least as good as i
    lt = (cc[None, :] < cc[:, None]) | (ee[None, :] < ee[:, None])
    dominated = (le & lt).any(axis=1)
    front[idx[~dominated]] = True
    return front.reshape(np.shape(cost))


def loglog_interpolate(errors, costs, target):
    """The cost at error ``target`` on the piecewise power law through the points (given in
    order of resolution). A pair of neighbouring points whose errors bracket ``target`` is
    preferred (the one with the smallest error span if several do); otherwise the power law of
    the two points nearest in error is extended. Returns ``(cost, extrapolated, (i, j))``."""
    e = np.asarray(errors, float)
    c = np.asarray(costs, float)
    if e.size < 2 or e.size != c.size:
        raise ValueError("need at least two (error, cost) points")
    if not (np.all(e > 0) and np.all(c > 0) and target > 0):
        raise ValueError("errors, costs and target must be positive")
    brackets = [(i, i + 1) for i in range(e.size - 1)
                if min(e[i], e[i + 1]) <= target <= max(e[i], e[i + 1]) and e[i] != e[i + 1]]
    extrapolated = not brackets
    if brackets:
        i, j = min(brackets, key=lambda p: abs(math.log(e[p[0]] / e[p[1]])))
    else:
        near = np.argsort(np.abs(np.log(e) - math.log(target)), kind="stable")
        i, j = sorted(int(k) for k in near[:2])
        if e[i] == e[j]:
            raise ValueError("the two nearest points have the same error")
    slope = math.log(c[j] / c[i]) / math.log(e[j] / e[i])
    return float(c[i] * (target / e[i]) ** slope), extrapolated, (i, j)
