"""The performance goals table gives a verdict per goal (no timing here: the verdict logic only)."""
import math

from sphverify.bench.goals import goal_verdict


def test_goal_verdicts_at_and_around_their_bounds():
    assert goal_verdict(0.100, "<=", 0.10) == "PASS"
    assert goal_verdict(0.103, "<=", 0.10) == "FAIL"
    assert goal_verdict(1.81, ">=", 1.8) == "PASS" and goal_verdict(1.50, ">=", 1.8) == "FAIL"
    assert goal_verdict(2.0, "==", 2.0) == "PASS" and goal_verdict(3.0, "==", 2.0) == "FAIL"
    assert goal_verdict(math.nan, "<=", 1.3) == "INCONCLUSIVE"
