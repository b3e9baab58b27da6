"""``preview-gn``: one Gauss–Newton step per sample on a move-blocked preview (trapctl's own).

The law keeps a plan of the next H commands ū_0 … ū_{H−1} (ū_j = (V̄_j, W̄_j)) and, at every
sample n, improves it by one Gauss–Newton step on the same objective as the whole-run optimum
restricted to the preview window, then applies the plan's first command:

    J(U) = Σ_{k=1..H} w_k ‖p_ref,n+k − p_k(U)‖²  +  r Σ_j ‖u_j‖²,     w_k = 1 inside the run, 0 past it

where p_k(U) is the exact ZOH unicycle (eq. 1 integrated over each held sample)

    p_{j+1} = p_j + c_j (cos m_j, sin m_j),  c_j = V_j T0 sinc(W_j T0/2),  m_j = θ_j + W_j T0/2,
    θ_{j+1} = θ_j + W_j T0,

rolled out from the measured pose (p_0, θ_0) = (x_n, y_n, θ_n).

**Sensitivities in closed form.** A heading change at sample j rotates every later position
about the mid-chord point q_j = (p_j + p_{j+1})/2, so for j < k

    ∂p_k/∂V_j = T0 sinc_j (cos m_j, sin m_j) =: a_j,
    ∂p_k/∂W_j = T0 R(p_k − q_j) + c'_j (cos m_j, sin m_j),   R = [[0, −1], [1, 0]],
    c'_j = ∂c_j/∂W_j = V_j T0 sinc'(W_j T0/2) T0/2,

and 0 for j >= k. **Move blocking**: the step changes the plan by a constant δ_b = (δV_b, δW_b)
over each block b = [s_b, e_b) of samples (default sizes 1, 1, 2, 4, 8, 12, 12: the first
command has its own variables, the far preview is coarse). The block sensitivities are sums of
the above over j ∈ b, j < k, which prefix sums give without a loop over (k, j):

    G_V[k, b] = A(min(k, e_b)) − A(s_b)                     (A = prefix sums of a_j)
    G_W[k, b] = T0 R(n_kb p_k − (Q(min(k,e_b)) − Q(s_b))) + (C'(min(k,e_b)) − C'(s_b)),
    n_kb = clip(k − s_b, 0, e_b − s_b).

The step itself leaves out the c'_j term: |c'_j| <= V T0² |W| T0/12 ≈ 2e-5 m·s against
T0 |p_k − q_j| ~ 0.1 m·s, so the Gauss–Newton model is inexact by ~1e-4 relatively, which moves
the ISE by < 1e-4 % on the paper's scenarios and saves a fifth of the work;
:func:`block_sensitivities` gives the exact ones (checked against finite differences).

**The step** minimises the Gauss–Newton model of J plus a trust term ρ‖δ‖². With e = the
residuals p_ref,n+k − p_k(ū) stacked (x and y rows) and G = [G_V  G_W] the block Jacobian,

    minimise  ½ δᵀ (Gᵀ diag(w) G + diag(r |b| + ρ)) δ − (Gᵀ diag(w) e − r Σ_{j∈b} ū_j)ᵀ δ

(r |b| and Σ_{j∈b} ū_j per block b, for the V and the W part) subject to the box

    lo_b = max_{j∈b} (−u_max − ū_j) <= δ_b <= hi_b = min_{j∈b} (u_max − ū_j),

so every command of the updated plan, and in particular the one applied, satisfies
|V| <= V_max and |W| <= W_max *by construction*: the simulator's saturator never acts. The
2M-variable box QP (M = 7: 14 variables) is solved exactly by a primal active-set method
(block principal pivoting; in practice 1–3 small linear solves).

Then ū ← ū + δ (per block), u_n = ū_0 is applied, and the plan is shifted by one sample
(the last command repeated) for the next step, so over successive samples the Gauss–Newton
iterations accumulate (a real-time iteration) along a plan of full per-sample resolution.
At n = 0 the plan starts from the reference's speeds and ``first_iterations`` steps are taken.

What makes it cheap: no solver library, one rollout, the sensitivities by prefix sums
(O(H·M)), one 14 × 14 Cholesky solve: about fifty numpy operations per sample (≈ 55–90 µs on
the shared 2-core machine; ``bench/bench_controllers.py``). It uses the preview of the known
reference (it is planned) and the measured pose only.

The defaults (H = 40 samples = 4 s: the square's corners need the preview; ρ = 1e-2,
r = 1e-5) were chosen on the paper's five scenarios: ρ damps the step, which matters on the
pioneer3at plant, where the law still predicts with the kinematic model and the velocity loop's
lag makes the undamped Gauss–Newton step overshoot (circle r = 2.5 m: ISE 3.196 with ρ = 0,
3.151 with ρ = 1e-2); on the kinematic plant ρ costs at most 0.05 % of ISE. Measured (90 s,
paper limits): within 0.01–0.22 % of the whole-run optimum on the kinematic plant, below every
paper baseline on both plants, never clipped.

**A command delay** of d samples (``delay_samples``, the law's own model of the robot: it is
not read from the plant): the command planned at n reaches the robot at n + d, after the d
commands already sent. The law rolls the exact unicycle from the measured pose through those
(``Setup.sent``) and plans from the predicted pose, with the reference from n + d on: a Smith
predictor on the kinematic model. On the pioneer3at plant with a 2-sample delay this took the
law from rank 6–7 to first among the shipped controllers on the circle, the square and the eight.

**Through the velocity loop** (``velocity_loop``, default ``auto``: the nominal set of the
robot's model type, p3dx-aurora on the pioneer3at plant, nothing on the kinematic one; never
the plant's own parameters). A real robot does not move at the commanded speed: its velocity
loop lags (Martins et al.: u̇ = (θ3 ω² − θ4 u + u_ref)/θ1, ω̇ = (−θ5 u ω − θ6 ω + ω_ref)/θ2;
with p3dx-aurora the time constants are θ1/θ4 = 0.56 s and θ2/θ6 = 0.20 s, against T0 = 0.1 s).
The law models each channel as the first-order lag without the cross terms (θ3, θ5 are small)
and plans commands c through it (:class:`VelocityLoop`): for c held over sample j,

    u_{j+1} = α u_j + β c_j,   ū_j = φ u_j + κ c_j,
    α = e^{−aT0},  β = (1 − α) b/a,  φ = (1 − α)/(a T0),  κ = (1 − φ) b/a,

(a = θ4/θ1, b = 1/θ1 for V; a = θ6/θ2, b = 1/θ2 for W), and the rollout above runs on the
velocities' sample averages ū_j, ω̄_j (exact for the heading, a chord of the mean speed for
the position). Over the preview ū = F u_0 + L c with L lower triangular, so the block
sensitivities keep the prefix-sum form with the block indicator replaced by LB = L·B (B: the
move-blocking matrix): ∂p_k/∂δV_b = Σ_{j<k} a_j LB_V[j, b] and
∂p_k/∂δW_b = T0 R(p_k Σ_{j<k} LB_W[j, b] − Σ_{j<k} q_j LB_W[j, b]). The box stays on the
commands, so the limits hold by construction as before. The loop's state (u, ω) is not
measured: the law rolls its model through the commands applied to the robot (``Setup.sent``,
delayed by ``delay_samples``), and with a delay predicts the pose and the state at n + d
through the commands in flight. Measured on the pioneer3at plant (90 s, paper limits), against
the kinematic model: the square 5.290 → 5.176 nominal and 6.455 → 6.038 with a 2-sample
delay; the circle and the eight by 0.2–0.8 %.

**An observer** (``observer``, default ``auto``: ``adaptive`` when the law has a velocity-loop
model, none without). Rolling the loop's state from the commands assumes the loop is the
nominal one; a real robot's is not (another unit, another floor, wear), and its odometry is
noisy. With ``ekf`` an extended Kalman filter (:mod:`~trapctl.controllers.observer`) estimates
the pose and the loop's state (u, ω) from the measured poses and the commands applied; with
``adaptive`` it estimates each channel's rate a and DC gain g as well (joint state and
parameter estimation, random-walk parameters started at the nominal set, kept within ¼–4×
of it), and the preview is planned through the estimated loop (the :class:`VelocityLoop` is
rebuilt when a rate or gain has moved by 2 % since the last build). The filter assumes
odometry noise of ``observer_noise`` (default 1 cm, 0.02 rad: its own model, never the
plant's); with a delay it estimates the state at n and the Smith predictor above carries it
to n + d. Measured on the pioneer3at plant (90 s, paper limits; ``bench/bench_robustness.py``):
with the plant's loop 1.5× slower than the nominal model, the square 4.689 → 4.561 (the
optimum 4.549); 1.5× faster, the circle (r = 1.5 m) 3.879 → 3.838 (optimum 3.835); nominal
and with a told delay within 0.01 % of the law without it on the circle and the eight, the
square 5.176 → 5.168. The filtered pose's error is ~0.4 of the raw noise's
(tests/test_observer.py). It costs about 35 µs a step. ``adaptive`` also estimates the command
delay, from ``delay_samples`` up to 5 samples more (:class:`~trapctl.controllers.loop.DelayBank`:
one nominal W lag per delay hypothesis, scored on the measured heading increments), so that a
delay it is not told is found rather than mistaken for a slow loop: on the eight with an untold
3-sample delay 3.373 against 3.163 told (5.160 without the estimate). The loop model and the filter live in
:mod:`~trapctl.controllers.loop`, which ``ltv-mpc`` plans through too (the same knowledge).

Deterministic: no randomness, fixed iteration counts; ``iterations`` reports the active-set
solves of the step, ``solve_time`` the wall time of the whole step.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from trapctl.controllers.base import Command, Setup, predicted_pose
from trapctl.controllers.loop import LoopPredictor

__all__ = ["PreviewGN", "box_qp", "block_sensitivities"]


def box_qp(Hm: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_iter: int = 64) -> tuple[np.ndarray, int]:
    """argmin ½ δᵀHδ + gᵀδ subject to lo <= δ <= hi (H positive definite), active set.

    Alternates: solve on the free set with the others at their bounds, fixing every free
    variable that crosses a bound (block principal pivoting); when the free solution is inside,
    release the bound whose KKT multiplier has the wrong sign (most violated first). Ends at a
    KKT point, which is the minimiser (the QP is strictly convex); after ``max_iter`` solves,
    the last iterate clipped. Returns (δ, linear solves)."""
    x, solves, _ = _active_set(Hm, g, lo, hi, np.zeros(g.size, dtype=np.int8), max_iter, None)
    return x, solves


def block_sensitivities(
    S: np.ndarray, U: np.ndarray, T0: float, starts: np.ndarray, ends: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """∂p_k/∂δV_b and ∂p_k/∂δW_b, each H × M × 2, for k = 1..H (see the module docstring)."""
    V, W = U
    H = V.size
    half = 0.5 * W * T0
    small = np.abs(half) < 1e-3
    hs = np.where(small, 1.0, half)
    sinc = np.where(small, 1.0 - half * half / 6.0, np.sin(hs) / hs)
    dsinc = np.where(small, -half / 3.0, (hs * np.cos(hs) - np.sin(hs)) / (hs * hs))
    mid = S[2, :H] + half
    cs = np.stack([np.cos(mid), np.sin(mid)], axis=1)  # H × 2
    a = (T0 * sinc)[:, None] * cs
    dc = (V * T0 * dsinc * 0.5 * T0)[:, None] * cs
    P = S[0:2].T  # (H+1) × 2
    q = 0.5 * (P[:-1] + P[1:])
    zero = np.zeros((1, 2))
    A = np.concatenate([zero, np.cumsum(a, axis=0)])
    Q = np.concatenate([zero, np.cumsum(q, axis=0)])
    C = np.concatenate([zero, np.cumsum(dc, axis=0)])
    k = np.arange(1, H + 1)[:, None]
    K = np.clip(k, starts[None, :], ends[None, :])  # H × M
    cnt = (K - starts[None, :]).astype(float)[:, :, None]
    GV = A[K] - A[starts][None, :, :]
    Qs = Q[K] - Q[starts][None, :, :]
    d = cnt * P[1:, None, :] - Qs  # Σ (p_k − q_j)
    GW = T0 * np.stack([-d[..., 1], d[..., 0]], axis=-1) + (C[K] - C[starts][None, :, :])
    return GV, GW


#: Most linear solves of one box QP: a guard against cycling (1.1–1.9 on average per sample on
#: the paper's scenarios).
_QP_MAX_SOLVES = 64
#: Active sets whose index arrays :func:`_solve_on` keeps (a few dozen recur on the paper's
#: square; 2·7 variables allow 3¹⁴, so the cache is bounded).
_INDEX_CACHE = 256
#: |W T0/2| below which the sinc series to h⁶ is exact to rounding (error h⁸/9! < 3e-14).
_SERIES_MAX = 0.1


class PreviewGN:
    """The ``preview-gn`` law (see the module docstring).

    Implementation notes (what keeps a step at a few dozen numpy operations): positions are
    complex numbers p = x + iy, so e^{i m} gives cos and sin at once and R is multiplication by
    i; the block sums over j ∈ b, j < k are one gather of the prefix sums at fixed indices;
    sinc and its slope are their series when W_max T0/2 <= 0.1 (exact to rounding there); the
    QP's active set is warm-started from the previous sample's, and its linear solves are
    LAPACK Cholesky solves.
    """

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant == "preview-gn"  # the registry builds this law for its variant only
        self._T0 = T0 = setup.sample_time
        N = setup.n_samples
        sizes = np.asarray(spec.blocks, dtype=np.int64)
        self._H = H = int(sizes.sum())
        self._ends = np.cumsum(sizes)
        self._starts = self._ends - sizes
        self._M = M = sizes.size
        self._block_of = np.repeat(np.arange(M), sizes)
        self._vmax = setup.v_max
        self._wmax = setup.w_max
        self._series = self._wmax * T0 / 2.0 <= _SERIES_MAX
        pref = reference.x[: N + 1] + 1j * reference.y[: N + 1]
        self._Pref = np.concatenate([pref, np.repeat(pref[-1:], H)])
        self._wts = np.concatenate([np.ones(N + 1), np.zeros(H)])
        self._N = N
        # The block sums over j ∈ b, j < k are Z[min(k, e_b)] − Z[s_b] for the prefix sums Z
        # of the per-sample terms: one gather at fixed indices.
        K = np.clip(np.arange(1, H + 1)[:, None], self._starts[None, :], self._ends[None, :])
        self._Kflat = K.ravel()
        self._Sflat = np.tile(self._starts, H)
        self._cnt = (K - self._starts[None, :]).astype(float)
        self._Z = np.zeros((2, H + 1), dtype=complex)
        self._sinc_coef = (T0, -T0 / 6.0, T0 / 120.0, -T0 / 5040.0)
        self._qp_cache: dict[bytes, Any] = {}
        self._Gc = np.empty((H, 2 * M + 1), dtype=complex)
        rdiag = float(spec.r) * T0 * np.concatenate([sizes, sizes]).astype(float)
        self._rdiag = rdiag + float(spec.trust)
        self._r = float(spec.r) * T0
        self._first = int(spec.first_iterations)
        self._delay = int(getattr(spec, "delay_samples", 0))
        self._sent = setup.sent
        loop = getattr(spec, "velocity_loop", "none")
        self._loop = None if loop == "none" else LoopPredictor(spec, setup, H, sizes)
        self._qp_iter = _QP_MAX_SOLVES
        n0 = min(H, len(reference.v))
        U = np.zeros((2, H))
        U[0, :n0] = np.clip(reference.v[:n0], -self._vmax, self._vmax)
        U[1, :n0] = np.clip(reference.w[:n0], -self._wmax, self._wmax)
        if n0 < H:
            U[:, n0:] = U[:, n0 - 1 : n0]
        self._U = U
        self._umax = np.array([[self._vmax], [self._wmax]])
        self._active = np.zeros(2 * M, dtype=np.int8)
        self._diag = np.diag_indices(2 * M)

    def _t0_sinc(self, half: np.ndarray) -> np.ndarray:
        """T0·sinc(W T0/2): the series (T0 folded into its coefficients) or the closed form."""
        if self._series:
            h2 = half * half
            c = self._sinc_coef
            out = h2 * c[3]
            out += c[2]
            out *= h2
            out += c[1]
            out *= h2
            out += c[0]
            return out
        small = np.abs(half) < 1e-3
        hs = np.where(small, 1.0, half)
        return self._T0 * np.where(small, 1.0 - half * half / 6.0, np.sin(hs) / hs)

    def _gn_step(self, n: int, s0: tuple[float, float, float], U: np.ndarray) -> tuple[np.ndarray, int]:
        H, M, T0 = self._H, self._M, self._T0
        V = U[0]
        W = U[1]
        half = (0.5 * T0) * W
        mid = np.cumsum(W)
        mid *= T0
        mid -= half
        mid += s0[2]
        E = np.exp(1j * mid)
        Z = self._Z  # 2 × (H+1), component-major: each gathered block is contiguous
        a = np.multiply(self._t0_sinc(half), E, out=Z[0, 1:])  # ∂p/∂V_j
        step = V * a  # p_{j+1} − p_j
        P = np.cumsum(step)
        P += s0[0] + 1j * s0[1]  # p_1 … p_H
        np.subtract(P, 0.5 * step, out=Z[1, 1:])  # mid-chord points q_j
        np.cumsum(Z, axis=1, out=Z)  # prefix sums (column 0 stays 0)
        R = Z.take(self._Kflat, axis=1)
        R -= Z.take(self._Sflat, axis=1)  # 2 × (H·M): Σ_{j∈b, j<k} of a and q
        # Complex Jacobian rows p_k, columns (δV_b, δW_b), and the residual as a last column.
        Gc = self._Gc
        Gc[:, :M] = R[0].reshape(H, M)
        Gw = Gc[:, M : 2 * M]
        np.multiply(self._cnt, P[:, None], out=Gw)
        Gw -= R[1].reshape(H, M)
        Gw *= 1j * T0  # (the c'_j term of ∂p_k/∂W_j is left out here: see the docstring)
        np.subtract(self._Pref[n + 1 : n + 1 + H], P, out=Gc[:, 2 * M])
        return self._qp_step(n, U, Gc)

    def _qp_step(self, n: int, U: np.ndarray, Gc: np.ndarray) -> tuple[np.ndarray, int]:
        """The box-constrained Gauss–Newton step from the complex Jacobian rows and residuals
        ``Gc`` (H × (2M + 1)), and the updated plan."""
        H, M = self._H, self._M
        # Real form, [Re; Im] stacked: Re(Gᴴ G) and Re(Gᴴ r) in one product.
        Gb = np.concatenate((Gc.real, Gc.imag))
        if n + H > self._N:  # past the end of the run: weights 0
            w = self._wts[n + 1 : n + 1 + H]
            Gb[:, : 2 * M] *= np.concatenate((w, w))[:, None]
        X = Gb[:, : 2 * M].T @ Gb
        Hm = X[:, : 2 * M]
        Hm[self._diag] += self._rdiag
        g = -X[:, 2 * M]
        if self._r:
            g += self._r * np.add.reduceat(U, self._starts, axis=1).ravel()
        lo = (-self._umax - np.minimum.reduceat(U, self._starts, axis=1)).ravel()
        hi = (self._umax - np.maximum.reduceat(U, self._starts, axis=1)).ravel()
        delta, solves, self._active = box_qp_warm(Hm, g, lo, hi, self._active, self._qp_iter, self._qp_cache)
        Un = U + delta.reshape(2, M)[:, self._block_of]
        np.clip(Un, -self._umax, self._umax, out=Un)  # δ_b is inside the box up to rounding
        return Un, solves

    def _gn_step_lag(
        self, n: int, s0: tuple[float, float, float], U: np.ndarray, x0: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """:meth:`_gn_step` through the velocity loop: the plan U holds commands, the rollout
        the sample averages of the velocities they give from the loop's state ``x0`` (the
        module docstring, "Through the velocity loop")."""
        H, M, T0 = self._H, self._M, self._T0
        assert self._loop is not None
        lag = self._loop.lag
        Ub = lag.averages(U, x0)
        V = Ub[0]
        W = Ub[1]
        half = (0.5 * T0) * W
        mid = np.cumsum(W)
        mid *= T0
        mid -= half
        mid += s0[2]
        E = np.exp(1j * mid)
        a = self._t0_sinc(half) * E  # ∂p/∂V̄_j
        step = V * a
        P = np.cumsum(step)
        P += s0[0] + 1j * s0[1]
        q = P - 0.5 * step
        Gc = self._Gc
        np.cumsum(a[:, None] * lag.LB[0], axis=0, out=Gc[:, :M])
        Gw = Gc[:, M : 2 * M]
        np.multiply(lag.SB, P[:, None], out=Gw)
        Gw -= np.cumsum(q[:, None] * lag.LB[1], axis=0)
        Gw *= 1j * T0
        np.subtract(self._Pref[n + 1 : n + 1 + H], P, out=Gc[:, 2 * M])
        return self._qp_step(n, U, Gc)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        t0 = time.perf_counter()
        s0 = (x, y, theta)
        U = self._U
        iters = 0
        steps = self._first if n == 0 else 1
        if self._loop is not None:
            s0, x0 = self._loop.predicted(n, s0)
            n = min(n + self._loop.delay, self._N)
            for _ in range(steps):
                U, it = self._gn_step_lag(n, s0, U, x0)
                iters += it
        else:
            if self._delay:  # plan the command that reaches the robot d samples from now
                s0 = predicted_pose(s0, self._sent, n, self._delay, self._T0)
                n = min(n + self._delay, self._N)
            for _ in range(steps):
                U, it = self._gn_step(n, s0, U)
                iters += it
        v = float(U[0, 0])
        w = float(U[1, 0])
        self._U = np.concatenate([U[:, 1:], U[:, -1:]], axis=1)
        dt = time.perf_counter() - t0
        return Command(v, w, 0.0, 0.0, theta + w * self._T0, True, iters, dt)


def box_qp_warm(
    Hm: np.ndarray,
    g: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    active: np.ndarray,
    max_iter: int = 64,
    cache: dict[bytes, Any] | None = None,
) -> tuple[np.ndarray, int, np.ndarray]:
    """:func:`box_qp` started from a guess of the active set (−1 lo, +1 hi, 0 free).

    Returns (δ, linear solves, the final active set). The guess only changes the path, not
    the answer: the loop ends at the KKT point of the strictly convex QP. ``cache`` keeps the
    index arrays of the active sets met before (:func:`_solve_on`)."""
    x, solves, at = _active_set(Hm, g, lo, hi, active.copy(), max_iter, {} if cache is None else cache)
    return x, solves, at


def _dposv(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """LAPACK dposv, imported on first use (every ``trapctl run`` loads this module)."""
    global _dposv
    from scipy.linalg.lapack import dposv

    _dposv = dposv
    return dposv(A, b)


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A⁻¹b for symmetric positive definite A: LAPACK's Cholesky solve (a 14 × 14 system costs
    ~1.5 µs this way, ~6 µs through numpy.linalg.solve's wrapper)."""
    _, x, info = _dposv(A, b)
    if info != 0:
        # Singular to working precision (e.g. r = ρ = 0 with V = 0: W moves nothing): a
        # Levenberg–Marquardt floor on the diagonal, then least squares as the last resort.
        eps = 1e-10 * (float(np.max(np.abs(np.diag(A)))) + 1.0)
        _, x, info = _dposv(A + eps * np.eye(A.shape[0]), b)
        if info != 0 or not np.all(np.isfinite(x)):
            x = np.linalg.lstsq(A, b, rcond=None)[0]
    return x


