"""MPC baselines: ``nmpc`` (CasADi + IPOPT) and ``ltv-mpc`` (one OSQP QP per sample).

Both predict the robot with the exact discrete unicycle (docs/architecture.md#whole-run-optimum) over H samples of the
known reference and apply the first command of the plan (receding horizon). At sample n, from
the measured pose s_n:

    minimise   T0·Σ_{k=1..H} q·w_k·‖p_ref,n+k − p_n+k‖² + T0·Σ_{k=0..H−1} (r_v V_k² + r_w W_k²)
    subject to s_n+k+1 = F(s_n+k, u_k),  |V_k| <= v_max,  |W_k| <= w_max,

with w_k = 1 for samples inside the run (n + k <= N) and 0 past its end, so that near the end
the MPC minimises the same objective as the whole-run optimum (:mod:`trapctl.optimum`).
F is the ZOH step x⁺ = x + V T0 sinc(W T0/2) cos(θ + W T0/2), … (or the plant's FOH step for
``nmpc`` on a FOH kinematic plant). With ``velocity_loop`` (default ``auto``, as preview-gn's)
both predict on a robot with a velocity loop through the same loop model and observer as
preview-gn (:mod:`~trapctl.controllers.loop`): the state grows by the loop's (u, ω).

- ``nmpc``: multiple shooting, exact Hessian, IPOPT; warm-started from the previous plan
  shifted by one sample (the first sample from the reference's own speeds). With a loop model
  the shooting states are (x, y, θ, u, ω), the step ū = φ u + κ c held over the sample and
  u⁺ = α u + β c per channel, the loop's α, β, φ, κ a parameter of the NLP (the adaptive
  observer's estimates move them).
- ``ltv-mpc``: the model is linearised along the previous plan shifted by one sample
  (nominal states rolled out from s_n), the predicted positions written as affine functions of
  the command change δU (condensed), and one box-constrained QP solved by OSQP (a real-time
  iteration). ``trust`` ρ adds ρ‖δU‖² so the step stays where the linearisation holds.
  ``velocity_loop``, ``observer`` (defaults ``auto``, as preview-gn's): on a robot with a
  velocity loop it predicts through the same loop model as preview-gn
  (:mod:`~trapctl.controllers.loop`): the unicycle moves by the velocities' sample averages
  Ū = F x0 + L U, so ∂p/∂U = ∂p/∂Ū · L, the box stays on the commands, and the loop's state
  x0 (and, adaptive, its rates and gains) comes from the same filter of the measured poses.

A solve that does not converge (IPOPT's success flag, OSQP's status) is a solver failure: the
sample's ``solver_failure`` is set (the summary's ``solver_failures`` counts them; the problem
itself is always feasible, the box being non-empty), and the command applied is the previous
plan's, shifted, which is inside the box. The command is
projected on the box (a no-op for IPOPT with bound_relax_factor 0; for OSQP it removes its
tolerance, ~1e-7), so the saturator of :mod:`trapctl.closedloop` never acts.
``iterations`` and ``solve_time`` report the solver's iterations and the wall time of the
whole step, like C1.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from trapctl.controllers.base import Command, Setup, predicted_pose
from trapctl.controllers.loop import LoopPredictor
from trapctl.discrete import foh_step, require_casadi, zoh_step

if TYPE_CHECKING:
    from trapctl.reference import ReferenceSamples

__all__ = ["NMPC", "LTVMPC", "zoh_rollout", "zoh_jacobians"]


def _padded(ref: ReferenceSamples, N: int, H: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference positions 2×(N+1+H) (the last one repeated past the end) and weights."""
    P = np.vstack([ref.x[: N + 1], ref.y[: N + 1]])
    P = np.hstack([P, np.repeat(P[:, -1:], H, axis=1)])
    wts = np.concatenate([np.ones(N + 1), np.zeros(H)])
    return P, wts


def _initial_plan(ref: ReferenceSamples, H: int, v_max: float, w_max: float) -> np.ndarray:
    """The reference's own speeds over the first horizon, inside the box: 2×H."""
    n = min(H, len(ref.v))
    U = np.zeros((2, H))
    U[0, :n] = np.clip(ref.v[:n], -v_max, v_max)
    U[1, :n] = np.clip(ref.w[:n], -w_max, w_max)
    return U


