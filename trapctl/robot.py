"""Plant models of the robot (docs/architecture.md#robot-models): the exact unicycle, the Pioneer 3AT velocity loop, and a skid-steer robot behind it.

A plant is advanced one sample T0 at a time with the command (V, W) the controller applies
from now (:meth:`Plant.step`). The per-sample code is scalar ``math`` on Python floats: a run
takes up to tens of thousands of steps and numpy's per-call overhead would dominate.

The heading θ is integrated, never wrapped (docs/architecture.md#control-law).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from typing import Protocol, runtime_checkable

import numpy as np

from trapctl.spec import KinematicRobot, MujocoRobot, OdometryNoise, Pioneer3ATRobot, SkidSteerRobot

__all__ = [
    "Plant",
    "KinematicPlant",
    "Odometry",
    "Pioneer3ATPlant",
    "SkidSteerPlant",
    "icr_coefficient",
    "make_plant",
    "GAUSS_NODES",
]

#: Gauss–Legendre nodes per quadrature panel of the FOH kinematic step. The rule integrates
#: V(τ)·cos θ(τ) exactly for polynomials of degree 23; with the heading turning by at most
#: :data:`_PANEL_TURN` rad per panel, the error per step is at rounding level (< 1e-13 m at
#: 1 m/s, checked against DOP853 in the tests). Larger turns split the sample into panels.
GAUSS_NODES = 12
_PANEL_TURN = 4.0  # most heading change per quadrature panel, rad


@runtime_checkable
class Plant(Protocol):
    """A robot advanced one sample at a time (docs/architecture.md#robot-models)."""

    def pose(self) -> tuple[float, float, float]:
        """True pose (x m, y m, θ rad), θ integrated, never wrapped."""
        ...

    def measured_pose(self) -> tuple[float, float, float]:
        """Pose the controller sees (x m, y m, θ rad): the true pose plus odometry noise.

        Noise is drawn once per sample, so repeated calls at one sample agree.
        """
        ...

    def velocity(self) -> tuple[float, float]:
        """The robot's actual (V m/s, W rad/s) at the current instant."""
        ...

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """Advance exactly one sample T0 with the command (V m/s, W rad/s) applied from now."""
        ...


def _sinc(u: float) -> float:
    """sin(u)/u, by its series near 0 (no division by a vanishing u)."""
    if abs(u) < 1e-4:
        u2 = u * u
        return 1.0 - u2 / 6.0 + u2 * u2 / 120.0  # next term u^6/5040 < 3e-28
    return math.sin(u) / u


def _arc(x: float, y: float, th: float, v: float, w: float, T0: float) -> tuple[float, float, float]:
    """The pose after T0 of the unicycle (1) with (V, W) held: exact, an arc or a segment."""
    half = 0.5 * w * T0
    chord = v * T0 * _sinc(half)
    mid = th + half
    return (x + chord * math.cos(mid), y + chord * math.sin(mid), th + w * T0)


@functools.cache
def _gauss_legendre() -> tuple[tuple[float, float], ...]:
    """The FOH step's quadrature: nodes on [0, 1] and weights summing to 1, as plain floats for
    the scalar hot loop. Computed once per process (leggauss costs ~0.3 ms, a tenth of a
    summary-only 90 s run)."""
    xi, wi = np.polynomial.legendre.leggauss(GAUSS_NODES)
    return tuple(zip(((xi + 1.0) / 2.0).tolist(), (wi / 2.0).tolist()))


class KinematicPlant:
    """The exact unicycle ẋ = V cos θ, ẏ = V sin θ, θ̇ = W (eq. 1), stepped in closed form.

    Parameters
    ----------
    sample_time : T0, s
    initial_pose : (x m, y m, θ rad) at t = 0
    hold : ``"zoh"``: the command is held over [t, t + T0] (exact closed form);
        ``"foh"``: V and W ramp linearly from the previous command (initially 0, 0) to the new
        one over the sample, the trapezoidal model the controller assumes (eq. 2). θ(τ) is then
        quadratic in τ, in closed form; x and y by Gauss–Legendre quadrature
        (:data:`GAUSS_NODES` nodes per panel, error at rounding level per step).

    Notes
    -----
    ``velocity()`` returns the last command: for ZOH the value held over the last sample, for
    FOH the value reached at the sample instant; (0, 0) before the first step. The measured
    pose equals the true pose.
    """

    def __init__(self, sample_time: float, initial_pose: tuple[float, float, float], hold: str = "zoh") -> None:
        if not sample_time > 0:
            raise ValueError(f"sample_time must be > 0 s, got {sample_time}")
        if hold not in ("zoh", "foh"):
            raise ValueError(f"hold must be 'zoh' or 'foh', got {hold!r}")
        self.sample_time = float(sample_time)
        self.hold = hold
        self._x, self._y, self._th = (float(c) for c in initial_pose)
        self._v = 0.0
        self._w = 0.0
        self._gl = _gauss_legendre()

    def pose(self) -> tuple[float, float, float]:
        """True pose (x m, y m, θ rad), θ never wrapped."""
        return (self._x, self._y, self._th)

    def measured_pose(self) -> tuple[float, float, float]:
        """Equals :meth:`pose`: the kinematic plant has no odometry noise."""
        return (self._x, self._y, self._th)

    def velocity(self) -> tuple[float, float]:
        """Last command (V m/s, W rad/s); (0, 0) before the first step."""
        return (self._v, self._w)

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """Advance one sample T0 with command (v_cmd m/s, w_cmd rad/s)."""
        v1 = float(v_cmd)
        w1 = float(w_cmd)
        if self.hold == "zoh" or (v1 == self._v and w1 == self._w):
            # A constant command over the sample: FOH and ZOH coincide, and the closed form is
            # both exact and faster than quadrature.
            self._step_constant(v1, w1)
        else:
            self._step_ramp(v1, w1)
        self._v = v1
        self._w = w1

    def _step_constant(self, v: float, w: float) -> None:
        self._x, self._y, self._th = _arc(self._x, self._y, self._th, v, w, self.sample_time)

    def _step_ramp(self, v1: float, w1: float) -> None:
        T0 = self.sample_time
        v0, w0, th0 = self._v, self._w, self._th
        dv = v1 - v0
        dw = w1 - w0
        # θ(s) = θ0 + T0·(w0·s + dw·s²/2) for s = τ/T0 in [0, 1]. W is linear in s, so the
        # heading moves by at most T0·max(|W0|, |W1|) over the sample: panel by that bound.
        turn = T0 * max(abs(w0), abs(w1))
        panels = 1 if turn <= _PANEL_TURN else int(math.ceil(turn / _PANEL_TURN))
        sx = 0.0
        sy = 0.0
        inv = 1.0 / panels
        for p in range(panels):
            for node, weight in self._gl:
                s = (p + node) * inv
                th = th0 + T0 * s * (w0 + 0.5 * dw * s)
                vw = (v0 + dv * s) * weight
                sx += vw * math.cos(th)
                sy += vw * math.sin(th)
        scale = T0 * inv
        self._x += sx * scale
        self._y += sy * scale
        self._th = th0 + T0 * (w0 + 0.5 * dw)


class Odometry:
    """Seeded odometry noise: the measured pose is the true pose plus white noise.

    N(0, position_std²) on x and y and N(0, heading_std²) on θ, drawn from ``rng`` once per
    call (the plants call it once per sample); a zero standard deviation draws nothing, so a
    noise-free run leaves the generator untouched.
    """

    def __init__(self, noise: OdometryNoise, rng: np.random.Generator) -> None:
        self._rng = rng
        self._pos_std = float(noise.position_std)
        self._head_std = float(noise.heading_std)
        self._n_draw = (2 if self._pos_std > 0.0 else 0) + (1 if self._head_std > 0.0 else 0)

    def measure(self, x: float, y: float, th: float) -> tuple[float, float, float]:
        """The pose the controller sees for the true pose (x m, y m, θ rad)."""
        if self._n_draw == 0:
            return (x, y, th)
        # One generator call per sample (each call costs microseconds): the x, y draws first,
        # then the heading's, skipping whichever standard deviation is zero.
        z = self._rng.standard_normal(self._n_draw).tolist()
        if self._pos_std > 0.0:
            x += self._pos_std * z[0]
            y += self._pos_std * z[1]
        if self._head_std > 0.0:
            th += self._head_std * z[-1]
        return (x, y, th)


class Pioneer3ATPlant:
    """The unicycle behind the velocity loop of Martins et al. (2008) (docs/architecture.md#robot-models).

    State (x, y, θ, u, ω) with

        ẋ = u cos θ,  ẏ = u sin θ,  θ̇ = ω,
        u̇ = (θ3/θ1)·ω² − (θ4/θ1)·u + u_ref/θ1,
        ω̇ = −(θ5/θ2)·u·ω − (θ6/θ2)·ω + ω_ref/θ2,

    where (u_ref, ω_ref) is the command held over the sample (ZOH) after a delay of
    ``delay_samples`` whole samples (a FIFO initially full of zeros). Integrated by classical
    RK4 with ``substeps`` fixed steps per sample. Initially u = ω = 0.

    The robot's own limits are modelled as saturation of the achieved velocities: after each RK4
    substep u is clipped to [−v_limit, v_limit] and ω to [−w_limit, w_limit].

    Odometry noise: at t = 0 and after every step the measured pose is drawn once as the true
    pose plus N(0, position_std²) on x and y and N(0, heading_std²) on θ, from ``rng``; a zero
    standard deviation draws nothing, so a noise-free run leaves the generator untouched.

    Parameters
    ----------
    spec : the robot spec (θ1..θ6 from its preset or custom dynamics, limits, substeps, delay,
        noise, initial pose)
    sample_time : T0, s
    rng : the run's seeded generator (used only for odometry noise)
    """

    def __init__(self, spec: Pioneer3ATRobot, sample_time: float, rng: np.random.Generator) -> None:
        if not sample_time > 0:
            raise ValueError(f"sample_time must be > 0 s, got {sample_time}")
        self.sample_time = float(sample_time)
        self.spec = spec
        th1, th2, th3, th4, th5, th6 = spec.theta  # the preset's set, or custom dynamics
        # Coefficients of the velocity loop, divided once (θ1, θ2 > 0 is checked by the spec).
        self._a_ww = th3 / th1
        self._a_u = th4 / th1
        self._b_u = 1.0 / th1
        self._a_uw = th5 / th2
        self._a_w = th6 / th2
        self._b_w = 1.0 / th2
        self._v_lim = float(spec.v_limit)
        self._w_lim = float(spec.w_limit)
        self._n_sub = int(spec.substeps)
        self._h = self.sample_time / self._n_sub
        self._x, self._y, self._th = (float(c) for c in spec.initial_pose)
        self._u = 0.0
        self._w = 0.0
        # Unbounded on purpose: step() appends then pops, so it always holds delay_samples items.
        self._fifo: deque[tuple[float, float]] = deque([(0.0, 0.0)] * spec.delay_samples)
        self._odometry = Odometry(spec.noise, rng)
        self._meas = self._measure()

    def _measure(self) -> tuple[float, float, float]:
        return self._odometry.measure(self._x, self._y, self._th)

    def pose(self) -> tuple[float, float, float]:
        """True pose (x m, y m, θ rad), θ never wrapped."""
        return (self._x, self._y, self._th)

    def measured_pose(self) -> tuple[float, float, float]:
        """True pose plus this sample's odometry noise (drawn once per sample), m, m, rad."""
        return self._meas

    def velocity(self) -> tuple[float, float]:
        """Achieved velocities (u m/s, ω rad/s), the states of the velocity loop."""
        return (self._u, self._w)

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """Advance one sample T0; the command enters the FIFO and the oldest one is applied."""
        self._fifo.append((float(v_cmd), float(w_cmd)))
        u_ref, w_ref = self._fifo.popleft()
        a_ww, a_u, a_uw, a_w = self._a_ww, self._a_u, self._a_uw, self._a_w
        cu = self._b_u * u_ref  # constant input terms over the sample (ZOH)
        cw = self._b_w * w_ref
        vl, wl = self._v_lim, self._w_lim
        h = self._h
        h2 = 0.5 * h
        h6 = h / 6.0
        cos, sin = math.cos, math.sin
        x, y, th, u, w = self._x, self._y, self._th, self._u, self._w
        for _ in range(self._n_sub):
            # Classical RK4, the ODE inlined (one function call per stage would double the cost).
            k1x = u * cos(th)
            k1y = u * sin(th)
            k1t = w
            k1u = a_ww * w * w - a_u * u + cu
            k1w = -a_uw * u * w - a_w * w + cw
            t2 = th + h2 * k1t
            u2 = u + h2 * k1u
            w2 = w + h2 * k1w
            k2x = u2 * cos(t2)
            k2y = u2 * sin(t2)
            k2t = w2
            k2u = a_ww * w2 * w2 - a_u * u2 + cu
            k2w = -a_uw * u2 * w2 - a_w * w2 + cw
            t3 = th + h2 * k2t
            u3 = u + h2 * k2u
            w3 = w + h2 * k2w
            k3x = u3 * cos(t3)
            k3y = u3 * sin(t3)
            k3t = w3
            k3u = a_ww * w3 * w3 - a_u * u3 + cu
            k3w = -a_uw * u3 * w3 - a_w * w3 + cw
            t4 = th + h * k3t
            u4 = u + h * k3u
            w4 = w + h * k3w
            k4x = u4 * cos(t4)
            k4y = u4 * sin(t4)
            k4t = w4
            k4u = a_ww * w4 * w4 - a_u * u4 + cu
            k4w = -a_uw * u4 * w4 - a_w * w4 + cw
            x += h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
            y += h6 * (k1y + 2.0 * (k2y + k3y) + k4y)
            th += h6 * (k1t + 2.0 * (k2t + k3t) + k4t)
            u += h6 * (k1u + 2.0 * (k2u + k3u) + k4u)
            w += h6 * (k1w + 2.0 * (k2w + k3w) + k4w)
            # The robot's own velocity limits (see the class docstring).
            if u > vl:
                u = vl
            elif u < -vl:
                u = -vl
            if w > wl:
                w = wl
            elif w < -wl:
                w = -wl
        self._x, self._y, self._th, self._u, self._w = x, y, th, u, w
        self._meas = self._measure()


def icr_coefficient(lam: float, a: float, b: float) -> float:
    """The ICR coefficient χ(λ) = 1 + a / (1 + b·√|λ|) of Wang et al. (2015), eq. (45).

    Parameters
    ----------
    lam : the path curvature variable λ = (v_r + v_l)/(v_r − v_l), dimensionless (0: turning
        in place; ±inf: a straight line, where χ → 1); the turn radius is λ·χ·B/2
    a, b : the fit's coefficients (0.4728, 0.0538 on the P3-AT)

    Returns
    -------
    χ ≥ 1: the robot turns as if its track were χ·B wide.
    """
    return 1.0 + a / (1.0 + b * math.sqrt(abs(lam)))


class SkidSteerPlant(Pioneer3ATPlant):
    """A skid-steer robot: the ICR kinematics of Wang et al. (2015) behind pioneer3at's velocity loop.

    The applied command, after the delay, drives the velocity loop of :class:`Pioneer3ATPlant`
    (same θ1..θ6, RK4 substeps and limits), or with ``preset: none`` sets its states directly
    (clipped to the robot's limits, held over the sample). The loop's states (u, ω_w) are the
    drive's: the firmware makes them track speeds v_r,l = u ± ω_w·B_fw/2, and the robot moves
    by the ICR model

        v = (v_l + v_r)/2 = u,    ω = (v_r − v_l)/(χ·B) = ω_w·B_fw/(χ·B),

    with χ = :func:`icr_coefficient` of λ = (v_r + v_l)/(v_r − v_l) = 2u/(ω_w·B_fw), or a
    constant χ; the body does not slide sideways (the tread ICRs lie symmetrically at
    ±χ·B/2). ``velocity()`` is the achieved (v, ω); :meth:`tracks` the track speeds.

    Without a loop the step is exact (χ is constant over the sample, so the robot follows an
    arc); with one, χ changes with (u, ω_w) inside the RK4 substeps.
    """

    def __init__(self, spec: SkidSteerRobot, sample_time: float, rng: np.random.Generator) -> None:
        super().__init__(spec, sample_time, rng)
        self._loop = spec.preset != "none"
        self._track = spec.track
        self._track_fw = spec.track_firmware
        self._ratio = self._track_fw / self._track
        self._lam_per_v = 2.0 / self._track_fw  # λ = (2/B_fw)·u/ω_w
        self._a, self._b = spec.fit
        self._chi = None if spec.chi is None else float(spec.chi)
        self._om = 0.0  # the body's turn rate ω, rad/s

    def chi_of(self, u: float, w: float) -> float:
        """χ at the drive's (u m/s, ω_w rad/s): the constant, or the fit at λ = 2u/(ω_w·B_fw)."""
        if self._chi is not None:
            return self._chi
        if w == 0.0:
            return 1.0  # λ = ±inf: a straight line
        return icr_coefficient(self._lam_per_v * u / w, self._a, self._b)

    def _turn(self, u: float, w: float) -> float:
        return 0.0 if w == 0.0 else w * self._ratio / self.chi_of(u, w)

    def velocity(self) -> tuple[float, float]:
        """Achieved (v m/s, ω rad/s) of the body: the ICR model's, after the skid."""
        return (self._u, self._om)

    def tracks(self) -> tuple[float, float]:
        """Track speeds (v_l, v_r), m/s, the firmware makes from the drive's (u, ω_w)."""
        half = 0.5 * self._w * self._track_fw
        return (self._u - half, self._u + half)

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """Advance one sample T0; the command enters the FIFO and the oldest one is applied."""
        self._fifo.append((float(v_cmd), float(w_cmd)))
        u_ref, w_ref = self._fifo.popleft()
        vl, wl = self._v_lim, self._w_lim
        if not self._loop:
            u = min(max(u_ref, -vl), vl)
            w = min(max(w_ref, -wl), wl)
            om = self._turn(u, w)
            self._x, self._y, self._th = _arc(self._x, self._y, self._th, u, om, self.sample_time)
        else:
            u, w = self._integrate(u_ref, w_ref)
            om = self._turn(u, w)
        self._u, self._w, self._om = u, w, om
        self._meas = self._measure()

    def _integrate(self, u_ref: float, w_ref: float) -> tuple[float, float]:
        """The loop and the pose by classical RK4 over the sample; the drive's (u, ω_w) after it."""
        a_ww, a_u, a_uw, a_w = self._a_ww, self._a_u, self._a_uw, self._a_w
        cu = self._b_u * u_ref
        cw = self._b_w * w_ref
        cos, sin, chi_fit = math.cos, math.sin, icr_coefficient
        ratio, lam_per_v, a, b = self._ratio, self._lam_per_v, self._a, self._b
        fixed = None if self._chi is None else ratio / self._chi

        def rates(th: float, u: float, w: float) -> tuple[float, float, float, float, float]:
            # θ̇ is _turn(u, w), unfolded: this runs four times per substep.
            if w == 0.0:
                turn = 0.0
            elif fixed is not None:
                turn = w * fixed
            else:
                turn = w * ratio / chi_fit(lam_per_v * u / w, a, b)
            return (u * cos(th), u * sin(th), turn, a_ww * w * w - a_u * u + cu, -a_uw * u * w - a_w * w + cw)

        vl, wl = self._v_lim, self._w_lim
        h = self._h
        h2 = 0.5 * h
        h6 = h / 6.0
        x, y, th, u, w = self._x, self._y, self._th, self._u, self._w
        for _ in range(self._n_sub):
            k1 = rates(th, u, w)
            k2 = rates(th + h2 * k1[2], u + h2 * k1[3], w + h2 * k1[4])
            k3 = rates(th + h2 * k2[2], u + h2 * k2[3], w + h2 * k2[4])
            k4 = rates(th + h * k3[2], u + h * k3[3], w + h * k3[4])
            x += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            y += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            th += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            u += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            w += h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            u = min(max(u, -vl), vl)  # the robot's own limits, as pioneer3at's
            w = min(max(w, -wl), wl)
        self._x, self._y, self._th = x, y, th
        return u, w


AnyPlant = KinematicPlant | Pioneer3ATPlant | SkidSteerPlant


def make_plant(
    robot_spec: KinematicRobot | Pioneer3ATRobot | MujocoRobot, sample_time: float, rng: np.random.Generator
) -> Plant:
    """Build the plant a robot spec describes.

    Parameters
    ----------
    robot_spec : ``KinematicRobot``, ``Pioneer3ATRobot`` or ``SkidSteerRobot`` (a
        ``Pioneer3ATRobot``) from :mod:`trapctl.spec`
    sample_time : T0, s
    rng : the run's seeded generator; only the odometry noise of the robots that have it draws from it

    Returns
    -------
    Plant
    """
    if isinstance(robot_spec, KinematicRobot):
        return KinematicPlant(sample_time, robot_spec.initial_pose, robot_spec.hold)
    if isinstance(robot_spec, SkidSteerRobot):
        return SkidSteerPlant(robot_spec, sample_time, rng)
    if isinstance(robot_spec, Pioneer3ATRobot):
        return Pioneer3ATPlant(robot_spec, sample_time, rng)
    if isinstance(robot_spec, MujocoRobot):
        raise TypeError("robot.model mujoco is the physics plant: trapctl.physics.MujocoPlant builds it")
    raise TypeError(f"unknown robot model {type(robot_spec).__name__}")
