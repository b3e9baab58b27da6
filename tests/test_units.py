"""trapctl.units: the one unit table and the one formatter every table uses."""

from __future__ import annotations

import pytest

from trapctl.units import UNITS, format_value, unit


def test_every_figure_of_a_run_has_its_unit() -> None:
    """Each summary figure's unit, from what it measures (docs/architecture.md, Metrics):
    ISE integrates a squared distance over time, IAE a distance, the rest are distances,
    speeds, turn rates, times or counts."""
    from trapctl.metrics import compute_metrics
    from trapctl.closedloop import simulate
    from trapctl.spec import parse_spec

    figures = compute_metrics(simulate(parse_spec({"duration": 1.0, "robot": {"model": "kinematic"}})))
    expected = {"ise": "m²·s", "iae": "m·s", "rmse": "m", "final_error": "m", "steady_state_max_error": "m",
                "clipped_samples": "samples", "infeasible_samples": "samples"}
    for key in figures:
        if key.endswith("_s"):
            expected[key] = "s"
        elif key.startswith(("max_abs_v", "reference_max_v")):
            expected[key] = "m/s"
        elif key.startswith(("max_abs_w", "reference_max_abs_w")):
            expected[key] = "rad/s"
    for key, want in expected.items():
        if key in figures:
            assert unit(key) == want, key


def test_a_count_can_go_without_its_unit_and_a_header_can_be_short() -> None:
    assert unit("clipped_samples") == "samples"
    assert unit("clipped_samples", counts=False) == ""
    assert unit("ise", counts=False) == "m²·s"
    assert unit("gap_to_optimum") == UNITS["gap_to_optimum"]
    assert len(unit("gap_to_optimum", short=True)) < len(unit("gap_to_optimum"))
    assert unit("ise", short=True) == "m²·s"
    assert unit("no_such_figure") == ""


def test_the_comparison_tables_take_their_units_from_the_table() -> None:
    from trapctl.compare import BOUND_COLUMNS, COLUMNS

    assert all(u == unit(k) for k, _, u in COLUMNS)
    assert all(u == unit(k, short=True) for k, _, u in BOUND_COLUMNS)


@pytest.mark.parametrize(("value", "digits", "text"), [
    (2 / 3, 4, "0.6667"),
    (2 / 3, 6, "0.666667"),
    (12345.678, 4, "1.235e+04"),
    (3.0, 6, "3"),
    (7, 4, "7"),
    (True, 4, "yes"),
    (False, 6, "no"),
    (None, 4, "—"),
    ("c1", 4, "c1"),
])
def test_format_value(value: object, digits: int, text: str) -> None:
    assert format_value(value, digits) == text


def test_a_gap_prints_as_a_signed_percentage() -> None:
    """0.0186 is +1.86 % of the optimum in every printed table (the files keep the ratio)."""
    from trapctl.units import format_value

    assert format_value(0.0186, key="gap_to_optimum") == "+1.86 %"
    assert format_value(0.3042, key="gap_bound") == "+30.4 %"
    assert format_value(-0.0004, key="gap_to_optimum") == "-0.04 %"
    assert format_value(0.0186) == "0.0186"  # any other figure as before
    assert format_value(None, key="gap_to_optimum") == "—"
