"""The whole-run optimum (DESIGN §9): how far any controller is from what the limits allow.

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
  with the same limits and start. It is a *reference figure*, not a bound: the real velocity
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

import json
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from trapctl.errors import SpecError

if TYPE_CHECKING:
    from trapctl.spec import Experiment

__all__ = [
    "Optimum",
    "whole_run_optimum",
    "cached_optimum",
    "scenario_key",
    "scenario_experiment",
    "resimulate",
    "optimum_model",
    "require_casadi",
    "zoh_step",
    "add_gap_to_optimum",
    "figure_optimum_path",
    "plot_optimum_path",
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

#: sinc series switch: below this |u| the series 1 − u²/6 + u⁴/120 − u⁶/5040 is exact to 1e-22.
_SINC_SERIES = 1e-3


def require_casadi() -> Any:
    """Import CasADi or raise a one-line error naming the install command."""
    try:
        import casadi
    except ImportError:
        raise SpecError(
            "the whole-run optimum and the MPC controllers need CasADi: pip install 'trapctl[mpc]'"
        ) from None
    return casadi


def _ca_sinc(ca: Any, u: Any) -> Any:
    """sin(u)/u with its series near 0, smooth for CasADi's AD (if_else keeps 0/0 out)."""
    u2 = u * u
    series = 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0))
    safe = ca.if_else(ca.fabs(u) < _SINC_SERIES, 1.0, u)  # never divide by a vanishing u
    return ca.if_else(ca.fabs(u) < _SINC_SERIES, series, ca.sin(safe) / safe)


def zoh_step(ca: Any, s: Any, u: Any, T0: float) -> Any:
    """Exact unicycle step with the command held over the sample (ZOH), CasADi symbols."""
    half = 0.5 * u[1] * T0
    chord = u[0] * T0 * _ca_sinc(ca, half)
    mid = s[2] + half
    return ca.vertcat(s[0] + chord * ca.cos(mid), s[1] + chord * ca.sin(mid), s[2] + u[1] * T0)


def foh_step(ca: Any, s: Any, u0: Any, u1: Any, T0: float, panels: int) -> Any:
    """Unicycle step with V, W ramping from u0 to u1 (FOH): the plant's Gauss–Legendre rule."""
    from trapctl.robot import GAUSS_NODES

    xi, wi = np.polynomial.legendre.leggauss(GAUSS_NODES)
    nodes = (xi + 1.0) / 2.0
    weights = wi / 2.0
    dv = u1[0] - u0[0]
    dw = u1[1] - u0[1]
    sx = 0
    sy = 0
    for p in range(panels):
        for node, weight in zip(nodes, weights):
            sf = (p + float(node)) / panels
            th = s[2] + T0 * sf * (u0[1] + 0.5 * dw * sf)
            vw = (u0[0] + dv * sf) * float(weight)
            sx = sx + vw * ca.cos(th)
            sy = sy + vw * ca.sin(th)
    scale = T0 / panels
    return ca.vertcat(s[0] + sx * scale, s[1] + sy * scale, s[2] + T0 * (u0[1] + 0.5 * dw))


def pioneer_step(ca: Any, s: Any, u: Any, T0: float, theta: tuple[float, ...], substeps: int) -> Any:
    """One sample of the Martins et al. velocity loop by the plant's RK4 (no velocity clip)."""
    th1, th2, th3, th4, th5, th6 = theta
    a_ww, a_u, b_u = th3 / th1, th4 / th1, 1.0 / th1
    a_uw, a_w, b_w = th5 / th2, th6 / th2, 1.0 / th2
    cu = b_u * u[0]
    cw = b_w * u[1]
    h = T0 / substeps

    def f(z: Any) -> Any:
        return ca.vertcat(
            z[3] * ca.cos(z[2]), z[3] * ca.sin(z[2]), z[4],
            a_ww * z[4] * z[4] - a_u * z[3] + cu,
            -a_uw * z[3] * z[4] - a_w * z[4] + cw,
        )

    z = s
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + 0.5 * h * k1)
        k3 = f(z + 0.5 * h * k2)
        k4 = f(z + h * k3)
        z = z + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    return z


