"""Reference trajectories: circle, square, figure eight, line, waypoints, a CSV file (docs/architecture.md#data-flow, #control-law).

Every trajectory is evaluated at any times by :func:`reference_at`, in closed form (a CSV
file: its cubic spline, built once when the spec was validated); the controller consumes it
sampled at t_n = n·T0 through :func:`sample_reference`.

Conventions (docs/architecture.md#control-law):

- Sample times are ``np.arange(n_last + 1) * T0``, computed from integers, never by
  accumulating T0, so t_n is the same number however long the run.
- The heading θ_ref is *unwrapped* (continuous in time, never reduced to (−π, π]); it is
  computed analytically wherever possible, not by ``np.unwrap`` of samples.
- Polylines (square, waypoints) have abrupt corners. The reference is right-continuous: at a
  corner time t_c the new side is already in use, and a time within :data:`CORNER_TOL` seconds
  before t_c counts as the corner itself, so a corner that falls on a sample instant up to
  float rounding (e.g. 40·0.1 s for side 2 m at 0.5 m/s) already uses the new side. At a corner
  θ_ref jumps by the turn angle; W_ref stays 0 there and the jump is counted in
  ``discontinuities`` instead (the turn would need an unbounded W).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trapctl.plugins import PluginError
from trapctl.spec import (
    CircleTrajectory,
    CsvTrajectory,
    EightTrajectory,
    LineTrajectory,
    PluginTrajectory,
    SquareTrajectory,
    WaypointsTrajectory,
)

__all__ = [
    "CORNER_TOL",
    "ReferenceSamples",
    "Admissibility",
    "sample_reference",
    "reference_at",
    "admissibility",
    "path_points",
    "corner_count",
    "period",
]

FloatArray = NDArray[np.float64]
AnyTrajectory = (
    CircleTrajectory
    | SquareTrajectory
    | EightTrajectory
    | LineTrajectory
    | WaypointsTrajectory
    | CsvTrajectory
    | PluginTrajectory
)
RefTuple = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]

#: Time tolerance of the right-continuous corner rule, s (docs/architecture.md#control-law).
CORNER_TOL = 1e-9

# A corner whose turn is below this is a collinear waypoint, not a heading jump, rad.
_TURN_EPS = 1e-12

# Slack in the admissibility comparisons, so a reference exactly at a limit passes despite
# float rounding of V = hypot(...) and similar (m/s or rad/s).
_LIMIT_SLACK = 1e-12


@dataclass(frozen=True, eq=False)
class ReferenceSamples:
    """The reference at the sample instants t_n = n·T0, n = 0 .. n_last (inclusive).

    Attributes
    ----------
    t : sample times n·T0 from integers, s
    x, y : reference position, m
    theta : reference heading, unwrapped (continuous), rad
    v : reference speed V_ref ≥ 0, m/s
    w : reference angular velocity W_ref, rad/s (0 at corners; see ``discontinuities``)
    discontinuities : number of heading jumps (corners) at times in (0, t_last]
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    v: FloatArray
    w: FloatArray
    discontinuities: int

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class Admissibility:
    """Whether a sampled reference can be tracked within the limits of eq. (23).

    Attributes
    ----------
    max_v : max |V_ref| over the samples, m/s
    max_abs_w : max |W_ref| over the samples, rad/s
    discontinuities : number of corners (heading jumps) in the sampled span
    admissible : ``max_v <= v_max``, ``max_abs_w <= w_max`` and no corners
    message : one human-readable line saying which limits hold and which do not
    """

    max_v: float
    max_abs_w: float
    discontinuities: int
    admissible: bool
    message: str


# --- helpers -------------------------------------------------------------------------------


