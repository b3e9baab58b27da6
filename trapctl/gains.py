"""The per-sample NLP of paper §IV: choose (k_v, k_w) for the trapezoidal law.

    minimise  k_v² + k_w²                                    (eq. 27)
    s.t.      |V_n+1(k_v)| <= V_max,  |W_n+1(k_v, k_w)| <= W_max   (eq. 23, two-sided)
              k_min <= k_v, k_w <= k_max                     (eqs. 25-26)

Structure (docs/architecture.md#control-law). With e_n = p_ref,n − p_n the vector of eqs. (10)-(11) is affine in k_v,

    b(k_v) = c + k_v·d,   c = (2/T0)(p_ref,n+1 − p_n) − ṗ_ref,n,   d = −(2/T0)·e_n,

V = |b| (atan2 convention), θez,n+1 = arg b unwrapped to the branch nearest θez,n, and

    W = A(k_v) − B·k_w,   A = (θez,n+1 + θez,n − 2θ_n)/T0,   B = (2/T0)(θez,n − θ_n).

So |V| <= V_max is a quadratic inequality in k_v (an interval); for fixed k_v the feasible k_w
is an interval and the best k_w is its lowest point. θez is monotone in k_v on each branch of
the unwrapping (b moves on a straight line), which makes the W-feasible set an interval of k_v
with closed-form ends. What remains is a bounded 1-D problem in k_v, solved by a scan (uniform
in k_v, in θez, and geometric around the point where b passes closest to the origin, so that a
fast turn of θez is resolved) and golden-section refinement. At n = 0, θez,0 := θez,1 makes
W = (2/T0)(1 − k_w)(θez,1 − θ_0): the same machinery with |θez,1 − θ_0| in place of A.

**One law, one feasibility test.** :func:`evaluate` is eq. (12) as the controller applies it
(θez by :func:`theta_ez_of`), and :func:`meets_limits` is the only test of the limits. Every
candidate's k_w is derived from θez = :func:`theta_ez_of` (never from another formula for the
angle), then checked by evaluating the law; a candidate that rounding puts outside is refined
inwards with the same test. The closed forms only say where to look. A solution is
``feasible`` exactly when its (V, W) meet both limits, whatever path found it.

**Infeasible samples and the least-violation rule** (docs/architecture.md#control-law, fallback ``least_violation``).
When no (k_v, k_w) in the box meets both limits, the gains minimise the violation
max(|V_n+1|/V_max, |W_n+1|/W_max) over the box. Ties are broken in this order:

1. among the points of least max-violation, prefer one that meets the *other* limit (when V
   sets the violation, one with |W_n+1| <= W_max; when W sets it, one with |V_n+1| <= V_max);
2. then the lowest objective k_v² + k_w².

V depends on k_v alone and W is affine in k_w, so: when V sets the violation, k_v is the lowest
minimiser of |b(k_v)| over the box and k_w the lowest one with |W| <= W_max if there is one
(else the lowest with |W|/W_max <= the violation); when W sets it, k_w is the one that minimises
|W| at the minimising k_v (unique unless B = 0, then k_min), and k_v is the minimiser of the
violation (unique unless e_n = 0, then k_min).

**SLSQP** (:func:`solve_slsqp`) is the paper's local solver. When its warm start (and any
multistart) finds no feasible point, it retries from fixed cold starts in the box before
giving up; a sample it still cannot solve is checked with the exact solver. If the exact solver
exhibits a feasible point, the sample is a *solver failure* (``solver_failure=True``), not an
infeasible sample: only a certificate (a feasible point, or the exact solver's interval
argument) decides feasibility.

Both solvers share :class:`GainProblem` and return :class:`GainSolution`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "GainProblem",
    "GainSolution",
    "solve_exact",
    "solve_slsqp",
    "solve_fallback",
    "evaluate",
    "meets_limits",
    "theta_ez_of",
    "violation",
    "COLD_STARTS",
]

_TWO_PI = 2.0 * math.pi
# Internal margin on the limits so a binding constraint stays inside after float rounding (a
# construction aid only: every candidate is checked at the true limits by meets_limits).
_MARGIN = 1.0 - 1e-12
# SLSQP's cold starts, as fractions of the box [k_min, k_max] for (k_v, k_w): fixed, so a run is
# reproducible. The upper corner first (the paper's k → 1⁻ makes V → V_ref, W → W_ref).
COLD_STARTS: tuple[tuple[float, float], ...] = (
    (1.0, 1.0),
    (0.0, 0.0),
    (0.5, 0.5),
    (1.0, 0.0),
    (0.0, 1.0),
    (0.5, 1.0),
    (1.0, 0.5),
)


def _wrap(a: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True, slots=True)
class GainProblem:
    """One sample's NLP data, all scalars (SI units: m/s, rad, rad/s, s).

    ``theta_ez_prev`` is θez,n; ``None`` at n = 0, where θez,0 := θez,1 and θez,1 is unwrapped
    against ``theta`` (θ_0).
    """

    c_x: float
    c_y: float
    d_x: float
    d_y: float
    theta: float
    theta_ez_prev: float | None
    T0: float
    v_max: float
    w_max: float
    k_min: float
    k_max: float


@dataclass(frozen=True, slots=True)
class GainSolution:
    """The chosen gains and the command they give (before any clipping).

    ``feasible``: (v, w) meet both limits. ``solver_failure``: the solver returned no feasible
    point although the exact solver exhibits one (SLSQP only; the sample is then not infeasible).
    """

    k_v: float
    k_w: float
    v: float
    w: float
    theta_ez: float
    feasible: bool
    iterations: int
    solver_failure: bool = False


def theta_ez_of(p: GainProblem, k_v: float) -> float:
    """θez,n+1(k_v): arg b(k_v), unwrapped to the branch nearest θez,n (θ_0 at n = 0)."""
    bx = p.c_x + k_v * p.d_x
    by = p.c_y + k_v * p.d_y
    ref = p.theta if p.theta_ez_prev is None else p.theta_ez_prev
    return ref + _wrap(math.atan2(by, bx) - ref)


def evaluate(p: GainProblem, k_v: float, k_w: float) -> tuple[float, float, float]:
    """(V, W, θez,n+1) of eq. (12) for the given gains: the law as the controller applies it."""
    bx = p.c_x + k_v * p.d_x
    by = p.c_y + k_v * p.d_y
    th = theta_ez_of(p, k_v)
    return math.hypot(bx, by), _w_of(p, th, k_w), th


def _w_of(p: GainProblem, th: float, k_w: float) -> float:
    """W_n+1 of eq. (12) at θez,n+1 = th: the one formula, for :func:`evaluate` and the search."""
    prev = th if p.theta_ez_prev is None else p.theta_ez_prev
    return (2.0 / p.T0) * (th - k_w * (prev - p.theta) - p.theta) - (th - prev) / p.T0


def meets_limits(p: GainProblem, v: float, w: float) -> bool:
    """The feasibility test: |V| <= V_max and |W| <= W_max (the true limits, no margin)."""
    return v <= p.v_max and abs(w) <= p.w_max


def _ok(p: GainProblem, k_v: float, k_w: float) -> bool:
    v, w, _ = evaluate(p, k_v, k_w)
    return v <= p.v_max and abs(w) <= p.w_max


def violation(p: GainProblem, k_v: float, k_w: float) -> float:
    """max(|V|/V_max, |W|/W_max): <= 1 means feasible."""
    v, w, _ = evaluate(p, k_v, k_w)
    return max(v / p.v_max, abs(w) / p.w_max)


def _kw_bounds(p: GainProblem, th: float, wm: float) -> tuple[float, float]:
    """Unclamped [lo, hi] of k_w with |A − B·k_w| <= wm at θez,n+1 = th (lo > hi when none).

    At n = 0 (θez,0 := θez,1) A = B = 2(th − θ_0)/T0, so W = (2/T0)(1 − k_w)(th − θ_0)."""
    prev = th if p.theta_ez_prev is None else p.theta_ez_prev
    A = (th + prev - 2.0 * p.theta) / p.T0
    B = (2.0 / p.T0) * (prev - p.theta)
    if B > 0.0:
        return (A - wm) / B, (A + wm) / B
    if B < 0.0:
        return (A + wm) / B, (A - wm) / B
    return (-math.inf, math.inf) if abs(A) <= wm else (math.inf, -math.inf)


def _lowest_kw(p: GainProblem, k_v: float, wm: float, *, with_v: bool = True) -> float | None:
    """The lowest k_w in the box at which the law (:func:`evaluate`) meets the limits, or None.

    The k_w interval comes in closed form from θez = theta_ez_of(k_v) (the law's own angle),
    with the margin ``wm`` and, when that leaves nothing, at the true limit; its lower end is
    then checked by evaluating the law and, if rounding puts it outside, moved inwards by
    bisection with the same test. None means no k_w works at this k_v. ``with_v=False``
    checks the W limit alone (the least-violation tie-break)."""
    if with_v and math.hypot(p.c_x + k_v * p.d_x, p.c_y + k_v * p.d_y) > p.v_max:
        return None  # V depends on k_v alone: the law's V, as evaluate computes it
    th = theta_ez_of(p, k_v)
    lo, hi = _kw_bounds(p, th, wm)
    lo, hi = max(p.k_min, lo), min(p.k_max, hi)
    if lo > hi:
        lo, hi = _kw_bounds(p, th, p.w_max)
        lo, hi = max(p.k_min, lo), min(p.k_max, hi)
        if lo > hi:
            return None

    def ok(k_w: float) -> bool:  # evaluate(p, k_v, k_w) meets the limits (V checked above)
        return abs(_w_of(p, th, k_w)) <= p.w_max

    if ok(lo):
        return lo
    good = next((k for k in (0.5 * (lo + hi), hi) if ok(k)), None)
    if good is None:
        return None
    bad = lo
    for _ in range(64):
        mid = 0.5 * (bad + good)
        if mid == bad or mid == good:
            break
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


def _v_interval(p: GainProblem, v_max: float) -> tuple[float, float]:
    """[lo, hi] of k_v in the box with |c + k_v d| <= v_max (lo > hi when empty)."""
    dd = p.d_x * p.d_x + p.d_y * p.d_y
    cd = p.c_x * p.d_x + p.c_y * p.d_y
    cc = p.c_x * p.c_x + p.c_y * p.c_y
    vv = v_max * v_max
    if dd == 0.0:
        return (p.k_min, p.k_max) if cc <= vv else (1.0, 0.0)
    # dd k² + 2 cd k + (cc − vv) <= 0; the discriminant in the numerically stable form.
    disc = cd * cd - dd * (cc - vv)
    if disc < 0.0:
        return 1.0, 0.0
    s = math.sqrt(disc)
    # Stable roots of the quadratic (avoid cancellation in −cd ± s).
    q = -(cd + math.copysign(s, cd))
    if q == 0.0:
        r1 = r2 = 0.0
    else:
        r1, r2 = q / dd, (cc - vv) / q
    lo, hi = min(r1, r2), max(r1, r2)
    return max(p.k_min, lo), min(p.k_max, hi)


def _kv_at_angle(p: GainProblem, phi: float) -> float | None:
    """k_v at which b(k_v) points along φ (the line c + k d meets the ray at angle φ)."""
    ux, uy = math.cos(phi), math.sin(phi)
    den = p.d_x * uy - p.d_y * ux
    if den == 0.0:
        return None
    return -(p.c_x * uy - p.c_y * ux) / den


@dataclass(slots=True)
class _Best:
    f: float = math.inf
    k_v: float = math.nan
    k_w: float = math.nan
    close: bool = False  # a search with the margin may have missed a point at the true limits


def _take(best: _Best, k_v: float, k_w: float) -> None:
    f = k_v * k_v + k_w * k_w
    if f < best.f:
        best.f, best.k_v, best.k_w = f, k_v, k_w


def _solution(p: GainProblem, k_v: float, k_w: float, iters: int, failure: bool = False) -> GainSolution:
    v, w, th = evaluate(p, k_v, k_w)
    return GainSolution(k_v, k_w, v, w, th, meets_limits(p, v, w), iters, failure)


def solve_exact(p: GainProblem) -> GainSolution:
    """Global optimum of the gain NLP by its structure (plain float math, no scipy).

    When no (k_v, k_w) in the box meets both limits, returns the gains of
    :func:`solve_fallback` ("least_violation") with ``feasible=False``; callers choose another
    fallback if asked. ``feasible`` is always the verdict of :func:`meets_limits` on the
    returned point.
    """
    # The unconstrained optimum of the box: most samples once the robot tracks.
    v, w, th = evaluate(p, p.k_min, p.k_min)
    if v <= p.v_max and abs(w) <= p.w_max:
        return GainSolution(p.k_min, p.k_min, v, w, th, True, 1)
    best = _Best()
    iters = _search(p, best, _MARGIN)
    if best.f == math.inf and best.close:
        # A feasible set thinner than the margin (limits so small that rounding is larger than
        # the margin, a window missed by a hair): search again at the true limits.
        iters += _search(p, best, 1.0)
    if best.f < math.inf:
        return _solution(p, best.k_v, best.k_w, iters)
    # Nothing found: the least-violation point, whose verdict is the law's like any other.
    return solve_fallback(p, "least_violation")


def _search(p: GainProblem, best: _Best, margin: float) -> int:
    """Every local candidate of the structured problem, each checked by the law, into best."""
    vm, wm = p.v_max * margin, p.w_max * margin
    a, b = _v_interval(p, vm)
    if a > b:
        a, b = _v_interval(p, p.v_max)  # the V interval at the true limit (tangent circle)
        if a > b:
            return 1
    first = p.theta_ez_prev is None
    ref = p.theta if first else p.theta_ez_prev
    assert ref is not None
    T0 = p.T0
    dn = math.hypot(p.d_x, p.d_y)
    if dn == 0.0:
        # e_n = 0: b, θez and A do not depend on k_v; the lowest feasible k_v is optimal.
        kw = _lowest_kw(p, a, wm)
        if kw is not None:
            _take(best, a, kw)
        best.close = True
        return 1
    # arg b(k) = arg d + atan2(h, s(k)) with s affine and increasing in k, h constant: a
    # continuous, monotone angle along the whole line (h != 0); the unwrapped θez differs
    # from it by a multiple of 2π that changes only where b is anti-parallel to θez,n.
    ux, uy = p.d_x / dn, p.d_y / dn
    ang_d = math.atan2(uy, ux)
    h = p.c_y * ux - p.c_x * uy  # c · n̂ with n̂ = d̂ rotated by +90°
    s0 = p.c_x * ux + p.c_y * uy
    k0 = -s0 / dn  # where b passes closest to the origin
    cr, sr = math.cos(ref), math.sin(ref)
    cuts: list[float] = []
    kj = _kv_at_angle(p, ref + math.pi)  # the unwrapping's branch cut
    if kj is not None and a < kj < b:
        if (p.c_x + kj * p.d_x) * cr + (p.c_y + kj * p.d_y) * sr < 0.0:
            cuts.append(kj)
    if first:
        # n = 0: |W| grows with |θez,1 − θ_0|, which turns back where b is parallel to θ_0.
        kp = _kv_at_angle(p, ref)
        if kp is not None and a < kp < b:
            if (p.c_x + kp * p.d_x) * cr + (p.c_y + kp * p.d_y) * sr > 0.0:
                cuts.append(kp)
    if h == 0.0 and a < k0 < b:
        cuts.append(k0)  # b passes through the origin: arg b jumps by π there
    edges = [a, *sorted(cuts), b]
    # θ window: the θez,n+1 at which some k_w in the box meets |W| <= wm.
    if first:
        half = 0.5 * T0 * wm
        dmax = half / (1.0 - p.k_max) if p.k_max < 1.0 else math.inf
        phi_lo, phi_hi = ref - dmax, ref + dmax
        B = 0.0
    else:
        B = (2.0 / T0) * (ref - p.theta)
        bk_lo = min(B * p.k_min, B * p.k_max)
        bk_hi = max(B * p.k_min, B * p.k_max)
        phi_lo = T0 * (bk_lo - wm) - ref + 2.0 * p.theta
        phi_hi = T0 * (bk_hi + wm) - ref + 2.0 * p.theta
    iters = 1
    for lo_k, hi_k in zip(edges[:-1], edges[1:]):
        mid = 0.5 * (lo_k + hi_k)

        def base(k: float) -> float:
            return ang_d + math.atan2(h, s0 + k * dn)

        turns = round((theta_ez_of(p, mid) - base(mid)) / _TWO_PI) * _TWO_PI

        def theta_piece(k: float, turns: float = turns, base: Callable[[float], float] = base) -> float:
            return base(k) + turns

        ka, kb = lo_k, hi_k
        # Shrink [ka, kb] to the θ-feasible part, with closed-form ends.
        for bound, is_upper in ((phi_lo, False), (phi_hi, True)):
            t_a, t_b = theta_piece(ka), theta_piece(kb)
            viol_a = t_a > bound if is_upper else t_a < bound
            viol_b = t_b > bound if is_upper else t_b < bound
            if viol_a and viol_b:
                # missed: by a hair (the margin, or θez's rounding near the origin)?
                if min(abs(t_a - bound), abs(t_b - bound)) <= 1e-7 * (1.0 + abs(bound)):
                    best.close = True
                ka, kb = 1.0, 0.0
                break
            if viol_a or viol_b:
                kx = _kv_at_angle(p, bound)
                if kx is None or not (ka <= kx <= kb):
                    kx = _bisect_theta(theta_piece, ka, kb, bound)
                if viol_a:
                    ka = kx
                else:
                    kb = kx
        if ka > kb:
            continue
        before = best.f
        _min_on_interval(p, best, ka, kb, B, wm, theta_piece, ref, k0, abs(h) / dn)
        if best.f == before == math.inf:
            best.close = True  # a window the law did not confirm
        iters += 2
    return iters


def _bisect_theta(theta_piece: Callable[[float], float], ka: float, kb: float, target: float) -> float:
    """Where the monotone θ(k) crosses target on [ka, kb] (rounding safety net)."""
    fa = theta_piece(ka) - target
    for _ in range(80):
        km = 0.5 * (ka + kb)
        fm = theta_piece(km) - target
        if (fm > 0) == (fa > 0):
            ka, fa = km, fm
        else:
            kb = km
    return 0.5 * (ka + kb)


def _min_on_interval(
    p: GainProblem,
    best: _Best,
    ka: float,
    kb: float,
    B: float,
    wm: float,
    theta_piece: Callable[[float], float],
    ref: float,
    k0: float,
    core: float,
) -> None:
    """Minimise k_v² + max(k_min, l(k_v))² on a W- and V-feasible interval [ka, kb], where l is
    the lowest k_w meeting |W| <= wm (monotone in k_v on the piece). b(k_v) passes closest to
    the origin at k0, where θez turns by ~π over k0 ± core."""
    kmin = p.k_min
    first = p.theta_ez_prev is None

    def l_of(k: float) -> float:
        # l from the law's own θez (theta_ez_of); the piece's continuous angle only where the
        # law's unwrapping lands on the other branch (at a piece's end on the branch cut).
        th = theta_ez_of(p, k)
        if abs(th - theta_piece(k)) > 1.0:
            th = theta_piece(k)
        return _kw_bounds(p, th, wm)[0]

    k_mid = 0.5 * (ka + kb)
    found = [False]

    def cand(k: float) -> None:
        # k_w from the law's own θez at k (_lowest_kw), checked by evaluating the law. A point
        # at the edge of the feasible interval can fall outside it by rounding when θez turns
        # fast with k_v (b near the origin); step towards the interior until it holds.
        for frac in (0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2):
            kk = k + frac * (k_mid - k)
            kw = _lowest_kw(p, kk, wm)
            if kw is not None:
                _take(best, kk, kw)
                found[0] = True
                return

    la = l_of(ka)
    cand(ka)
    if not found[0]:
        # A sliver thinner than the nudges: its middle in θ, mapped back to k_v in closed form.
        th_m = 0.5 * (theta_piece(ka) + theta_piece(kb))
        km = _kv_at_angle(p, th_m)
        if km is not None and ka <= km <= kb:
            cand(km)
        cand(k_mid)
    if la <= kmin:
        return  # f is k_v² + k_min² from ka on when l is below k_min: ka is optimal
    lb = l_of(kb)
    if not lb < la:
        return  # both terms grow with k_v: ka is optimal
    # Tradeoff on [ka, ke]: ke is where l falls to k_min (beyond it f only grows).
    ke = kb
    if lb < kmin:
        if first:
            # l = k_min  <=>  |θ − θ_0| = (T0 wm / 2) / (1 − k_min), on this piece's side of θ_0
            side = 1.0 if theta_piece(k_mid) >= ref else -1.0
            th_c = ref + side * (0.5 * p.T0 * wm) / (1.0 - kmin)
        else:
            # l = k_min  <=>  A = B k_min ± wm  <=>  θ = T0 (B k_min ± wm) − prev + 2θ_n
            th_c = p.T0 * (B * kmin + (wm if B > 0.0 else -wm)) - ref + 2.0 * p.theta
        kx = _kv_at_angle(p, th_c)
        if kx is None or not (ka <= kx <= kb):
            kx = _bisect_theta(theta_piece, ka, kb, th_c)
        ke = kx
        cand(ke)
        _polish_end(p, best, ke, kb, wm)
    else:
        cand(ke)

    def g(k: float) -> float:  # objective on [ka, ke] (l >= k_min there), smooth: the piece's
        lk = _kw_bounds(p, theta_piece(k), wm)[0]  # angle; candidates go through the law
        return k * k + lk * lk

    # g is smooth but θez can turn fast (b near the origin): scan uniformly in k_v, uniformly
    # in θez, and geometrically in the distance from k0 (where b is closest to the origin).
    m = 12
    step = (ke - ka) / m
    if step <= 0.0:
        return
    ks = {ka + i * step for i in range(m)} | {ke}
    # θez turns by most of its range within ±core of k0; when that is finer than the cells,
    # add points uniform in θez and geometric in |k_v − k0| from core/4 outwards.
    if core < step and ka - step < k0 < ke + step:
        t_a, t_e = theta_piece(ka), theta_piece(ke)
        for i in range(1, m):
            kt = _kv_at_angle(p, t_a + (t_e - t_a) * i / m)
            if kt is not None and ka < kt < ke:
                ks.add(kt)
        ks |= _geometric_around(k0, ka, ke, max(0.25 * core, 1e-12 * (ke - ka)), m)
    pts = sorted(ks)
    gs = [g(k) for k in pts]
    for i in range(1, len(pts) - 1):
        if gs[i] <= gs[i - 1] and gs[i] <= gs[i + 1]:
            cand(_golden(g, pts[i - 1], pts[i + 1]))
    i_best = min(range(len(pts)), key=gs.__getitem__)
    cand(pts[i_best])


def _geometric_around(k0: float, ka: float, ke: float, near: float, m: int) -> set[float]:
    """Points of (ka, ke) at distances from k0 in geometric progression, m + 1 per side of k0,
    from ``near`` (or the interval's nearest point) to its far end."""
    out: set[float] = set()
    for side in (-1.0, 1.0):
        if side > 0:
            d_lo, d_hi = max(near, ka - k0), ke - k0
        else:
            d_lo, d_hi = max(near, k0 - ke), k0 - ka
        if d_hi <= d_lo:
            continue
        ratio = (d_hi / d_lo) ** (1.0 / m)
        dist = d_lo
        for _ in range(m + 1):
            kk = k0 + side * dist
            if ka < kk < ke:
                out.add(kk)
            dist *= ratio
    return out


def _polish_end(p: GainProblem, best: _Best, ke: float, kb: float, wm: float) -> None:
    """The first k_v from ke on (within [ke, kb]) at which the law's own lowest k_w is k_min.

    ke is where l(k_v) falls to k_min in closed form; when b is near the origin, θez turns so
    fast that one ulp of k_v moves l by more than rounding, and the law's k_w at ke can sit
    above k_min (or, at the end of a sliver, ke can fall outside it). Past ke the objective k_v² + k_min² grows by ulps only, so step up by
    doubling ulps until the law gives k_min, then bisect back to the first such k_v."""
    kw = _lowest_kw(p, ke, wm)
    if kw is not None and kw - p.k_min <= 1e-12:
        return  # at k_min up to rounding: nothing to gain
    ulp = math.ulp(ke)
    lo, hi = 0, 1
    while True:
        kk = ke + hi * ulp
        if kk > kb:
            return
        kw = _lowest_kw(p, kk, wm)
        if kw is not None and kw <= p.k_min:
            break
        if hi >= 1 << 24:
            return
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        kw = _lowest_kw(p, ke + mid * ulp, wm)
        if kw is not None and kw <= p.k_min:
            hi = mid
        else:
            lo = mid
    _take(best, ke + hi * ulp, p.k_min)


_INVPHI = (math.sqrt(5.0) - 1.0) / 2.0


def _golden(f: Callable[[float], float], a: float, b: float, tol: float = 1e-13) -> float:
    """Golden-section minimum of a unimodal f on [a, b]."""
    c = b - _INVPHI * (b - a)
    d = a + _INVPHI * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _INVPHI * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _INVPHI * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def solve_fallback(p: GainProblem, kind: Literal["least_violation", "k_max"]) -> GainSolution:
    """Gains for an infeasible sample (docs/architecture.md#control-law), with the law's own verdict in ``feasible``.

    ``least_violation`` minimises max(|V|/V_max, |W|/W_max) over the box (k_v by a scan and
    golden refinement; for each k_v the k_w minimising |W| is in closed form), then breaks ties
    by the module's rule: prefer a point meeting the other limit, then the lowest objective.
    ``k_max`` puts both gains at the upper bound.
    """
    if kind == "k_max":
        return _solution(p, p.k_max, p.k_max, 0)

    def kw_min_w(k_v: float) -> float:
        th = theta_ez_of(p, k_v)
        prev = th if p.theta_ez_prev is None else p.theta_ez_prev
        A = (th + prev - 2.0 * p.theta) / p.T0
        B = (2.0 / p.T0) * (prev - p.theta)
        if B == 0.0:
            return p.k_min
        return min(p.k_max, max(p.k_min, A / B))

    def g(k_v: float) -> float:
        return violation(p, k_v, kw_min_w(k_v))

    m = 64
    h = (p.k_max - p.k_min) / m
    ks = [p.k_min + i * h for i in range(m)] + [p.k_max]  # k_min + m·h may round past k_max
    gs = [g(k) for k in ks]
    i0 = min(range(m + 1), key=gs.__getitem__)
    k_v = ks[i0]
    if h > 0.0:
        k_r = _golden(g, max(p.k_min, k_v - h), min(p.k_max, k_v + h), tol=1e-12)
        if g(k_r) < gs[i0]:
            k_v = k_r
        # θez can turn within a cell when b passes near the origin: look there too.
        k_v = _refine_near_origin(p, g, k_v)
    target = g(k_v)
    v_term = math.hypot(p.c_x + k_v * p.d_x, p.c_y + k_v * p.d_y) / p.v_max
    k_w_opt = kw_min_w(k_v)
    if v_term >= target:
        # V sets the violation: prefer a k_w that meets the W limit, the lowest such.
        kw = _lowest_kw(p, k_v, p.w_max * _MARGIN, with_v=False)
        if kw is not None:
            return _solution(p, k_v, kw, m + 1)
    elif v_term > 1.0:
        # W sets it and V misses its limit: if the violation is flat in k_v (θez constant, b on
        # a line through the origin), the nearest k_v meeting the V limit ties: prefer it.
        a, b = _v_interval(p, p.v_max * _MARGIN)
        if a <= b:
            k_alt = a if k_v < a else b
            v_alt = math.hypot(p.c_x + k_alt * p.d_x, p.c_y + k_alt * p.d_y)
            if v_alt <= p.v_max and g(k_alt) <= target * (1.0 + 1e-12):  # a tie, up to rounding
                k_v = k_alt
                k_w_opt = kw_min_w(k_v)
    # Lowest k_w with the same violation: |W| is affine in k_w, so bisect from k_min.
    lo, hi = p.k_min, k_w_opt
    if violation(p, k_v, lo) > target:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if violation(p, k_v, mid) > target:
                lo = mid
            else:
                hi = mid
        k_w = hi
    else:
        k_w = lo
    return _solution(p, k_v, k_w, m + 1)


def _refine_near_origin(p: GainProblem, g: Callable[[float], float], k_v: float) -> float:
    """A better k_v for the violation g near k0, where b passes closest to the origin and θez
    turns fastest (a dip narrower than the scan's cells); k_v itself when none is better."""
    dd = p.d_x * p.d_x + p.d_y * p.d_y
    if dd == 0.0:
        return k_v
    k0 = -(p.c_x * p.d_x + p.c_y * p.d_y) / dd
    core = abs(p.c_x * p.d_y - p.c_y * p.d_x) / dd  # θez turns by ~π over k0 ± core
    if not p.k_min < k0 < p.k_max or core >= (p.k_max - p.k_min) / 64:
        return k_v  # no fast turn inside, or one the scan's cells resolve
    g_best = g(k_v)
    pts = [k0]
    for side in (-1.0, 1.0):
        far = (p.k_max - k0) if side > 0 else (k0 - p.k_min)
        dist = far * 1e-12
        while dist < far:
            pts.append(k0 + side * dist)
            dist *= 10.0
    pts.sort()
    gs = [g(k) for k in pts]
    i = min(range(len(pts)), key=gs.__getitem__)
    if gs[i] < g_best * (1.0 - 1e-12):
        lo, hi = pts[max(0, i - 1)], pts[min(len(pts) - 1, i + 1)]
        k_r = _golden(g, lo, hi, tol=1e-15)
        k_c = k_r if g(k_r) < gs[i] else pts[i]
        return k_c
    return k_v


def solve_slsqp(
    p: GainProblem,
    warm: tuple[float, float] | None = None,
    multistart: int = 0,
    fallback: Literal["least_violation", "k_max"] = "least_violation",
    cold_starts: bool = True,
) -> GainSolution:
    """scipy.optimize SLSQP on the same NLP (the paper used MATLAB fmincon), warm-started.

    The constraints are smooth: V_max² − |b|² >= 0 and W_max ∓ W >= 0, posed with limits
    tightened by 1e-9 (relative) because SLSQP ends on a binding constraint to within about
    1e-10, on either side. With ``multistart`` extra starts on a grid of the box, the best
    feasible local optimum is kept. A result counts as feasible when it meets both true
    limits on evaluation (:func:`meets_limits`).

    When no start gives a feasible point, SLSQP is retried from the fixed :data:`COLD_STARTS`
    (``cold_starts=False`` skips them: the warm-only solver, for comparison).
    If those fail too, the verdict is checked by :func:`solve_exact`: when it exhibits a
    feasible point the result is ``solver_failure=True`` (the fallback gains are returned, as a
    failed solve gives them), otherwise the sample is infeasible.
    """
    import numpy as np
    from scipy.optimize import minimize

    vm = p.v_max * (1.0 - 1e-9)
    wm = p.w_max * (1.0 - 1e-9)
    vm2 = vm * vm

    def cons_v(k: np.ndarray) -> float:
        bx, by = p.c_x + k[0] * p.d_x, p.c_y + k[0] * p.d_y
        return (vm2 - (bx * bx + by * by)) / vm2

    def cons_w_hi(k: np.ndarray) -> float:
        return (wm - evaluate(p, float(k[0]), float(k[1]))[1]) / wm

    def cons_w_lo(k: np.ndarray) -> float:
        return (wm + evaluate(p, float(k[0]), float(k[1]))[1]) / wm

    constraints = [
        {"type": "ineq", "fun": cons_v},
        {"type": "ineq", "fun": cons_w_hi},
        {"type": "ineq", "fun": cons_w_lo},
    ]
    bounds = [(p.k_min, p.k_max), (p.k_min, p.k_max)]
    best: tuple[float, float, float] | None = None
    iters = 0

    def run(starts: list[tuple[float, float]]) -> None:
        nonlocal best, iters
        for s in starts:
            res = minimize(
                lambda k: float(k[0] * k[0] + k[1] * k[1]),
                np.array(s, dtype=float),
                jac=lambda k: 2.0 * k,
                method="SLSQP",
                bounds=bounds,
                constraints=constraints,
                options={"ftol": 1e-12, "maxiter": 100},
            )
            iters += int(getattr(res, "nit", 0))  # no .nit when k_min == k_max fixes both gains
            kv = min(p.k_max, max(p.k_min, float(res.x[0])))
            kw = min(p.k_max, max(p.k_min, float(res.x[1])))
            if _ok(p, kv, kw):
                f = kv * kv + kw * kw
                if best is None or f < best[0]:
                    best = (f, kv, kw)

    starts = [warm if warm is not None else (p.k_max, p.k_max)]
    if multistart:
        g = max(2, int(math.ceil(math.sqrt(multistart))))
        lin = [p.k_min + (p.k_max - p.k_min) * i / (g - 1) for i in range(g)]
        grid = [(a, b) for a in lin for b in lin]
        starts += grid[:multistart]
    run(starts)
    if best is None and cold_starts:
        span = p.k_max - p.k_min
        cold = [(p.k_min + fv * span, p.k_min + fw * span) for fv, fw in COLD_STARTS]
        run([s for s in dict.fromkeys(cold) if s not in starts])
    if best is not None:
        return _solution(p, best[1], best[2], iters)
    # No start found a feasible point: only a certificate may call the sample infeasible.
    exact = solve_exact(p)
    sol = exact if not exact.feasible and fallback == "least_violation" else solve_fallback(p, fallback)
    return GainSolution(sol.k_v, sol.k_w, sol.v, sol.w, sol.theta_ez, sol.feasible, iters, exact.feasible)