@dataclass(frozen=True, eq=False)
class Optimum:
    """The whole-run optimum of one scenario.

    Attributes
    ----------
    ise : ISE of the optimal commands re-simulated through our plant (eq. 28), m²·s
    ise_nlp : the NLP's own objective at its solution, m²·s
    model : ``kinematic-zoh``, ``kinematic-foh``, ``pioneer3at-dynamic`` or ``pioneer3at-kinematic``
    is_bound : True when the model is the spec's plant (a true lower bound up to the solver's
        tolerance); False for the kinematic reference figure of a pioneer3at spec
    status : IPOPT's return status; ``converged`` is its success flag
    source : ``nlp`` or ``warm start`` (IPOPT ended above the warm run, whose commands are kept)
    warm_controller, warm_ise : the simulated run the NLP started from and its ISE, m²·s
    iterations : IPOPT iterations; solve_time : wall seconds (not reproducible)
    v, w : the command sequence u_0 … u_{N−1}, m/s and rad/s
    x, y, theta : the re-simulated poses at n = 0 … N
    max_clip : how far the plant's own velocity clip acted in the re-simulation (pioneer3at), m/s
    """

    ise: float
    ise_nlp: float
    model: str
    is_bound: bool
    status: str
    converged: bool
    source: str
    warm_controller: str
    warm_ise: float
    iterations: int
    solve_time: float
    v: FloatArray = field(repr=False)
    w: FloatArray = field(repr=False)
    x: FloatArray = field(repr=False)
    y: FloatArray = field(repr=False)
    theta: FloatArray = field(repr=False)
    max_clip: float = 0.0

    @property
    def label(self) -> str:
        """One phrase: the kind of figure and whether it converged."""
        kind = "bound" if self.is_bound else "kinematic reference figure (not a bound for this plant)"
        if self.converged:
            return kind
        return f"{kind}, NOT CONVERGED ({self.status}; best of NLP and warm start)"

    def summary(self) -> dict[str, Any]:
        """The reproducible figures as plain JSON numbers (no wall-clock time)."""
        return {
            "ise": self.ise,
            "ise_nlp": self.ise_nlp,
            "model": self.model,
            "is_bound": self.is_bound,
            "status": self.status,
            "converged": self.converged,
            "source": self.source,
            "warm_controller": self.warm_controller,
            "warm_ise": self.warm_ise,
            "iterations": self.iterations,
            "max_abs_v": float(np.max(np.abs(self.v))) if self.v.size else 0.0,
            "max_abs_w": float(np.max(np.abs(self.w))) if self.w.size else 0.0,
        }


def optimum_model(experiment: Experiment, model: ModelChoice = "auto") -> str:
    """The NLP model for a spec: its own plant, or the kinematic reference for pioneer3at.

    ``auto`` is the spec's own plant: ``kinematic-zoh``/``-foh``, or ``pioneer3at-dynamic``
    (it converges in 18–24 IPOPT iterations on the paper's scenarios); ``kinematic`` asks for
    the kinematic ZOH reference figure of a pioneer3at spec.
    """
    robot = experiment.robot
    if robot.model == "kinematic":
        if model == "dynamic":
            raise SpecError("--dynamic: the spec's plant is kinematic; the dynamic optimum needs robot.model: pioneer3at")
        return f"kinematic-{robot.hold}"
    return "pioneer3at-kinematic" if model == "kinematic" else "pioneer3at-dynamic"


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


def resimulate(experiment: Experiment, v: FloatArray, w: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray, float]:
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


