"""The one Pareto-front function (sphverify.frontier) and its NaN handling, as every reader of
it (the work-precision study, the cross-code comparison) sees it."""
import numpy as np

from sphverify.bench.peer import pareto
from sphverify.frontier import pareto_front


def test_a_point_with_a_nan_is_never_on_the_front_and_dominates_nothing():
    # (nan, 0.01) would dominate everything if NaN compared as small; (0.5, nan) likewise
    cost = [1.0, 2.0, np.nan, 0.5, 3.0]
    error = [0.2, 0.1, 0.01, np.nan, 0.3]
    assert pareto_front(cost, error).tolist() == [True, True, False, False, False]


def test_an_infinite_cost_is_treated_as_missing():
    assert pareto_front([1.0, np.inf], [0.5, 0.1]).tolist() == [True, False]


def test_all_nan_gives_an_empty_front_of_the_input_shape():
    front = pareto_front(np.full((2, 3), np.nan), np.ones((2, 3)))
    assert front.shape == (2, 3) and not front.any()


def test_the_cross_code_comparison_uses_the_same_front():
    ours = [{"solver_s": 1.0, "error": 0.2}, {"solver_s": 2.0, "error": 0.1},
            {"solver_s": 3.0, "error": 0.15}, {"solver_s": 0.5, "error": float("nan")}]
    assert pareto(ours) == [True, True, False, False]
    assert pareto(ours) == pareto_front([o["solver_s"] for o in ours], [o["error"] for o in ours]).tolist()