def _wrap(angle: FloatArray | float) -> FloatArray | float:
    """Angle mapped to (−π, π], rad (a U-turn counts as a left turn of +π)."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def _direction_sign(direction: str) -> float:
    return 1.0 if direction == "ccw" else -1.0


@dataclass(frozen=True)
class _Polyline:
    """Segments of a waypoint path: vertices, unit directions, unwrapped headings, timing."""

    vertices: FloatArray  # (M + 1, 2): segment j runs from vertices[j] to vertices[j + 1], m
    units: FloatArray  # (M, 2): unit direction of each segment
    headings: FloatArray  # (M,): unwrapped heading of each segment within the first lap, rad
    t_start: FloatArray  # (M + 1,): time at which segment j starts; t_start[M] = lap time, s
    turns: FloatArray  # (M,): heading jump entering segment j (turns[0]: closing corner, loop only)
    lap_turn: float  # heading gained over one lap including the closing corner (loop), rad
    speed: float
    loop: bool


def _polyline(traj: WaypointsTrajectory) -> _Polyline:
    pts = np.asarray(traj.points, dtype=np.float64)
    if traj.loop:
        pts = np.vstack([pts, pts[:1]])
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    units = seg / lengths[:, None]
    raw = np.arctan2(seg[:, 1], seg[:, 0])
    turns = np.zeros_like(raw)
    turns[1:] = _wrap(np.diff(raw))
    headings = raw[0] + np.cumsum(turns)
    lap_turn = 0.0
    if traj.loop:
        turns[0] = float(_wrap(raw[0] - raw[-1]))
        lap_turn = float(headings[-1] - headings[0] + turns[0])
    t_start = np.concatenate([[0.0], np.cumsum(lengths)]) / traj.speed
    return _Polyline(pts, units, headings, t_start, turns, lap_turn, float(traj.speed), traj.loop)


def _square_as_waypoints(traj: SquareTrajectory) -> WaypointsTrajectory:
    """The square's four corners as a looped waypoint path (used only for drawing)."""
    s = _direction_sign(traj.direction)
    corners = [np.array(traj.start, dtype=np.float64)]
    for k in range(3):
        h = traj.heading + s * (np.pi / 2) * k
        corners.append(corners[-1] + traj.side * np.array([math.cos(h), math.sin(h)]))
    return WaypointsTrajectory(points=[(float(c[0]), float(c[1])) for c in corners], speed=traj.speed, loop=True)


# --- closed forms --------------------------------------------------------------------------


def _circle(traj: CircleTrajectory, t: FloatArray) -> RefTuple:
    s = _direction_sign(traj.direction)
    r, h = traj.radius, traj.heading
    # The centre lies to the left of the initial heading for ccw, to the right for cw.
    cx = traj.start[0] - s * r * math.sin(h)
    cy = traj.start[1] + s * r * math.cos(h)
    theta = h + s * (traj.speed / r) * t
    x = cx + s * r * np.sin(theta)
    y = cy - s * r * np.cos(theta)
    v = np.full(t.shape, float(traj.speed))
    w = np.full(t.shape, s * traj.speed / r)
    return x, y, theta, v, w


def _square(traj: SquareTrajectory, t: FloatArray) -> RefTuple:
    s = _direction_sign(traj.direction)
    side, speed = traj.side, traj.speed
    t_side = side / speed
    # Right-continuous side index, the tolerance taken in time (docs/architecture.md#control-law).
    k = np.floor((t + CORNER_TOL) / t_side)
    # Four corners and unit directions computed once; k mod 4 picks them, so the path closes
    # exactly however many laps are asked for.
    dirs = np.array(
        [[math.cos(traj.heading + s * (np.pi / 2) * j), math.sin(traj.heading + s * (np.pi / 2) * j)] for j in range(4)]
    )
    corners = np.empty((4, 2))
    corners[0] = traj.start
    for i in range(1, 4):
        corners[i] = corners[i - 1] + side * dirs[i - 1]
    j = np.mod(k, 4).astype(np.intp)
    along = np.clip((t - k * t_side) * speed, 0.0, side)  # distance along the current side, m
    x = corners[j, 0] + along * dirs[j, 0]
    y = corners[j, 1] + along * dirs[j, 1]
    theta = traj.heading + s * (np.pi / 2) * k
    return x, y, theta, np.full(t.shape, float(speed)), np.zeros(t.shape)


def _eight_rates(traj: EightTrajectory, t: FloatArray) -> tuple[FloatArray, ...]:
    om = 2.0 * np.pi / traj.period
    a, b = traj.amplitude_x, traj.amplitude_y
    ph = om * t
    xd = a * om * np.cos(ph)
    yd = 2.0 * b * om * np.cos(2.0 * ph)
    return ph, xd, yd


