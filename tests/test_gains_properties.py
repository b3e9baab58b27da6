"""Property-based checks of the gain NLP (issue 10) over adversarial families of problems.

Every verdict of ``solve_exact`` is checked against a brute force that evaluates the law with
its own numpy implementation, written here from docs/architecture.md#control-law (not trapctl.gains' internals):

    b(k_v) = c + k_v d,   θez,n+1 = arg b unwrapped to the branch nearest θez,n (θ_0 at n = 0)
    V = |b|,   W = (2/T0)(θez,n+1 − k_w(θez,n − θ_n) − θ_n) − (θez,n+1 − θez,n)/T0

- a 2,000 × 2,000 grid of the box plus a zoomed 400 × 400 pass around its best point: the
  exact optimum is never worse than the grid's by more than the zoomed grid's resolution, and
  the exact solver never says "infeasible" where the grid finds a feasible point;
- an "infeasible" verdict also needs a certificate: the V interval is empty, or the θez,n+1
  reached on every cell of a fine k_v grid (θez is monotone between consecutive points on a
  branch) misses the window of θez,n+1 at which some k_w meets |W| <= W_max; a cell that
  cannot be excluded is zoomed twice (2,000 points each), where a feasible point would refute
  the verdict;
- a "feasible" verdict comes with its point, and the point's V and W evaluated by the law
  (here, and by trapctl's own ``evaluate`` with no tolerance at all) meet the limits.

"Feasible" on the grid means: within the limits by more than the rounding of the law
(a few ulps of the terms of W), so that a grid point that only rounding makes feasible does not
count for or against the solver.

The families: b passing 1e-9 … 1e-3 from the origin inside the box; θez near the unwrapping's
branch cut; n = 0; k_min = k_max; the V circle tangent to the line b(k_v); the W boundary
nearly tangent to the feasible set; limits at 1e-6 and 1e3; T0 from 1e-3 to 1 s. The default
run draws a few dozen problems per family (a few hundred in all); the slow set 1,000 each.
Hypothesis is derandomized, so CI sees the same problems every time.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trapctl.gains import GainProblem, evaluate, solve_exact

EPS = np.finfo(float).eps
GRID = 2000
ZOOM = 400
DEFAULT_EXAMPLES = 60
SLOW_EXAMPLES = 1000

# --- the law, independently -------------------------------------------------------------------


def law(p: GainProblem, kv: np.ndarray, kw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (len kv), W (kv × kw) and θez,n+1 (len kv) of eq. (12), vectorised."""
    kv = np.asarray(kv, dtype=float)
    kw = np.asarray(kw, dtype=float)
    bx = p.c_x + kv * p.d_x
    by = p.c_y + kv * p.d_y
    ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
    th = ref + (np.mod(np.arctan2(by, bx) - ref + np.pi, 2.0 * np.pi) - np.pi)
    prev = th if p.theta_ez_prev is None else np.full_like(th, p.theta_ez_prev)
    V = np.sqrt(bx * bx + by * by)
    delta = th[:, None] - kw[None, :] * (prev - p.theta)[:, None] - p.theta
    W = (2.0 / p.T0) * delta - ((th - prev) / p.T0)[:, None]
    return V, W, th


#: The exact solver builds its candidates on the limits scaled by 1 − 1e-12 (a rounding margin,
#: gains.py). The grid searches the same set: at a tangency of V(k_v) with V_max that margin
#: moves the feasible end of k_v by √(2·1e-12)·V_max/|d| (2.2e-8 on the v_tangent family), more
#: than the grid's own resolution of the objective.
MARGIN = 1.0 - 1e-12


def tolerances(p: GainProblem) -> tuple[float, float]:
    """Rounding of V and W as computed by any implementation of the law (a few ulps of terms)."""
    ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
    tol_v = 16 * EPS * (math.hypot(p.c_x, p.c_y) + math.hypot(p.d_x, p.d_y))
    tol_w = 64 * EPS * (2 * abs(ref) + abs(p.theta) + 2 * math.pi + 1.0) / p.T0
    return tol_v, tol_w


