"""The whole-run optimum (docs/architecture.md#whole-run-optimum): how far any controller is from what the limits allow.

For a scenario (reference, duration, start pose, limits, plant model) the smallest ISE over
every command sequence is one nonlinear program over the whole run:

    minimise   T0 · Σ_{n=0..N} ‖p_ref,n − p_n‖²                       (eq. 28, every sample)
    over       u_0 … u_{N−1},  u_n = (V_n, W_n)
    subject to s_{n+1} = F(s_n, u_n)  (FOH: F(s_n, u_{n−1}, u_n), u_{−1} = 0)
               |V_n| ≤ V_max,  |W_n| ≤ W_max,  s_0 = the spec's initial pose (and rest).

F is the plant's exact discrete model, not an approximation of it:

- ``kinematic-zoh``: the closed-form unicycle step
  x⁺ = x + V T0 sinc(W T0/2) cos(θ + W T0/2), y⁺ likewise with sin, θ⁺ = θ + W T0, with the
  series of sinc near W = 0 (no 0/0 in the value or its derivatives);
- ``kinematic-foh``: V and W ramp linearly from the previous command; θ(τ) is quadratic and x, y
  use the plant's own Gauss–Legendre rule (:data:`trapctl.robot.GAUSS_NODES` nodes);
- ``pioneer3at-dynamic``: the Martins et al. velocity loop (state x, y, θ, u, ω) by the plant's
  own RK4 with its substeps, the command delay as a shift, and the robot's own limits
  |u| ≤ v_limit, |ω| ≤ w_limit as bounds on the sampled states (the plant clips after every
  substep; the re-simulation shows whether that clip ever acted);
- ``pioneer3at-kinematic``: for a pioneer3at spec, the optimum of the kinematic ZOH unicycle
  with the same limits and start. It is a *reference value*, not a bound: the real velocity
  loop lags and can overshoot V_max, so a pioneer3at run can differ from it either way.

Multiple shooting (all states are variables) with CasADi, exact Hessian, IPOPT. The NLP is
warm-started from a simulated run of a feasible controller (C2 by default: its applied
command is inside the box by construction) on the same plant model, and the result is never
worse than that run: if IPOPT ends above it, the warm run's commands are kept and the result
says so. The optimal commands are then re-simulated through our own plant
(:mod:`trapctl.robot`), and *that* ISE is the figure reported; it equals the NLP's objective
to ~1e-9 when IPOPT converged, so the figure never rests on the NLP's copy of the model.

CasADi is imported only inside the functions here (``pip install 'trapctl[mpc]'``).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from trapctl.discrete import foh_step, pioneer_step, require_casadi, zoh_step
from trapctl.errors import SpecError

if TYPE_CHECKING:
    from trapctl.spec import Experiment, Pioneer3ATRobot
    from trapctl.trace import Trace

__all__ = [
    "Optimum",
    "Start",
    "lower_bound",
    "step_bounds",
    "DEFAULT_WARM",
    "whole_run_optimum",
    "cached_optimum",
    "scenario_key",
    "scenario_experiment",
    "resimulate",
    "optimum_model",
    "require_casadi",
    "check_optimum_cost",
    "MAX_NLP_STEPS",
    "zoh_step",
    "add_gap_to_optimum",
    "gaps",
]

FloatArray = NDArray[np.float64]
ModelChoice = Literal["auto", "kinematic", "dynamic"]

#: IPOPT settings of the bound: tight enough that the re-simulated ISE equals the NLP's to
#: ~1e-9, and bound_relax_factor 0 so that every command is inside the box exactly.
IPOPT_DEFAULTS: dict[str, Any] = {
    "tol": 1e-10,
    "constr_viol_tol": 1e-12,
    "acceptable_tol": 1e-8,
    "bound_relax_factor": 0.0,
    "max_iter": 500,
    "print_level": 0,
    "sb": "yes",
    "mu_strategy": "adaptive",
}

#: CasADi expand (the NLP as scalar expressions): faster iterations, but its build time grows
#: with N·substeps (21 s for a 20 s pioneer3at run), so off.
_EXPAND = False


#: The controllers whose simulated runs start the NLP, besides the cold start: C2 (its command
#: is inside the box by construction), C1 (the paper's) and preview-gn (the nearest to the
#: optimum on the nominal plant). Their runs are feasible points of the NLP, so they count
#: among the candidates too.
DEFAULT_WARM: tuple[str, ...] = ("c2", "c1", "preview-gn")
#: Wall-clock limit of one IPOPT solve, s. When it acts the start's status says
#: ``Maximum_WallTime_Exceeded`` (and the figure may then depend on the machine's speed).
DEFAULT_TIME_LIMIT = 60.0
#: Two starts agree when their re-simulated ISEs are within this relative distance.
AGREE_RTOL = 1e-3


@dataclass(frozen=True)
class Start:
    """One start of the multi-start optimum and where IPOPT took it.

    Attributes
    ----------
    label : ``cold`` (every command 0), a controller's name (its simulated run on the NLP's
        plant), or ``run <label>`` (a run handed in, e.g. a row of a comparison)
    start_ise : ISE of the start's own commands (clipped into the box) through our plant, m²·s:
        a feasible point, so an upper bound on the true optimum
    ise : ISE of IPOPT's solution from this start, re-simulated through our plant, m²·s
    status, converged, iterations : IPOPT's return status, success flag and iteration count
    solve_time : wall seconds (not reproducible; not in :meth:`Optimum.summary`)
    """

    label: str
    start_ise: float
    ise: float
    status: str
    converged: bool
    iterations: int
    solve_time: float = 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "start_ise": self.start_ise,
            "ise": self.ise,
            "status": self.status,
            "converged": self.converged,
            "iterations": self.iterations,
        }


@dataclass(frozen=True, eq=False)
class Optimum:
    """The best known whole-run optimum of one scenario, and what is certain about it.

    The NLP is not convex, so IPOPT finds a *local* optimum: every figure it gives is the ISE of
    a feasible command sequence, an **upper** bound on the true optimum, whatever its status.
    :attr:`ise` is the least ISE of every start's solution and of every start itself (runs of
    controllers are feasible points too), re-simulated through our plant. :attr:`lower_bound`
    is a certified lower bound (a relaxation solved through its dual, :func:`lower_bound`), so
    the true optimum lies in [lower_bound, ise].

    Attributes
    ----------
    ise : the best known optimum: ISE of the best command sequence found, re-simulated through
        our plant (eq. 28), m²·s
    ise_nlp : the NLP's own objective at the best solution (NaN when the best is a start), m²·s
    model : ``kinematic-zoh``, ``kinematic-foh``, ``pioneer3at-dynamic`` or ``pioneer3at-kinematic``
    same_plant : True when the NLP's model is the spec's plant; False for the kinematic
        reference value of a pioneer3at spec (then no run of the spec is a point of the NLP)
    lower_bound : certified lower bound on the true optimum, m²·s; None when none is known
    status, converged : IPOPT's return status and success flag of the solve the best came
        from (of the best solve when the best is a start)
    source : ``nlp from <start>`` or ``start <start>`` (a start no solve improved on)
    starts : every start tried, in order
    iterations : IPOPT iterations of that solve; solve_time : wall seconds of all solves
    v, w : the best command sequence u_0 … u_{N−1}, m/s and rad/s
    x, y, theta : its re-simulated poses at n = 0 … N
    max_clip : how far the plant's own velocity clip acted in the re-simulation (pioneer3at), m/s
    """

    ise: float
    ise_nlp: float
    model: str
    same_plant: bool
    lower_bound: float | None
    status: str
    converged: bool
    source: str
    starts: tuple[Start, ...]
    iterations: int
    solve_time: float
    v: FloatArray = field(repr=False)
    w: FloatArray = field(repr=False)
    x: FloatArray = field(repr=False)
    y: FloatArray = field(repr=False)
    theta: FloatArray = field(repr=False)
    max_clip: float = 0.0

    @property
    def starts_agreed(self) -> int:
        """How many starts' solutions are within :data:`AGREE_RTOL` of the best known optimum."""
        return sum(1 for s in self.starts if math.isfinite(s.ise) and s.ise <= self.ise * (1.0 + AGREE_RTOL) + 1e-15)

    @property
    def spread(self) -> float:
        """(worst − best) / best over the starts' solutions: 0 when every start agrees."""
        found = [s.ise for s in self.starts if math.isfinite(s.ise)]
        if not found or not self.ise > 0:
            return 0.0
        return (max(found) - self.ise) / self.ise

    @property
    def label(self) -> str:
        """One phrase: what the figure is, how many starts agree, and the certified bound."""
        if not self.same_plant:
            return "kinematic reference value (not of this plant: neither bound applies to its runs)"
        text = f"best known optimum, {self.starts_agreed} of {len(self.starts)} starts agree"
        if not any(s.converged for s in self.starts):
            text += f", NO START CONVERGED ({self.status})"
        if self.lower_bound is not None:
            text += f"; the true optimum is ≥ {self.lower_bound:.4g}"
        return text

    def summary(self) -> dict[str, Any]:
        """The reproducible figures as plain JSON numbers (no wall-clock time)."""
        return {
            "ise": self.ise,
            "ise_nlp": self.ise_nlp if math.isfinite(self.ise_nlp) else None,
            "lower_bound": self.lower_bound,
            "model": self.model,
            "same_plant": self.same_plant,
            "status": self.status,
            "converged": self.converged,
            "source": self.source,
            "n_starts": len(self.starts),
            "starts_agreed": self.starts_agreed,
            "spread": self.spread,
            "starts": [s.summary() for s in self.starts],
            "iterations": self.iterations,
            "max_abs_v": float(np.max(np.abs(self.v))) if self.v.size else 0.0,
            "max_abs_w": float(np.max(np.abs(self.w))) if self.w.size else 0.0,
        }


