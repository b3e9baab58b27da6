"""The per-sample gain NLP: exact solver against brute force, SLSQP against exact.

The brute force here evaluates eq. (12) on a grid with numpy, written from the paper's
equations independently of ``trapctl.gains.evaluate``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapctl.controllers.trapezoidal import gain_problem
from trapctl.gains import GainProblem, evaluate, solve_exact, solve_fallback, solve_slsqp
from trapctl.reference import sample_reference
from trapctl.closedloop import simulate

from conftest import PAPER_SCENARIOS, paper_experiment


def grid_eval(p: GainProblem, kv: np.ndarray, kw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """V (len kv) and W (kv × kw) of eq. (12), vectorised, from the problem's raw data."""
    bx = p.c_x + kv * p.d_x
    by = p.c_y + kv * p.d_y
    raw = np.arctan2(by, bx)
    ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
    th = ref + np.mod(raw - ref + np.pi, 2 * np.pi) - np.pi  # branch nearest ref
    prev = th if p.theta_ez_prev is None else np.full_like(th, p.theta_ez_prev)
    V = np.hypot(bx, by)
    delta = th[:, None] - kw[None, :] * (prev[:, None] - p.theta) - p.theta
    W = (2 / p.T0) * delta - ((th - prev) / p.T0)[:, None]
    return V, W


def brute_force(p: GainProblem, n: int = 500, zoom: int = 200) -> tuple[bool, float, float]:
    """(feasible, best objective, resolution in objective) on an n×n grid plus a zoomed pass."""
    kv = np.linspace(p.k_min, p.k_max, n)
    kw = np.linspace(p.k_min, p.k_max, n)
    V, W = grid_eval(p, kv, kw)
    ok = (V[:, None] <= p.v_max) & (np.abs(W) <= p.w_max)
    h = (p.k_max - p.k_min) / (n - 1)
    if not ok.any():
        return False, math.inf, 0.0
    f = np.where(ok, kv[:, None] ** 2 + kw[None, :] ** 2, np.inf)
    i, j = np.unravel_index(np.argmin(f), f.shape)
    best = float(f[i, j])
    # zoom: ±2 cells around the best grid point
    kv2 = np.linspace(max(p.k_min, kv[i] - 2 * h), min(p.k_max, kv[i] + 2 * h), zoom)
    kw2 = np.linspace(max(p.k_min, kw[j] - 2 * h), min(p.k_max, kw[j] + 2 * h), zoom)
    V2, W2 = grid_eval(p, kv2, kw2)
    ok2 = (V2[:, None] <= p.v_max) & (np.abs(W2) <= p.w_max)
    if ok2.any():
        best = min(best, float(np.min(np.where(ok2, kv2[:, None] ** 2 + kw2[None, :] ** 2, np.inf))))
    h2 = 4 * h / (zoom - 1)
    return True, best, 2 * 2 * p.k_max * h2  # two cells of the zoomed grid, in f = k_v² + k_w²


def problems_from_trace(tr) -> list[GainProblem]:  # type: ignore[no-untyped-def]
    exp = tr.experiment
    ref = sample_reference(exp.trajectory, exp.sample_time, exp.n_samples + 1)
    kmin, kmax = exp.controller.k_bounds
    out = []
    for n in range(len(tr) - 1):
        prev = None if n == 0 else float(tr.theta_ez[n - 1])
        out.append(
            gain_problem(
                n, float(tr.x_meas[n]), float(tr.y_meas[n]), float(tr.theta_meas[n]), ref, prev,
                exp.sample_time, exp.limits.v_max, exp.limits.w_max, kmin, kmax,
            )
        )
    return out


def random_problems(rng: np.random.Generator, count: int) -> list[GainProblem]:
    """Random states around random references: errors up to 2 m, any headings."""
    out = []
    for _ in range(count):
        T0 = 0.1
        vr = rng.uniform(0.0, 0.5)
        thr = rng.uniform(-np.pi, np.pi)
        e = rng.normal(0.0, rng.choice([0.01, 0.1, 1.0]), 2)
        step = vr * T0 * np.array([np.cos(thr), np.sin(thr)])
        c = (2 / T0) * (e + step) - vr * np.array([np.cos(thr), np.sin(thr)])
        d = -(2 / T0) * e
        theta = rng.uniform(-10, 10)
        prev = None if rng.random() < 0.05 else theta + rng.normal(0, rng.choice([0.01, 0.3, 2.0]))
        kmin = rng.choice([0.94, rng.uniform(0.5, 0.98)])
        kmax = rng.uniform(kmin, 0.9999)
        out.append(GainProblem(float(c[0]), float(c[1]), float(d[0]), float(d[1]), theta, prev, T0,
                               0.55, 0.5, float(kmin), float(kmax)))
    return out