def kw_window(p: GainProblem, th: np.ndarray, w_lim: float) -> tuple[np.ndarray, np.ndarray]:
    """For each θez,n+1: the k_w in the box with |W| <= w_lim (W is affine in k_w): [lo, hi]."""
    prev = th if p.theta_ez_prev is None else np.full_like(th, p.theta_ez_prev)
    w0 = (2.0 / p.T0) * (th - p.theta) - (th - prev) / p.T0  # W at k_w = 0
    slope = (2.0 / p.T0) * (prev - p.theta)  # W = w0 − slope·k_w
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a tiny slope: an unbounded window
        a = (w0 - w_lim) / slope
        b = (w0 + w_lim) / slope
    lo = np.where(slope > 0, a, np.where(slope < 0, b, np.where(np.abs(w0) <= w_lim, -np.inf, np.inf)))
    hi = np.where(slope > 0, b, np.where(slope < 0, a, np.where(np.abs(w0) <= w_lim, np.inf, -np.inf)))
    return np.maximum(lo, p.k_min), np.minimum(hi, p.k_max)


# --- brute force ----------------------------------------------------------------------------------


def grid_best_full(p: GainProblem, kv: np.ndarray, kw: np.ndarray) -> tuple[float, float, float]:
    """(best objective, k_v, k_w) over the robustly feasible points of the grid kv × kw, the
    law evaluated at every point (inf when none)."""
    tol_v, tol_w = tolerances(p)
    V, _, th = law(p, kv, kw[:1])
    prev = th if p.theta_ez_prev is None else np.full_like(th, p.theta_ez_prev)
    # eq. (12) at every grid point, with the k_w-free terms computed once per row
    w0 = (2.0 / p.T0) * (th - p.theta) - (th - prev) / p.T0
    W = np.multiply.outer((2.0 / p.T0) * (prev - p.theta), kw)
    np.subtract(w0[:, None], W, out=W)
    np.abs(W, out=W)
    ok = W <= p.w_max * MARGIN - tol_w
    ok[V > p.v_max * MARGIN - tol_v] = False
    rows = ok.any(axis=1)
    if not rows.any():
        return math.inf, math.nan, math.nan
    j = ok.argmax(axis=1)  # the lowest feasible k_w of each row is that row's best
    f = np.where(rows, kv * kv + kw[j] ** 2, np.inf)
    i = int(np.argmin(f))
    return float(f[i]), float(kv[i]), float(kw[j[i]])


def grid_best_rows(p: GainProblem, kv: np.ndarray, kw: np.ndarray) -> tuple[float, float, float]:
    """The same as :func:`grid_best_full` at O(len kv) cost: W is affine in k_w (eq. 12), so
    each row's feasible grid points are a run of kw found by its closed-form window; the
    lowest one of each row is then checked by evaluating the law there (the next one up if
    rounding rejects it)."""
    tol_v, tol_w = tolerances(p)
    w_lim = p.w_max * MARGIN - tol_w
    V, _, th = law(p, kv, kw[:1])
    lo, hi = kw_window(p, th, w_lim)
    best = (math.inf, math.nan, math.nan)
    j = np.searchsorted(kw, lo, side="left")
    for step in (0, 1):
        jj = np.minimum(j + step, len(kw) - 1)
        rows = (V <= p.v_max * MARGIN - tol_v) & (j + step < len(kw)) & (kw[jj] <= hi)
        if not rows.any():
            continue
        ki, kj = kv[rows], kw[jj[rows]]
        ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
        bx, by = p.c_x + ki * p.d_x, p.c_y + ki * p.d_y
        t = ref + (np.mod(np.arctan2(by, bx) - ref + np.pi, 2.0 * np.pi) - np.pi)
        prev = t if p.theta_ez_prev is None else p.theta_ez_prev
        Wp = (2.0 / p.T0) * (t - kj * (prev - p.theta) - p.theta) - (t - prev) / p.T0
        good = (np.abs(Wp) <= w_lim) & (np.sqrt(bx * bx + by * by) <= p.v_max * MARGIN - tol_v)
        if good.any():
            f = np.where(good, ki * ki + kj * kj, np.inf)
            i = int(np.argmin(f))
            if f[i] < best[0]:
                best = (float(f[i]), float(ki[i]), float(kj[i]))
    return best


