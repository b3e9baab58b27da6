"""The experiment spec's pydantic models (docs/architecture.md#experiment-spec): the trajectories,
controllers, robots and limits, and :class:`Experiment`; the tags of their discriminated unions.

Units are in the field names or descriptions; bounds are constraints (the number types:
:mod:`trapctl.spec.fields`); unknown keys are errors (``extra="forbid"``). Every model is
frozen. A ``type: csv`` trajectory reads its file with :mod:`trapctl.spec.trajectory_file`.
"""

# No postponed annotations here: pydantic reads these classes' annotations as objects, where from strings
# it would compile each one again (a quarter of this module's import).

import functools
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal, NamedTuple

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    ValidatorFunctionWrapHandler,
    model_validator,
)

from trapctl.spec.fields import (
    MAX_COORD,
    MAX_DURATION,
    Coord,
    Float,
    Gain,
    Length,
    NotBool,
    Point2,
    PosFloat,
    Speed,
    bounded,
)
from trapctl.spec.messages import SpecModels, describe, field_error, tags_of
from trapctl.spec.trajectory_file import CsvPath, read_trajectory_file

__all__ = [
    "Limits",
    "CUSTOM",
    "Direction",
    "CircleTrajectory",
    "SquareTrajectory",
    "EightTrajectory",
    "LineTrajectory",
    "WaypointsTrajectory",
    "CsvTrajectory",
    "PluginTarget",
    "PluginHash",
    "PluginParams",
    "PluginTrajectoryType",
    "PluginTrajectory",
    "Trajectory",
    "KBound",
    "C1Controller",
    "C2Controller",
    "C3Controller",
    "C4Controller",
    "EulerController",
    "TanhController",
    "Horizon",
    "NonNegFloat",
    "Weight",
    "PosWeight",
    "Tolerance",
    "NMPCController",
    "LTVMPCController",
    "PreviewGNController",
    "PluginVariant",
    "PluginController",
    "Controller",
    "Pose",
    "KinematicRobot",
    "OdometryNoise",
    "DynamicsPreset",
    "ROBOT_PRESETS",
    "DEFAULT_PRESET",
    "P3DX_THETA",
    "Theta",
    "Theta6",
    "Pioneer3ATRobot",
    "RK4_LIMIT",
    "Robot",
    "NAME_PATTERN",
    "MAX_SAMPLES",
    "Experiment",
    "union_tags",
    "typing_members",
    "builtin_variants",
    "controller_variants",
    "spec_models",
]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class Limits(_Model):
    """Velocity limits of eq. (23): |V| <= v_max, |W| <= w_max."""

    v_max: PosFloat = Field(0.55, description="maximum |V|, m/s (paper: 0.55)")
    w_max: PosFloat = Field(0.5, description="maximum |W|, rad/s (paper: 0.5)")


# --- trajectories --------------------------------------------------------------------------

#: The variant (controller) or type (trajectory) of a plugin given by a ``target``
#: (``module:Class`` or ``path/to/file.py:Class``).
CUSTOM = "custom"

Direction = Literal["ccw", "cw"]


class CircleTrajectory(_Model):
    """A circle traversed at constant speed; the centre follows from start, heading, direction."""

    type: Literal["circle"] = "circle"
    radius: Length = Field(1.5, description="radius, m")
    speed: Speed = Field(0.3, description="reference speed V_ref, m/s")
    start: Point2 = Field((1.0, 0.5), description="reference position at t = 0, m")
    heading: Float = Field(0.0, description="reference heading at t = 0, rad (0 = +x)")
    direction: Direction = Field("ccw", description="ccw (turning left) or cw")


class SquareTrajectory(_Model):
    """A square at constant speed with abrupt (right-continuous) corners."""

    @model_validator(mode="after")
    def _within_reach(self) -> "SquareTrajectory":
        if max(map(abs, self.start)) + self.side * math.sqrt(2.0) > MAX_COORD:
            raise ValueError(f"side: the square's corners must lie within ±{MAX_COORD:g} m of the origin")
        return self

    type: Literal["square"] = "square"
    side: Length = Field(2.0, description="side length, m")
    speed: Speed = Field(0.3, description="reference speed V_ref, m/s")
    start: Point2 = Field((1.0, 1.0), description="start corner, m")
    heading: Float = Field(0.0, description="heading of the first side, rad (0 = +x)")
    direction: Direction = Field("ccw", description="ccw (left turns) or cw")


class EightTrajectory(_Model):
    """Lemniscate of Gerono: x = x0 + A sin(wt), y = y0 + B sin(2wt), w = 2 pi / period."""

    type: Literal["eight"] = "eight"
    start: Point2 = Field((1.0, -1.0), description="(x0, y0): position at t = 0, m")
    amplitude_x: Length = Field(1.5, description="A, half-width along x, m")
    amplitude_y: Length = Field(1.0, description="B, half-height of each lobe along y, m")
    period: Annotated[float, bounded(0.0, 1e9, gt=True), NotBool] = Field(
        60.0, description="time for one full figure eight, s (>= 2 sample_time)"
    )


class LineTrajectory(_Model):
    """A straight line at constant speed."""

    type: Literal["line"] = "line"
    start: Point2 = Field((1.0, 0.5), description="position at t = 0, m")
    heading: Float = Field(0.0, description="direction of travel, rad")
    speed: Speed = Field(0.3, description="reference speed, m/s")


class WaypointsTrajectory(_Model):
    """A polyline through the points at constant speed (abrupt corners, like the square)."""

    type: Literal["waypoints"] = "waypoints"
    points: list[Point2] = Field(..., min_length=2, description="waypoints [[x, y], ...], m; the first is the start")
    speed: Speed = Field(0.3, description="reference speed, m/s")
    loop: bool = Field(False, description="return to the first point and repeat")

    @model_validator(mode="after")
    def _segments_have_length(self) -> "WaypointsTrajectory":
        pts = list(self.points) + ([self.points[0]] if self.loop else [])
        for i in range(len(pts) - 1):
            if math.dist(pts[i], pts[i + 1]) <= 1e-9:
                raise ValueError(f"points {i} and {i + 1} coincide; every segment needs length > 0")
        return self


