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


@pytest.mark.parametrize("every", [pytest.param(4, id="a quarter"), pytest.param(1, id="all", marks=pytest.mark.slow)])
def test_exact_matches_brute_force(problems: list[GainProblem], every: int) -> None:
    # The default run takes every 4th problem (hard and easy alike); the slow set all of them.
    mismatched, worse = [], []
    for p in problems[::every]:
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


@pytest.mark.parametrize("size", [pytest.param(20, id="20"), pytest.param(300, id="300", marks=pytest.mark.slow)])
def test_slsqp_multistart_agrees_with_exact(problems: list[GainProblem], size: int) -> None:
    rng = np.random.default_rng(3)
    idx = rng.choice(len(problems), size=size, replace=False)
    compared = failures = 0
    for i in idx:
        p = problems[int(i)]
        ex = solve_exact(p)
        sq = solve_slsqp(p, warm=None, multistart=9)
        f_ex, f_sq = ex.k_v**2 + ex.k_w**2, sq.k_v**2 + sq.k_w**2
        if ex.feasible and sq.feasible:
            # exact is the global optimum: never worse than any feasible point SLSQP returns
            assert f_ex <= f_sq + 1e-6
        if sq.solver_failure:
            # No start converged: the sample says so (issue 10) and is not a converged solve
            # to compare; the exact solver certified the problem feasible.
            assert ex.feasible
            failures += 1
            continue
        if not (ex.feasible and sq.feasible):
            continue
        compared += 1
        # where SLSQP converges, with multistart it finds the same optimum
        assert abs(f_ex - f_sq) <= 1e-6, (p, ex, sq)
    assert compared >= size // 3
    assert failures <= max(1, size // 50), f"{failures} SLSQP solver failures in {size} problems"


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


# --- issue 10: the defects, each as a regression --------------------------------------------


def test_near_origin_optimum_is_not_missed() -> None:
    """Defect 1: b(k_v) passes ~1e-5 from the origin, where θez turns by almost π within a
    sliver of k_v. The old solver placed k_w there with one formula for θez and checked it with
    another, rejected every candidate and returned objective 1.8686 (the 2,000² grid's best
    too: it cannot see the sliver); the sliver holds 1.7712, exhibited and checked here by an
    independent evaluation of the law."""
    from test_gains_properties import check, law, tolerances

    p = GainProblem(36.46963569737406, 10.56815334900539, -38.710201666832766, -11.217423580351973,
                    -0.8109148777455963, -0.7020546526315576, 0.1, 0.55, 9.857421111210337, 0.94, 0.999)
    check(p)  # never worse than the grid, and its point meets the limits
    sol = solve_exact(p)
    assert sol.feasible and sol.k_v**2 + sol.k_w**2 < 1.78
    tol_v, tol_w = tolerances(p)
    V, W, _ = law(p, np.array([sol.k_v]), np.array([sol.k_w]))
    assert V[0] <= p.v_max + tol_v and abs(W[0, 0]) <= p.w_max + tol_w


def test_feasible_means_meets_both_limits_on_every_path() -> None:
    """Defect 2: the least-violation point of a feasible problem meets both limits, and says so."""
    rng = np.random.default_rng(5)
    for p in random_problems(rng, 200):
        for sol in (solve_exact(p), solve_fallback(p, "least_violation"), solve_fallback(p, "k_max")):
            V, W = grid_eval(p, np.array([sol.k_v]), np.array([sol.k_w]))
            meets = bool(V[0] <= p.v_max and abs(W[0, 0]) <= p.w_max)
            assert sol.feasible == meets, (p, sol)
        if solve_exact(p).feasible:
            assert solve_fallback(p, "least_violation").feasible  # violation <= 1 exists


def test_least_violation_prefers_meeting_the_other_limit() -> None:
    """Defect 4: V sets the violation (|b| >= 3.6 > V_max over the whole box); among the gains
    of least violation the one meeting |W| <= W_max with the lowest objective is chosen (the
    old rule took k_w = k_min and sent |W| = 0.62 > W_max)."""
    p = GainProblem(2.7, -0.15, 0.96, 0.95, 0.0, 0.16, 0.1, 0.55, 0.5, 0.94, 0.999)
    kv = np.linspace(p.k_min, p.k_max, 2001)
    kw = np.linspace(p.k_min, p.k_max, 20001)
    V, _ = grid_eval(p, kv, kw[:1])
    _, W = grid_eval(p, kv[:1], kw)  # the row k_v = k_min
    assert V.min() > p.v_max  # infeasible, V-dominated everywhere
    sol = solve_fallback(p, "least_violation")
    assert not sol.feasible and solve_exact(p) == sol
    # least max-violation: V's minimum over the box (at k_min, where |b| is least)
    assert sol.k_v == p.k_min and sol.v / p.v_max == pytest.approx(V.min() / p.v_max, rel=1e-12)
    # meets the W limit, at the lowest k_w that does (the grid's, to its resolution)
    assert abs(sol.w) <= p.w_max
    ok_row = np.abs(W[0]) <= p.w_max
    assert ok_row.any() and not np.abs(grid_eval(p, kv[:1], kw[:1])[1][0, 0]) <= p.w_max
    assert sol.k_w == pytest.approx(float(kw[np.argmax(ok_row)]), abs=2 * (kw[1] - kw[0]))


def meets(p: GainProblem, sol) -> bool:  # type: ignore[no-untyped-def]
    V, W = grid_eval(p, np.array([sol.k_v]), np.array([sol.k_w]))
    return bool(V[0] <= p.v_max and abs(W[0, 0]) <= p.w_max)


def test_slsqp_failure_is_reported_not_counted_infeasible() -> None:
    """A sliver SLSQP cannot find (b passes 5e-8 from the origin): the exact solver exhibits a
    feasible point, so the result is a solver failure, not an infeasible sample."""
    p = GainProblem(1.236061349279012, -3.243941901676267, -1.2517138636809455, 3.2850204978684028,
                    3.217467057171548, 3.272383133919549, 0.1, 0.55, 0.13250828207589208, 0.94, 0.999)
    ex = solve_exact(p)
    assert ex.feasible and meets(p, ex)
    sq = solve_slsqp(p, warm=None)
    assert sq.solver_failure
    assert sq.feasible == meets(p, sq)
    # a truly infeasible sample (a square corner) is not a solver failure
    corner = GainProblem(6.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.55, 0.5, 0.94, 0.999)
    sq = solve_slsqp(corner, warm=None)
    assert not sq.feasible and not sq.solver_failure


def _exact_vs_slsqp_run(scenario: str, model: str, duration: float, warm_only: bool = False) -> tuple[int, int, int]:
    """Every sample of a C1 SLSQP run against the exact solver on the same problem; returns
    (samples feasible for both, infeasible samples, warm-only failures the cold starts rescued).
    With ``warm_only``, each feasible sample is also solved warm-only from a 3 × 3 grid of the
    k box: whether the previous sample's gains alone lead SLSQP astray depends on the scipy
    release, a grid of poor warm starts does on every one."""
    tr = simulate(paper_experiment(scenario, model=model, duration=duration,
                                   controller={"variant": "c1", "solver": "slsqp"}))
    assert not tr.solver_failure.any(), f"{scenario}/{model}: SLSQP failures at {np.flatnonzero(tr.solver_failure)}"
    both = rescued = 0
    for n, p in enumerate(problems_from_trace(tr)):
        ex = solve_exact(p)
        if warm_only and ex.feasible:
            grid = np.linspace(p.k_min, p.k_max, 3)
            for warm in ((float(a), float(b)) for a in grid for b in grid):
                if solve_slsqp(p, warm, cold_starts=False).solver_failure:
                    sol = solve_slsqp(p, warm)
                    assert sol.feasible and not sol.solver_failure, f"n={n} warm={warm}: not rescued"
                    rescued += 1
        assert bool(tr.feasible[n]) == ex.feasible, f"{scenario}/{model} n={n}: slsqp {tr.feasible[n]}, exact {ex.feasible}"
        if ex.feasible:
            both += 1
            f_sq = float(tr.k_v[n] ** 2 + tr.k_w[n] ** 2)
            f_ex = ex.k_v**2 + ex.k_w**2
            assert f_ex <= f_sq + 1e-9, f"{scenario}/{model} n={n}: exact worse"
            assert abs(f_sq - f_ex) <= 1e-6, f"{scenario}/{model} n={n}: slsqp {f_sq!r} vs exact {f_ex!r}"
    return both, int(np.count_nonzero(~tr.feasible)), rescued


def test_slsqp_agrees_with_exact_on_the_square_corners() -> None:
    """Defect 3: on the square, warm-only SLSQP counted 104 infeasible samples against 18 for
    exact (90 s, kinematic). With the cold starts every verdict and optimum agrees."""
    both, infeasible, _ = _exact_vs_slsqp_run("square", "kinematic", 20.0)
    assert both > 100 and infeasible >= 2


def test_slsqp_cold_starts_rescue_the_circles_start() -> None:
    """On the r = 1.5 m circle (pioneer3at), warm-only SLSQP finds no feasible point from some
    starts in the k box (at n = 1 from the previous sample's gains, on scipy before 1.16), and
    the old code called such a sample infeasible; the cold starts find the optimum from each."""
    both, infeasible, rescued = _exact_vs_slsqp_run("circle-r1.5", "pioneer3at", 2.0, warm_only=True)
    assert both == 20 and infeasible == 0 and rescued >= 1  # problems_from_trace: n = 0 .. N − 1


@pytest.mark.slow
@pytest.mark.parametrize("model", ["kinematic", "pioneer3at"])
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_slsqp_agrees_with_exact_on_every_paper_sample(scenario: str, model: str) -> None:
    _exact_vs_slsqp_run(scenario, model, 90.0)


def test_least_violation_w_dominated_tie_prefers_meeting_v() -> None:
    """Defect 4, the other side: b(k_v) lies on a line through the origin, so θez and the W
    violation are the same for every k_v; W sets the violation. Among those ties the gains meet
    |V| <= V_max (from k_v = 0.8 on) at the lowest objective: k_v = 0.8, not k_min."""
    p = GainProblem(-0.36, -0.48, 0.3, 0.4, 0.0, -1.0, 0.1, 0.2, 0.5, 0.5, 0.99)
    kv = np.linspace(p.k_min, p.k_max, 2001)
    kw = np.linspace(p.k_min, p.k_max, 2001)
    V, W = grid_eval(p, kv, kw)
    viol = np.maximum(V[:, None] / p.v_max, np.abs(W) / p.w_max)
    least = float(viol.min())
    assert least > 1.0  # infeasible
    sol = solve_fallback(p, "least_violation")
    assert not sol.feasible and solve_exact(p) == sol
    assert max(sol.v / p.v_max, abs(sol.w) / p.w_max) <= least * (1 + 1e-9)
    assert sol.v <= p.v_max  # meets the other limit
    ties_meeting_v = kv[(viol.min(axis=1) <= least * (1 + 1e-9)) & (V <= p.v_max)]
    assert sol.k_v == pytest.approx(float(ties_meeting_v.min()), abs=2 * (kv[1] - kv[0]))