def _solve_on(
    Hm: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, at: np.ndarray, cache: dict[bytes, Any]
) -> np.ndarray:
    """The minimiser with the variables of ``at`` fixed at their bounds and the others free.

    ``cache`` maps an active set to its index arrays (free, fixed, and the two submatrix
    gathers). The sets recur: from one sample to the next, and from one corner of a path to
    the next, so up to :data:`_INDEX_CACHE` of them are kept (then the cache starts afresh)."""
    if not at.any():
        return _spd_solve(Hm, -g)
    key = at.tobytes()
    idx = cache.get(key)
    if idx is None:
        if len(cache) >= _INDEX_CACHE:
            cache.clear()
        free = np.flatnonzero(at == 0)
        fixed = np.flatnonzero(at)
        idx = cache[key] = (free, fixed, np.ix_(free, free), np.ix_(free, fixed))
    free, fixed, ff, fx = idx
    x = np.where(at < 0, lo, hi)
    if free.size:
        x[free] = _spd_solve(Hm[ff], -(g[free] + Hm[fx] @ x[fixed]))
    return x


def _active_set(
    Hm: np.ndarray,
    g: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    at: np.ndarray,
    max_iter: int,
    cache: dict[bytes, Any] | None = None,
) -> tuple[np.ndarray, int, np.ndarray]:
    """Block principal pivoting from the active set ``at``: one linear solve per iteration.

    After each solve: free variables that crossed a bound are fixed at it (all at once);
    otherwise the KKT multipliers are checked (at lo the gradient must be >= 0, at hi <= 0,
    i.e. at·grad <= 0) and the worst violator is released; none left: the minimiser."""
    c: dict[bytes, Any] = {} if cache is None else cache
    x = _solve_on(Hm, g, lo, hi, at, c)
    if not at.any() and ((x >= lo) & (x <= hi)).all():
        return x, 1, at  # the common case: nothing active, the Newton step inside the box
    solves = 1
    while solves < max_iter:
        free = at == 0
        out_lo = free & (x < lo)
        out_hi = free & (x > hi)
        if out_lo.any() or out_hi.any():
            at[out_lo] = -1
            at[out_hi] = 1
        else:
            bad = at * (Hm @ x + g)
            j = int(np.argmax(bad))
            if bad[j] <= 1e-12:
                return x, solves, at
            at[j] = 0
        x = _solve_on(Hm, g, lo, hi, at, c)
        solves += 1
    return np.clip(x, lo, hi), solves, at