def brute_force(p: GainProblem, full: bool = False) -> tuple[float, float]:
    """(best objective on the 2,000² grid and its 400² zoom, resolution of that objective)."""
    grid_best = grid_best_full if full else grid_best_rows
    kv = np.linspace(p.k_min, p.k_max, GRID)
    kw = np.linspace(p.k_min, p.k_max, GRID)
    best, i_kv, i_kw = grid_best(p, kv, kw)
    if best == math.inf:
        return math.inf, 0.0
    h = (p.k_max - p.k_min) / (GRID - 1)
    kv2 = np.linspace(max(p.k_min, i_kv - 2 * h), min(p.k_max, i_kv + 2 * h), ZOOM)
    kw2 = np.linspace(max(p.k_min, i_kw - 2 * h), min(p.k_max, i_kw + 2 * h), ZOOM)
    best = min(best, grid_best(p, kv2, kw2)[0])
    h2 = 4 * h / (ZOOM - 1)
    return best, 4 * p.k_max * h2 + 1e-12


def feasible_point_in(p: GainProblem, lo: float, hi: float, depth: int = 2) -> bool:
    """Whether a 1-D scan of [lo, hi] (the best k_w per k_v in closed form) finds a robustly
    feasible point, zooming into the cells that the θez argument cannot exclude."""
    tol_v, tol_w = tolerances(p)
    kv = np.linspace(lo, hi, 2001)
    V, _, th = law(p, kv, np.array([p.k_min]))
    kwl, kwh = kw_window(p, th, p.w_max - 2 * tol_w)
    ok = (V <= p.v_max - tol_v) & (kwl <= kwh)
    if ok.any():
        # the scan's claim, checked by the law itself at the point it names
        i = int(np.argmax(ok))
        Vi, Wi, _ = law(p, kv[i : i + 1], np.array([kwl[i]]))
        return bool(Vi[0] <= p.v_max - tol_v and abs(Wi[0, 0]) <= p.w_max - tol_w)
    if depth == 0:
        return False
    cells = candidate_cells(p, kv, V, th)
    return any(feasible_point_in(p, float(kv[i]), float(kv[i + 1]), depth - 1) for i in cells[:8])


def theta_window(p: GainProblem) -> tuple[float, float]:
    """θez,n+1 values (n >= 1) or |θez,1 − θ_0| values (n = 0) at which some k_w in the box
    meets |W| <= W_max (with a rounding allowance)."""
    _tol_v, tol_w = tolerances(p)
    w = p.w_max + 2 * tol_w
    if p.theta_ez_prev is None:
        # W = (2/T0)(1 − k_w)(θez,1 − θ_0): smallest at k_max
        dmax = 0.5 * p.T0 * w / (1.0 - p.k_max) if p.k_max < 1.0 else math.inf
        return -dmax, dmax
    prev = p.theta_ez_prev
    slope = (2.0 / p.T0) * (prev - p.theta)
    s_lo, s_hi = sorted((slope * p.k_min, slope * p.k_max))
    # W = (θ + prev − 2θ_n)/T0 − slope·k_w  ∈ [−w, w]
    return p.T0 * (s_lo - w) - prev + 2 * p.theta, p.T0 * (s_hi + w) - prev + 2 * p.theta


