"""The physics plant (docs/robot.md#mujoco): a Pioneer 3-AT on the MuJoCo engine.

The robot is built here as an MJCF model from :data:`trapctl.spec.P3AT_BODY` (no file is
read): a free rigid base, four wheels on hinges driven by PI speed servos with a torque limit,
soft tyre contacts on a rigid ground plane. Each sample the command (V, W), after the delay and
the robot's own limits, becomes the wheel speeds the firmware sets (v_l,r = V ∓ W·B/2 over the
wheel radius) and the engine advances a whole number of its steps. MuJoCo is an optional extra
(``pip install 'trapctl[physics]'``), imported only when a plant is built.

Single-threaded MuJoCo is deterministic: the same spec gives the same numbers, bit for bit.
"""

from __future__ import annotations

import math
import os
from collections import deque
from typing import Any

import numpy as np

from trapctl.errors import SpecError
from trapctl.robot import Odometry
from trapctl.spec import P3AT_BODY, WHEEL_ARMATURE, MujocoRobot, physics_steps
from trapctl.topics import PHYSICS_FIELDS, WHEELS

__all__ = ["MujocoPlant", "p3at_mjcf", "PHYSICS_FIELDS", "WHEELS", "TYRE_SOLREF", "TYRE_SOLIMP", "INSTALL"]

INSTALL = "pip install 'trapctl[physics]'"

#: The tyres' contact softness (MuJoCo's solref: time constant s, damping ratio): a time constant
#: of 0.05 s and critical damping, so that the four contacts of the rigid base share its weight
#: smoothly (stiffer contacts, 0.02 s, let the base chatter when it skids in a turn).
TYRE_SOLREF = (0.05, 1.0)
#: MuJoCo's solimp (d0, d_width, width m, midpoint, power): the contact's impedance grows from 0 to
#: 0.95 over 1 cm of tyre deflection, a soft tyre rather than a rigid one.
TYRE_SOLIMP = (0.0, 0.95, 0.01, 0.5, 2.0)


def _mujoco() -> Any:
    # trapctl never renders: without an OpenGL context the engine imports ~0.2 s faster. A
    # MUJOCO_GL the user set is kept.
    os.environ.setdefault("MUJOCO_GL", "disable")
    try:
        import mujoco
    except ImportError:
        raise SpecError(f"robot.model: mujoco needs the MuJoCo engine: {INSTALL}") from None
    return mujoco


def _f(value: float) -> str:
    return repr(float(value))


def p3at_mjcf(robot: MujocoRobot) -> str:
    """The MJCF text of the robot and its ground (geometry and masses: :data:`trapctl.spec.P3AT_BODY`)."""
    b = P3AT_BODY
    r, half_w = b.wheel_radius, b.wheel_width / 2
    mu = _f(robot.ground.mu)
    solref = " ".join(_f(v) for v in TYRE_SOLREF)
    solimp = " ".join(_f(v) for v in TYRE_SOLIMP)
    j_axle, j_diam = b.wheel_inertia
    L, W, H = b.size
    com_z = b.base_com_height - r  # the base's frame is at the axles' height
    wheels = []
    actuators = []
    for name in WHEELS:
        x = b.axles[0] if name.startswith("front") else b.axles[1]
        y = b.wheel_y if name.endswith("left") else -b.wheel_y
        wheels.append(
            f'<body name="{name}" pos="{_f(x)} {_f(y)} 0">'
            f'<joint name="{name}" type="hinge" axis="0 1 0" armature="{_f(WHEEL_ARMATURE)}"/>'
            f'<inertial pos="0 0 0" mass="{_f(b.wheel_mass)}" diaginertia="{_f(j_diam)} {_f(j_axle)} {_f(j_diam)}"/>'
            f'<geom name="{name}" type="cylinder" size="{_f(r)} {_f(half_w)}" euler="90 0 0" '
            f'friction="{mu} 0 0" condim="3" solref="{solref}" solimp="{solimp}" rgba="0.12 0.12 0.12 1"/>'
            "</body>"
        )
        # A PI speed servo: the actuator's state integrates the speed set point, and the motor
        # pulls the wheel to that angle (kp) with damping (kv), so a load leaves no speed error.
        actuators.append(
            f'<intvelocity name="{name}" joint="{name}" kp="{_f(robot.servo_kp)}" kv="{_f(robot.servo_kv)}" '
            f'actrange="-1e9 1e9" forcelimited="true" '
            f'forcerange="{_f(-robot.wheel_torque)} {_f(robot.wheel_torque)}"/>'
        )
    return (
        '<mujoco model="pioneer3at"><compiler angle="degree"/>'
        f'<option timestep="{_f(robot.timestep)}" solver="{robot.solver}" integrator="{robot.integrator}" '
        'cone="elliptic"/>'
        '<worldbody><geom name="ground" type="plane" size="0 0 1" '
        f'friction="{mu} 0 0" condim="3"/>'
        f'<body name="base" pos="0 0 {_f(r)}"><freejoint name="base"/>'
        f'<inertial pos="0 0 {_f(com_z)}" mass="{_f(b.base_mass)}" '
        f'diaginertia="{" ".join(_f(v) for v in b.base_inertia)}"/>'
        # The body's box is drawn but never touches anything: only the tyres do.
        f'<geom name="body" type="box" size="{_f(L / 2)} {_f(W / 2 - b.wheel_width)} {_f(H / 2 - r / 2)}" '
        f'pos="0 0 {_f(com_z)}" contype="0" conaffinity="0" mass="0" rgba="0.85 0 0 1"/>'
        f"{''.join(wheels)}</body></worldbody>"
        f"<actuator>{''.join(actuators)}</actuator></mujoco>"
    )