def _eight(traj: EightTrajectory, t: FloatArray) -> RefTuple:
    om = 2.0 * np.pi / traj.period
    a, b = traj.amplitude_x, traj.amplitude_y
    ph, xd, yd = _eight_rates(traj, t)
    x = traj.start[0] + a * np.sin(ph)
    y = traj.start[1] + b * np.sin(2.0 * ph)
    v = np.hypot(xd, yd)  # never 0: xd = 0 forces cos 2ph = -1, so yd != 0
    # Curvature numerator xd*ydd - yd*xdd simplifies to -2 A B om^3 sin(ph) (2 cos^2(ph) + 1):
    # the right lobe (sin ph > 0) turns clockwise, the left lobe counter-clockwise.
    cos_ph = np.cos(ph)
    w = -2.0 * a * b * om**3 * np.sin(ph) * (2.0 * cos_ph**2 + 1.0) / v**2
    # The continuous heading starts at a0 = atan2(2B, A) in (0, pi/2), turns by -(pi + 2 a0)
    # over the right lobe and back over the left one (turning number 0), so it stays in
    # [-pi - a0, a0], a window narrower than 2 pi: reducing atan2 into (a0 - 2 pi, a0] is the
    # exact unwrapping, for any times, sorted or not.
    a0 = math.atan2(2.0 * b, a)
    theta = a0 - np.mod(a0 - np.arctan2(yd, xd), 2.0 * np.pi)
    return x, y, theta, v, w


def _line(traj: LineTrajectory, t: FloatArray) -> RefTuple:
    c, s = math.cos(traj.heading), math.sin(traj.heading)
    d = traj.speed * t
    return (
        traj.start[0] + c * d,
        traj.start[1] + s * d,
        np.full(t.shape, float(traj.heading)),
        np.full(t.shape, float(traj.speed)),
        np.zeros(t.shape),
    )


def _waypoints(traj: WaypointsTrajectory, t: FloatArray) -> RefTuple:
    pl = _polyline(traj)
    m = pl.units.shape[0]
    t_lap = float(pl.t_start[-1])
    if pl.loop:
        lap = np.floor((t + CORNER_TOL) / t_lap)
        local = t - lap * t_lap
    else:
        lap = np.zeros(t.shape)
        local = t
    j = np.clip(np.searchsorted(pl.t_start, local + CORNER_TOL, side="right") - 1, 0, m - 1)
    seg_time = np.diff(pl.t_start)
    tau = np.clip(local - pl.t_start[j], 0.0, seg_time[j])  # time into segment j, s
    x = pl.vertices[j, 0] + pl.speed * tau * pl.units[j, 0]
    y = pl.vertices[j, 1] + pl.speed * tau * pl.units[j, 1]
    theta = pl.headings[j] + lap * pl.lap_turn
    v = np.full(t.shape, pl.speed)
    if not pl.loop:
        # Past the last point the reference waits there (right-continuous like a corner).
        stopped = local + CORNER_TOL >= t_lap
        x = np.where(stopped, pl.vertices[-1, 0], x)
        y = np.where(stopped, pl.vertices[-1, 1], y)
        v = np.where(stopped, 0.0, v)
    return x, y, theta, v, np.zeros(t.shape)


