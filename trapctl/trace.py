"""The result of a closed-loop run: numpy arrays indexed by sample n = 0 .. N."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from trapctl.spec import Experiment

__all__ = ["Trace", "TRACE_ARRAYS"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Trace:
    """Per-sample record of a run; every array has length ``N + 1`` (samples n = 0 .. N).

    At sample n (t = n·T0) the controller reads the measured pose, computes the command
    (eq. 12) that the plant then applies over [t_n, t_n+1]. The command of the last sample
    is computed and logged but not applied.

    Attributes
    ----------
    t : simulated time n·T0, s
    x, y, theta : true robot pose at t_n, m, m, rad (theta integrated, never wrapped)
    x_meas, y_meas, theta_meas : pose the controller saw (true pose plus odometry noise)
    x_ref, y_ref, theta_ref, v_ref, w_ref : reference at t_n (theta_ref unwrapped), m, rad, m/s, rad/s
    v_cmd, w_cmd : command computed by the controller before clipping, m/s, rad/s
    v, w : command applied to the robot after clipping to the limits, m/s, rad/s
    v_robot, w_robot : the robot's achieved velocity at t_n, m/s, rad/s
    k_v, k_w : controller gains used at n (NaN-free; 0 for controllers without them)
    theta_ez : θez,n+1 computed at n (eq. 7/24), rad; the target heading for controllers without it
    feasible : the gain NLP had a feasible point (always True for fixed-gain controllers)
    clipped : the command was clipped to the limits
    iterations : solver iterations at n (0 when no solver runs)
    solve_time : wall-clock seconds spent choosing the gains (not reproducible; never logged)
    solver_failure : the solver found no feasible point although the NLP has one (certified by
        the exact solver; SLSQP only): counted apart from infeasible samples
    physics : what a physics plant adds per sample (wheel speeds, slip, contact forces, by the
        names of ``trapctl.physics.PHYSICS_FIELDS``), or None for the other plants
    """

    experiment: Experiment
    t: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    x_meas: FloatArray
    y_meas: FloatArray
    theta_meas: FloatArray
    x_ref: FloatArray
    y_ref: FloatArray
    theta_ref: FloatArray
    v_ref: FloatArray
    w_ref: FloatArray
    v_cmd: FloatArray
    w_cmd: FloatArray
    v: FloatArray
    w: FloatArray
    v_robot: FloatArray
    w_robot: FloatArray
    k_v: FloatArray
    k_w: FloatArray
    theta_ez: FloatArray
    feasible: BoolArray
    clipped: BoolArray
    iterations: IntArray
    solve_time: FloatArray
    solver_failure: BoolArray
    physics: dict[str, FloatArray] | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def e_x(self) -> FloatArray:
        """Tracking error x_ref − x (Remark 1), m."""
        return self.x_ref - self.x

    @property
    def e_y(self) -> FloatArray:
        """Tracking error y_ref − y, m."""
        return self.y_ref - self.y

    @property
    def e_theta(self) -> FloatArray:
        """Heading error θ_ref − θ wrapped to (−π, π], rad."""
        d = self.theta_ref - self.theta
        return np.pi - np.mod(np.pi - d, 2.0 * np.pi)

    @property
    def e_norm(self) -> FloatArray:
        """‖e‖ = (e_x² + e_y²)^½, m."""
        return np.hypot(self.e_x, self.e_y)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-sample arrays by name (everything but the experiment)."""
        return {name: getattr(self, name) for name in TRACE_ARRAYS}


TRACE_ARRAYS: tuple[str, ...] = tuple(f.name for f in fields(Trace) if f.name not in ("experiment", "physics"))
