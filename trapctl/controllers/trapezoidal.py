"""The trapezoidal-approximation law (paper §III; docs/architecture.md#control-law) and its variants C1 and C2.

    b(k_v)   = (2/T0)(p_ref,n+1 − k_v e_n − p_n) − ṗ_ref,n            eqs. (10)-(11), (5)
    θez,n+1  = atan2(b_y, b_x), unwrapped to the branch nearest θez,n   eq. (7)/(24)
    W_ez,n   = (θez,n+1 − θez,n)/T0                                     eq. (6)
    V_n+1    = |b|,   W_n+1 = (2/T0)(θez,n+1 − k_w(θez,n − θ_n) − θ_n) − W_ez,n   eq. (12)

Conventions: θez,0 := θez,1 (W_ez,0 = 0, no fictitious turn at rest) with θez,1 unwrapped
against θ_0; the robot heading is never wrapped; V = |b| >= 0 (atan2, not the paper's atan).
C1 chooses (k_v, k_w) per sample by the NLP of :mod:`trapctl.gains`; C2 fixes them.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Setup
from trapctl.gains import GainProblem, evaluate, solve_exact, solve_fallback, solve_slsqp

if TYPE_CHECKING:
    from trapctl.reference import ReferenceSamples

__all__ = ["TrapezoidalController", "gain_problem"]


def gain_problem(
    n: int,
    x: float,
    y: float,
    theta: float,
    ref: ReferenceSamples,
    theta_ez_prev: float | None,
    T0: float,
    v_max: float,
    w_max: float,
    k_min: float,
    k_max: float,
) -> GainProblem:
    """The per-sample NLP data: b(k_v) = c + k_v d from the pose and the reference at n, n+1."""
    two = 2.0 / T0
    xr1, yr1 = float(ref.x[n + 1]), float(ref.y[n + 1])
    vr, thr = float(ref.v[n]), float(ref.theta[n])
    c_x = two * (xr1 - x) - vr * math.cos(thr)
    c_y = two * (yr1 - y) - vr * math.sin(thr)
    d_x = -two * (float(ref.x[n]) - x)
    d_y = -two * (float(ref.y[n]) - y)
    return GainProblem(c_x, c_y, d_x, d_y, theta, theta_ez_prev, T0, v_max, w_max, k_min, k_max)


class TrapezoidalController:
    """C1 (NLP-tuned gains) or C2 (fixed gains) on the same law; holds θez,n between samples."""

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        self._ref = reference
        self._T0 = setup.sample_time
        self._v_max = setup.v_max
        self._w_max = setup.w_max
        self._variant = spec.variant
        if spec.variant == "c1":
            self._k_min, self._k_max = spec.k_bounds
            self._solver = spec.solver
            self._fallback = spec.fallback
            self._multistart = spec.multistart
        elif spec.variant == "c2":
            self._k_fixed = (spec.k_v, spec.k_w)
            self._k_min, self._k_max = min(self._k_fixed), max(self._k_fixed)
        else:  # pragma: no cover - registry guards this
            raise ValueError(f"not a trapezoidal variant: {spec.variant}")
        self._theta_ez_prev: float | None = None
        self._warm: tuple[float, float] | None = None

    def problem(self, n: int, x: float, y: float, theta: float) -> GainProblem:
        """The NLP this sample would solve (also used to record problems for tests/benchmarks)."""
        return gain_problem(
            n,
            x,
            y,
            theta,
            self._ref,
            self._theta_ez_prev,
            self._T0,
            self._v_max,
            self._w_max,
            self._k_min,
            self._k_max,
        )

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        p = self.problem(n, x, y, theta)
        if self._variant == "c2":
            k_v, k_w = self._k_fixed
            v, w, th = evaluate(p, k_v, k_w)
            cmd = Command(v, w, k_v, k_w, th, True, 0, 0.0)
        else:
            t0 = time.perf_counter()
            if self._solver == "exact":
                sol = solve_exact(p)
                if not sol.feasible and self._fallback != "least_violation":
                    sol = solve_fallback(p, self._fallback)
            else:
                sol = solve_slsqp(p, self._warm, self._multistart, self._fallback)
            dt = time.perf_counter() - t0
            self._warm = (sol.k_v, sol.k_w)
            # feasible: the NLP has a feasible point (a solver failure is not an infeasible sample)
            cmd = Command(
                sol.v,
                sol.w,
                sol.k_v,
                sol.k_w,
                sol.theta_ez,
                sol.feasible or sol.solver_failure,
                sol.iterations,
                dt,
                sol.solver_failure,
            )
        self._theta_ez_prev = cmd.theta_ez
        return cmd