class CsvTrajectory(_Model):
    """A reference read from a CSV file: a C2 interpolating cubic spline through its rows.

    Header ``t,x,y`` (s, m, m; optionally ``theta``, rad) at strictly increasing, possibly
    irregular times, or ``x,y`` alone, followed at ``speed``. ``#`` starts a comment line;
    blank lines are ignored. See docs/architecture.md#experiment-spec.
    """

    type: Literal["csv"] = "csv"
    file: str = Field(
        ...,
        min_length=1,
        description="the CSV file, relative to the spec file's folder; columns t,x,y[,theta] (s, m, m, rad; times "
        "are shifted so that the first row is t = 0) or x,y (with speed). The resolved spec names it by its "
        "absolute path",
    )
    speed: Speed | None = Field(
        None,
        description="for an x,y file: the reference speed, m/s; the path is timed by its chord lengths / speed, "
        "so on curves the spline's speed is close to, not exactly, this. Refused for a file with a t column",
    )
    loop: bool = Field(
        False,
        description="repeat the closed path (periodic spline): an x,y file is closed back to its first point; "
        "a t,x,y file's last row must repeat the first position (its t is the lap time)",
    )
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")] | None = Field(
        None, description="SHA-256 of the file, written by trapctl; when given, the file must still match it"
    )
    _csv: CsvPath | None = PrivateAttr(None)

    @model_validator(mode="wrap")
    @classmethod
    def _read_file(cls, data: Any, handler: ValidatorFunctionWrapHandler, info: ValidationInfo) -> "CsvTrajectory":
        model = handler(data)
        if model._csv is not None:  # an instance already validated
            return model
        context = info.context if isinstance(info.context, dict) else {}
        base = context.get("base_dir")
        shown = Path(model.file) if base is None else Path(base) / model.file
        csv = read_trajectory_file(
            shown, speed=model.speed, loop=model.loop, allow_large=bool(context.get("allow_large", False))
        )
        if model.sha256 is not None and model.sha256 != csv.sha256:
            raise field_error(
                "trajectory.sha256",
                f"{shown}: the file changed: its SHA-256 is {csv.sha256}, the spec records {model.sha256}; "
                f"restore the file, or remove sha256 from the spec to use the new content",
            )
        out = model.model_copy(update={"file": os.path.abspath(shown), "sha256": csv.sha256})
        out._csv = csv
        return out

    @property
    def path(self) -> CsvPath:
        """The file read and its spline (built once, when the model was validated)."""
        assert self._csv is not None, "a CsvTrajectory is built by validation"
        return self._csv


# The fields a plugin block (controller or trajectory) has besides its tag.
PluginTarget = Annotated[
    str | None, Field(description="custom only: module:Class, or path/to/file.py:Class relative to the spec's folder")
]
PluginHash = Annotated[
    str | None,
    Field(description="custom file targets: the file's SHA-256 (trapctl records it; a changed file is refused)"),
]
PluginParams = Annotated[dict[str, Any], Field(description="the plugin's parameters (its Params model)")]


def _trajectory_plugin_types() -> tuple[str, ...]:
    from trapctl.plugins import TRAJECTORY_GROUP, installed

    return (*installed(TRAJECTORY_GROUP), CUSTOM)


if TYPE_CHECKING:
    PluginTrajectoryType = str
else:  # the trajectory plugins installed when trapctl starts, as tags (see PluginVariant)
    PluginTrajectoryType = Literal[_trajectory_plugin_types()]


class PluginTrajectory(_Model):
    """A reference from outside trapctl: an installed plugin (entry-point group
    ``trapctl.trajectories``; its name is the type) or ``type: custom`` with a ``target``.

    The object named is built from its validated ``Params`` (or with no argument when it
    declares none) and evaluates the reference at any times, vectorised: ``at(t) -> (x, y,
    theta, v, w)`` (m, m, rad unwrapped, m/s, rad/s); an optional ``period`` attribute (s) says
    when the path repeats. See docs/architecture.md#plugins.
    """

    type: PluginTrajectoryType = Field(
        ..., description="an installed trajectory plugin's name, or custom (with target)"
    )
    target: PluginTarget = None
    sha256: PluginHash = None
    params: PluginParams = Field(default_factory=dict)

    @model_validator(mode="after")
    def _load(self, info: ValidationInfo) -> "PluginTrajectory":
        _resolve_plugin(self, "trajectory", self.type, info)
        return self


Trajectory = Annotated[
    CircleTrajectory
    | SquareTrajectory
    | EightTrajectory
    | LineTrajectory
    | WaypointsTrajectory
    | CsvTrajectory
    | PluginTrajectory,
    Field(discriminator="type"),
]

# --- controllers ---------------------------------------------------------------------------

KBound = Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False), NotBool]


class C1Controller(_Model):
    """C1: the trapezoidal law with (k_v, k_w) chosen by the per-sample NLP (paper §IV)."""

    variant: Literal["c1"] = "c1"
    k_bounds: tuple[KBound, KBound] = Field(
        (0.94, 0.999), description="[k_min, k_max] for both gains, 0 < k_min <= k_max < 1 (eqs. 25-26)"
    )
    solver: Literal["exact", "slsqp"] = Field(
        "exact", description="exact (global optimum, closed form + 1-D search) or slsqp (scipy)"
    )
    fallback: Literal["least_violation", "k_max"] = Field(
        "least_violation", description="gains used when no k in the box meets both limits"
    )
    multistart: Annotated[int, Field(ge=0, le=64), NotBool] = Field(
        0, description="slsqp only: extra starting points besides the warm start"
    )

    @model_validator(mode="after")
    def _ordered(self) -> "C1Controller":
        if self.k_bounds[0] > self.k_bounds[1]:
            raise ValueError("k_bounds must be [k_min, k_max] with k_min <= k_max")
        return self


class C2Controller(_Model):
    """C2: the trapezoidal law with fixed gains and a plain saturator (paper §V.C)."""

    variant: Literal["c2"] = "c2"
    k_v: KBound = Field(0.94, description="fixed position gain, 0 < k_v < 1")
    k_w: KBound = Field(0.94, description="fixed heading gain, 0 < k_w < 1")


class C3Controller(_Model):
    """C3: Kanayama, Kimura, Miyazaki, Noguchi (ICRA 1990) nonlinear tracking law.

    v = v_r cos e_θ + K_x e_x,  ω = ω_r + v_r (K_y e_y + K_θ sin e_θ) on the body-frame errors.
    Defaults: critical damping (ζ = 1) of the linearisation at v_r = 0.3 m/s with ω_n = 0.6 rad/s
    (see :mod:`trapctl.controllers.kanayama`). The command is clipped to the limits (counted).
    """

    variant: Literal["c3"] = "c3"
    k_x: Gain = Field(1.2, description="K_x, longitudinal gain, 1/s (2 ζ ω_n)")
    k_y: Gain = Field(4.0, description="K_y, lateral gain, 1/m² (ω_n² / v_r²)")
    k_theta: Gain = Field(4.0, description="K_θ, heading gain, 1/m (2 ζ ω_n / v_r)")