def candidate_cells(p: GainProblem, kv: np.ndarray, V: np.ndarray, th: np.ndarray) -> list[int]:
    """Cells [kv_i, kv_i+1] that the interval argument cannot exclude: V can meet the limit
    (|b| is convex in k_v, so a cell whose ends both exceed it by more than its chord sag is
    out) and the θez,n+1 (n = 0: θez,1 − θ_0) hull of the cell meets the window."""
    tol_v, _ = tolerances(p)
    lo, hi = theta_window(p)
    ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
    x = th - ref if p.theta_ez_prev is None else th
    a, b = x[:-1], x[1:]
    jump = np.abs(b - a) > np.pi  # the unwrapping changes branch inside: keep the cell
    h_lo, h_hi = np.minimum(a, b), np.maximum(a, b)
    if p.theta_ez_prev is None:
        # the window is on |θez,1 − θ_0|: a cell whose ends differ in sign contains 0
        cross = (a <= 0) != (b <= 0)
        meets = cross | ((h_lo <= hi) & (h_hi >= lo))
    else:
        meets = (h_lo <= hi) & (h_hi >= lo)
    # min of |b| on a cell: below min(V_i, V_i+1); the line's closest approach may be inside
    dd = p.d_x**2 + p.d_y**2
    k0 = -(p.c_x * p.d_x + p.c_y * p.d_y) / dd if dd > 0 else math.inf
    vmin = np.minimum(V[:-1], V[1:])
    inside = (kv[:-1] <= k0) & (k0 <= kv[1:])
    v0 = abs(p.c_x * p.d_y - p.c_y * p.d_x) / math.sqrt(dd) if dd > 0 else float(V[0])
    vmin = np.where(inside, v0, vmin)
    v_ok = vmin <= p.v_max + tol_v
    return [int(i) for i in np.flatnonzero((meets | jump) & v_ok)]


def certify_infeasible(p: GainProblem) -> str | None:
    """None when infeasibility is proven (or below every resolution here); else a description
    of the feasible point found."""
    kv = np.linspace(p.k_min, p.k_max, 20001)
    V, _, th = law(p, kv, np.array([p.k_min]))
    if p.k_min == p.k_max:
        return "feasible point at k_min = k_max" if feasible_point_in(p, p.k_min, p.k_max, 0) else None
    for i in candidate_cells(p, kv, V, th)[:16]:
        if feasible_point_in(p, float(kv[i]), float(kv[i + 1])):
            return f"a feasible point in k_v ∈ [{kv[i]!r}, {kv[i + 1]!r}]"
    return None


# --- the property -------------------------------------------------------------------------------


def check(p: GainProblem, full: bool = False) -> None:
    sol = solve_exact(p)
    assert p.k_min <= sol.k_v <= p.k_max and p.k_min <= sol.k_w <= p.k_max, (p, sol)
    v, w, th = evaluate(p, sol.k_v, sol.k_w)
    assert (v, w, th) == (sol.v, sol.w, sol.theta_ez), "the solution's command is not the law's"
    meets = v <= p.v_max and abs(w) <= p.w_max
    assert sol.feasible == meets, f"feasible={sol.feasible} but the point {'meets' if meets else 'misses'} the limits"
    best, res = brute_force(p, full)
    if sol.feasible:
        tol_v, tol_w = tolerances(p)
        V, W, _ = law(p, np.array([sol.k_v]), np.array([sol.k_w]))
        assert V[0] <= p.v_max + tol_v and abs(W[0, 0]) <= p.w_max + tol_w, (p, sol, V, W)
        f = sol.k_v**2 + sol.k_w**2
        assert f <= best + res, f"exact {f!r} worse than the grid {best!r} (+{res:.3g}): {p}"
    else:
        assert best == math.inf, f"exact says infeasible, the grid finds objective {best!r}: {p}"
        found = certify_infeasible(p)
        assert found is None, f"exact says infeasible, but {found}: {p}"


# --- the families -------------------------------------------------------------------------------

unit = st.floats(0.0, 1.0)
angle = st.floats(-math.pi, math.pi)


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


