"""Conformance decisions: two-sided and one-sided tolerances, the tolerance-to-uncertainty
ratio, and a job's decision from its features'."""

import pytest

from app.db.models import RecipeFeature
from app.services.results import decision, feature_row
from measurement.errors import InvalidInput
from measurement.pipelines.base import MeasuredFeature
from measurement.tolerance import Tolerance, job_decision, judge, uncertainty_ratio

UPPER_ONLY = Tolerance(0.0, None, 0.2, natural_bound=0.0)


@pytest.mark.parametrize(
    ("measured", "u", "decision"),
    [
        (0.003, 0.002, "conforms"),  # near the natural zero: no limit there to straddle
        (0.0, 0.0, "conforms"),
        (0.19, 0.005, "conforms"),  # 0.19 + 2u = 0.2: the interval touches the limit
        (0.191, 0.005, "not_proven"),
        (0.199, 0.002, "not_proven"),
        (0.2, 0.0, "conforms"),
        (0.209, 0.005, "not_proven"),
        (0.211, 0.005, "does_not_conform"),
        (0.25, 0.002, "does_not_conform"),
    ],
)
def test_an_upper_limit_alone_decides_at_and_around_the_limit(
    measured: float, u: float, decision: str
) -> None:
    assert judge(measured, u, UPPER_ONLY).decision == decision


def test_a_lower_limit_of_zero_is_a_limit_on_a_two_sided_tolerance() -> None:
    two = Tolerance(0.0, 0.0, 0.2)
    assert judge(0.003, 0.002, two).decision == "not_proven"
    assert judge(-0.001, 0.0, two).decision == "does_not_conform"


def test_a_lower_limit_alone_decides_below_it() -> None:
    wall = Tolerance(2.0, -0.1, None)  # a minimum wall thickness: 1.9 mm at least
    assert judge(5.0, 0.01, wall).decision == "conforms"
    assert judge(1.91, 0.01, wall).decision == "not_proven"
    assert judge(1.85, 0.01, wall).decision == "does_not_conform"
    assert judge(1.9001, 0.0, wall).passed and not judge(1.8999, 0.0, wall).passed


def test_a_tolerance_needs_a_limit_in_order() -> None:
    with pytest.raises(InvalidInput, match="lower limit, an upper limit"):
        Tolerance(0.0, None, None)
    with pytest.raises(InvalidInput, match="exceeds"):
        Tolerance(0.0, 0.1, -0.1)


def test_the_uncertainty_ratio_is_2U_over_the_span() -> None:
    # +-0.01 mm at u 0.002: 2U/T = 2 * 0.004 / 0.02, not capable (VDA 5 asks 0.3 at most)
    assert uncertainty_ratio(0.002, Tolerance(60.0, -0.01, 0.01)) == pytest.approx(0.4)
    # an upper limit over the natural zero spans from zero: 4 * 0.002 / 0.2
    assert uncertainty_ratio(0.002, UPPER_ONLY) == pytest.approx(0.04)
    assert uncertainty_ratio(0.002, Tolerance(2.0, -0.1, None)) is None  # open above
    assert uncertainty_ratio(None, UPPER_ONLY) is None


def test_stored_results_judge_form_and_position_one_sided() -> None:
    spec = RecipeFeature(
        name="hole_01.position", unit="mm", nominal=0.0, lower_tol=0.0, upper_tol=0.2
    )
    position = MeasuredFeature("hole_01.position", 0.003, "mm", 0.002, natural_zero=True)
    row = feature_row(position, spec)
    assert (row.decision, row.lower_tol, row.upper_tol) == ("conforms", None, 0.2)
    assert row.uncertainty_ratio == pytest.approx(0.04)
    # a two-sided characteristic with the same numbers: 0 is a limit its 2u straddles
    length = MeasuredFeature("hole_01.position", 0.003, "mm", 0.002)
    assert feature_row(length, spec).decision == "not_proven"
    # a lower limit above the natural zero stays a limit
    spec.lower_tol = 0.001
    assert feature_row(position, spec).decision == "not_proven"
    spec.lower_tol = None
    assert feature_row(position, spec).decision == "conforms"


@pytest.mark.parametrize(
    ("decisions", "job"),
    [
        ([], None),
        ([None, None], None),
        (["conforms", None, "conforms"], "conforms"),
        (["conforms", "not_proven"], "not_proven"),
        (["not_proven", "not_measured", "conforms"], "incomplete"),
        (["not_measured", "does_not_conform", "not_proven"], "does_not_conform"),
    ],
)
def test_the_job_decision_follows_its_features(
    decisions: list[str | None], job: str | None
) -> None:
    assert job_decision(decisions) == job


def test_a_job_with_a_covered_hole_is_incomplete_not_out_of_tolerance() -> None:
    spec = RecipeFeature(name="hole_06.x", unit="mm", nominal=10.0, lower_tol=-0.2, upper_tol=0.2)
    rows = [
        feature_row(MeasuredFeature("hole_05.x", 10.001, "mm", 0.002), spec),
        feature_row(MeasuredFeature("hole_06.x", None, "mm", None, not_measured="covered"), spec),
    ]
    assert [r.decision for r in rows] == ["conforms", "not_measured"]
    assert decision(rows) == "incomplete"