class C4Controller(_Model):
    """C4: fuzzy tracking controller with velocity limitation (in the spirit of the paper's [3]).

    Rule base and memberships in :mod:`trapctl.controllers.fuzzy`; |V| <= v_max and
    |W| <= w_max hold by construction (weighted average of bounded singleton consequents).
    """

    variant: Literal["c4"] = "c4"
    e_x_scale: PosFloat = Field(
        0.2, description="E_x: e_x at the 'small' set centre, m (the 'big' sets start at 2 E_x)"
    )
    e_y_scale: PosFloat = Field(
        0.1, description="E_y: e_y at the 'small' set centre, m (the 'big' sets start at 2 E_y)"
    )
    e_theta_scale: Annotated[float, Field(gt=0, le=math.pi / 2, allow_inf_nan=False), NotBool] = Field(
        0.15, description="E_θ: e_θ at the 'small' set centre, rad (the 'big' sets start at 2 E_θ)"
    )
    reserve: Annotated[float, Field(ge=0.05, le=0.95, allow_inf_nan=False), NotBool] = Field(
        0.2,
        description="fraction of each limit always kept for feedback: the feed-forward is "
        "capped at (1 − reserve)·limit",
    )


class EulerController(_Model):
    """Euler-approximation linear-algebra controller of Scaglia et al. (CEP 2010), the paper's [11].

    Fixed gains; see :mod:`trapctl.controllers.euler`. ``theta_ez_step``: the W law steers to
    ``n+1`` (default: θez,n+1, computed from p_ref,n+1, with the feed-forward θez,n+1 − θez,n)
    or ``n`` (θez,n, no feed-forward: kept only to show the steady error of decimetres it leaves).
    """

    variant: Literal["euler"] = "euler"
    k_x: KBound = Field(0.94, description="position gain for x, 0 < k_x < 1")
    k_y: KBound = Field(0.94, description="position gain for y, 0 < k_y < 1")
    k_theta: KBound = Field(0.94, description="heading gain, 0 < k_θ < 1")
    theta_ez_step: Literal["n+1", "n"] = Field(
        "n+1", description="which θez the W law steers to: n+1 (converges) or n (comparison)"
    )


class TanhController(_Model):
    """Tanh-saturated kinematic controller on a point ahead of the axle (the paper's [1, 2]).

    u = K(θ)⁻¹ (ḣ_d + K1 tanh(K2 h̃)); see :mod:`trapctl.controllers.tanh_sat` for the bound
    |V| <= |ḣ_d| + √2 K1, |W| <= (|ḣ_d| + √2 K1)/a that the defaults are chosen from.
    """

    variant: Literal["tanh"] = "tanh"
    a: Annotated[float, bounded(1e-3, 1e3), NotBool] = Field(
        1.1, description="distance of the control point ahead of the axle, m"
    )
    k1: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        0.12, description="K1, saturation level of the feedback per axis, m/s"
    )
    k2: Gain = Field(5.0, description="K2, slope of the tanh, 1/m (linear gain K1·K2, 1/s)")


# --- MPC baselines (controllers/mpc.py) -------------------------------------------

Horizon = Annotated[int, Field(ge=1, le=1000), NotBool]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False), NotBool]
# Physical bounds (whatever validates runs): weights up to 1e6, tolerances up to 1.
Weight = Annotated[float, bounded(0.0, 1e6), NotBool]
PosWeight = Annotated[float, bounded(0.0, 1e6, gt=True), NotBool]
Tolerance = Annotated[float, bounded(0.0, 1.0, gt=True), NotBool]


#: The command delay a model-based law compensates (its own model of the robot, never read from
#: the plant): it predicts the pose through the commands already sent but not yet applied, and
#: plans from there.
ModelDelay = Annotated[
    int,
    Field(
        ge=0,
        le=20,
        description="the command delay the law compensates, samples: it predicts the pose "
        "through the commands already sent but not yet applied, and plans from there (0: none)",
    ),
    NotBool,
]


class ObserverNoise(_Model):
    """The odometry noise a law's filter assumes (its own model: never the plant's)."""

    position_std: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        0.01, description="standard deviation of the measured x and y the filter assumes, m"
    )
    heading_std: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        0.02, description="standard deviation of the measured heading the filter assumes, rad"
    )


class LoopModel(_Model):
    """The velocity-loop model of a model-based law (preview-gn, ltv-mpc): which loop it plans
    through and how it estimates the loop's state. See :mod:`trapctl.controllers.loop`."""

    velocity_loop: Literal["none", "auto", "p3dx-aurora", "p3dx-laser"] = Field(
        "auto",
        description="the robot's velocity loop the law predicts through: none (the kinematic model), a "
        "published set θ1..θ6 by name, or auto (none on the kinematic plant, the default set "
        "p3dx-aurora on a robot with a velocity loop: pioneer3at, skid-steer; never the plant's own set)",
    )
    observer: Literal["auto", "none", "ekf", "adaptive"] = Field(
        "auto",
        description="how the law estimates the pose and the velocity loop's state from the measured poses: "
        "none (the measured pose, the loop's state rolled from the commands), ekf (an extended Kalman "
        "filter on pose and loop state), adaptive (the filter estimates the loop's rates and gains too, and the "
        "command delay from delay_samples up; the plan follows them), or auto (adaptive when the law has a "
        "velocity-loop model, none without)",
    )
    observer_noise: ObserverNoise = Field(default_factory=ObserverNoise)

    @model_validator(mode="after")
    def _observer_needs_a_loop(self) -> "LoopModel":
        if self.velocity_loop == "none" and self.observer in ("ekf", "adaptive"):
            raise ValueError(
                f"observer: {self.observer} estimates the velocity loop's state and needs its model: "
                "set velocity_loop (auto, p3dx-aurora, p3dx-laser) or observer: none"
            )
        return self


class NMPCController(LoopModel):
    """Receding-horizon NMPC: CasADi + IPOPT on the exact discrete unicycle, box constraints.

    At every sample: minimise T0·Σ_{k=1..H} q‖p_ref,n+k − p_n+k‖² + T0·Σ_k (r_v V_k² + r_w W_k²)
    subject to the model and |V| <= v_max, |W| <= w_max; apply the first command. Warm-started
    from the previous solution, shifted; a solve that does not converge is a solver failure
    (counted as an infeasible sample). See :mod:`trapctl.controllers.mpc`.
    """

    variant: Literal["nmpc"] = "nmpc"
    horizon: Horizon = Field(40, description="H, samples predicted (40 = 4 s at T0 = 0.1 s)")
    q_position: PosWeight = Field(1.0, description="q, weight of the squared position error, 1/(m²·s)")
    r_v: Weight = Field(1e-5, description="r_v, weight of V², s/m² (small: the limits do the work)")
    r_w: Weight = Field(1e-5, description="r_w, weight of W², s/rad²")
    model: Literal["auto", "zoh", "foh"] = Field(
        "auto", description="prediction model: auto = the kinematic plant's hold (zoh for pioneer3at)"
    )
    max_iter: Annotated[int, Field(ge=1, le=10_000), NotBool] = Field(200, description="IPOPT iterations per sample")
    tol: Tolerance = Field(1e-8, description="IPOPT tolerance")
    delay_samples: ModelDelay = 0

    @model_validator(mode="after")
    def _hold_of_the_loop(self) -> "NMPCController":
        if self.model == "foh" and self.velocity_loop not in ("none", "auto"):
            raise ValueError(
                "model: foh is the kinematic plant's hold; through a velocity loop the law holds the "
                "velocities' sample averages (zoh): set model: zoh or velocity_loop: none"
            )
        return self