@st.composite
def base(draw: Callable[..., Any], *, T0: float | None = None, scale: float = 1.0,
         first: bool | None = None, k_equal: bool = False) -> dict[str, Any]:
    """A plausible sample: a reference moving at V_ref, a tracking error up to ~3 m, any
    headings; the data of b(k_v) = c + k_v d as docs/architecture.md#control-law defines them."""
    T0 = draw(st.sampled_from([0.1, 0.05, 0.2])) if T0 is None else T0
    v_max = 0.55 * scale
    w_max = draw(st.sampled_from([0.5, 0.25, 1.0, 2.0]))
    vr = draw(unit) * 0.9 * v_max
    thr = draw(angle)
    e_mag = draw(log_uniform(1e-4, 3.0)) * scale
    e_ang = draw(angle)
    ex, ey = e_mag * math.cos(e_ang), e_mag * math.sin(e_ang)
    ux, uy = math.cos(thr), math.sin(thr)
    c_x = (2 / T0) * (ex + vr * T0 * ux) - vr * ux  # (2/T0)(p_ref,n+1 − p_n) − ṗ_ref,n
    c_y = (2 / T0) * (ey + vr * T0 * uy) - vr * uy
    d_x, d_y = -(2 / T0) * ex, -(2 / T0) * ey
    theta = draw(st.floats(-20.0, 20.0))
    if first is None:
        first = draw(st.integers(0, 19)) == 0
    prev = None if first else theta + draw(st.sampled_from([0.01, 0.3, 2.0])) * draw(st.floats(-1.0, 1.0))
    k_min = draw(st.sampled_from([0.94, 0.5, 0.8, 0.9]))
    k_max = k_min if k_equal else k_min + (0.9999 - k_min) * draw(st.floats(0.0, 1.0))
    return dict(c_x=c_x, c_y=c_y, d_x=d_x, d_y=d_y, theta=theta, theta_ez_prev=prev, T0=T0,
                v_max=v_max, w_max=w_max, k_min=k_min, k_max=k_max)


def _arg_b(q: dict[str, Any], k: float) -> float:
    return math.atan2(q["c_y"] + k * q["d_y"], q["c_x"] + k * q["d_x"])


@st.composite
def near_origin(draw: Callable[..., Any]) -> GainProblem:
    """b(k_v) passes within 1e-9 … 1e-3 of the origin at a k_v inside the box."""
    q = draw(base())
    k0 = q["k_min"] + (q["k_max"] - q["k_min"]) * draw(unit)
    phi = draw(angle)
    dn = draw(log_uniform(0.05, 100.0))
    dist = draw(log_uniform(1e-9, 1e-3)) * draw(st.sampled_from([-1.0, 1.0]))
    dx, dy = dn * math.cos(phi), dn * math.sin(phi)
    q.update(d_x=dx, d_y=dy, c_x=-k0 * dx - dist * math.sin(phi), c_y=-k0 * dy + dist * math.cos(phi))
    if q["theta_ez_prev"] is not None:
        # headings near b's direction at the closest approach, so W can be met around there
        q["theta_ez_prev"] = phi + math.copysign(math.pi / 2, dist) + draw(st.floats(-1.0, 1.0))
        q["theta"] = q["theta_ez_prev"] + draw(st.floats(-0.3, 0.3))
    q["w_max"] = draw(log_uniform(0.05, 50.0))
    return GainProblem(**q)


@st.composite
def branch_cut(draw: Callable[..., Any]) -> GainProblem:
    """θez,n+1 crosses the unwrapping's branch cut (b anti-parallel to θez,n) inside the box,
    or passes within 1e-12 … 1e-3 rad of it."""
    q = draw(base(first=False))
    kc = q["k_min"] + (q["k_max"] - q["k_min"]) * draw(unit)
    off = draw(st.sampled_from([0.0, 1.0])) * draw(log_uniform(1e-12, 1e-3)) * draw(st.sampled_from([-1.0, 1.0]))
    q["theta_ez_prev"] = _arg_b(q, kc) + math.pi + off + 2 * math.pi * draw(st.integers(-3, 3))
    q["theta"] = q["theta_ez_prev"] + draw(st.floats(-2.0, 2.0))
    q["w_max"] = draw(log_uniform(1.0, 200.0))
    # a V limit the cut's neighbourhood can meet, so W decides
    q["v_max"] = math.hypot(q["c_x"] + kc * q["d_x"], q["c_y"] + kc * q["d_y"]) * draw(st.floats(0.8, 3.0))
    return GainProblem(**q)