def optimum_model(experiment: Experiment, model: ModelChoice = "auto") -> str:
    """The NLP model for a spec: its own plant, or the kinematic reference for pioneer3at.

    ``auto`` is the spec's own plant: ``kinematic-zoh``/``-foh``, or ``pioneer3at-dynamic``;
    ``kinematic`` asks for the kinematic ZOH reference value of a pioneer3at spec. A
    skid-steer spec is refused (:class:`SpecError`): no NLP here models its ICR coefficient; nor a
    mujoco spec: no NLP here models its contacts.
    """
    robot = experiment.robot
    if robot.model == "skid-steer":
        raise SpecError(
            "robot.model: skid-steer: the whole-run optimum has no model of the skid-steer plant (its turn "
            "rate depends on the path through the ICR coefficient); bound the scenario on pioneer3at or "
            "kinematic (--set robot.model=pioneer3at)"
        )
    if robot.model == "mujoco":
        raise SpecError(
            "robot.model: mujoco: the whole-run optimum has no model of the physics plant (its motion comes "
            "from tyre contacts and wheel servos no NLP here expresses); bound the scenario on pioneer3at or "
            "kinematic (--set robot.model=pioneer3at)"
        )
    if robot.model == "kinematic":
        if model == "dynamic":
            raise SpecError(
                "--dynamic: the spec's plant is kinematic; the dynamic optimum needs robot.model: pioneer3at"
            )
        return f"kinematic-{robot.hold}"
    return "pioneer3at-kinematic" if model == "kinematic" else "pioneer3at-dynamic"