class LTVMPCController(LoopModel):
    """Linear time-varying MPC: one QP per sample (OSQP), linearised along the previous solution.

    The exact ZOH unicycle is linearised along the previous plan shifted by one sample; the
    condensed QP in the command change, with the box as bounds, is solved once (a real-time
    iteration). See :mod:`trapctl.controllers.mpc`.
    """

    variant: Literal["ltv-mpc"] = "ltv-mpc"
    horizon: Horizon = Field(40, description="H, samples predicted")
    q_position: PosWeight = Field(1.0, description="q, weight of the squared position error, 1/(m²·s)")
    r_v: Weight = Field(1e-5, description="r_v, weight of V², s/m²")
    r_w: Weight = Field(1e-5, description="r_w, weight of W², s/rad²")
    trust: Weight = Field(
        1e-3,
        description="ρ, weight of the squared change from the linearisation point (keeps the QP where the model is valid)",
    )
    first_iterations: Annotated[int, Field(ge=1, le=100), NotBool] = Field(
        10, description="QP iterations at n = 0 (no previous plan to linearise along yet)"
    )
    eps: Tolerance = Field(1e-7, description="OSQP absolute and relative tolerance")
    delay_samples: ModelDelay = 0


# --- ours (controllers/preview_gn.py) ---------------------------------------------


class PreviewGNController(LoopModel):
    """preview-gn: one Gauss–Newton step per sample on a move-blocked preview of the reference.

    Keeps a plan of the next H = sum(blocks) commands, improves it by one Gauss–Newton step of
    the preview ISE (exact ZOH unicycle, sensitivities in closed form) within the box, applies
    its first command: within the limits by construction. See :mod:`trapctl.controllers.preview_gn`.
    """

    variant: Literal["preview-gn"] = "preview-gn"
    # The default is a tuple (validated into the list): spec code that collects field defaults
    # in a set needs them hashable.
    blocks: list[Annotated[int, Field(ge=1, le=1000), NotBool]] = Field(
        (1, 1, 2, 4, 8, 12, 12),
        min_length=1,
        max_length=64,
        validate_default=True,
        description="samples per move block, nearest first (their sum is the preview H)",
    )
    r: Weight = Field(1e-5, description="r, weight of ‖u‖² per sample, s·(m/s)⁻² (small: the limits do the work)")
    trust: Weight = Field(
        1e-2,
        description="ρ, weight of the squared step ‖δ‖² (damps the step: keeps it where the model holds; 1e-2 also absorbs the pioneer3at velocity loop's lag)",
    )
    first_iterations: Annotated[int, Field(ge=1, le=100), NotBool] = Field(
        10, description="Gauss–Newton steps at n = 0 (the plan starts from the reference's speeds)"
    )
    delay_samples: ModelDelay = 0


# --- controllers from outside trapctl (plugins.py) ---------------------------------


def _plugin_variants() -> tuple[str, ...]:
    from trapctl.plugins import installed

    return (*installed(), CUSTOM)


# The plugins installed when trapctl starts are tags of the controller union like the
# built-ins' (a string discriminator: no Python runs to pick the member, so nothing there can
# swallow a Ctrl-C); reading the entry points costs a few ms and imports no plugin.
if TYPE_CHECKING:
    PluginVariant = str
else:
    PluginVariant = Literal[_plugin_variants()]


class PluginController(_Model):
    """A controller from outside trapctl: an installed plugin (entry-point group
    ``trapctl.controllers``; its name is the variant) or ``variant: custom`` with a ``target``.

    ``params`` are validated by the plugin's own pydantic model (its ``Params`` attribute) and
    stored with every default filled in. A file target is resolved against the spec's folder
    and recorded as an absolute path with the SHA-256 of its content; a spec whose recorded
    hash no longer matches the file is refused. See docs/architecture.md#plugins.
    """

    variant: PluginVariant = Field(..., description="an installed plugin's entry-point name, or custom (with target)")
    target: PluginTarget = None
    sha256: PluginHash = None
    params: PluginParams = Field(default_factory=dict)

    @model_validator(mode="after")
    def _load(self, info: ValidationInfo) -> "PluginController":
        _resolve_plugin(self, "controller", self.variant, info)
        return self

    @property
    def label(self) -> str:
        """The name results are labelled with: the variant."""
        return self.variant


def _as_path(value: Any) -> Path | None:
    return None if value is None else Path(value)


def _resolve_plugin(model: Any, block: str, name: str, info: ValidationInfo) -> None:
    """Load the plugin a ``controller`` or ``trajectory`` block names (``name``: its variant or
    type), record a custom file target's absolute path and SHA-256, and store the parameters
    validated by the plugin's ``Params`` (the block is frozen: set through ``object``)."""
    from trapctl import plugins

    context = info.context if isinstance(info.context, dict) else {}
    if name == CUSTOM:
        if not model.target:
            raise field_error(f"{block}.target", "custom needs a target: module:Class or path/to/file.py:Class")
        try:
            loaded = plugins.load_target(model.target, _as_path(context.get("base_dir")))
        except plugins.TargetNotFound as exc:
            raise field_error(f"{block}.target", str(exc)) from None
        if model.sha256 is not None and loaded.sha256 is not None and model.sha256 != loaded.sha256:
            raise field_error(
                f"{block}.target",
                f"{loaded.origin.rpartition(':')[0]} changed since this spec recorded its sha256 "
                f"({model.sha256[:12]}… now {loaded.sha256[:12]}…); remove sha256 to run the file as it is",
            )
        object.__setattr__(model, "target", loaded.origin)
        object.__setattr__(model, "sha256", loaded.sha256)
    else:
        if model.target is not None or model.sha256 is not None:
            raise field_error(f"{block}.target", f"target is for {CUSTOM}; {name} is an installed plugin")
        group = plugins.CONTROLLER_GROUP if block == "controller" else plugins.TRAJECTORY_GROUP
        loaded = plugins.load_entry_point(name, group)
    object.__setattr__(model, "params", _plugin_params(f"{block} {name}", block, loaded.obj, model.params))