@pytest.fixture(scope="module")
def problems() -> list[GainProblem]:
    """≥ 2,000 problems: real C1 runs of the five paper scenarios (both plants) plus random."""
    rng = np.random.default_rng(7)
    real: list[GainProblem] = []
    for scen in PAPER_SCENARIOS:
        for model in ("kinematic", "pioneer3at"):
            tr = simulate(paper_experiment(scen, model=model, duration=40.0))
            real += problems_from_trace(tr)
    # keep every problem where (k_min, k_min) is not feasible, and a sample of the easy ones
    hard = [p for p in real if not _box_min_feasible(p)]
    easy = [p for p in real if _box_min_feasible(p)]
    pick = rng.choice(len(easy), size=min(len(easy), 400), replace=False)
    out = hard + [easy[i] for i in pick] + random_problems(rng, 1400)
    assert len(out) >= 2000
    assert len(hard) >= 100, "the paper scenarios must exercise the constraints"
    return out


def _box_min_feasible(p: GainProblem) -> bool:
    V, W = grid_eval(p, np.array([p.k_min]), np.array([p.k_min]))
    return bool(V[0] <= p.v_max and abs(W[0, 0]) <= p.w_max)


def test_exact_matches_brute_force(problems: list[GainProblem]) -> None:
    mismatched, worse = [], []
    for p in problems:
        sol = solve_exact(p)
        feasible, best, res = brute_force(p)
        if sol.feasible != feasible:
            mismatched.append((p, sol.feasible, feasible))
            continue
        if feasible:
            # the solution really is feasible (independent evaluation) and inside the box
            V, W = grid_eval(p, np.array([sol.k_v]), np.array([sol.k_w]))
            assert V[0] <= p.v_max and abs(W[0, 0]) <= p.w_max
            assert p.k_min <= sol.k_v <= p.k_max and p.k_min <= sol.k_w <= p.k_max
            f = sol.k_v**2 + sol.k_w**2
            if f > best + res:
                worse.append((p, f, best))
    assert not mismatched, f"{len(mismatched)} feasibility verdicts differ, e.g. {mismatched[:2]}"
    assert not worse, f"{len(worse)} exact optima worse than the grid, e.g. {worse[:2]}"


def test_slsqp_multistart_agrees_with_exact(problems: list[GainProblem]) -> None:
    rng = np.random.default_rng(3)
    idx = rng.choice(len(problems), size=300, replace=False)
    compared = 0
    for i in idx:
        p = problems[int(i)]
        ex = solve_exact(p)
        sq = solve_slsqp(p, warm=None, multistart=9)
        if not (ex.feasible and sq.feasible):
            continue
        compared += 1
        f_ex, f_sq = ex.k_v**2 + ex.k_w**2, sq.k_v**2 + sq.k_w**2
        # exact is the global optimum: never worse than a converged local solve
        assert f_ex <= f_sq + 1e-6
        # with multistart, SLSQP finds the same optimum
        assert abs(f_ex - f_sq) <= 1e-6, (p, ex, sq)
    assert compared >= 100


def test_infeasible_fallbacks_are_flagged_and_in_box() -> None:
    # A square corner: the robot heads +x, the reference turns to +y: W ≈ (π/2)/T0 needed.
    p = GainProblem(6.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.55, 0.5, 0.94, 0.999)
    assert not solve_exact(p).feasible
    for kind in ("least_violation", "k_max"):
        s = solve_fallback(p, kind)  # type: ignore[arg-type]
        assert not s.feasible
        assert 0.94 <= s.k_v <= 0.999 and 0.94 <= s.k_w <= 0.999
    lv = solve_fallback(p, "least_violation")
    km = solve_fallback(p, "k_max")
    viol = lambda s: max(s.v / 0.55, abs(s.w) / 0.5)  # noqa: E731
    assert viol(lv) <= viol(km) + 1e-12
    # least violation against a brute-force grid of the violation
    kv = np.linspace(0.94, 0.999, 400)
    V, W = grid_eval(p, kv, kv)
    grid_best = float(np.min(np.maximum(V[:, None] / 0.55, np.abs(W) / 0.5)))
    assert viol(lv) <= grid_best + 1e-6


def test_evaluate_matches_grid_formula() -> None:
    rng = np.random.default_rng(11)
    for p in random_problems(rng, 50):
        kv, kw = rng.uniform(p.k_min, p.k_max, 2)
        v, w, _ = evaluate(p, float(kv), float(kw))
        V, W = grid_eval(p, np.array([kv]), np.array([kw]))
        assert v == pytest.approx(float(V[0]), rel=1e-13, abs=1e-13)
        assert w == pytest.approx(float(W[0, 0]), rel=1e-12, abs=1e-11)
