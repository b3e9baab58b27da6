"""Figures of merit of a run: pure functions of a Trace (DESIGN §7).

:func:`compute_metrics` gives the reproducible figures (summary.json); :func:`timing_metrics`
the wall-clock ones, kept apart because they differ between two runs of the same spec.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from trapctl.reference import Admissibility, ReferenceSamples, admissibility, corner_count
from trapctl.trace import Trace

__all__ = ["ise", "compute_metrics", "timing_metrics", "settling_times", "THRESHOLDS"]

THRESHOLDS = (0.05, 0.01)  # m: the bands of the settling times
_AT_LIMIT_RTOL = 1e-9


def ise(trace: Trace) -> float:
    """Eq. (28): T0·Σ_i ((x_i − x_ref,i)² + (y_i − y_ref,i)²) over every sample from n = 0, m²·s."""
    ex, ey = trace.e_x, trace.e_y
    return float(trace.experiment.sample_time * np.sum(ex * ex + ey * ey))


def settling_times(t: np.ndarray, e: np.ndarray, threshold: float) -> tuple[float | None, float | None]:
    """(time to enter, time to stay) within ``threshold``: first t with e < threshold, and the
    first t after which e stays below it to the end; None when it never happens."""
    inside = e < threshold
    if not inside.any():
        return None, None
    enter = float(t[int(np.argmax(inside))])
    if not inside[-1]:
        return enter, None
    outside = np.flatnonzero(~inside)
    stay = float(t[0]) if outside.size == 0 else float(t[outside[-1] + 1])
    return enter, stay


def _mm(value: float) -> str:
    return f"{value * 1000:g}mm"


def compute_metrics(trace: Trace, *, steady_window: float = 30.0) -> dict[str, Any]:
    """All reproducible figures of a run, as plain JSON-ready numbers.

    Keys: ise (eq. 28, m²·s), iae (T0·Σ‖e‖, m·s), rmse (m), ``enter_<band>_s`` and
    ``settle_<band>_s`` for the bands 0.05 m and 0.01 m (s, None if never), steady_state_max_error
    (max ‖e‖ over the last ``steady_window`` s, m), max_abs_v, max_abs_w (applied), samples,
    samples_at_limit, clipped_samples, infeasible_samples (no feasible gains exist),
    solver_failures (the solver found none although they exist); max_abs_v_robot / max_abs_w_robot (the
    robot's achieved velocities) and the reference's admissibility (``reference_*``).
    """
    exp = trace.experiment
    T0 = exp.sample_time
    e = trace.e_norm
    t = trace.t
    out: dict[str, Any] = {
        "samples": int(len(t)),
        "duration_s": float(t[-1]),
        "ise": ise(trace),
        "iae": float(T0 * np.sum(e)),
        "rmse": float(math.sqrt(float(np.mean(e * e)))),
        "final_error": float(e[-1]),
    }
    for band in THRESHOLDS:
        enter, stay = settling_times(t, e, band)
        out[f"enter_{_mm(band)}_s"] = enter
        out[f"settle_{_mm(band)}_s"] = stay
    window = t >= t[-1] - steady_window + 1e-9 * T0
    out["steady_window_s"] = float(steady_window)
    out["steady_state_max_error"] = float(np.max(e[window]))
    v_max, w_max = exp.limits.v_max, exp.limits.w_max
    out["max_abs_v"] = float(np.max(np.abs(trace.v)))
    out["max_abs_w"] = float(np.max(np.abs(trace.w)))
    out["max_abs_v_cmd"] = float(np.max(np.abs(trace.v_cmd)))
    out["max_abs_w_cmd"] = float(np.max(np.abs(trace.w_cmd)))
    # What the robot achieved (its velocity loop may overshoot the applied command).
    out["max_abs_v_robot"] = float(np.max(np.abs(trace.v_robot)))
    out["max_abs_w_robot"] = float(np.max(np.abs(trace.w_robot)))
    at_limit = (np.abs(trace.v) >= v_max * (1 - _AT_LIMIT_RTOL)) | (
        np.abs(trace.w) >= w_max * (1 - _AT_LIMIT_RTOL)
    )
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
    ref = ReferenceSamples(trace.t, trace.x_ref, trace.y_ref, trace.theta_ref, trace.v_ref,
                           trace.w_ref, corner_count(exp.trajectory, float(trace.t[-1])))
    return admissibility(ref, exp.limits.v_max, exp.limits.w_max)


def timing_metrics(trace: Trace) -> dict[str, float]:
    """Wall-clock figures of the gain selection (not reproducible: timing.json only), s."""
    st = trace.solve_time
    return {
        "solve_time_median_s": float(np.median(st)),
        "solve_time_max_s": float(np.max(st)),
        "solve_time_total_s": float(np.sum(st)),
    }