def _sinc_and_slope(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sinc(h) = sin h / h and its derivative, with series near 0."""
    small = np.abs(h) < 1e-3
    hs = np.where(small, 1.0, h)
    s = np.where(small, 1.0 - h * h / 6.0, np.sin(hs) / hs)
    ds = np.where(small, -h / 3.0 + h**3 / 30.0, (hs * np.cos(hs) - np.sin(hs)) / (hs * hs))
    return s, ds


def zoh_rollout(s0: tuple[float, float, float], U: np.ndarray, T0: float) -> np.ndarray:
    """States 3×(H+1) of the exact ZOH unicycle from s0 under the commands U (2×H)."""
    V, W = U
    half = 0.5 * W * T0
    sinc, _ = _sinc_and_slope(half)
    th = s0[2] + np.concatenate([[0.0], np.cumsum(W * T0)])
    mid = th[:-1] + half
    chord = V * T0 * sinc
    x = s0[0] + np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = s0[1] + np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    return np.vstack([x, y, th])


def zoh_jacobians(S: np.ndarray, U: np.ndarray, T0: float) -> tuple[np.ndarray, np.ndarray]:
    """A_k = ∂F/∂s (H×3×3) and B_k = ∂F/∂u (H×3×2) of the ZOH step along (S, U)."""
    V, W = U
    H = U.shape[1]
    half = 0.5 * W * T0
    sinc, dsinc = _sinc_and_slope(half)
    mid = S[2, :H] + half
    c, s_ = np.cos(mid), np.sin(mid)
    chord = V * T0 * sinc
    A = np.zeros((H, 3, 3))
    A[:, 0, 0] = A[:, 1, 1] = A[:, 2, 2] = 1.0
    A[:, 0, 2] = -chord * s_
    A[:, 1, 2] = chord * c
    dchord_dw = V * T0 * dsinc * 0.5 * T0
    B = np.zeros((H, 3, 2))
    B[:, 0, 0] = T0 * sinc * c
    B[:, 1, 0] = T0 * sinc * s_
    B[:, 0, 1] = dchord_dw * c - chord * s_ * 0.5 * T0
    B[:, 1, 1] = dchord_dw * s_ + chord * c * 0.5 * T0
    B[:, 2, 1] = T0
    return A, B


class _MPCBase:
    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant in ("nmpc", "ltv-mpc")  # the registry builds each for its variant
        self._spec = spec
        self._T0 = setup.sample_time
        self._N = setup.n_samples
        self._H = int(spec.horizon)
        self._v_max = setup.v_max
        self._w_max = setup.w_max
        self._P, self._wts = _padded(reference, self._N, self._H)
        self._U = _initial_plan(reference, self._H, self._v_max, self._w_max)
        self._lb = np.array([-self._v_max, -self._w_max])
        self._delay = int(spec.delay_samples)
        self._sent = setup.sent

    def _planned_from(self, n: int, s0: tuple[float, float, float]) -> tuple[int, tuple[float, float, float]]:
        """The sample and the pose a plan starts from: now, or with ``delay_samples`` = d the
        pose predicted for n + d, when the command planned now reaches the robot."""
        if not self._delay:
            return n, s0
        return min(n + self._delay, self._N), predicted_pose(s0, self._sent, n, self._delay, self._T0)

    def _box(self, v: float, w: float) -> tuple[float, float]:
        return (min(max(v, -self._v_max), self._v_max), min(max(w, -self._w_max), self._w_max))

    def _shift(self, U: np.ndarray) -> np.ndarray:
        return np.hstack([U[:, 1:], U[:, -1:]])


class NMPC(_MPCBase):
    """``nmpc``: receding-horizon NMPC with IPOPT (see the module docstring)."""

    def __init__(self, setup: Setup) -> None:
        super().__init__(setup)
        ca = require_casadi()
        spec = self._spec
        assert spec.variant == "nmpc"
        H, T0 = self._H, self._T0
        # "auto" is resolved by make_controller from the spec (the experiment's stated hold);
        # built directly, the controller predicts with the zero-order hold.
        model = "zoh" if spec.model == "auto" else spec.model
        self._foh = model == "foh"
        loop = getattr(spec, "velocity_loop", "none")
        self._loop = None if loop == "none" else LoopPredictor(spec, setup, H, np.ones(H, dtype=np.int64))
        nx = 3 if self._loop is None else 5  # with a loop model: (x, y, θ, u, ω)
        self._nx = nx
        s = ca.SX.sym("s", nx)
        u = ca.SX.sym("u", 2)
        X = ca.MX.sym("X", nx, H + 1)
        U = ca.MX.sym("U", 2, H)
        Pref = ca.MX.sym("Pref", 2, H)
        Wt = ca.MX.sym("Wt", 1, H)
        Uprev = ca.MX.sym("Uprev", 2, 1)
        Lp = ca.MX.sym("Lp", 8, 1)  # the loop model's α, β, φ, κ of V, then of W
        if self._loop is not None:
            # The loop per channel: ū = φ u + κ c moves the unicycle (held over the sample), u⁺ = α u + β c.
            lp = ca.SX.sym("lp", 8)
            ub = lp[2] * s[3] + lp[3] * u[0]
            wb = lp[6] * s[4] + lp[7] * u[1]
            pose = zoh_step(ca, s[0:3], ca.vertcat(ub, wb), T0)
            lagged = ca.vertcat(lp[0] * s[3] + lp[1] * u[0], lp[4] * s[4] + lp[5] * u[1])
            F = ca.Function("F", [s, u, lp], [ca.vertcat(pose, lagged)])
            nxt = F.map(H)(X[:, :H], U, ca.repmat(Lp, 1, H))
        elif self._foh:
            up = ca.SX.sym("up", 2)
            panels = max(1, math.ceil(T0 * self._w_max / 4.0))
            F = ca.Function("F", [s, up, u], [foh_step(ca, s, up, u, T0, panels)])
            nxt = F.map(H)(X[:, :H], ca.horzcat(Uprev, U[:, : H - 1]), U)
        else:
            F = ca.Function("F", [s, u], [zoh_step(ca, s, u, T0)])
            nxt = F.map(H)(X[:, :H], U)
        err = X[0:2, 1:] - Pref
        J = T0 * spec.q_position * ca.sum2(Wt * ca.sum1(err * err))
        J = J + T0 * (spec.r_v * ca.sumsqr(U[0, :]) + spec.r_w * ca.sumsqr(U[1, :]))
        z = ca.veccat(X, U)
        p = ca.veccat(Pref, Wt, Uprev, Lp)
        opts = {
            "ipopt": {
                "tol": spec.tol,
                "max_iter": spec.max_iter,
                "print_level": 0,
                "sb": "yes",
                "bound_relax_factor": 0.0,
                "mu_strategy": "adaptive",
            },
            "print_time": False,
            "error_on_fail": False,
        }
        self._solver = ca.nlpsol("nmpc", "ipopt", {"x": z, "f": J, "g": ca.vec(X[:, 1:] - nxt), "p": p}, opts)
        nz = nx * (H + 1) + 2 * H
        self._lbz = np.full(nz, -np.inf)
        self._ubz = np.full(nz, np.inf)
        self._lbz[nx * (H + 1) :] = np.tile(self._lb, H)
        self._ubz[nx * (H + 1) :] = np.tile(-self._lb, H)
        self._X: np.ndarray | None = None
        self._u_prev = np.zeros(2)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        t0 = time.perf_counter()
        H, nx = self._H, self._nx
        U0 = self._U
        lp = np.zeros(8)
        s0: tuple[float, ...]
        if self._loop is not None:  # the pose and the loop's state at n + d, and the loop model
            pose, x0 = self._loop.predicted(n, (x, y, theta))
            n = min(n + self._loop.delay, self._N)
            lag = self._loop.lag
            lp = np.array([lag.alpha, lag.beta, lag.phi, lag.kappa]).T.ravel()
            s0 = (*pose, float(x0[0]), float(x0[1]))
            first = None if self._X is not None else _loop_rollout(pose, x0, U0, lag, self._T0)
        else:
            n, pose = self._planned_from(n, (x, y, theta))
            s0 = pose
            first = None if self._X is not None else zoh_rollout(pose, U0, self._T0)
        X0 = first if first is not None else np.hstack([self._X[:, 1:], self._X[:, -1:]])  # type: ignore[index]
        X0[:, 0] = s0
        z0 = np.concatenate([X0.ravel(order="F"), U0.ravel(order="F")])
        self._lbz[:nx] = self._ubz[:nx] = s0
        p = np.concatenate(
            [self._P[:, n + 1 : n + 1 + H].ravel(order="F"), self._wts[n + 1 : n + 1 + H], self._u_prev, lp]
        )
        sol = self._solver(x0=z0, lbx=self._lbz, ubx=self._ubz, lbg=0.0, ubg=0.0, p=p)
        st = self._solver.stats()
        ok = bool(st.get("success", False))
        zs = np.asarray(sol["x"]).ravel()
        if ok and np.all(np.isfinite(zs)):
            Xs = zs[: nx * (H + 1)].reshape((nx, H + 1), order="F")
            Us = np.clip(zs[nx * (H + 1) :].reshape((2, H), order="F"), self._lb[:, None], -self._lb[:, None])
            self._X = Xs
        else:  # solver failure: the previous plan, shifted (inside the box)
            ok = False
            Us = U0
            self._X = None
        v, w = self._box(float(Us[0, 0]), float(Us[1, 0]))
        self._U = self._shift(Us)
        self._u_prev = np.array([v, w])
        dt = time.perf_counter() - t0
        return Command(
            v, w, 0.0, 0.0, theta + w * self._T0, True, int(st.get("iter_count", 0)), dt, solver_failure=not ok
        )


def _loop_rollout(pose: tuple[float, float, float], x0: np.ndarray, U: np.ndarray, lag: Any, T0: float) -> np.ndarray:
    """States 5×(H+1) (x, y, θ, u, ω) of the unicycle behind the loop model ``lag`` from
    (pose, x0) under the commands U: nmpc's first warm start."""
    S = np.empty((5, U.shape[1] + 1))
    S[0:3] = zoh_rollout(pose, lag.averages(U, x0), T0)
    S[3:5, 0] = x0
    for k in range(U.shape[1]):
        S[3:5, k + 1] = lag.alpha * S[3:5, k] + lag.beta * U[:, k]
    return S


class LTVMPC(_MPCBase):
    """``ltv-mpc``: one condensed QP per sample (OSQP), linearised along the previous plan."""

    def __init__(self, setup: Setup) -> None:
        super().__init__(setup)
        try:
            import osqp
            import scipy.sparse as sp
        except ImportError:
            from trapctl.errors import SpecError

            raise SpecError("ltv-mpc needs OSQP: pip install 'trapctl[mpc]'") from None
        spec = self._spec
        assert spec.variant == "ltv-mpc"
        H = self._H
        m = 2 * H
        self._rdiag = self._T0 * np.tile([spec.r_v, spec.r_w], H)
        self._trust = float(spec.trust)
        self._first = int(spec.first_iterations)
        full = np.triu(np.ones((m, m)))
        self._P_pattern = sp.csc_matrix(full)
        self._triu = np.triu_indices(m)
        # csc of an upper-triangular dense pattern: data is column by column, rows 0..j.
        cols = [np.arange(j + 1) for j in range(m)]
        self._order = (np.concatenate(cols), np.concatenate([np.full(j + 1, j) for j in range(m)]))
        self._qp = osqp.OSQP()
        self._new_osqp = _osqp_new(osqp)
        # OSQP >= 1.0 renamed polish/warm_start to polishing/warm_starting.
        polish, warm = ("polishing", "warm_starting") if self._new_osqp else ("polish", "warm_start")
        self._qp.setup(
            P=self._P_pattern,
            q=np.zeros(m),
            A=sp.identity(m, format="csc"),
            l=-np.ones(m),
            u=np.ones(m),
            eps_abs=spec.eps,
            eps_rel=spec.eps,
            max_iter=20000,
            verbose=False,
            **{polish: False, warm: True},
        )
        self._lbU = np.tile(self._lb, H)
        self._ubU = -self._lbU
        loop = getattr(spec, "velocity_loop", "none")
        self._loop = None if loop == "none" else LoopPredictor(spec, setup, H, np.ones(H, dtype=np.int64))
        self._Lint: tuple[Any, np.ndarray] | None = None

    def _loop_matrix(self) -> np.ndarray:
        """∂Ū/∂U of the loop model, 2H × 2H in the QP's interleaved order (V_0, W_0, V_1, …)."""
        assert self._loop is not None
        lag = self._loop.lag
        if self._Lint is None or self._Lint[0] is not lag:
            H = self._H
            M = np.zeros((2 * H, 2 * H))
            M[0::2, 0::2] = lag.L[0]
            M[1::2, 1::2] = lag.L[1]
            self._Lint = (lag, M)
        return self._Lint[1]

    def _qp_step(
        self, n: int, s0: tuple[float, float, float], U: np.ndarray, x0: np.ndarray | None = None
    ) -> tuple[np.ndarray, bool, int]:
        H, T0 = self._H, self._T0
        # With a loop model the unicycle moves by the velocities' sample averages Ū = F x0 + L U.
        Um = U if x0 is None or self._loop is None else self._loop.lag.averages(U, x0)
        S = zoh_rollout(s0, Um, T0)
        A, B = zoh_jacobians(S, Um, T0)
        # Condensed sensitivities: G[k] = ∂s_{k+1}/∂U (3 × 2H), G[k] = A_k G[k−1] + B_k E_k.
        G = np.zeros((H, 3, 2 * H))
        prev = np.zeros((3, 2 * H))
        for k in range(H):
            cur = A[k] @ prev
            cur[:, 2 * k : 2 * k + 2] += B[k]
            G[k] = cur
            prev = cur
        Gp = G[:, 0:2, :].reshape(2 * H, 2 * H)  # rows: x_1, y_1, x_2, y_2, ...
        if Um is not U:
            Gp = Gp @ self._loop_matrix()  # ∂p/∂U = ∂p/∂Ū · ∂Ū/∂U
        wq = T0 * self._spec.q_position * np.repeat(self._wts[n + 1 : n + 1 + H], 2)
        resid = (self._P[:, n + 1 : n + 1 + H] - S[0:2, 1:]).ravel(order="F")
        u_flat = U.ravel(order="F")
        Hm = Gp.T @ (wq[:, None] * Gp)
        Hm[np.diag_indices_from(Hm)] += self._rdiag + self._trust
        g = -Gp.T @ (wq * resid) + self._rdiag * u_flat
        Px = (2.0 * Hm)[self._order]
        self._qp.update(Px=Px, q=2.0 * g, l=self._lbU - u_flat, u=self._ubU - u_flat)
        res = self._qp.solve(raise_error=False) if self._new_osqp else self._qp.solve()
        status = str(getattr(res.info, "status", ""))
        ok = status == "solved" and res.x is not None and np.all(np.isfinite(res.x))
        if not ok:
            return U, False, int(getattr(res.info, "iter", 0))
        Un = np.clip(u_flat + res.x, self._lbU, self._ubU).reshape((2, H), order="F")
        return Un, True, int(res.info.iter)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        t0 = time.perf_counter()
        first = n == 0
        x0 = None
        if self._loop is not None:  # the pose and the loop's state at n + d
            s0, x0 = self._loop.predicted(n, (x, y, theta))
            n = min(n + self._loop.delay, self._N)
        else:
            n, s0 = self._planned_from(n, (x, y, theta))
        U = self._U
        ok_all = True
        iters = 0
        for _ in range(self._first if first else 1):
            U, ok, it = self._qp_step(n, s0, U, x0)
            ok_all = ok_all and ok
            iters += it
        v, w = self._box(float(U[0, 0]), float(U[1, 0]))
        self._U = self._shift(U)
        dt = time.perf_counter() - t0
        return Command(v, w, 0.0, 0.0, theta + w * self._T0, True, iters, dt, solver_failure=not ok_all)


def _osqp_new(osqp: Any) -> bool:
    """OSQP >= 1.0 renamed polish/warm_start to polishing/warm_starting."""
    try:
        return int(str(osqp.__version__).split(".")[0]) >= 1
    except (AttributeError, ValueError):
        return True
