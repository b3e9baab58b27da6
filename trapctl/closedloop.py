"""The closed loop: ``simulate(experiment) -> Trace`` (docs/architecture.md#data-flow).

At each sample n = 0 .. N the controller reads the measured pose, its command is clipped to
the limits (|V| <= v_max, |W| <= w_max, the same saturator for every controller), and the
plant applies the clipped command over [t_n, t_n+1]. The command of sample N is logged but
not applied. One ``numpy.random.Generator`` seeded from ``experiment.seed`` drives every
random source.

The trapezoidal law (C1 with the exact gain solver, C2) has a fast path, :func:`_simulate_trapezoidal`:
the same arithmetic in the same order as the controller object, the gain solver and the plant
(so the same bits), inlined into one loop on Python floats with no per-sample objects. It runs
for those variants whenever their factory is the built-in one; every other controller goes
through ``step``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from trapctl.controllers import VARIANTS, TrapezoidalController, make_controller
from trapctl.errors import RunError
from trapctl.gains import GainProblem, solve_exact, solve_fallback
from trapctl.physics import PHYSICS_FIELDS, MujocoPlant
from trapctl.reference import ReferenceSamples, sample_reference
from trapctl.robot import KinematicPlant, Plant, make_plant
from trapctl.spec import Experiment, MujocoRobot
from trapctl.trace import Trace

__all__ = ["simulate", "plant_of", "Trace", "clip", "fast_path"]

Progress = Callable[[int, int], None]


def clip(value: float, limit: float) -> float:
    """Saturate to [−limit, limit] (exact: returns ±limit itself when outside).

    A NaN would pass every comparison, so it is refused here rather than sent to the plant."""
    if value != value:
        raise RunError("the controller returned a NaN command")
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


def plant_of(experiment: Experiment, rng: np.random.Generator) -> Plant | MujocoPlant:
    """The plant of a spec's robot: the physics plant for ``robot.model: mujoco``, else
    :func:`trapctl.robot.make_plant`'s."""
    if isinstance(experiment.robot, MujocoRobot):
        return MujocoPlant(experiment.robot, experiment.sample_time, rng)
    return make_plant(experiment.robot, experiment.sample_time, rng)


def simulate(experiment: Experiment, *, progress: Progress | None = None, every: int = 100) -> Trace:
    """Run the closed loop and return its :class:`Trace`.

    Parameters
    ----------
    experiment : the validated spec.
    progress : optional ``progress(done, total)`` called every ``every`` samples and at the end.
    """
    N = experiment.n_samples
    T0 = experiment.sample_time
    ref = sample_reference(experiment.trajectory, T0, N + 1)
    rng = np.random.default_rng(experiment.seed)
    plant = plant_of(experiment, rng)
    physical = plant if isinstance(plant, MujocoPlant) else None
    physics: list[tuple[float, ...]] | None = None if physical is None else []
    if physical is None and fast_path(experiment):
        return _simulate_trapezoidal(experiment, ref, plant, progress, every)
    ctrl, sent = make_controller(experiment, ref)
    v_max, w_max = experiment.limits.v_max, experiment.limits.w_max

    cols: dict[str, list] = {
        k: []
        for k in (
            "x",
            "y",
            "theta",
            "x_meas",
            "y_meas",
            "theta_meas",
            "v_cmd",
            "w_cmd",
            "v",
            "w",
            "v_robot",
            "w_robot",
            "k_v",
            "k_w",
            "theta_ez",
            "feasible",
            "clipped",
            "iterations",
            "solve_time",
            "solver_failure",
        )
    }
    ap = {k: lst.append for k, lst in cols.items()}
    for n in range(N + 1):
        x, y, th = plant.pose()
        xm, ym, thm = plant.measured_pose()
        vr, wr = plant.velocity()
        cmd = ctrl.step(n, xm, ym, thm)
        try:
            v = clip(cmd.v, v_max)
            w = clip(cmd.w, w_max)
        except RunError as exc:
            raise RunError(
                f"{experiment.name}: sample {n} (t = {n * T0:g} s): {exc} "
                f"(controller {experiment.controller.variant}); please report it"
            ) from None
        ap["x"](x)
        ap["y"](y)
        ap["theta"](th)
        ap["x_meas"](xm)
        ap["y_meas"](ym)
        ap["theta_meas"](thm)
        ap["v_cmd"](cmd.v)
        ap["w_cmd"](cmd.w)
        ap["v"](v)
        ap["w"](w)
        ap["v_robot"](vr)
        ap["w_robot"](wr)
        ap["k_v"](cmd.k_v)
        ap["k_w"](cmd.k_w)
        ap["theta_ez"](cmd.theta_ez)
        ap["feasible"](cmd.feasible)
        ap["clipped"](v != cmd.v or w != cmd.w)
        ap["iterations"](cmd.iterations)
        ap["solve_time"](cmd.solve_time)
        ap["solver_failure"](cmd.solver_failure)
        if physical is not None and physics is not None:
            physics.append(physical.physics_state())
        if n < N:
            sent.v[n] = v
            sent.w[n] = w
            plant.step(v, w)
        if progress is not None and (n % every == 0 or n == N):
            progress(n + 1, N + 1)

    arr: dict[str, np.ndarray] = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
    arr["feasible"] = np.asarray(cols["feasible"], dtype=bool)
    arr["clipped"] = np.asarray(cols["clipped"], dtype=bool)
    arr["iterations"] = np.asarray(cols["iterations"], dtype=np.int64)
    arr["solver_failure"] = np.asarray(cols["solver_failure"], dtype=bool)
    return Trace(
        experiment=experiment,
        t=ref.t[: N + 1].copy(),
        x_ref=ref.x[: N + 1].copy(),
        y_ref=ref.y[: N + 1].copy(),
        theta_ref=ref.theta[: N + 1].copy(),
        v_ref=ref.v[: N + 1].copy(),
        w_ref=ref.w[: N + 1].copy(),
        physics=None
        if physics is None
        else {name: np.asarray(col, dtype=np.float64) for (name, _d), col in zip(PHYSICS_FIELDS, zip(*physics))},
        **arr,
    )