@st.composite
def first_sample(draw: Callable[..., Any]) -> GainProblem:
    """n = 0: θez,0 := θez,1 (the robot at rest, no fictitious turn)."""
    q = draw(base(first=True))
    if draw(st.booleans()):  # b near the origin too, where θez,1 turns fast
        k0 = q["k_min"] + (q["k_max"] - q["k_min"]) * draw(unit)
        phi = draw(angle)
        dn = draw(log_uniform(0.05, 100.0))
        dist = draw(log_uniform(1e-9, 1e-2))
        q.update(d_x=dn * math.cos(phi), d_y=dn * math.sin(phi),
                 c_x=-k0 * dn * math.cos(phi) - dist * math.sin(phi),
                 c_y=-k0 * dn * math.sin(phi) + dist * math.cos(phi))
    q["w_max"] = draw(log_uniform(0.01, 5.0))
    return GainProblem(**q)


@st.composite
def equal_bounds(draw: Callable[..., Any]) -> GainProblem:
    """k_min = k_max: the box is a point."""
    q = draw(base(k_equal=True))
    q["w_max"] = draw(log_uniform(0.05, 50.0))
    q["v_max"] = draw(log_uniform(0.05, 50.0))
    return GainProblem(**q)


@st.composite
def v_tangent(draw: Callable[..., Any]) -> GainProblem:
    """The circle |b| = V_max tangent to the line b(k_v) (within ±1e-15 … 1e-6 relative) at a
    k_v inside the box."""
    q = draw(base())
    kt = q["k_min"] + (q["k_max"] - q["k_min"]) * draw(unit)
    phi = draw(angle)
    dn = draw(log_uniform(0.05, 100.0))
    dist = draw(log_uniform(1e-3, 2.0))
    dx, dy = dn * math.cos(phi), dn * math.sin(phi)
    q.update(d_x=dx, d_y=dy, c_x=-kt * dx - dist * math.sin(phi), c_y=-kt * dy + dist * math.cos(phi))
    rel = draw(st.sampled_from([0.0, 1.0])) * draw(log_uniform(1e-15, 1e-6)) * draw(st.sampled_from([-1.0, 1.0]))
    q["v_max"] = dist * (1.0 + rel)
    if q["theta_ez_prev"] is not None:
        q["theta_ez_prev"] = phi + math.pi / 2 + draw(st.floats(-0.5, 0.5))
        q["theta"] = q["theta_ez_prev"] + draw(st.floats(-0.3, 0.3))
    q["w_max"] = draw(log_uniform(0.05, 50.0))
    return GainProblem(**q)


@st.composite
def w_tangent(draw: Callable[..., Any]) -> GainProblem:
    """W_max within ±1e-6 relative of the least |W| the box reaches where V is met: the W
    boundary nearly tangent to the set of V-feasible gains."""
    q = draw(base())
    q["v_max"] = 1e3  # keep V out of the way
    p = GainProblem(**{**q, "w_max": 1.0})
    kv = np.linspace(p.k_min, p.k_max, 4001)
    _, W, _ = law(p, kv, np.array([p.k_min, p.k_max]))
    lo = np.minimum(W[:, 0], W[:, 1])
    hi = np.maximum(W[:, 0], W[:, 1])
    dist = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    least = float(np.min(dist))
    if least <= 1e-9:
        least = float(np.max(dist)) * draw(st.floats(0.1, 1.0)) + 1e-6
    rel = draw(st.sampled_from([0.0, 1.0])) * draw(log_uniform(1e-15, 1e-6)) * draw(st.sampled_from([-1.0, 1.0]))
    q["w_max"] = least * (1.0 + rel)
    return GainProblem(**q)


