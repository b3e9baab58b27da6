"""Metrics against direct computations from their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapctl.metrics import compute_metrics, ise, settling_times, timing_metrics
from trapctl.closedloop import simulate

from conftest import paper_experiment


def test_ise_is_eq_28() -> None:
    tr = simulate(paper_experiment("circle-r1.5", duration=20.0))
    total = 0.0
    for i in range(len(tr)):  # T0 · Σ_{i=0}^{N} (x_i − x_ref,i)² + (y_i − y_ref,i)²
        total += (float(tr.x[i]) - float(tr.x_ref[i])) ** 2 + (float(tr.y[i]) - float(tr.y_ref[i])) ** 2
    assert math.isclose(ise(tr), 0.1 * total, rel_tol=1e-12)
    m = compute_metrics(tr)
    assert m["ise"] == ise(tr)
    # the initial error alone contributes T0·|e_0|² = 0.1·(1² + 0.5²)
    assert m["ise"] > 0.1 * 1.25


def test_settling_times() -> None:
    t = np.arange(10) * 1.0
    e = np.array([1.0, 0.5, 0.04, 0.2, 0.03, 0.02, 0.009, 0.02, 0.008, 0.001])
    assert settling_times(t, e, 0.05) == (2.0, 4.0)
    assert settling_times(t, e, 0.01) == (6.0, 8.0)
    assert settling_times(t, e, 0.0001) == (None, None)
    assert settling_times(t, np.array([0.0] * 9 + [1.0]), 0.05) == (0.0, None)


def test_counts_and_maxima() -> None:
    tr = simulate(paper_experiment("square", controller={"variant": "c2"}, duration=30.0))
    m = compute_metrics(tr)
    assert m["clipped_samples"] == int(np.sum(tr.clipped)) > 0
    assert m["infeasible_samples"] == 0  # C2 solves no NLP
    assert m["max_abs_v"] <= 0.55 and m["max_abs_w"] <= 0.5
    assert m["samples_at_limit"] >= m["clipped_samples"]
    last = tr.t > tr.t[-1] - 10.0 + 1e-9  # a 30 s run: its last third (issue 9)
    assert m["steady_state_max_error"] == float(np.max(tr.e_norm[last]))


@pytest.mark.parametrize("duration", [1.0, 1.1])  # 11 and 12 samples: an odd and an even count
def test_timing_figures_are_numpys(duration: float) -> None:
    tr = simulate(paper_experiment("square", duration=duration))
    st = tr.solve_time
    assert len(set(st.tolist())) > 1  # wall-clock times: the order matters
    assert timing_metrics(tr) == {
        "solve_time_median_s": float(np.median(st)),
        "solve_time_max_s": float(st.max()),
        "solve_time_total_s": float(st.sum()),
    }


# --- issue 9, item 7: the steady-state window of short runs, times on the sample grid ---------


@pytest.mark.parametrize("duration, window, start", [(90.0, 30.0, 60.0), (30.0, 10.0, 20.0), (20.0, 6.6, 13.4)])
def test_steady_window_is_a_fraction_of_a_short_run(duration: float, window: float, start: float) -> None:
    tr = simulate(paper_experiment("circle-r1.5", duration=duration))
    m = compute_metrics(tr)
    # min(30 s, a third of the run), on the sample grid; the window is (start, end]
    assert m["steady_window_s"] == window and m["duration_s"] == duration
    n_start = round(start / 0.1)
    inside = np.arange(len(tr)) > n_start
    assert m["steady_state_max_error"] == float(np.max(tr.e_norm[inside]))
    assert inside.sum() == round(window / 0.1)
    # never the initial error: the robot starts 1.1 m off and has converged by then
    assert m["steady_state_max_error"] < 0.1 * float(tr.e_norm[0])


def test_times_in_the_summary_are_on_the_sample_grid() -> None:
    tr = simulate(paper_experiment("eight", duration=20.0))
    m = compute_metrics(tr)
    times = {k: v for k, v in m.items() if k.endswith("_s") and v is not None}
    assert {"duration_s", "enter_50mm_s", "settle_50mm_s", "steady_window_s"} <= set(times)
    for key, value in times.items():
        n = round(value * 10)
        assert abs(value * 10 - n) < 1e-6, key
        # n / 10 is the float nearest n·0.1 (one correctly rounded division): 3.4, not 34 * 0.1
        assert value == n / 10, (key, value)
        assert repr(value) == repr(n / 10)
    assert m["enter_50mm_s"] == 3.4 and 34 * 0.1 != 3.4  # the case the issue saw


def test_grid_time_against_decimal_arithmetic() -> None:
    from fractions import Fraction

    from trapctl.metrics import grid_time

    for T0 in (0.1, 0.05, 0.02, 0.001, 0.3, 1 / 3, 0.0125):
        for n in (0, 1, 3, 7, 34, 299, 10_001):
            exact = Fraction(repr(T0)) * n  # the decimal T0 the user wrote, times n, exactly
            got = grid_time(n, T0)
            assert got == float(exact)  # float(Fraction) rounds once, correctly