class MujocoPlant:
    """A Pioneer 3-AT on the MuJoCo engine, advanced one sample T0 at a time (see the module).

    Parameters
    ----------
    spec : the robot spec (ground, servos, limits, the engine's step, solver and integrator,
        delay, noise, initial pose)
    sample_time : T0, s (a whole number of engine steps: checked by the spec)
    rng : the run's seeded generator (used only for odometry noise)

    Notes
    -----
    The pose is that of the base's frame (between the axles, on the wheels' axis line), θ its
    yaw unwrapped from sample to sample; ``velocity()`` is the base's forward speed and yaw
    rate. :meth:`physics_state` is what the log's physics topic carries.
    """

    def __init__(self, spec: MujocoRobot, sample_time: float, rng: np.random.Generator) -> None:
        if not sample_time > 0:
            raise ValueError(f"sample_time must be > 0 s, got {sample_time}")
        mujoco = _mujoco()
        self._mj = mujoco
        self.spec = spec
        self.sample_time = float(sample_time)
        self._model = model = mujoco.MjModel.from_xml_string(p3at_mjcf(spec))
        self._data = data = mujoco.MjData(model)
        self._n_steps = physics_steps(spec, sample_time)
        x0, y0, th0 = (float(c) for c in spec.initial_pose)
        data.qpos[0:3] = (x0, y0, P3AT_BODY.wheel_radius)
        data.qpos[3:7] = (math.cos(0.5 * th0), 0.0, 0.0, math.sin(0.5 * th0))
        mujoco.mj_forward(model, data)
        self._wheel_geoms = tuple(model.geom(name).id for name in WHEELS)
        self._wheel_dofs = tuple(int(model.joint(name).dofadr[0]) for name in WHEELS)
        self._inv_r = 1.0 / P3AT_BODY.wheel_radius
        self._half_track = 0.5 * spec.firmware_track
        self._v_lim = float(spec.v_limit)
        self._w_lim = float(spec.w_limit)
        self._fifo: deque[tuple[float, float]] = deque([(0.0, 0.0)] * spec.delay_samples)
        self._odometry = Odometry(spec.noise, rng)
        self._th = th0
        self._x, self._y = x0, y0
        self._cmd = (0.0, 0.0)
        self._force = np.zeros(6)
        self._read()
        self._meas = self._odometry.measure(self._x, self._y, self._th)

    def _read(self) -> None:
        """The base's pose and velocity from the engine's state; θ unwrapped from the last sample."""
        d = self._data
        qw, qx, qy, qz = d.qpos[3:7].tolist()
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        self._th += math.remainder(yaw - self._th, 2.0 * math.pi)
        self._x, self._y, self._z = d.qpos[0:3].tolist()
        vx, vy, _vz, wx, wy, wz = d.qvel[0:6].tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        self._v = c * vx + s * vy
        self._v_lat = -s * vx + c * vy
        # qvel's angular part is in the base's frame: the world yaw rate is its z row of R.
        R = d.xmat[1]
        self._w = float(R[6] * wx + R[7] * wy + R[8] * wz)
        self._roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        self._pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))

    def pose(self) -> tuple[float, float, float]:
        """True pose of the base (x m, y m, θ rad), θ never wrapped."""
        return (self._x, self._y, self._th)

    def measured_pose(self) -> tuple[float, float, float]:
        """True pose plus this sample's odometry noise (drawn once per sample), m, m, rad."""
        return self._meas

    def velocity(self) -> tuple[float, float]:
        """The base's forward speed (m/s) and yaw rate (rad/s)."""
        return (self._v, self._w)

    def wheel_commands(self, v: float, w: float) -> tuple[float, float]:
        """The left and right wheel speeds (rad/s) the firmware sets for (V m/s, W rad/s)."""
        v = min(max(v, -self._v_lim), self._v_lim)
        w = min(max(w, -self._w_lim), self._w_lim)
        half = w * self._half_track
        return ((v - half) * self._inv_r, (v + half) * self._inv_r)

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """Advance one sample T0; the command enters the FIFO and the oldest one is applied."""
        self._fifo.append((float(v_cmd), float(w_cmd)))
        v, w = self._fifo.popleft()
        left, right = self._cmd = self.wheel_commands(v, w)
        d = self._data
        d.ctrl[:] = (left, left, right, right)
        self._mj.mj_step(self._model, d, nstep=self._n_steps)
        self._read()
        self._meas = self._odometry.measure(self._x, self._y, self._th)

    def physics_state(self) -> tuple[float, ...]:
        """The values of :data:`PHYSICS_FIELDS` at the current instant."""
        mj, m, d = self._mj, self._model, self._data
        omega = [float(d.qvel[i]) for i in self._wheel_dofs]
        normal = [0.0] * 4
        friction = [0.0] * 4
        slot = {g: i for i, g in enumerate(self._wheel_geoms)}
        force = self._force
        for k in range(d.ncon):
            con = d.contact[k]
            i = slot.get(int(con.geom1), slot.get(int(con.geom2)))
            if i is None:
                continue
            mj.mj_contactForce(m, d, k, force)  # in the contact frame: normal, then two tangents
            normal[i] += float(force[0])
            friction[i] += math.hypot(float(force[1]), float(force[2]))
        r = P3AT_BODY.wheel_radius
        b = P3AT_BODY.wheel_y
        rim_left = 0.5 * (omega[0] + omega[1]) * r
        rim_right = 0.5 * (omega[2] + omega[3]) * r
        torque = [float(t) for t in d.actuator_force]
        return (
            *omega,
            *self._cmd,
            rim_left - (self._v - self._w * b),
            rim_right - (self._v + self._w * b),
            self._v_lat,
            *normal,
            *friction,
            *torque,
            self._z,
            self._roll,
            self._pitch,
        )