def fast_path(experiment: Experiment) -> bool:
    """Whether :func:`simulate` runs ``experiment`` through the trapezoidal fast path (C1 with
    the exact solver, or C2, built by the built-in factory)."""
    spec = experiment.controller
    variant = getattr(spec, "variant", None)
    if variant not in ("c1", "c2") or VARIANTS.get(variant) is not TrapezoidalController:
        return False
    return variant == "c2" or getattr(spec, "solver", None) == "exact"


def _nan_error(experiment: Experiment, n: int) -> RunError:
    return RunError(
        f"{experiment.name}: sample {n} (t = {n * experiment.sample_time:g} s): the controller returned a NaN "
        f"command (controller {experiment.controller.variant}); please report it"
    )


def _simulate_trapezoidal(
    experiment: Experiment, ref: ReferenceSamples, plant: Plant, progress: Progress | None, every: int
) -> Trace:
    """:func:`simulate` for C1 (exact solver) and C2: TrapezoidalController.step, gain_problem,
    solve_exact's first test (the box's lower corner, where most samples end), clip and the
    kinematic ZOH step written out in one loop, each expression as those functions write it.
    A sample whose lower corner misses the limits goes to :func:`~trapctl.gains.solve_exact`
    itself. The controller reads no sent command, so none is recorded."""
    spec: Any = experiment.controller
    N = experiment.n_samples
    T0 = experiment.sample_time
    v_max, w_max = experiment.limits.v_max, experiment.limits.w_max
    c1 = spec.variant == "c1"
    if c1:
        k_lo, k_hi = spec.k_bounds
        fallback = spec.fallback
        k_v0 = k_w0 = k_lo
    else:
        k_v0, k_w0 = spec.k_v, spec.k_w
        k_lo, k_hi = min(k_v0, k_w0), max(k_v0, k_w0)
        fallback = "least_violation"
    rx, ry = ref.x.tolist(), ref.y.tolist()
    rv, rth = ref.v.tolist(), ref.theta.tolist()
    inline = type(plant) is KinematicPlant and plant.hold == "zoh"
    x, y, th = plant.pose()
    vr = wr = 0.0
    cos, sin, atan2, hypot, clock = math.cos, math.sin, math.atan2, math.hypot, time.perf_counter
    pi, two_pi = math.pi, 2.0 * math.pi
    two = 2.0 / T0
    m = N + 1
    X, Y, TH = [0.0] * m, [0.0] * m, [0.0] * m
    XM, YM, THM = ([0.0] * m, [0.0] * m, [0.0] * m) if not inline else (X, Y, TH)
    VC, WC, V, W, VR, WR = [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m
    KV, KW, TEZ, ST = [k_v0] * m, [k_w0] * m, [0.0] * m, [0.0] * m
    FE, CL, IT, SF = [True] * m, [False] * m, [1 if c1 else 0] * m, [False] * m
    prev: float | None = None
    for n in range(m):
        if inline:
            xm, ym, thm = x, y, th
        else:
            x, y, th = plant.pose()
            xm, ym, thm = plant.measured_pose()
            vr, wr = plant.velocity()
            XM[n], YM[n], THM[n] = xm, ym, thm
        X[n], Y[n], TH[n], VR[n], WR[n] = x, y, th, vr, wr
        # gain_problem: b(k_v) = c + k_v d
        thr, vref = rth[n], rv[n]
        c_x = two * (rx[n + 1] - xm) - vref * cos(thr)
        c_y = two * (ry[n + 1] - ym) - vref * sin(thr)
        d_x = -two * (rx[n] - xm)
        d_y = -two * (ry[n] - ym)
        t0 = clock()
        # evaluate(p, k_v0, k_w0): theta_ez_of, hypot, _w_of
        bx = c_x + k_v0 * d_x
        by = c_y + k_v0 * d_y
        r = thm if prev is None else prev
        tez = r + ((atan2(by, bx) - r + pi) % two_pi - pi)
        v = hypot(bx, by)
        pr = tez if prev is None else prev
        w = (2.0 / T0) * (tez - k_w0 * (pr - thm) - thm) - (tez - pr) / T0
        if c1:
            if not (v <= v_max and abs(w) <= w_max):
                p = GainProblem(c_x, c_y, d_x, d_y, thm, prev, T0, v_max, w_max, k_lo, k_hi)
                sol = solve_exact(p)
                if not sol.feasible and fallback != "least_violation":
                    sol = solve_fallback(p, fallback)
                v, w, tez = sol.v, sol.w, sol.theta_ez
                KV[n], KW[n], IT[n] = sol.k_v, sol.k_w, sol.iterations
                FE[n], SF[n] = sol.feasible or sol.solver_failure, sol.solver_failure
            ST[n] = clock() - t0
        prev = tez
        # clip
        if v != v or w != w:
            raise _nan_error(experiment, n)
        va = v_max if v > v_max else (-v_max if v < -v_max else v)
        wa = w_max if w > w_max else (-w_max if w < -w_max else w)
        VC[n], WC[n], V[n], W[n], TEZ[n] = v, w, va, wa, tez
        if va != v or wa != w:
            CL[n] = True
        if n < N:
            if inline:  # the plant's step (robot._arc), written out
                half = 0.5 * wa * T0
                if abs(half) < 1e-4:
                    u2 = half * half
                    chord = va * T0 * (1.0 - u2 / 6.0 + u2 * u2 / 120.0)
                else:
                    chord = va * T0 * (sin(half) / half)
                mid = th + half
                x, y, th = x + chord * cos(mid), y + chord * sin(mid), th + wa * T0
                vr, wr = va, wa
            else:
                plant.step(va, wa)
        if progress is not None and (n % every == 0 or n == N):
            progress(n + 1, m)
    f64 = np.float64
    return Trace(
        experiment=experiment,
        t=ref.t[:m].copy(),
        x_ref=ref.x[:m].copy(),
        y_ref=ref.y[:m].copy(),
        theta_ref=ref.theta[:m].copy(),
        v_ref=ref.v[:m].copy(),
        w_ref=ref.w[:m].copy(),
        x=np.array(X, dtype=f64),
        y=np.array(Y, dtype=f64),
        theta=np.array(TH, dtype=f64),
        x_meas=np.array(XM, dtype=f64),
        y_meas=np.array(YM, dtype=f64),
        theta_meas=np.array(THM, dtype=f64),
        v_cmd=np.array(VC, dtype=f64),
        w_cmd=np.array(WC, dtype=f64),
        v=np.array(V, dtype=f64),
        w=np.array(W, dtype=f64),
        v_robot=np.array(VR, dtype=f64),
        w_robot=np.array(WR, dtype=f64),
        k_v=np.array(KV, dtype=f64),
        k_w=np.array(KW, dtype=f64),
        theta_ez=np.array(TEZ, dtype=f64),
        feasible=np.array(FE, dtype=bool),
        clipped=np.array(CL, dtype=bool),
        iterations=np.array(IT, dtype=np.int64),
        solve_time=np.array(ST, dtype=f64),
        solver_failure=np.array(SF, dtype=bool),
    )