def _pioneer(experiment: Experiment) -> Pioneer3ATRobot:
    """The robot of a spec whose model is ``pioneer3at-dynamic`` (:func:`optimum_model`)."""
    robot = experiment.robot
    assert robot.model == "pioneer3at", robot.model
    return robot


def _model_experiment(experiment: Experiment, model: str, warm: str) -> Experiment:
    """The spec the NLP's plant and warm start are simulated with."""
    from trapctl.spec import parse_spec

    data = experiment.model_dump(mode="json")
    data["controller"] = {"variant": warm}
    if model == "pioneer3at-kinematic":
        data["robot"] = {"model": "kinematic", "hold": "zoh", "initial_pose": data["robot"]["initial_pose"]}
    elif model == "pioneer3at-dynamic":
        # The optimum is of the true pose; odometry noise only disturbs what a controller sees.
        data["robot"]["noise"] = {"position_std": 0.0, "heading_std": 0.0}
    return parse_spec(data, "<optimum>")


def resimulate(
    experiment: Experiment, v: FloatArray, w: FloatArray
) -> tuple[float, FloatArray, FloatArray, FloatArray, float]:
    """Apply the command sequence to our own plant: (ISE, x, y, θ, largest velocity clip).

    The ISE is eq. (28) over n = 0 … N, as :func:`trapctl.metrics.ise` computes it.
    """
    from trapctl.reference import sample_reference
    from trapctl.robot import Pioneer3ATPlant, make_plant

    N = experiment.n_samples
    T0 = experiment.sample_time
    ref = sample_reference(experiment.trajectory, T0, N + 1)
    plant = make_plant(experiment.robot, T0, np.random.default_rng(experiment.seed))
    xs = np.empty(N + 1)
    ys = np.empty(N + 1)
    ths = np.empty(N + 1)
    clip = 0.0
    for n in range(N + 1):
        xs[n], ys[n], ths[n] = plant.pose()
        if n < N:
            plant.step(float(v[n]), float(w[n]))
            if isinstance(plant, Pioneer3ATPlant):
                u, om = plant.velocity()
                clip = max(clip, abs(u) - plant.spec.v_limit, abs(om) - plant.spec.w_limit)
    ex = ref.x[: N + 1] - xs
    ey = ref.y[: N + 1] - ys
    return float(T0 * np.sum(ex * ex + ey * ey)), xs, ys, ths, max(clip, 0.0)