def _plugin_params(label: str, block: str, obj: Any, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` validated by the plugin's ``Params`` model, with its defaults filled in."""
    model = getattr(obj, "Params", None)
    if model is None:
        if params:
            raise field_error(f"{block}.params.{next(iter(params))}", f"{label} takes no parameters")
        return {}
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        from trapctl.plugins import PluginError

        raise PluginError(f"{label}: its Params is not a pydantic model (got {model!r})")
    try:
        return model.model_validate(params).model_dump(mode="json")
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(k) for k in first["loc"])
        msg = describe(first, tuple(first["loc"]), tuple(first["loc"]), spec_models(), model)
        raise field_error(f"{block}.params.{where}" if where else f"{block}.params", msg) from None


Controller = Annotated[
    C1Controller
    | C2Controller
    | C3Controller
    | C4Controller
    | EulerController
    | TanhController
    | NMPCController
    | LTVMPCController
    | PreviewGNController
    | PluginController,
    Field(discriminator="variant"),
]

_BUILTIN_VARIANT_NAMES: Final = frozenset(
    str(m.model_fields["variant"].default)
    for m in (
        C1Controller,
        C2Controller,
        C3Controller,
        C4Controller,
        EulerController,
        TanhController,
        NMPCController,
        LTVMPCController,
        PreviewGNController,
    )
)

# --- robots --------------------------------------------------------------------------------

Pose = tuple[Coord, Coord, Annotated[float, bounded(-1e6, 1e6), NotBool]]  # x, y within ±1e6 m; θ within ±1e6 rad


class KinematicRobot(_Model):
    """The exact unicycle (1), integrated in closed form over each sample."""

    model: Literal["kinematic"] = "kinematic"
    initial_pose: Pose = Field((0.0, 0.0, 0.0), description="(x m, y m, theta rad) at t = 0")
    hold: Literal["zoh", "foh"] = Field(
        "zoh", description="zoh: command held over the sample; foh: velocity ramps linearly"
    )


class OdometryNoise(_Model):
    """Seeded white noise added to the measured pose (the robot's true pose is unaffected)."""

    position_std: Annotated[float, bounded(0.0, 1e3), NotBool] = Field(
        0.0, description="standard deviation of x and y noise, m"
    )
    heading_std: Annotated[float, bounded(0.0, 1e3), NotBool] = Field(
        0.0, description="standard deviation of heading noise, rad"
    )


class DynamicsPreset(NamedTuple):
    """A published parameter set θ1..θ6 of the velocity-input model of Martins et al. (2008)."""

    theta: tuple[float, float, float, float, float, float]
    robot: str
    source: str


#: Named parameter sets of the velocity loop, with their provenance. No set identified on a
#: Pioneer 3-AT is published; both are Pioneer 3-DX sets.
ROBOT_PRESETS: dict[str, DynamicsPreset] = {
    "p3dx-aurora": DynamicsPreset(
        (0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590),
        "Pioneer 3-DX",
        "F. N. Martins, A. S. Brandão (2018), the set used by the AuRoRA group at UFES",
    ),
    "p3dx-laser": DynamicsPreset(
        (0.2604, 0.2509, -0.0005, 0.9965, 0.0026, 1.0768),
        "Pioneer 3-DX carrying a laser scanner",
        "F. N. Martins, W. C. Celeste, R. Carelli, M. Sarcinelli-Filho, T. F. Bastos-Filho, "
        "Control Engineering Practice 16 (2008) 1354-1363",
    ),
}
DEFAULT_PRESET: Final = "p3dx-aurora"
# The default set, by its old name (tests and older code).
P3DX_THETA = ROBOT_PRESETS[DEFAULT_PRESET].theta

_PRESET_HELP = "; ".join(
    f"{name}: {p.robot}, θ = [{', '.join(f'{v:g}' for v in p.theta)}] ({p.source})" for name, p in ROBOT_PRESETS.items()
)

Theta = Annotated[float, bounded(-1e3, 1e3), NotBool]
Theta6 = tuple[Theta, Theta, Theta, Theta, Theta, Theta]


class Pioneer3ATRobot(_Model):
    """Unicycle behind the velocity loop of Martins et al. (2008), robot speed limits, noise, delay.

    The velocity loop's parameters θ1..θ6 come from a named ``preset`` (see
    :data:`ROBOT_PRESETS`: both published sets are for a Pioneer 3-DX) or, with
    ``preset: custom``, from ``dynamics``. :attr:`theta` is the set in use.
    """

    model: Literal["pioneer3at"] = "pioneer3at"
    initial_pose: Pose = Field((0.0, 0.0, 0.0), description="(x m, y m, theta rad) at t = 0")
    preset: Literal["p3dx-aurora", "p3dx-laser", "custom"] = Field(
        DEFAULT_PRESET,
        description="published parameter set θ1..θ6 of the velocity loop, or custom (then give "
        f"dynamics). {_PRESET_HELP}",
    )
    dynamics: Theta6 | None = Field(
        None,
        description="θ1..θ6 of the velocity-input model (θ1, θ2 > 0), with preset: custom; null: the preset's values",
    )
    v_limit: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        0.7, description="robot's own maximum |u|, m/s (datasheet)"
    )
    w_limit: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        math.radians(140.0), description="robot's own maximum |omega|, rad/s (datasheet 140 deg/s)"
    )
    substeps: Annotated[int, Field(ge=1, le=10_000), NotBool] = Field(20, description="RK4 steps per sample T0")
    delay_samples: Annotated[int, Field(ge=0, le=1000), NotBool] = Field(0, description="command delay, whole samples")
    noise: OdometryNoise = Field(default_factory=OdometryNoise)

    @model_validator(mode="before")
    @classmethod
    def _preset_of_dynamics(cls, data: Any) -> Any:
        # A spec written before presets existed gives `dynamics` alone: a published set means
        # that preset, other values mean custom. A named preset with its own values repeated
        # is that preset.
        if not isinstance(data, dict) or data.get("dynamics") is None:
            return data
        try:
            given = tuple(float(v) for v in data["dynamics"])
        except (TypeError, ValueError):
            return data  # the field validation says what is wrong
        named = next((n for n, p in ROBOT_PRESETS.items() if p.theta == given), None)
        preset = data.get("preset")
        if preset is None:
            return {**data, "preset": named or "custom", **({"dynamics": None} if named else {})}
        if named is not None and preset == named:
            return {**data, "dynamics": None}
        return data

    @model_validator(mode="after")
    def _positive_inertias(self) -> "Pioneer3ATRobot":
        if self.preset == "custom":
            if self.dynamics is None:
                raise ValueError("preset custom needs dynamics: [θ1, θ2, θ3, θ4, θ5, θ6]")
        elif self.dynamics is not None:
            raise ValueError(
                f"dynamics is given with preset {self.preset}, which fixes θ1..θ6; remove "
                f"dynamics, or set preset: custom to use these values"
            )
        if self.theta[0] <= 0 or self.theta[1] <= 0:
            raise ValueError("dynamics: theta1 and theta2 must be > 0 (they divide the model)")
        return self

    @property
    def theta(self) -> tuple[float, float, float, float, float, float]:
        """θ1..θ6 in use: the preset's, or ``dynamics`` with preset custom."""
        if self.dynamics is not None:
            return tuple(float(v) for v in self.dynamics)  # type: ignore[return-value]
        return ROBOT_PRESETS[self.preset].theta


# --- skid-steer robot (robot.model: skid-steer) ---
# The instantaneous-centre-of-rotation (ICR) kinematics of a four-wheel skid-steer robot, with
# the parameters Wang, Wu, Liang, Han, Chen and Zhao identified on a Pioneer P3-AT (Sensors
# 15(5), 2015, 9681-9702), behind the same velocity loop as pioneer3at. The plant is
# trapctl.robot.SkidSteerPlant; docs/robot.md (section skid-steer) says what is simulated and
# where each number comes from.

__all__ += ["SkidPreset", "SKID_PRESETS", "SkidSteerRobot"]


class SkidPreset(NamedTuple):
    """A published parameter set of the skid-steer ICR model: track width and fitted χ(λ)."""

    track_width: float  # B, m
    chi_fit: tuple[float, float]  # (a, b) of χ(λ) = 1 + a / (1 + b·√|λ|)
    robot: str
    source: str


#: Named parameter sets of the skid-steer model, with their provenance.
SKID_PRESETS: dict[str, SkidPreset] = {
    "p3at-wang2015": SkidPreset(
        0.40,
        (0.4728, 0.0538),
        "Pioneer P3-AT on a tiled laboratory floor, 0.1-0.5 m/s",
        "T. Wang, Y. Wu, J. Liang, C. Han, J. Chen, Q. Zhao, Sensors 15(5) (2015) 9681-9702: "
        "track width B from Table 1, χ(λ) = 1 + a/(1 + b√λ) eq. (45), fitted to Table 3",
    ),
}
DEFAULT_SKID_PRESET: Final = "p3at-wang2015"
#: θ of a robot whose command reaches the drive directly (``preset: none``): the plant never
#: reads it; with zero rates the checks of the loop's integration have nothing to refuse.
NO_LOOP_THETA: Final = (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)

_SKID_HELP = "; ".join(
    f"{name}: {p.robot}, B = {p.track_width:g} m, a = {p.chi_fit[0]:g}, b = {p.chi_fit[1]:g} ({p.source})"
    for name, p in SKID_PRESETS.items()
)
Track = Annotated[float, bounded(0.01, 100.0), NotBool]  # m: a track width
FitCoefficient = Annotated[float, bounded(0.0, 100.0), NotBool]


class SkidSteerRobot(Pioneer3ATRobot):
    """A skid-steer robot: the ICR model of Wang et al. (2015) behind pioneer3at's velocity loop.

    The command (V, W), after the delay, passes the velocity loop of ``preset`` (as for
    pioneer3at, or ``none``), whose output (u, ω_w) the firmware turns into track speeds
    v_r,l = u ± ω_w·B_fw/2. The robot moves by the ICR model: forward speed (v_l + v_r)/2 and
    turn rate (v_r − v_l)/(χ·B), with the ICR coefficient χ ≥ 1 from the fit χ(λ) of the path
    curvature variable λ = (v_r + v_l)/(v_r − v_l) (``icr_preset``, ``chi_fit``) or constant
    (``chi``). Limits, substeps, delay and noise are pioneer3at's.
    """

    model: Literal["skid-steer"] = "skid-steer"  # type: ignore[assignment]
    preset: Literal["p3dx-aurora", "p3dx-laser", "custom", "none"] = Field(  # type: ignore[assignment]
        DEFAULT_PRESET,
        description="the velocity loop in front of the drive, as for pioneer3at: a published set "
        f"θ1..θ6, custom (then give dynamics), or none (the command, held over the sample, sets the "
        f"track speeds directly). {_PRESET_HELP}",
    )
    icr_preset: Literal["p3at-wang2015"] = Field(
        DEFAULT_SKID_PRESET,
        description=f"published parameter set of the ICR model (track width B, fit a, b of χ(λ)). {_SKID_HELP}",
    )
    track_width: Track | None = Field(
        None, description="B, the distance between the left and right wheels, m; null: the icr_preset's"
    )
    chi_fit: tuple[FitCoefficient, FitCoefficient] | None = Field(
        None,
        description="(a, b) of the ICR coefficient χ(λ) = 1 + a/(1 + b·√|λ|), λ = (v_r + v_l)/(v_r − v_l) "
        "the path curvature variable (turn radius λ·χ·B/2); null: the icr_preset's",
    )
    chi: Annotated[float, bounded(1.0, 100.0), NotBool] | None = Field(
        None,
        description="a constant ICR coefficient χ (effective track χ·B; 1: no skid, the unicycle) instead "
        "of the fit χ(λ); null: the fit",
    )
    firmware_track: Track | None = Field(
        None,
        description="the track width the firmware turns W into track speeds with, m (v_r,l = u ± ω·B_fw/2); "
        "null: track_width (a firmware that assumes no skid)",
    )

    @model_validator(mode="after")
    def _positive_inertias(self) -> "SkidSteerRobot":
        if self.preset == "none":
            if self.dynamics is not None:
                raise ValueError(
                    "dynamics is given with preset none (no velocity loop); remove dynamics, or set preset: custom"
                )
            return self
        super()._positive_inertias()  # type: ignore[operator]  # the validator, as a method
        return self

    @property
    def theta(self) -> tuple[float, float, float, float, float, float]:
        """θ1..θ6 of the velocity loop in use (:data:`NO_LOOP_THETA` with preset none)."""
        return NO_LOOP_THETA if self.preset == "none" else super().theta

    @property
    def track(self) -> float:
        """B in use, m: ``track_width``, or the icr_preset's."""
        return SKID_PRESETS[self.icr_preset].track_width if self.track_width is None else float(self.track_width)

    @property
    def fit(self) -> tuple[float, float]:
        """(a, b) of χ(λ) in use: ``chi_fit``, or the icr_preset's."""
        if self.chi_fit is None:
            return SKID_PRESETS[self.icr_preset].chi_fit
        return (float(self.chi_fit[0]), float(self.chi_fit[1]))

    @property
    def track_firmware(self) -> float:
        """B_fw in use, m: ``firmware_track``, or :attr:`track`."""
        return self.track if self.firmware_track is None else float(self.firmware_track)


# --- physics robot (robot.model: mujoco) ---
# A Pioneer 3-AT as a rigid body on four wheels in the MuJoCo engine: the geometry and masses of
# the robot's public description, velocity servos on the wheels, soft tyre contacts with a
# ground friction. The plant is trapctl.physics.MujocoPlant; docs/robot.md (section mujoco) says
# what is simulated and where each number comes from.

__all__ += ["GroundPreset", "GROUND_PRESETS", "Ground", "P3AT_BODY", "MujocoRobot"]


class GroundPreset(NamedTuple):
    """A tyre-on-ground sliding friction coefficient with its provenance."""

    friction: float
    source: str


#: Named grounds: the sliding friction coefficient μ between the tyres and the floor.
GROUND_PRESETS: dict[str, GroundPreset] = {
    "concrete": GroundPreset(
        0.8,
        "rubber on dry concrete, within the 0.6-0.85 of the Engineering ToolBox's table of friction coefficients",
    ),
    "carpet": GroundPreset(0.5, "an assumption: no published tyre-on-carpet coefficient was found"),
    "grass": GroundPreset(
        0.35, "an assumption: no published coefficient for small tyres on grass; the ground stays rigid"
    ),
}
DEFAULT_GROUND: Final = "concrete"
_GROUND_HELP = "; ".join(f"{name}: μ = {g.friction:g} ({g.source})" for name, g in GROUND_PRESETS.items())


class Ground(_Model):
    """The floor under a physics robot: a rigid plane and its friction with the tyres."""

    preset: Literal["concrete", "carpet", "grass"] = Field(
        DEFAULT_GROUND, description=f"named ground, its sliding friction μ. {_GROUND_HELP}"
    )
    friction: Annotated[float, bounded(0.0, 10.0, gt=True), NotBool] | None = Field(
        None, description="sliding friction coefficient μ of tyre on ground; null: the preset's"
    )

    @property
    def mu(self) -> float:
        """μ in use: ``friction``, or the preset's."""
        return GROUND_PRESETS[self.preset].friction if self.friction is None else float(self.friction)


class _Body(NamedTuple):
    """The Pioneer 3-AT's published geometry and masses (docs/robot.md#mujoco)."""

    size: tuple[float, float, float]  # overall length, width, height, m
    base_mass: float  # kg
    base_inertia: tuple[float, float, float]  # about the base's centre of mass, kg m²
    base_com_height: float  # m above the ground
    wheel_radius: float  # m
    wheel_width: float  # m
    wheel_mass: float  # kg
    wheel_inertia: tuple[float, float]  # about the axle, about a diameter, kg m²
    axles: tuple[float, float]  # x of the front and rear axles, m
    wheel_y: float  # |y| of the wheels' centres, m


#: From the manufacturer's data (size) and the P3-AT URDF of the public amr-ros-config
#: repository (masses, inertias, axle and wheel positions).
P3AT_BODY: Final = _Body(
    size=(0.508, 0.497, 0.277),
    base_mass=21.5,
    base_inertia=(0.3338, 0.4783, 0.3338),
    base_com_height=0.177,
    wheel_radius=0.111,
    wheel_width=0.075,
    wheel_mass=1.2,
    wheel_inertia=(0.015218160428, 0.012411765597),
    axles=(0.135, -0.134),
    wheel_y=0.197,
)


class MujocoRobot(_Model):
    """A Pioneer 3-AT simulated as a rigid body on four wheels by the MuJoCo physics engine.

    The command (V, W), after ``delay_samples``, is clipped to the robot's own limits and turned
    into wheel speeds as the firmware does (v_l,r = V ∓ W·B/2 over the wheel radius, B
    ``firmware_track``); a PI speed servo on each wheel (``servo_kp``, ``servo_kv``, torque limit
    ``wheel_torque``) drives the wheels in left and right pairs, and the robot moves by the
    tyres' soft contacts with the ground (``ground``). ``timestep``, ``solver`` and
    ``integrator`` are the engine's.
    """

    model: Literal["mujoco"] = "mujoco"
    initial_pose: Pose = Field((0.0, 0.0, 0.0), description="(x m, y m, theta rad) at t = 0")
    ground: Ground = Field(default_factory=Ground)
    v_limit: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        0.7, description="robot's own maximum |V| the firmware accepts, m/s (datasheet)"
    )
    w_limit: Annotated[float, bounded(0.0, 1e3, gt=True), NotBool] = Field(
        math.radians(140.0), description="robot's own maximum |W| the firmware accepts, rad/s (datasheet 140 deg/s)"
    )
    firmware_track: Track = Field(
        2 * P3AT_BODY.wheel_y,
        description="the track B the firmware turns W into wheel speeds with, m (v_r,l = V ± W·B/2); "
        "default: the distance between the wheels' centres",
    )
    servo_kp: Annotated[float, bounded(0.0, 1e5, gt=True), NotBool] = Field(
        90.0,
        description="each wheel's PI speed servo: torque per radian of lag behind the integrated speed set "
        "point, N·m/rad (an assumption, see docs/robot.md#mujoco)",
    )
    servo_kv: Annotated[float, bounded(0.0, 1e4), NotBool] = Field(
        6.0, description="each wheel's servo damping, N·m·s/rad (an assumption, see docs/robot.md#mujoco)"
    )
    wheel_torque: Annotated[float, bounded(0.0, 1e4, gt=True), NotBool] = Field(
        5.0, description="each wheel's largest motor torque, N·m (an assumption, see docs/robot.md#mujoco)"
    )
    timestep: Annotated[float, bounded(1e-5, 0.025), NotBool] = Field(
        0.01,
        description="the engine's step, s (a whole number of steps per sample_time; <= 0.025 s, half the "
        "tyres' contact time constant); 0.01 s with RK4 changes the paper's ISEs by < 0.01 % against 0.005 s",
    )
    solver: Literal["Newton", "CG", "PGS"] = Field("Newton", description="the engine's constraint solver")
    integrator: Literal["RK4", "implicitfast", "implicit", "Euler"] = Field(
        "RK4",
        description="the engine's integrator: RK4 (4th order; the default), or the first-order implicitfast, "
        "implicit, Euler (these need a step of 0.5 ms or less for the same ISE to 0.1 %)",
    )
    delay_samples: Annotated[int, Field(ge=0, le=1000), NotBool] = Field(0, description="command delay, whole samples")
    noise: OdometryNoise = Field(default_factory=OdometryNoise)


def physics_steps(robot: MujocoRobot, sample_time: float) -> int:
    """Engine steps per sample T0, ``round(T0 / timestep)``."""
    return max(1, round(sample_time / robot.timestep))


__all__ += ["physics_steps", "servo_rate"]


#: Rotor inertia reflected to each wheel's axle, kg m² (an assumption of the order of a small DC
#: motor's through a ~50:1 gearbox); the physics plant adds it to the wheel's own.
WHEEL_ARMATURE: Final = 0.01

__all__ += ["WHEEL_ARMATURE"]


def servo_rate(robot: MujocoRobot) -> float:
    """The fastest rate of a wheel's servo off the ground, 1/s: the largest |s| of J s² + kv s + kp = 0."""
    j = P3AT_BODY.wheel_inertia[0] + WHEEL_ARMATURE
    disc = robot.servo_kv**2 - 4.0 * j * robot.servo_kp
    if disc >= 0.0:
        return (robot.servo_kv + math.sqrt(disc)) / (2.0 * j)
    return math.sqrt(robot.servo_kp / j)


def _check_timestep(robot: MujocoRobot, sample_time: float) -> None:
    """Refuse an engine step that does not divide the sample time (the command changes only at
    samples), or that RK4 cannot integrate a free wheel's servo with."""
    n = sample_time / robot.timestep
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise field_error(
            "robot.timestep",
            f"{robot.timestep:g} s does not divide sample_time {sample_time:g} s into whole steps; "
            f"choose e.g. {sample_time / max(1, round(n)):g} s",
        )
    rate = servo_rate(robot)
    if robot.integrator == "RK4" and robot.timestep * rate > RK4_LIMIT:
        raise field_error(
            "robot.timestep",
            f"{robot.timestep:g} s is too long for RK4 with the wheels' servo (rate {rate:.3g} 1/s off the "
            f"ground); take at most {RK4_LIMIT / rate:.3g} s, or lower robot.servo_kp",
        )


RK4_LIMIT = 2.5  # h·|λ| below RK4's stability bound on the real axis (2.785), with a margin


def _check_rk4(robot: Pioneer3ATRobot, sample_time: float) -> None:
    """Refuse dynamics too fast for the RK4 step T0/substeps (the run would blow up to NaN).

    The rate is a bound on the Jacobian of the velocity model over |u| <= v_limit and
    |ω| <= w_limit (row sums): θ4/θ1 and 2|θ3/θ1|·w_limit for u̇, θ6/θ2 + |θ5/θ2|·(v_limit +
    w_limit) for ω̇.
    """
    t1, t2, t3, t4, t5, t6 = robot.theta
    rate = max(
        abs(t4 / t1) + 2 * abs(t3 / t1) * robot.w_limit, abs(t6 / t2) + abs(t5 / t2) * (robot.v_limit + robot.w_limit)
    )
    h = sample_time / robot.substeps
    if h * rate > RK4_LIMIT:
        need = math.ceil(sample_time * rate / RK4_LIMIT)
        hint = (
            f"raise robot.substeps to at least {need}"
            if need <= 10_000
            else "check robot.dynamics (theta1, theta2 are inertias, ~0.1-1)"
        )
        raise field_error(
            "robot.dynamics",
            f"the velocity loop (rate {rate:.3g} 1/s) is too fast for "
            f"{robot.substeps} RK4 substeps per sample of {sample_time:g} s; {hint}",
        )


Robot = Annotated[KinematicRobot | Pioneer3ATRobot | SkidSteerRobot | MujocoRobot, Field(discriminator="model")]

# --- experiment ----------------------------------------------------------------------------

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
MAX_SAMPLES = 10_000_000


class Experiment(_Model):
    """One closed-loop experiment (docs/architecture.md#experiment-spec)."""

    name: Annotated[str, Field(pattern=NAME_PATTERN)] = Field(
        "experiment", description="run name: letters, digits, '.', '_', '-' (no '/')"
    )
    sample_time: Annotated[float, Field(ge=1e-6, allow_inf_nan=False), NotBool] = Field(
        0.1, description="T0, s (>= 1 µs: the log times samples in whole nanoseconds)"
    )
    duration: Annotated[float, bounded(0.0, MAX_DURATION, gt=True), NotBool] = Field(
        90.0, description="simulated time, s (>= sample_time; <= 4.2e9 s, the log's 32-bit seconds)"
    )
    limits: Limits = Field(default_factory=Limits)
    trajectory: Trajectory = Field(default_factory=CircleTrajectory)
    controller: Controller = Field(default_factory=C1Controller)
    robot: Robot = Field(default_factory=Pioneer3ATRobot)
    seed: Annotated[int, Field(ge=0, le=2**63 - 1), NotBool] = Field(0, description="seed of every random source")

    @model_validator(mode="before")
    @classmethod
    def _variant_case(cls, data: Any) -> Any:
        """``C1`` as the paper, the reports and the figures write it: the variant ``c1``."""
        if isinstance(data, dict):
            ctrl = data.get("controller")
            tag = ctrl.get("variant") if isinstance(ctrl, dict) else None
            if isinstance(ctrl, dict) and isinstance(tag, str) and tag.lower() in _BUILTIN_VARIANT_NAMES - {tag}:
                data = {**data, "controller": {**ctrl, "variant": tag.lower()}}
        return data

    @model_validator(mode="after")
    def _duration(self) -> "Experiment":
        if self.duration < self.sample_time:
            raise ValueError("duration must be >= sample_time")
        if self.duration / self.sample_time > MAX_SAMPLES:
            raise ValueError(f"duration / sample_time exceeds {MAX_SAMPLES} samples")
        period = getattr(self.trajectory, "period", None)
        if period is not None and period < 2 * self.sample_time:
            raise field_error(
                "trajectory.period",
                f"{period:g} s is shorter than two samples "
                f"(2 sample_time = {2 * self.sample_time:g} s): the eight would be aliased",
            )
        if isinstance(self.robot, Pioneer3ATRobot):
            _check_rk4(self.robot, self.sample_time)
        if isinstance(self.robot, MujocoRobot):
            _check_timestep(self.robot, self.sample_time)
        if isinstance(self.trajectory, CsvTrajectory) and not self.trajectory.loop:
            csv = self.trajectory.path
            if self.duration > csv.t_end * (1.0 + 1e-12) + 1e-9:
                raise field_error(
                    "trajectory.file",
                    f"{csv.source}:{csv.last_line}: the path ends at t = {csv.t_end:g} s (this row), before the "
                    f"run does (duration {self.duration:g} s); shorten duration, or set trajectory.loop: true "
                    f"for a closed path",
                )
        return self

    @property
    def n_samples(self) -> int:
        """Number of control steps N; the trace holds samples n = 0 .. N."""
        return int(math.floor(self.duration / self.sample_time + 1e-9))


# --- the unions' tags ----------------------------------------------------------------------


@functools.cache  # a pure function of the models, asked once per override (a sweep: per point)
def union_tags() -> dict[str, tuple[str, tuple[str, ...]]]:
    """For each discriminated block: its tag key and the allowed tags (read-only)."""
    import typing

    out: dict[str, tuple[str, tuple[str, ...]]] = {}
    for block, key in (("trajectory", "type"), ("controller", "variant"), ("robot", "model")):
        union = Experiment.model_fields[block].annotation
        members = typing.get_args(union)
        out[block] = (key, tuple(tag for m in members for tag in tags_of(m, key)))
    return out


def typing_members(block: str) -> tuple[type[BaseModel], ...]:
    """The models of the discriminated union of ``block`` (trajectory, controller, robot)."""
    import typing

    return tuple(typing.get_args(Experiment.model_fields[block].annotation))


def builtin_variants() -> tuple[str, ...]:
    """The built-in controller variants (no plugins, no custom)."""
    return tuple(t for m in typing_members("controller") if m is not PluginController for t in tags_of(m, "variant"))


def controller_variants() -> tuple[str, ...]:
    """Every variant a spec may name: the built-ins, the plugins installed when trapctl
    started, and custom."""
    return union_tags()["controller"][1]


def spec_models() -> SpecModels:
    """The spec's models as :mod:`trapctl.spec.messages` words their problems."""
    return SpecModels(Experiment, union_tags(), typing_members)
