"""Figures of merit of a run: pure functions of a Trace (docs/architecture.md#metrics).

:func:`compute_metrics` gives the reproducible figures (summary.json); :func:`timing_metrics`
the wall-clock ones, kept apart because they differ between two runs of the same spec.
"""

from __future__ import annotations

import math
from decimal import Decimal
from typing import Any

import numpy as np

from trapctl.reference import Admissibility, ReferenceSamples, admissibility, corner_count
from trapctl.trace import Trace

__all__ = [
    "ise",
    "compute_metrics",
    "timing_metrics",
    "settling_times",
    "settling_indices",
    "steady_window_samples",
    "grid_time",
    "THRESHOLDS",
    "STEADY_WINDOW_S",
    "STEADY_FRACTION",
]

THRESHOLDS = (0.05, 0.01)  # m: the bands of the settling times
#: The steady-state window is the last STEADY_WINDOW_S seconds of the run, or the last
#: STEADY_FRACTION of it when the run is shorter than 3 × 30 s: a 30 s window on a 30 s run
#: would hold the initial error and call it "steady".
STEADY_WINDOW_S = 30.0
STEADY_FRACTION = 1.0 / 3.0
_AT_LIMIT_RTOL = 1e-9


def ise(trace: Trace) -> float:
    """Eq. (28): T0·Σ_i ((x_i − x_ref,i)² + (y_i − y_ref,i)²) over every sample from n = 0, m²·s."""
    ex, ey = trace.e_x, trace.e_y
    return float(trace.experiment.sample_time * np.sum(ex * ex + ey * ey))


def grid_time(n: int, sample_time: float) -> float:
    """The time of sample n, n·T0 s, as the float nearest the exact decimal product.

    ``34 * 0.1`` is 3.4000000000000004 in binary floating point; the sample is at 3.4 s, and
    summary.json says so: the product is formed in decimal from T0's shortest repr, then
    rounded once to a float.
    """
    return float(Decimal(repr(float(sample_time))) * int(n))


def settling_indices(e: np.ndarray, threshold: float) -> tuple[int | None, int | None]:
    """(first sample with e < threshold, first sample after which e stays below it to the
    end); None when it never happens."""
    inside = e < threshold
    if not inside.any():
        return None, None
    enter = int(np.argmax(inside))
    if not inside[-1]:
        return enter, None
    outside = np.flatnonzero(~inside)
    return enter, 0 if outside.size == 0 else int(outside[-1] + 1)


def settling_times(t: np.ndarray, e: np.ndarray, threshold: float) -> tuple[float | None, float | None]:
    """(time to enter, time to stay) within ``threshold``: first t with e < threshold, and the
    first t after which e stays below it to the end; None when it never happens."""
    enter, stay = settling_indices(e, threshold)
    return (None if enter is None else float(t[enter]), None if stay is None else float(t[stay]))


def steady_window_samples(n_last: int, sample_time: float) -> int:
    """How many samples, counted back from the last (n = N), the steady-state window holds.

    The window is the last min(:data:`STEADY_WINDOW_S`, :data:`STEADY_FRACTION` · t_N)
    seconds, on the sample grid: the samples with t_n > t_N − window (at least one).
    """
    span = n_last * sample_time
    window = min(STEADY_WINDOW_S, STEADY_FRACTION * span)
    return max(1, min(n_last + 1, int(math.floor(window / sample_time + 1e-9))))


def _mm(value: float) -> str:
    return f"{value * 1000:g}mm"