def whole_run_optimum(
    experiment: Experiment,
    *,
    model: ModelChoice = "auto",
    warm_controller: str = "c2",
    ipopt: dict[str, Any] | None = None,
) -> Optimum:
    """Solve the whole-run NLP for ``experiment``'s scenario (see the module docstring).

    Parameters
    ----------
    experiment : the spec; its controller is ignored
    model : ``auto`` (the spec's plant, pioneer3at through its velocity loop), ``kinematic``
        (the kinematic ZOH reference for pioneer3at, the plant itself for kinematic specs) or
        ``dynamic`` (pioneer3at through its velocity loop)
    warm_controller : the controller whose simulated run starts the NLP (its applied commands
        are in the box); the result is never worse than that run
    ipopt : IPOPT options over :data:`IPOPT_DEFAULTS`
    """
    ca = require_casadi()
    from trapctl.metrics import ise as trace_ise
    from trapctl.reference import sample_reference
    from trapctl.closedloop import simulate

    name = optimum_model(experiment, model)
    exp = _model_experiment(experiment, name, warm_controller)
    N = exp.n_samples
    T0 = exp.sample_time
    v_max, w_max = exp.limits.v_max, exp.limits.w_max
    ref = sample_reference(exp.trajectory, T0, N + 1)
    warm = simulate(exp)
    warm_ise = trace_ise(warm)
    v_warm = np.clip(warm.v[:N], -v_max, v_max)
    w_warm = np.clip(warm.w[:N], -w_max, w_max)

    dynamic = name == "pioneer3at-dynamic"
    nx = 5 if dynamic else 3
    s = ca.SX.sym("s", nx)
    u = ca.SX.sym("u", 2)
    delay = 0
    if dynamic:
        rob = exp.robot
        step = ca.Function("F", [s, u], [pioneer_step(ca, s, u, T0, tuple(float(c) for c in rob.theta), rob.substeps)])
        delay = rob.delay_samples
    elif exp.robot.hold == "foh":
        u_prev = ca.SX.sym("u_prev", 2)
        panels = max(1, math.ceil(T0 * w_max / 4.0))
        step = ca.Function("F", [s, u_prev, u], [foh_step(ca, s, u_prev, u, T0, panels)])
    else:
        step = ca.Function("F", [s, u], [zoh_step(ca, s, u, T0)])

    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", 2, N)
    if dynamic and delay:
        applied = ca.horzcat(ca.DM.zeros(2, min(delay, N)), U[:, : max(N - delay, 0)])
    else:
        applied = U
    if step.n_in() == 3:
        prev = ca.horzcat(ca.DM.zeros(2, 1), U[:, : N - 1])
        nxt = step.map(N)(X[:, :N], prev, U)
    else:
        nxt = step.map(N)(X[:, :N], applied)
    g = ca.vec(X[:, 1:] - nxt)
    P = np.vstack([ref.x[: N + 1], ref.y[: N + 1]])
    J = T0 * ca.sumsqr(X[0:2, :] - ca.DM(P))
    z = ca.veccat(X, U)

    x0 = list(exp.robot.initial_pose) + ([0.0, 0.0] if dynamic else [])
    lbX = np.full((nx, N + 1), -np.inf)
    ubX = np.full((nx, N + 1), np.inf)
    lbX[:, 0] = ubX[:, 0] = x0
    if dynamic:
        lbX[3, 1:], ubX[3, 1:] = -exp.robot.v_limit, exp.robot.v_limit
        lbX[4, 1:], ubX[4, 1:] = -exp.robot.w_limit, exp.robot.w_limit
    lbU = np.vstack([np.full(N, -v_max), np.full(N, -w_max)])
    ubU = -lbU
    if delay:  # commands that never reach the plant within the run
        lbU[:, max(N - delay, 0):] = 0.0
        ubU[:, max(N - delay, 0):] = 0.0
    # CasADi vectorises column-major: vec(X) then vec(U).
    lbz = np.concatenate([lbX.ravel(order="F"), lbU.ravel(order="F")])
    ubz = np.concatenate([ubX.ravel(order="F"), ubU.ravel(order="F")])

    Xw = np.vstack([warm.x, warm.y, warm.theta] + ([warm.v_robot, warm.w_robot] if dynamic else []))
    Uw = np.vstack([v_warm, w_warm])
    if delay:
        Uw[:, max(N - delay, 0):] = 0.0
    # A warm start strictly inside the box (IPOPT would push boundary points in anyway).
    Uw = np.clip(Uw, lbU + 1e-9 * (ubU - lbU), ubU - 1e-9 * (ubU - lbU))
    z0 = np.concatenate([Xw.ravel(order="F"), Uw.ravel(order="F")])

    opts = {**IPOPT_DEFAULTS, **(ipopt or {})}
    solver = ca.nlpsol("optimum", "ipopt", {"x": z, "f": J, "g": g},
                       {"ipopt": opts, "print_time": False, "error_on_fail": False})
    t0 = time.perf_counter()
    sol = solver(x0=z0, lbx=lbz, ubx=ubz, lbg=0.0, ubg=0.0)
    dt = time.perf_counter() - t0
    st = solver.stats()
    zs = np.asarray(sol["x"]).ravel()
    Us = zs[nx * (N + 1):].reshape((2, N), order="F")
    v_opt = np.clip(Us[0], -v_max, v_max)  # a no-op with bound_relax_factor 0; kept as a guard
    w_opt = np.clip(Us[1], -w_max, w_max)
    ise_nlp = float(sol["f"])
    ise, xs, ys, ths, clip = resimulate(exp, v_opt, w_opt)
    source = "nlp"
    if not ise <= warm_ise:
        source = "warm start"
        v_opt, w_opt = v_warm, w_warm
        ise, xs, ys, ths, clip = resimulate(exp, v_opt, w_opt)
    return Optimum(
        ise=ise,
        ise_nlp=ise_nlp,
        model=name,
        is_bound=name != "pioneer3at-kinematic",
        status=str(st.get("return_status", "unknown")),
        converged=bool(st.get("success", False)),
        source=source,
        warm_controller=warm_controller,
        warm_ise=warm_ise,
        iterations=int(st.get("iter_count", 0)),
        solve_time=dt,
        v=v_opt,
        w=w_opt,
        x=xs,
        y=ys,
        theta=ths,
        max_clip=clip,
    )