def _rk4_linear_coefficients(z: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Classical RK4 on u' = A_i − a·u (A_i the input at stage i), h·a = −z: the stage values
    u_i = γ_i·u + Σ_j δ_ij·A_j·h and u_next = R·u + Σ_j β_j·A_j·h, as arrays (γ, δ, R, β).

    The map is linear in (u, A_1 … A_4), so the coefficients are its values at unit inputs."""

    def stages(u: float, A: tuple[float, ...]) -> tuple[list[float], float]:
        us, ks = [], []
        prev_k = 0.0
        for i, c in enumerate((0.0, 0.5, 0.5, 1.0)):
            ui = u + c * prev_k
            k = A[i] + z * ui  # h·(A_i − a·u_i), with A already times h
            us.append(ui)
            ks.append(k)
            prev_k = k
        return us, u + (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3]) / 6.0

    us, R = stages(1.0, (0.0, 0.0, 0.0, 0.0))
    gamma = np.array(us)
    delta = np.empty((4, 4))
    beta = np.empty(4)
    for j in range(4):
        unit = tuple(1.0 if i == j else 0.0 for i in range(4))
        uj, beta[j] = stages(0.0, unit)
        delta[:, j] = uj
    return gamma, delta, np.array(R), beta


def step_bounds(experiment: Experiment, model: str) -> FloatArray | None:
    """d_n ≥ ‖p_{n+1} − p_n‖ for every command sequence within the limits, n = 0 … N−1, m.

    - kinematic ZOH and FOH: V_max·T0 (the chord of an arc no longer than |V|·T0; FOH's
      quadrature weights are positive and sum to T0, and |V| ≤ V_max along the ramp);
    - pioneer3at (the velocity loop, integrated by the plant's RK4 with its clip): 0 for the
      first ``delay_samples`` samples (the robot is at rest and its command is 0); then the
      position moves by h/6·Σ w_i·u_i per substep, and u_i is bounded through RK4's exact
      linear map on u' = A_i − (θ4/θ1)·u, where |A_i| ≤ |θ3/θ1|·Ω_i² + V_max/θ1 and Ω_i bounds
      |ω| at stage i (from |ω| ≤ w_limit at each substep's start, the plant's clip); |u| starts
      at 0 and is clipped to v_limit;
    - the kinematic reference value of a pioneer3at spec: None (it is not the spec's plant).
    """
    N = experiment.n_samples
    T0 = experiment.sample_time
    if model.startswith("kinematic-"):
        return np.full(N, experiment.limits.v_max * T0)
    if model != "pioneer3at-dynamic":
        return None
    rob = _pioneer(experiment)
    th1, th2, th3, th4, th5, th6 = (float(c) for c in rob.theta)
    vl, wl = float(rob.v_limit), float(rob.w_limit)
    cu = abs(experiment.limits.v_max / th1)
    cw = abs(experiment.limits.w_max / th2)
    h = T0 / rob.substeps
    # |ω| at each stage: the substep starts within w_limit, each stage moves it by at most
    # c·h·|ω'|, with |u| ≤ v_limit (the plant's clip) in the coupling term.
    stage_w = [wl]
    for c in (0.5, 0.5, 1.0):
        stage_w.append(wl + c * h * (abs(th5 / th2) * vl * stage_w[-1] + abs(th6 / th2) * stage_w[-1] + cw))
    A = np.array([abs(th3 / th1) * om * om + cu for om in stage_w]) * h
    gamma, delta, R, beta = _rk4_linear_coefficients(-(th4 / th1) * h)
    weights = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0
    d = np.zeros(N)
    U = 0.0  # |u| at the start of the first sample the robot can move in
    for n in range(min(rob.delay_samples, N), N):
        moved = 0.0
        for _ in range(rob.substeps):
            stage_u = np.minimum(np.abs(gamma) * U + np.abs(delta) @ A, np.inf)
            moved += h * float(weights @ stage_u)
            U = min(vl, float(abs(R) * U + np.abs(beta) @ A))
        d[n] = moved
    return d


def lower_bound(experiment: Experiment, model: str) -> float | None:
    """A certified lower bound on the whole-run optimum: the relaxation that keeps only
    ‖p_{n+1} − p_n‖ ≤ d_n (:func:`step_bounds`), solved through its Lagrange dual.

    The relaxation drops the heading and W_max, so it is loose where turning limits the robot,
    and tight where the speed does. For any multipliers y_n ∈ ℝ², weak duality gives

        g(y) = T0‖p_0 − r_0‖² − y_0·p_0 + Σ_{n=1..N} (c_n·r_n − ‖c_n‖²/(4 T0)) − Σ_n d_n‖y_n‖
               ≤ ISE of every admissible run,   c_n = y_{n−1} − y_n  (y_N = 0),

    whatever y is; y is taken from the relaxation's primal solution (IPOPT; the problem is
    convex) by the stationarity condition, so g(y) equals its optimum up to the solver's
    tolerance, and an inexact solve only loosens the bound, never breaks it.
    """
    d = step_bounds(experiment, model)
    if d is None:
        return None
    from trapctl.reference import sample_reference

    ca = require_casadi()
    N = experiment.n_samples
    T0 = experiment.sample_time
    ref = sample_reference(experiment.trajectory, T0, N + 1)
    R = np.vstack([ref.x[: N + 1], ref.y[: N + 1]])
    p0 = np.asarray(experiment.robot.initial_pose[:2], dtype=float)
    if N == 0:
        return float(T0 * np.sum((R[:, 0] - p0) ** 2))
    P = ca.MX.sym("P", 2, N + 1)
    steps = P[:, 1:] - P[:, :-1]
    free = d > 0.0
    g = ca.sum1(steps * steps)[np.flatnonzero(free).tolist()] if free.any() else ca.MX.zeros(0, 1)
    lbp = np.full((2, N + 1), -np.inf)
    ubp = np.full((2, N + 1), np.inf)
    fixed = np.concatenate([[True], np.cumprod(~free).astype(bool)])  # at rest before the first free step
    lbp[:, fixed] = ubp[:, fixed] = p0[:, None]
    # Start on the reference where it is reachable (clipped towards p0 along each step).
    init = np.repeat(p0[:, None], N + 1, axis=1)
    for n in range(N):
        delta = R[:, n + 1] - init[:, n]
        norm = float(np.hypot(*delta))
        init[:, n + 1] = init[:, n] + (delta if norm <= d[n] else delta * (d[n] / norm * 0.999))
    solver = ca.nlpsol(
        "relaxation",
        "ipopt",
        {"x": ca.vec(P), "f": T0 * ca.sumsqr(P - ca.DM(R)), "g": g},
        {
            "ipopt": {"tol": 1e-12, "print_level": 0, "sb": "yes", "max_iter": 300},
            "print_time": False,
            "error_on_fail": False,
        },
    )
    sol = solver(
        x0=init.ravel(order="F"), lbx=lbp.ravel(order="F"), ubx=ubp.ravel(order="F"), lbg=-np.inf, ubg=(d[free] ** 2)
    )
    p = np.asarray(sol["x"]).reshape((2, N + 1), order="F")
    # Stationarity: c_n = −2 T0 (p_n − r_n) for n = 1..N, and y_{n−1} = c_n + y_n backwards.
    c = -2.0 * T0 * (p[:, 1:] - R[:, 1:])
    y = np.cumsum(c[:, ::-1], axis=1)[:, ::-1]  # y_{n−1} = Σ_{m ≥ n} c_m, columns n−1 = 0..N−1
    c_from_y = y - np.hstack([y[:, 1:], np.zeros((2, 1))])  # c_n = y_{n−1} − y_n, y_N = 0
    value = (
        T0 * float(np.sum((p0 - R[:, 0]) ** 2))
        - float(y[:, 0] @ p0)
        + float(np.sum(c_from_y * R[:, 1:]))
        - float(np.sum(c_from_y * c_from_y)) / (4.0 * T0)
        - float(np.sum(d * np.hypot(y[0], y[1])))
    )
    # Rounding in the sums above is ~1e-16 of their terms; keep the bound on the safe side.
    scale = (
        T0 * float(np.sum(R * R)) + float(np.sum(np.abs(c_from_y * R[:, 1:]))) + float(np.sum(d * np.hypot(y[0], y[1])))
    )
    return max(0.0, value - 1e-12 * scale)


#: The largest NLP solved without ``--allow-large``: samples × RK4 substeps of the plant's
#: model (1 for the kinematic plants). 10⁵ is a 1,000 s kinematic run at T0 = 0.1 s or a
#: 500 s pioneer3at run with 20 substeps; memory and time grow linearly beyond it (a
#: 500,001-sample kinematic NLP took 60 s and 5.1 GB per solve).
MAX_NLP_STEPS = 100_000


def check_optimum_cost(experiment: Experiment, source: str, model: ModelChoice = "auto") -> None:
    """Refuse an optimum above :data:`MAX_NLP_STEPS`, in one line naming the fields."""
    name = optimum_model(experiment, model)
    substeps = _pioneer(experiment).substeps if name == "pioneer3at-dynamic" else 1
    steps = experiment.n_samples * substeps
    if steps <= MAX_NLP_STEPS:
        return
    times = f" × {substeps} robot.substeps" if substeps > 1 else ""
    raise SpecError(
        f"{source}: the whole-run optimum of {experiment.n_samples} samples (duration {experiment.duration:g} s "
        f"/ sample_time {experiment.sample_time:g} s){times} = {steps:,} model steps is above the limit of "
        f"{MAX_NLP_STEPS:,} (each IPOPT start needs memory and time in proportion): shorten duration, raise "
        f"sample_time or lower robot.substeps, or pass --allow-large"
    )


class _Problem:
    """The whole-run NLP of one scenario, built once and solved from several starts."""

    def __init__(
        self,
        experiment: Experiment,
        model: ModelChoice = "auto",
        *,
        ipopt: dict[str, Any] | None = None,
        time_limit: float = DEFAULT_TIME_LIMIT,
    ) -> None:
        ca = self.ca = require_casadi()
        from trapctl.reference import sample_reference

        self.name = optimum_model(experiment, model)
        self.source = experiment
        exp = self.exp = _model_experiment(experiment, self.name, "c2")
        N = self.N = exp.n_samples
        T0 = exp.sample_time
        self.v_max, self.w_max = exp.limits.v_max, exp.limits.w_max
        ref = sample_reference(exp.trajectory, T0, N + 1)
        self.dynamic = dynamic = self.name == "pioneer3at-dynamic"
        nx = self.nx = 5 if dynamic else 3
        s = ca.SX.sym("s", nx)
        u = ca.SX.sym("u", 2)
        delay = 0
        if dynamic:
            rob = _pioneer(exp)
            step = ca.Function(
                "F", [s, u], [pioneer_step(ca, s, u, T0, tuple(float(c) for c in rob.theta), rob.substeps)]
            )
            delay = rob.delay_samples
        elif exp.robot.model == "kinematic" and exp.robot.hold == "foh":  # not dynamic: a kinematic plant
            u_prev = ca.SX.sym("u_prev", 2)
            panels = max(1, math.ceil(T0 * self.w_max / 4.0))
            step = ca.Function("F", [s, u_prev, u], [foh_step(ca, s, u_prev, u, T0, panels)])
        else:
            step = ca.Function("F", [s, u], [zoh_step(ca, s, u, T0)])
        self.delay = delay

        def inputs(U: Any) -> list[Any]:
            """The step's inputs after the state, for commands U (2 × N)."""
            if step.n_in() == 3:
                return [ca.horzcat(ca.DM.zeros(2, 1), U[:, : N - 1]), U]
            if delay:
                return [ca.horzcat(ca.DM.zeros(2, min(delay, N)), U[:, : max(N - delay, 0)])]
            return [U]

        X = ca.MX.sym("X", nx, N + 1)
        U = ca.MX.sym("U", 2, N)
        nxt = step.map(N)(X[:, :N], *inputs(U))
        g = ca.vec(X[:, 1:] - nxt)
        P = np.vstack([ref.x[: N + 1], ref.y[: N + 1]])
        J = T0 * ca.sumsqr(X[0:2, :] - ca.DM(P))
        z = ca.veccat(X, U)
        self.x0 = list(exp.robot.initial_pose) + ([0.0, 0.0] if dynamic else [])
        Uc = ca.MX.sym("Uc", 2, N)
        roll = step.mapaccum("roll", N)(ca.DM(self.x0), *inputs(Uc))
        self.rollout = ca.Function("rollout", [Uc], [ca.horzcat(ca.DM(self.x0), roll)])

        lbX = np.full((nx, N + 1), -np.inf)
        ubX = np.full((nx, N + 1), np.inf)
        lbX[:, 0] = ubX[:, 0] = self.x0
        if dynamic:
            rob = _pioneer(exp)
            lbX[3, 1:], ubX[3, 1:] = -rob.v_limit, rob.v_limit
            lbX[4, 1:], ubX[4, 1:] = -rob.w_limit, rob.w_limit
        lbU = np.vstack([np.full(N, -self.v_max), np.full(N, -self.w_max)])
        ubU = -lbU
        if delay:  # commands that never reach the plant within the run
            lbU[:, max(N - delay, 0) :] = 0.0
            ubU[:, max(N - delay, 0) :] = 0.0
        self.lbU, self.ubU = lbU, ubU
        # CasADi vectorises column-major: vec(X) then vec(U).
        self.lbz = np.concatenate([lbX.ravel(order="F"), lbU.ravel(order="F")])
        self.ubz = np.concatenate([ubX.ravel(order="F"), ubU.ravel(order="F")])
        opts = {**IPOPT_DEFAULTS, "max_wall_time": float(time_limit), **(ipopt or {})}
        # expand: the whole graph as scalar expressions, several times faster to evaluate.
        self.solver = ca.nlpsol(
            "optimum",
            "ipopt",
            {"x": z, "f": J, "g": g},
            {"ipopt": opts, "print_time": False, "error_on_fail": False, "expand": bool(_EXPAND)},
        )
        self.tried: set[bytes] = set()

    def commands(self, v: FloatArray, w: FloatArray) -> FloatArray:
        """Commands u_0 … u_{N−1} clipped into the NLP's box (2 × N)."""
        N = self.N
        U = np.vstack([np.resize(np.asarray(v, float)[:N], N), np.resize(np.asarray(w, float)[:N], N)])
        return np.clip(U, self.lbU, self.ubU)

    def warm(self, controller: str) -> tuple[FloatArray, float]:
        """A controller's simulated run on the NLP's plant: its commands and ISE."""
        from trapctl.closedloop import simulate
        from trapctl.metrics import ise as trace_ise

        exp = _model_experiment(self.source, self.name, controller)
        tr = simulate(exp)
        return self.commands(tr.v, tr.w), trace_ise(tr)

    def solve(self, label: str, U0: FloatArray) -> tuple[Start, FloatArray | None, float]:
        """IPOPT from commands ``U0`` (2 × N, in the box): the start, the solution's commands
        (None when IPOPT raised) and its NLP objective."""
        ca = self.ca
        N = self.N
        start_ise = resimulate(self.exp, U0[0], U0[1])[0]
        # Strictly inside the box (IPOPT pushes boundary points in anyway).
        width = self.ubU - self.lbU
        Uw = np.clip(U0, self.lbU + 1e-9 * width, self.ubU - 1e-9 * width)
        Xw = np.asarray(self.rollout(ca.DM(Uw)))
        z0 = np.concatenate([Xw.ravel(order="F"), Uw.ravel(order="F")])
        t0 = time.perf_counter()
        sol = self.solver(x0=z0, lbx=self.lbz, ubx=self.ubz, lbg=0.0, ubg=0.0)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        zs = np.asarray(sol["x"]).ravel()
        Us = np.clip(zs[self.nx * (N + 1) :].reshape((2, N), order="F"), self.lbU, self.ubU)
        ise = resimulate(self.exp, Us[0], Us[1])[0]
        if not math.isfinite(ise):
            Us, ise = None, math.inf
        start = Start(
            label=label,
            start_ise=start_ise,
            ise=ise,
            status=str(st.get("return_status", "unknown")),
            converged=bool(st.get("success", False)),
            iterations=int(st.get("iter_count", 0)),
            solve_time=dt,
        )
        return start, Us, float(sol["f"])

    def digest(self, U: FloatArray) -> bytes:
        return hashlib.sha256(np.ascontiguousarray(U).tobytes()).digest()


Candidate = tuple[float, str, FloatArray, Start | None, float]  # ISE, source, commands, solve, NLP objective


def _best(
    problem: _Problem,
    starts: list[Start],
    candidates: list[Candidate],
    lower: float | None,
    previous: Optimum | None = None,
) -> Optimum:
    """The Optimum of the least-ISE candidate (ties: the first)."""
    if previous is not None:
        candidates = [
            (previous.ise, previous.source, np.vstack([previous.v, previous.w]), None, previous.ise_nlp),
            *candidates,
        ]
        starts = [*previous.starts, *starts]
    ise, source, U, solve, f = min(candidates, key=lambda c: c[0])
    ise, xs, ys, ths, clip = resimulate(problem.exp, U[0], U[1])
    ref_start = solve
    if ref_start is None and previous is not None and source == previous.source:
        status, converged, iterations = previous.status, previous.converged, previous.iterations
    else:
        if ref_start is None:  # a start itself is the best: report the best solve's status
            found = [s for s in starts if math.isfinite(s.ise)]
            ref_start = min(found, key=lambda s: s.ise) if found else None
        status = ref_start.status if ref_start else "not solved"
        converged = bool(ref_start and ref_start.converged)
        iterations = ref_start.iterations if ref_start else 0
    return Optimum(
        ise=ise,
        ise_nlp=f,
        model=problem.name,
        same_plant=problem.name != "pioneer3at-kinematic",
        lower_bound=lower,
        status=status,
        converged=converged,
        source=source,
        starts=tuple(starts),
        iterations=iterations,
        solve_time=sum(s.solve_time for s in starts),
        v=U[0].copy(),
        w=U[1].copy(),
        x=xs,
        y=ys,
        theta=ths,
        max_clip=clip,
    )


StartProgress = Callable[[str, int, int], None]


def _run_starts(
    problem: _Problem,
    named: list[tuple[str, FloatArray]],
    progress: StartProgress | None,
    done: int = 0,
    total: int | None = None,
) -> tuple[list[Start], list[Candidate]]:
    """Solve from every start not tried before on this problem; every start is a candidate too."""
    starts: list[Start] = []
    candidates: list[Candidate] = []
    total = len(named) if total is None else total
    for i, (label, U0) in enumerate(named):
        key = problem.digest(U0)
        if key in problem.tried:
            continue
        problem.tried.add(key)
        if progress is not None:
            progress(f"start {label}", done + i, total)
        start, Us, f = problem.solve(label, U0)
        starts.append(start)
        candidates.append((start.start_ise, f"start {label}", U0, None, math.nan))
        if Us is not None:
            candidates.append((start.ise, f"nlp from {label}", Us, start, f))
    if progress is not None:
        progress("", done + len(named), total)
    return starts, candidates


def whole_run_optimum(
    experiment: Experiment,
    *,
    model: ModelChoice = "auto",
    warm_controllers: Sequence[str] = DEFAULT_WARM,
    runs: Mapping[str, Trace] | None = None,
    cold: bool = True,
    ipopt: dict[str, Any] | None = None,
    time_limit: float = DEFAULT_TIME_LIMIT,
    certify: bool = True,
    progress: StartProgress | None = None,
) -> Optimum:
    """The best known whole-run optimum of ``experiment``'s scenario (module docstring), by
    multi-start: IPOPT from a cold start and from the runs of ``warm_controllers`` and of
    ``runs`` on the same plant; the least ISE of every solution and every start is kept.

    Parameters
    ----------
    experiment : the spec; its controller is ignored
    model : ``auto`` (the spec's plant, pioneer3at through its velocity loop), ``kinematic``
        (the kinematic ZOH reference for pioneer3at, the plant itself for kinematic specs) or
        ``dynamic`` (pioneer3at through its velocity loop)
    warm_controllers : controllers whose simulated runs start the NLP
    runs : label → Trace of runs of the same scenario (e.g. a comparison's), also starts; their
        commands are clipped into the box
    cold : also start from every command 0
    ipopt : IPOPT options over :data:`IPOPT_DEFAULTS`
    time_limit : wall seconds for one solve (IPOPT's max_wall_time)
    certify : also compute the certified :func:`lower_bound`
    progress : ``progress(what, done, total)`` before each start
    """
    problem = _Problem(experiment, model, ipopt=ipopt, time_limit=time_limit)
    return _solve_problem(problem, warm_controllers, runs, cold, certify, progress)


def _start_list(
    problem: _Problem, warm_controllers: Sequence[str], runs: Mapping[str, Trace] | None, cold: bool
) -> list[tuple[str, FloatArray]]:
    named = [(c, problem.warm(c)[0]) for c in warm_controllers]
    named += [(f"run {label}", problem.commands(tr.v, tr.w)) for label, tr in (runs or {}).items()]
    if cold or not named:
        named.append(("cold", problem.commands(np.zeros(problem.N), np.zeros(problem.N))))
    return named


def _solve_problem(
    problem: _Problem,
    warm_controllers: Sequence[str],
    runs: Mapping[str, Trace] | None,
    cold: bool,
    certify: bool,
    progress: StartProgress | None,
) -> Optimum:
    named = _start_list(problem, warm_controllers, runs, cold)
    starts, candidates = _run_starts(problem, named, progress, total=len(named) + (1 if certify else 0))
    lower = None
    if certify and problem.name != "pioneer3at-kinematic":
        if progress is not None:
            progress("certified lower bound", len(named), len(named) + 1)
        lower = lower_bound(problem.exp, problem.name)
        if progress is not None:
            progress("", len(named) + 1, len(named) + 1)
    return _best(problem, starts, candidates, lower)


_CACHE: dict[str, Optimum] = {}
_PROBLEMS: dict[str, _Problem] = {}


def scenario_key(experiment: Experiment, model: ModelChoice = "auto") -> str:
    """What the optimum of ``experiment`` depends on, as canonical JSON: runs with equal keys
    share one optimum.

    That is the spec the NLP and its warm start are built from (:func:`_model_experiment`)
    without its name and seed, plus the model. The controller is not in it (the warm start's
    is), nor the seed, nor odometry noise: noise only disturbs the pose a controller *sees*
    (ISE is of the true pose), and the command delay is a whole number of samples, so the
    optimum is the same for every seed, and every seed's run is one of its feasible points.
    For a pioneer3at spec asked for its kinematic figure, the whole robot block reduces to the
    start pose.
    """
    name = optimum_model(experiment, model)
    data = _model_experiment(experiment, name, "c2").model_dump(mode="json")
    data.pop("name")
    data.pop("seed")
    return json.dumps({"scenario": data, "model": name}, sort_keys=True, separators=(",", ":"))


def scenario_experiment(experiment: Experiment) -> Experiment:
    """``experiment`` with what :func:`scenario_key` leaves out fixed (name ``optimum``, seed 0),
    so that the optimum solved from it is a function of the key alone."""
    return experiment.model_copy(update={"name": "optimum", "seed": 0})


def cached_optimum(
    experiment: Experiment,
    model: ModelChoice = "auto",
    *,
    runs: Mapping[str, Trace] | None = None,
    progress: StartProgress | None = None,
) -> Optimum:
    """:func:`whole_run_optimum`, solved once per scenario (:func:`scenario_key`); ``runs``
    handed in later (a comparison's, a reproduction's) are solved from as further starts, each
    once, and the best known optimum is the least over all of them."""
    key = scenario_key(experiment, model)
    problem = _PROBLEMS.get(key)
    if problem is None:
        problem = _PROBLEMS[key] = _Problem(scenario_experiment(experiment), model)
    prev = _CACHE.get(key)
    if prev is None:
        _CACHE[key] = _solve_problem(problem, DEFAULT_WARM, runs, True, True, progress)
    elif runs:
        named = [(f"run {label}", problem.commands(tr.v, tr.w)) for label, tr in runs.items()]
        starts, candidates = _run_starts(problem, named, progress)
        if starts:
            _CACHE[key] = _best(problem, starts, candidates, prev.lower_bound, prev)
    return _CACHE[key]


def gaps(ise: float | None, best: float | None, lower: float | None) -> tuple[float | None, float | None]:
    """The one gap formula: (ISE / best known optimum − 1, ISE / certified lower bound − 1).
    The true gap lies between the two; each is None where its figure (or the run's ISE) is
    missing or zero."""
    if ise is None:
        return None, None
    return (ise / best - 1.0 if best else None, ise / lower - 1.0 if lower else None)


def add_gap_to_optimum(rows: list[dict[str, Any]], opt: Optimum) -> None:
    """Add to each row, in place: ``gap_to_optimum`` = ISE / best known optimum − 1 (the true
    gap is at least this), ``gap_bound`` = ISE / certified lower bound − 1 (the true gap is at
    most this; None without a bound), and the two figures themselves."""
    lb = opt.lower_bound
    for row in rows:
        row["gap_to_optimum"], row["gap_bound"] = gaps(row["ise"], opt.ise, lb)
        row["optimum_ise"] = opt.ise
        row["optimum_lower_bound"] = lb