def _csv(traj: CsvTrajectory, t: FloatArray) -> RefTuple:
    """The spline through the file's rows (C2: v and ω are continuous).

    v = |p'|, ω = (x'y'' − y'x'')/|p'|² (or θ' with a theta column), θ unwrapped. With
    ``loop`` the spline is periodic and θ gains ``lap_turn`` per lap; without it the reference
    waits at the last row after the file's end (v = ω = 0), as an open waypoint path does.
    """
    csv = traj.path
    sp, t_end = csv.spline, csv.t_end
    flat = t.reshape(-1)
    if csv.loop:
        lap = np.floor(flat / t_end)
        local = flat - lap * t_end
    else:
        lap = np.zeros(flat.shape)
        local = np.clip(flat, 0.0, t_end)
    p, d1, d2 = sp(local), sp(local, 1), sp(local, 2)
    x, y = p[:, 0], p[:, 1]
    v = np.hypot(d1[:, 0], d1[:, 1])
    if csv.heading_column:
        theta = p[:, 2] + csv.lap_turn * flat / t_end
        w = d1[:, 2] + csv.lap_turn / t_end
    else:
        speed2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(speed2 > 0.0, (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed2, 0.0)
        # Unwrapped: the direction of p' within half a turn of its (unwrapped) value at the
        # knot that starts the interval, plus whole laps.
        assert csv.knot_heading is not None
        k = np.clip(np.searchsorted(sp.x, local, side="right") - 1, 0, sp.x.shape[0] - 1)
        h = csv.knot_heading[k]
        theta = h + _wrap(np.arctan2(d1[:, 1], d1[:, 0]) - h) + lap * csv.lap_turn
    if not csv.loop:
        outside = (flat < 0.0) | (flat > t_end)
        v = np.where(outside, 0.0, v)
        w = np.where(outside, 0.0, w)
    shape = t.shape
    return x.reshape(shape), y.reshape(shape), np.asarray(theta).reshape(shape), v.reshape(shape), w.reshape(shape)


_PLUGIN_IMPLS: dict[str, Any] = {}  # a trajectory plugin's built object, by its block as JSON


def _plugin_impl(traj: PluginTrajectory) -> Any:
    """The plugin object a trajectory block names, built once from its parameters."""
    key = traj.model_dump_json()
    impl = _PLUGIN_IMPLS.get(key)
    if impl is None:
        from trapctl import plugins

        loaded = (
            plugins.load_target(traj.target)
            if traj.target
            else plugins.load_entry_point(traj.type, plugins.TRAJECTORY_GROUP)
        )
        model = getattr(loaded.obj, "Params", None)
        try:
            impl = loaded.obj(model.model_validate(traj.params)) if model is not None else loaded.obj()
        except Exception as exc:
            raise PluginError(
                f"trajectory {_plugin_label(traj)}: building it failed: {type(exc).__name__}: {exc}"
            ) from None
        if not callable(getattr(impl, "at", None)):
            raise PluginError(f"trajectory {_plugin_label(traj)}: {type(impl).__name__} has no at(t) method")
        if len(_PLUGIN_IMPLS) >= 16:
            _PLUGIN_IMPLS.clear()
        _PLUGIN_IMPLS[key] = impl
    return impl


def _plugin_label(traj: PluginTrajectory) -> str:
    return f"{traj.type} ({traj.target})" if traj.target else traj.type


def _plugin(traj: PluginTrajectory, t: FloatArray) -> RefTuple:
    impl = _plugin_impl(traj)
    try:
        out = impl.at(t)
    except Exception as exc:
        raise PluginError(f"trajectory {_plugin_label(traj)}: at(t) raised {type(exc).__name__}: {exc}") from None
    if not (isinstance(out, (tuple, list)) and len(out) == 5):
        raise PluginError(
            f"trajectory {_plugin_label(traj)}: at(t) returned {type(out).__name__}; expected (x, y, theta, v, w)"
        )
    arrays = []
    for name, value in zip(("x", "y", "theta", "v", "w"), out):
        try:
            a = np.broadcast_to(np.asarray(value, dtype=np.float64), t.shape).copy()
        except (TypeError, ValueError):
            raise PluginError(
                f"trajectory {_plugin_label(traj)}: at(t)'s {name} is not a number array of t's shape {t.shape}"
            ) from None
        bad = ~np.isfinite(a)
        if bad.any():
            at = float(t.reshape(-1)[int(np.argmax(bad.reshape(-1)))])
            raise PluginError(f"trajectory {_plugin_label(traj)}: at(t)'s {name} is not finite at t = {at:g} s")
        arrays.append(a)
    return arrays[0], arrays[1], arrays[2], arrays[3], arrays[4]


_EVALUATORS: dict[type, Callable[[Any, FloatArray], RefTuple]] = {
    PluginTrajectory: _plugin,
    CircleTrajectory: _circle,
    SquareTrajectory: _square,
    EightTrajectory: _eight,
    LineTrajectory: _line,
    WaypointsTrajectory: _waypoints,
    CsvTrajectory: _csv,
}


def _evaluator(traj: AnyTrajectory) -> Callable[[Any, FloatArray], RefTuple]:
    try:
        return _EVALUATORS[type(traj)]
    except KeyError:
        raise TypeError(f"unknown trajectory type {type(traj).__name__}") from None


# --- public API ----------------------------------------------------------------------------


def reference_at(traj: AnyTrajectory, t: ArrayLike) -> RefTuple:
    """Evaluate a reference trajectory at arbitrary times (vectorised, closed form).

    Parameters
    ----------
    traj : one of the trajectory models of :mod:`trapctl.spec`
    t : times, s (any shape, any order; t ≥ 0 is the meaningful range)

    Returns
    -------
    x, y : reference position, m
    theta : reference heading, unwrapped, rad
    v : reference speed V_ref, m/s
    w : reference angular velocity W_ref, rad/s (0 on straight sides; corners are jumps of theta)

    Each array has the shape of ``t``. Corners are right-continuous with a tolerance of
    :data:`CORNER_TOL` seconds (see the module docstring).
    """
    tt = np.asarray(t, dtype=np.float64)
    return _evaluator(traj)(traj, tt)


def corner_count(traj: AnyTrajectory, t_last: float) -> int:
    """Number of heading jumps at times in (0, t_last] (right-continuous, CORNER_TOL slack).

    Parameters
    ----------
    traj : a trajectory model
    t_last : end of the span, s

    Returns
    -------
    int : corners of a square, or waypoints with a nonzero turn, reached by ``t_last``
    """
    if isinstance(traj, SquareTrajectory):
        return int(math.floor((t_last + CORNER_TOL) / (traj.side / traj.speed)))
    if isinstance(traj, WaypointsTrajectory):
        pl = _polyline(traj)
        jumps = np.abs(pl.turns) > _TURN_EPS
        interior = pl.t_start[1:-1][jumps[1:]]  # corners inside one lap, times from lap start
        if not pl.loop:
            return int(np.count_nonzero(interior <= t_last + CORNER_TOL))
        t_lap = float(pl.t_start[-1])
        laps = math.floor((t_last + CORNER_TOL) / t_lap)
        rest = t_last - laps * t_lap
        per_lap = int(np.count_nonzero(jumps))  # interior corners plus the closing one
        return laps * per_lap + int(np.count_nonzero(interior <= rest + CORNER_TOL))
    return 0


def sample_reference(traj: AnyTrajectory, sample_time: float, n_last: int) -> ReferenceSamples:
    """Sample a reference at t_n = n·T0 for n = 0 .. n_last (inclusive).

    Parameters
    ----------
    traj : a trajectory model
    sample_time : T0, s (> 0)
    n_last : index of the last sample (≥ 0); the result holds ``n_last + 1`` samples

    Returns
    -------
    ReferenceSamples
        Times from integers (``np.arange(n_last + 1) * T0``), never accumulated.
    """
    if not sample_time > 0:
        raise ValueError(f"sample_time must be > 0 s, got {sample_time}")
    if n_last < 0:
        raise ValueError(f"n_last must be >= 0, got {n_last}")
    t = np.arange(n_last + 1, dtype=np.int64) * np.float64(sample_time)
    x, y, theta, v, w = reference_at(traj, t)
    return ReferenceSamples(t, x, y, theta, v, w, corner_count(traj, float(t[-1])))


def admissibility(ref: ReferenceSamples, v_max: float, w_max: float) -> Admissibility:
    """Check the sampled reference against the velocity limits |V| ≤ v_max, |W| ≤ w_max.

    Parameters
    ----------
    ref : the sampled reference
    v_max : speed limit, m/s
    w_max : angular-velocity limit, rad/s

    Returns
    -------
    Admissibility
        ``admissible`` is True when both limits hold at every sample and the reference has no
        corners: a corner is a heading jump that no bounded W follows in one sample, so the
        controller will log infeasible samples there (docs/architecture.md#control-law).
    """
    max_v = float(np.max(np.abs(ref.v))) if len(ref) else 0.0
    max_w = float(np.max(np.abs(ref.w))) if len(ref) else 0.0
    v_ok = max_v <= v_max + _LIMIT_SLACK
    w_ok = max_w <= w_max + _LIMIT_SLACK
    n_c = ref.discontinuities
    parts = [
        f"max V_ref {max_v:.3f} m/s {'<=' if v_ok else '> (exceeds)'} v_max {v_max:g}",
        f"max |W_ref| {max_w:.3f} rad/s {'<=' if w_ok else '> (exceeds)'} w_max {w_max:g}",
        f"{n_c} corner{'' if n_c == 1 else 's'}" + (" (heading jumps: W_ref is unbounded there)" if n_c else ""),
    ]
    return Admissibility(max_v, max_w, n_c, v_ok and w_ok and n_c == 0, "; ".join(parts))


def period(traj: AnyTrajectory) -> float | None:
    """Time after which the path repeats, s; ``None`` for a line, an open waypoint path or an
    open CSV path."""
    if isinstance(traj, CircleTrajectory):
        return 2.0 * math.pi * traj.radius / traj.speed
    if isinstance(traj, SquareTrajectory):
        return 4.0 * traj.side / traj.speed
    if isinstance(traj, EightTrajectory):
        return float(traj.period)
    if isinstance(traj, WaypointsTrajectory) and traj.loop:
        return float(_polyline(traj).t_start[-1])
    if isinstance(traj, CsvTrajectory) and traj.loop:
        return traj.path.t_end
    if isinstance(traj, PluginTrajectory):
        rep = getattr(_plugin_impl(traj), "period", None)
        rep = rep() if callable(rep) else rep
        if rep is not None and not (isinstance(rep, (int, float)) and math.isfinite(rep) and rep > 0):
            raise PluginError(
                f"trajectory {_plugin_label(traj)}: period must be a number of seconds > 0 or None, got {rep!r}"
            )
        return None if rep is None else float(rep)
    return None


def _thin(points: FloatArray, max_points: int) -> FloatArray:
    if points.shape[0] <= max_points:
        return points
    keep = np.unique(np.linspace(0, points.shape[0] - 1, max_points).round().astype(np.intp))
    return points[keep]


def path_points(traj: AnyTrajectory, duration: float, max_points: int = 2000) -> FloatArray:
    """A polyline of the reference path over [0, duration], for drawing.

    Parameters
    ----------
    traj : a trajectory model
    duration : end of the span, s (≥ 0)
    max_points : most points returned (≥ 2)

    Returns
    -------
    ndarray, shape (k, 2)
        Points (x, y) in m. Polylines (line, square, waypoints) give their vertices exactly,
        including every corner reached, and the point reached at ``duration``. Smooth paths
        (circle, eight, a CSV file's spline) are sampled at ``max_points`` even times. A path that
        repeats (circle, square, eight, looped waypoints or CSV path) is drawn over at most one period,
        since later laps retrace it.
    """
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    duration = max(float(duration), 0.0)
    rep = period(traj)
    span = min(duration, rep) if rep is not None else duration
    if isinstance(traj, (CircleTrajectory, EightTrajectory, CsvTrajectory, PluginTrajectory)):
        x, y, *_ = reference_at(traj, np.linspace(0.0, span, max_points))
        return np.column_stack([x, y])
    if isinstance(traj, LineTrajectory):
        x, y, *_ = reference_at(traj, np.array([0.0, span]))
        return np.column_stack([x, y])
    wp = _square_as_waypoints(traj) if isinstance(traj, SquareTrajectory) else traj
    assert isinstance(wp, WaypointsTrajectory)
    pl = _polyline(wp)
    inside = pl.t_start < span
    ex, ey, *_ = reference_at(wp, np.array([span]))
    pts = np.vstack([pl.vertices[inside], [[float(ex[0]), float(ey[0])]]])
    if rep is not None and duration >= rep:
        pts[-1] = pl.vertices[0]  # close the lap exactly
    # Drop a repeated end point (duration exactly at a vertex) so no segment has zero length.
    keep = np.ones(pts.shape[0], dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 0.0, axis=1)
    return _thin(pts[keep], max_points)