_CACHE: dict[str, Optimum] = {}


def scenario_key(experiment: Experiment, model: ModelChoice = "auto") -> str:
    """What the optimum of ``experiment`` depends on, as canonical JSON: runs with equal keys
    share one optimum.

    That is the spec the NLP and its warm start are built from (:func:`_model_experiment`)
    without its name and seed, plus the model. The controller is not in it (the warm start's
    is), nor the seed, nor odometry noise: noise only disturbs the pose a controller *sees*
    (ISE is of the true pose), and the command delay is a whole number of samples, so the
    optimum is the same for every seed, and it bounds every seed's ISE, noisy runs included.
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


def cached_optimum(experiment: Experiment, model: ModelChoice = "auto") -> Optimum:
    """:func:`whole_run_optimum`, computed once per scenario (:func:`scenario_key`)."""
    key = scenario_key(experiment, model)
    if key not in _CACHE:
        _CACHE[key] = whole_run_optimum(scenario_experiment(experiment), model=model)
    return _CACHE[key]


def add_gap_to_optimum(rows: list[dict[str, Any]], opt: Optimum) -> None:
    """Add ``gap_to_optimum`` = ISE / optimum − 1 (and the optimum itself) to each row, in place."""
    for row in rows:
        row["gap_to_optimum"] = row["ise"] / opt.ise - 1.0 if opt.ise > 0 else None
        row["optimum_ise"] = opt.ise


def figure_optimum_path(traces: dict[str, Any], opt: Optimum | dict[str, Optimum]) -> Any:
    """The paths figure of a comparison with the optimum's path drawn over it.

    The optimum's path is the re-simulated one (its poses through our plant), a thick grey
    line with ``gid="optimum"``. A mapping label → Optimum draws one optimum per scenario
    (``gid="optimum/<label>"``), for a figure of several scenarios (the paper's Fig. 2)."""
    from trapctl.plots import figure_paths

    opts = {"": opt} if isinstance(opt, Optimum) else dict(opt)
    fig = figure_paths(traces)
    ax = fig.axes[0]
    for name, o in opts.items():
        ax.plot(o.x, o.y, color="0.35", lw=4.0, alpha=0.35, zorder=1,
                gid=f"optimum/{name}" if name else "optimum",
                label=f"whole-run optimum{' ' + name if name else ''} "
                      f"(ISE {o.ise:.4g}{'' if o.converged else ', not converged'})")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    return fig


def plot_optimum_path(traces: dict[str, Any], opt: Optimum | dict[str, Optimum], path: Any, *,
                      dpi: float | None = None) -> Any:
    """Save :func:`figure_optimum_path` at ``path`` (format from its suffix); returns the path."""
    from trapctl.plots import _save

    return _save(figure_optimum_path(traces, opt), path, dpi=dpi)