@st.composite
def extreme_limits(draw: Callable[..., Any]) -> GainProblem:
    """V_max and W_max at 1e-6 and at 1e3 (the problem scaled with them)."""
    v_scale = draw(st.sampled_from([1e-6, 1e3])) / 0.55
    q = draw(base(scale=v_scale))
    w_max = draw(st.sampled_from([1e-6, 1e3])) * draw(st.floats(0.5, 2.0))
    q["w_max"] = w_max
    if q["theta_ez_prev"] is not None and draw(st.booleans()):
        # headings such that W can be met near some k_v: θez,n ≈ arg b there, θ_n close to it
        k = q["k_min"] + (q["k_max"] - q["k_min"]) * draw(unit)
        q["theta_ez_prev"] = _arg_b(q, k) + 2 * math.pi * draw(st.integers(-2, 2))
        q["theta"] = q["theta_ez_prev"] - w_max * q["T0"] * draw(log_uniform(0.01, 100.0)) * draw(
            st.sampled_from([-1.0, 1.0]))
    return GainProblem(**q)


@st.composite
def sample_times(draw: Callable[..., Any]) -> GainProblem:
    """T0 from 1e-3 to 1 s."""
    T0 = draw(log_uniform(1e-3, 1.0))
    return GainProblem(**draw(base(T0=T0)))


FAMILIES: dict[str, st.SearchStrategy[GainProblem]] = {
    "near_origin": near_origin(),
    "branch_cut": branch_cut(),
    "first_sample": first_sample(),
    "equal_bounds": equal_bounds(),
    "v_tangent": v_tangent(),
    "w_tangent": w_tangent(),
    "extreme_limits": extreme_limits(),
    "sample_times": sample_times(),
}


def _run(family: str, examples: int, full: bool = False) -> None:
    @settings(max_examples=examples, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck), print_blob=True)
    @given(FAMILIES[family])
    def prop(p: GainProblem) -> None:
        check(p, full)

    prop()


@pytest.mark.parametrize("family", list(FAMILIES))
def test_exact_against_brute_force(family: str) -> None:
    _run(family, DEFAULT_EXAMPLES)


@pytest.mark.slow
@pytest.mark.parametrize("family", list(FAMILIES))
def test_exact_against_brute_force_slow(family: str) -> None:
    _run(family, SLOW_EXAMPLES, full=True)


# Problems the slow set found while the solver was written (each was once worse than the grid
# or wrongly "infeasible"): b(k_v) within 1e-9 … 1e-7 of the origin, some with a box 6e-9 wide.
KNOWN_HARD = [
    GainProblem(-0.9400292480468749, -1e-08, 1.0, 0.0, -1.3207963267948966, -1.5707963267948966, 0.1, 0.55, 10.0,
                0.94, 0.9401169921875),
    GainProblem(-0.9400000598999999, 1e-07, 1.0, 0.0, 19.875, None, 0.1, 0.55, 1.0, 0.94, 0.9400000598999999),
    GainProblem(-0.5078841666745804, 0.790982726259725, 0.5403023058681398, -0.8414709848078965, 0.0, None, 0.1,
                0.55, 0.23713737056616552, 0.94, 0.94000000599),
    GainProblem(-0.3628862599758031, 0.8671294957045192, 0.38604921372157586, -0.9224781865090107, 0.0, None, 0.1,
                0.55, 0.23045993377341245, 0.94, 0.94000000599),
    GainProblem(-0.5, 1e-05, 1.0, 0.0, 1.0, None, 0.1, 0.55, 1.0, 0.5, 0.74995),
    GainProblem(-0.26930968194926197, 0.4212757947098164, 0.5403023058681398, -0.8414709848078965, 0.0, None, 0.1,
                0.55, 0.01, 0.5, 0.74995),
]


@pytest.mark.parametrize("p", KNOWN_HARD, ids=range(len(KNOWN_HARD)))
def test_known_hard_problems(p: GainProblem) -> None:
    check(p, full=True)