def compute_metrics(trace: Trace) -> dict[str, Any]:
    """All reproducible figures of a run, as plain JSON-ready numbers.

    Keys: ise (eq. 28, m²·s), iae (T0·Σ‖e‖, m·s), rmse (m), ``enter_<band>_s`` and
    ``settle_<band>_s`` for the bands 0.05 m and 0.01 m (s, None if never), steady_state_max_error
    (max ‖e‖ over the last ``steady_window_s`` s, m: 30 s, or the last third of a run shorter
    than 90 s, see :func:`steady_window_samples`), max_abs_v, max_abs_w (applied), samples,
    samples_at_limit, clipped_samples, infeasible_samples (no feasible gains exist),
    solver_failures (the solver found none although they exist); max_abs_v_robot / max_abs_w_robot (the
    robot's achieved velocities) and the reference's admissibility (``reference_*``).

    Times are on the sample grid, n·T0, as :func:`grid_time` rounds them (3.4, not
    3.4000000000000004); they depend on the sample indices and T0 alone, so the same figures
    come back from a log.
    """
    exp = trace.experiment
    T0 = exp.sample_time
    e = trace.e_norm
    t = trace.t
    n_last = int(len(t)) - 1
    out: dict[str, Any] = {
        "samples": int(len(t)),
        "duration_s": grid_time(n_last, T0),
        "ise": ise(trace),
        "iae": float(T0 * np.sum(e)),
        "rmse": float(math.sqrt(float(np.mean(e * e)))),
        "final_error": float(e[-1]),
    }
    for band in THRESHOLDS:
        enter, stay = settling_indices(e, band)
        out[f"enter_{_mm(band)}_s"] = None if enter is None else grid_time(enter, T0)
        out[f"settle_{_mm(band)}_s"] = None if stay is None else grid_time(stay, T0)
    m = steady_window_samples(n_last, T0)
    out["steady_window_s"] = grid_time(m, T0)  # the window is (duration_s − this, duration_s]
    out["steady_state_max_error"] = float(np.max(e[n_last - m + 1 :]))
    v_max, w_max = exp.limits.v_max, exp.limits.w_max
    out["max_abs_v"] = float(np.max(np.abs(trace.v)))
    out["max_abs_w"] = float(np.max(np.abs(trace.w)))
    out["max_abs_v_cmd"] = float(np.max(np.abs(trace.v_cmd)))
    out["max_abs_w_cmd"] = float(np.max(np.abs(trace.w_cmd)))
    # What the robot achieved (its velocity loop may overshoot the applied command).
    out["max_abs_v_robot"] = float(np.max(np.abs(trace.v_robot)))
    out["max_abs_w_robot"] = float(np.max(np.abs(trace.w_robot)))
    at_limit = (np.abs(trace.v) >= v_max * (1 - _AT_LIMIT_RTOL)) | (np.abs(trace.w) >= w_max * (1 - _AT_LIMIT_RTOL))
    out["samples_at_limit"] = int(np.count_nonzero(at_limit))
    out["clipped_samples"] = int(np.count_nonzero(trace.clipped))
    out["infeasible_samples"] = int(np.count_nonzero(~trace.feasible))
    # The solver missed a feasible point the exact solver exhibits (SLSQP): not infeasibility.
    out["solver_failures"] = int(np.count_nonzero(trace.solver_failure))
    adm = reference_admissibility(trace)
    out["reference_max_v"] = adm.max_v
    out["reference_max_abs_w"] = adm.max_abs_w
    out["reference_corners"] = adm.discontinuities
    out["reference_admissible"] = adm.admissible
    return out


def reference_admissibility(trace: Trace) -> Admissibility:
    """Admissibility of the trace's reference over the samples it covers (t_0 .. t_N)."""
    exp = trace.experiment
    ref = ReferenceSamples(
        trace.t,
        trace.x_ref,
        trace.y_ref,
        trace.theta_ref,
        trace.v_ref,
        trace.w_ref,
        corner_count(exp.trajectory, float(trace.t[-1])),
    )
    return admissibility(ref, exp.limits.v_max, exp.limits.w_max)


def timing_metrics(trace: Trace) -> dict[str, float]:
    """Wall-clock figures of the gain selection (not reproducible: timing.json only), s."""
    st = trace.solve_time
    # The median by sorting: np.median imports numpy.ma on its first call, a tenth of what
    # the log of a short run costs.
    ordered, mid = np.sort(st), len(st) // 2
    median = ordered[mid] if len(st) % 2 else (ordered[mid - 1] + ordered[mid]) / 2
    return {
        "solve_time_median_s": float(median),
        "solve_time_max_s": float(np.max(st)),
        "solve_time_total_s": float(np.sum(st)),
    }
