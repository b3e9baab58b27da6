"""The closed loop: ``simulate(experiment) -> Trace`` (docs/architecture.md#data-flow).

At each sample n = 0 .. N the controller reads the measured pose, its command is clipped to
the limits (|V| <= v_max, |W| <= w_max, the same saturator for every controller), and the
plant applies the clipped command over [t_n, t_n+1]. The command of sample N is logged but
not applied. One ``numpy.random.Generator`` seeded from ``experiment.seed`` drives every
random source.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from trapctl.controllers import make_controller
from trapctl.errors import RunError
from trapctl.physics import PHYSICS_FIELDS, MujocoPlant
from trapctl.reference import sample_reference
from trapctl.robot import Plant, make_plant
from trapctl.spec import Experiment, MujocoRobot
from trapctl.trace import Trace

__all__ = ["simulate", "plant_of", "Trace", "clip"]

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
