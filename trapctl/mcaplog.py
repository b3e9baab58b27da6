"""Trace ⇄ MCAP (DESIGN §6): a Foxglove-ready log that any MCAP reader can decode.

Every message is JSON (``message_encoding="json"``) described by a JSON Schema
(``schema encoding="jsonschema"``). The well-known Foxglove types are embedded under their
exact names from Foxglove's published definitions (``trapctl/schemas/foxglove.*.json``), so
the 3D panel recognises them; the trapctl types are plain ``"type": "object"`` schemas
without ``$ref``, so the plot panel can draw every field.

Rules that make the file reproducible and easy to replay:

- times are integer nanoseconds computed from the sample index, ``n * T0_ns`` with
  ``T0_ns = round(T0 * 1e9)``, never accumulated; ``log_time == publish_time`` is the sample's
  simulated time and every ``timestamp`` field equals it (the 3D panel looks transforms up by
  ``timestamp``); the message ``sequence`` is the sample index n;
- numbers are plain JSON numbers (``allow_nan=False``, Python floats only, compact separators,
  sorted keys), so the same Trace gives the same bytes;
- no wall-clock time anywhere (attachment ``create_time`` and ``log_time`` are 0).

Topics (each under an optional prefix such as ``/c1``, so several controllers can replay side
by side from one file) are listed in :data:`TOPIC_SCHEMAS`. The robot frame is
``base_link``, the reference frame ``reference``, both children of ``world`` on ``/tf``
(with a prefix ``/c1`` they are ``c1/base_link`` and ``c1/reference``).
"""

from __future__ import annotations

import heapq
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from trapctl import __version__
from trapctl.errors import LogError, OutputError, RunError, SpecError, TrapctlError
from trapctl.trace import TRACE_ARRAYS, Trace

__all__ = [
    "TF",
    "ROBOT_POSE",
    "REFERENCE_POSE",
    "REFERENCE_PATH",
    "ROBOT_BODY",
    "ROBOT_PATH",
    "ROBOT_STATE",
    "REFERENCE_STATE",
    "CONTROL",
    "TRACKING_ERROR",
    "LOG",
    "TOPIC_SCHEMAS",
    "FOXGLOVE_SCHEMAS",
    "WORLD_FRAME",
    "SPEC_METADATA",
    "SUMMARY_METADATA",
    "PREFIX_KEY",
    "TraceLogWriter",
    "write_trace",
    "read_trace",
    "read_metadata",
    "log_prefixes",
    "log_info",
    "schema_for",
    "frame_names",
    "ns_of",
]

# --- names: topics, schemas, frames, metadata (one place) ------------------------------------

TF = "/tf"
ROBOT_POSE = "/robot/pose"
REFERENCE_POSE = "/reference/pose"
REFERENCE_PATH = "/reference/path"
ROBOT_BODY = "/robot/body"
ROBOT_PATH = "/robot/path"
ROBOT_STATE = "/robot/state"
REFERENCE_STATE = "/reference/state"
CONTROL = "/control"
TRACKING_ERROR = "/tracking/error"
LOG = "/log"

FRAME_TRANSFORM = "foxglove.FrameTransform"
POSE_IN_FRAME = "foxglove.PoseInFrame"
POSES_IN_FRAME = "foxglove.PosesInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"
FOXGLOVE_LOG = "foxglove.Log"
FOXGLOVE_SCHEMAS = (FRAME_TRANSFORM, POSE_IN_FRAME, POSES_IN_FRAME, SCENE_UPDATE, FOXGLOVE_LOG)

ROBOT_STATE_SCHEMA = "trapctl.RobotState"
REFERENCE_STATE_SCHEMA = "trapctl.ReferenceState"
CONTROL_SCHEMA = "trapctl.Control"
TRACKING_ERROR_SCHEMA = "trapctl.TrackingError"

TOPIC_SCHEMAS: dict[str, str] = {
    TF: FRAME_TRANSFORM,
    ROBOT_POSE: POSE_IN_FRAME,
    REFERENCE_POSE: POSE_IN_FRAME,
    REFERENCE_PATH: SCENE_UPDATE,
    ROBOT_BODY: SCENE_UPDATE,
    ROBOT_PATH: POSES_IN_FRAME,
    ROBOT_STATE: ROBOT_STATE_SCHEMA,
    REFERENCE_STATE: REFERENCE_STATE_SCHEMA,
    CONTROL: CONTROL_SCHEMA,
    TRACKING_ERROR: TRACKING_ERROR_SCHEMA,
    LOG: FOXGLOVE_LOG,
}
"""Every topic (before the prefix) and the name of its schema."""

WORLD_FRAME = "world"
SPEC_METADATA = "trapctl.spec"
SUMMARY_METADATA = "trapctl.summary"
PREFIX_KEY = "trapctl.topic_prefix"  # in every trapctl metadata record: which prefix it describes
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
PROFILE = ""  # not a ROS log: no profile

# Pioneer 3-AT body, m (paper §V.B: 0.508 long, 0.497 wide, 0.277 high): drawn at base_link.
_BODY_SIZE = (0.508, 0.497, 0.277)
_PATH_THICKNESS = 0.03  # m, world units
_TRAIL_STEP_S = 0.5  # one robot-path pose every half second of simulated time
_TRAIL_PUBLISH_S = 1.0  # /robot/path republished once per simulated second
# Past this many poses the trail keeps every other pose and samples half as often, so it spans
# the whole run evenly at a bounded size: /robot/path costs the same per second in any run.
# Even, so that halving the cap + 1 poses keeps the first and the newest.
_TRAIL_MAX_POSES = 500
_BLOCK = 1024  # samples turned into JSON text at a time: bounded memory, whatever the run length
_PREFIX_RE = re.compile(r"^(/[A-Za-z0-9_.-]+)*$")

# --- custom schemas: field -> (Trace attribute, JSON type, description with unit) -----------

_FieldTable = tuple[tuple[str, str, str, str], ...]

ROBOT_STATE_FIELDS: _FieldTable = (
    ("t", "t", "number", "simulated time n*T0, s"),
    ("x", "x", "number", "true robot position x, m"),
    ("y", "y", "number", "true robot position y, m"),
    ("theta", "theta", "number", "true robot heading, integrated (not wrapped), rad"),
    ("v", "v_robot", "number", "achieved linear velocity V, m/s"),
    ("w", "w_robot", "number", "achieved angular velocity W, rad/s"),
    ("x_meas", "x_meas", "number", "measured x the controller saw (odometry), m"),
    ("y_meas", "y_meas", "number", "measured y the controller saw (odometry), m"),
    ("theta_meas", "theta_meas", "number", "measured heading the controller saw, rad"),
)
REFERENCE_STATE_FIELDS: _FieldTable = (
    ("x", "x_ref", "number", "reference position x_ref, m"),
    ("y", "y_ref", "number", "reference position y_ref, m"),
    ("theta", "theta_ref", "number", "reference heading theta_ref, unwrapped, rad"),
    ("v", "v_ref", "number", "reference speed V_ref, m/s"),
    ("w", "w_ref", "number", "reference angular velocity W_ref, rad/s"),
)
CONTROL_FIELDS: _FieldTable = (
    ("v_cmd", "v_cmd", "number", "V computed by the controller before clipping (eq. 12), m/s"),
    ("w_cmd", "w_cmd", "number", "W computed by the controller before clipping (eq. 12), rad/s"),
    ("v", "v", "number", "V applied to the robot after clipping to |V| <= v_max, m/s"),
    ("w", "w", "number", "W applied to the robot after clipping to |W| <= w_max, rad/s"),
    ("k_v", "k_v", "number", "position gain k_v used at this sample"),
    ("k_w", "k_w", "number", "heading gain k_w used at this sample"),
    ("theta_ez", "theta_ez", "number", "theta_ez,n+1 computed at this sample (eq. 7/24), rad"),
    ("feasible", "feasible", "boolean", "the gain NLP had a feasible point"),
    ("clipped", "clipped", "boolean", "the command was clipped to the limits"),
    ("iterations", "iterations", "integer", "solver iterations at this sample"),
    ("solver_failure", "solver_failure", "boolean",
     "the solver found no feasible point although the exact solver exhibits one (not infeasible)"),
)
# Fields added after the first logs were written, with the value a log without them means.
_ADDED_FIELDS: dict[str, Any] = {"solver_failure": False}
TRACKING_ERROR_FIELDS: _FieldTable = (
    ("e_x", "e_x", "number", "x_ref - x, m"),
    ("e_y", "e_y", "number", "y_ref - y, m"),
    ("e_theta", "e_theta", "number", "theta_ref - theta wrapped to (-pi, pi], rad"),
    ("e_norm", "e_norm", "number", "|e| = (e_x^2 + e_y^2)^(1/2), m"),
)
_CUSTOM: dict[str, tuple[str, str, _FieldTable]] = {
    ROBOT_STATE_SCHEMA: (ROBOT_STATE, "Robot state at a sample", ROBOT_STATE_FIELDS),
    REFERENCE_STATE_SCHEMA: (REFERENCE_STATE, "Reference state at a sample", REFERENCE_STATE_FIELDS),
    CONTROL_SCHEMA: (CONTROL, "Controller output at a sample", CONTROL_FIELDS),
    TRACKING_ERROR_SCHEMA: (TRACKING_ERROR, "Tracking error at a sample (Remark 1)", TRACKING_ERROR_FIELDS),
}
# The topics read_trace rebuilds the Trace from, and which arrays they carry.
_READ_BACK = {ROBOT_STATE: ROBOT_STATE_FIELDS, REFERENCE_STATE: REFERENCE_STATE_FIELDS, CONTROL: CONTROL_FIELDS}
_NOT_LOGGED = ("solve_time",)  # wall-clock: never in the log (DESIGN §6)

_TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
    "description": "simulated time of the sample (equals the message log time)",
}


def _custom_schema(name: str, description: str, table: _FieldTable) -> dict[str, Any]:
    props: dict[str, Any] = {"timestamp": _TIME_SCHEMA}
    for fname, _attr, jtype, desc in table:
        props[fname] = {"type": jtype, "description": desc}
    return {
        "title": name,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


@cache
def schema_for(name: str) -> dict[str, Any]:
    """The JSON Schema embedded in the log under ``name`` (a Foxglove or trapctl type)."""
    if name in _CUSTOM:
        _topic, desc, table = _CUSTOM[name]
        return _custom_schema(name, desc, table)
    if name in FOXGLOVE_SCHEMAS:
        text = (resources.files("trapctl") / "schemas" / f"{name}.json").read_text("utf-8")
        return json.loads(text)
    raise KeyError(name)


def _dumps(obj: Any) -> str:
    # Canonical JSON: the one place that decides the bytes of every message and record.
    return json.dumps(obj, allow_nan=False, separators=(",", ":"), sort_keys=True)


# --- small pure helpers -----------------------------------------------------------------


def ns_of(sample_time: float) -> int:
    """T0 in integer nanoseconds, ``round(T0 * 1e9)``; sample n is logged at ``n * T0_ns``."""
    t0_ns = round(sample_time * 1e9)
    if t0_ns <= 0:
        raise SpecError(f"sample_time {sample_time!r} s is below 1 ns; the log cannot time it")
    return t0_ns


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _position(x: Any, y: Any) -> dict[str, Any]:
    return {"x": x, "y": y, "z": 0.0}


def _quaternion(z: Any, w: Any) -> dict[str, Any]:
    # Planar robot: rotation about z only.
    return {"x": 0.0, "y": 0.0, "z": z, "w": w}


def _yaw_quaternion(theta: float) -> dict[str, Any]:
    # Unit norm to rounding for any (unwrapped) theta.
    return _quaternion(math.sin(0.5 * theta), math.cos(0.5 * theta))


def _pose(x: float, y: float, theta: float) -> dict[str, Any]:
    return {"position": _position(x, y), "orientation": _yaw_quaternion(theta)}


def _check_prefix(prefix: str) -> str:
    if not _PREFIX_RE.match(prefix):
        raise SpecError(
            f"topic prefix {prefix!r}: expected '' or '/name' (letters, digits, '.', '_', '-')"
        )
    return prefix


def frame_names(prefix: str = "") -> tuple[str, str]:
    """(robot frame, reference frame) for a topic prefix: ``base_link``/``reference`` or
    ``c1/base_link``/``c1/reference`` for the prefix ``/c1``; both are children of ``world``."""
    ns = _check_prefix(prefix).strip("/")
    ns = f"{ns}/" if ns else ""
    return f"{ns}base_link", f"{ns}reference"


def _flatten(data: dict[str, Any], parent: str = "") -> dict[str, str]:
    """Nested mapping -> {"a.b": JSON text}: MCAP metadata values are strings, and flat keys
    read well in Foxglove's metadata view."""
    out: dict[str, str] = {}
    for key, value in data.items():
        path = f"{parent}.{key}" if parent else str(key)
        if isinstance(value, dict) and value:
            out.update(_flatten(value, path))
        else:
            out[path] = _dumps(_plain(value))
    return out


def _unflatten(flat: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for path, text in flat.items():
        keys = path.split(".")
        node = out
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = json.loads(text)
    return out


def _plain(value: Any) -> Any:
    """numpy scalars and tuples -> plain JSON-able Python values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


# --- per-sample messages as templates ---------------------------------------------------------
#
# A run logs ~8 messages per sample. Building nested dicts for each and calling json.dumps was
# most of a run's time, so every per-sample message is a template instead: the message's
# payload, built as it would be but with _slot(name) for each per-sample value, is encoded
# once by _dumps (so key order and constant parts are exactly _dumps's), and each sample
# fills the slots with the JSON text of its values. A float's text is repr, which is what
# json writes; it is computed once per sample and shared by every message that carries it.


def _slot(name: str) -> str:
    """A placeholder in a template payload for the per-sample JSON text ``name``."""
    return f"\x00{name}\x00"


_SLOT_RE = re.compile(r'"\\u0000(\w+)\\u0000"')  # a _slot as _dumps writes it
_STAMP_SLOTS = {"sec": _slot("sec"), "nsec": _slot("nsec")}  # _stamp's layout


@dataclass(frozen=True)
class _Template:
    """A message as a %-format of its JSON, with one ``%s`` per slot (see :func:`_slot`)."""

    text: str
    slots: tuple[str, ...]  # slot names, in the order they appear in text

    @classmethod
    def of(cls, payload: Any) -> _Template:
        names: list[str] = []

        def hole(match: re.Match[str]) -> str:
            names.append(match.group(1))
            return "%s"

        return cls(_SLOT_RE.sub(hole, _dumps(payload).replace("%", "%%")), tuple(names))

    def fill(self, texts: Mapping[str, Sequence[str]]) -> list[str]:
        """One message per sample from columns of JSON text, by slot name."""
        text = self.text
        return [text % values for values in zip(*(texts[name] for name in self.slots))]

    def at(self, texts: Mapping[str, Sequence[str]], i: int) -> str:
        """The message of sample ``i`` of the columns."""
        return self.text % tuple(texts[name][i] for name in self.slots)

    def format(self, **texts: str) -> str:
        return self.text % tuple(texts[name] for name in self.slots)


def _pose_slots(suffix: str) -> dict[str, Any]:
    """A pose template: position ``x{suffix}``, ``y{suffix}`` and yaw quaternion ``qz{suffix}``,
    ``qw{suffix}`` (see :func:`_sample_texts`)."""
    return {
        "position": _position(_slot("x" + suffix), _slot("y" + suffix)),
        "orientation": _quaternion(_slot("qz" + suffix), _slot("qw" + suffix)),
    }


def _sample_templates(ch: _Channels) -> list[tuple[str, _Template]]:
    """The messages of every sample, in log order: /tf (robot, reference), the two poses and
    the four trapctl.* records."""
    robot, reference = _pose_slots(""), _pose_slots("_ref")
    payloads: list[tuple[str, dict[str, Any]]] = []
    for child, pose in ((ch.robot_frame, robot), (ch.reference_frame, reference)):
        payloads.append((TF, {
            "timestamp": _STAMP_SLOTS,
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": child,
            "translation": pose["position"],
            "rotation": pose["orientation"],
        }))
    payloads.append((ROBOT_POSE, {"timestamp": _STAMP_SLOTS, "frame_id": WORLD_FRAME, "pose": robot}))
    payloads.append((REFERENCE_POSE, {"timestamp": _STAMP_SLOTS, "frame_id": WORLD_FRAME, "pose": reference}))
    for topic, _desc, table in _CUSTOM.values():
        body: dict[str, Any] = {"timestamp": _STAMP_SLOTS}
        for fname, attr, _t, _d in table:
            body[fname] = _slot(attr)
        payloads.append((topic, body))
    return [(topic, _Template.of(payload)) for topic, payload in payloads]


def _logged_columns(trace: Trace) -> dict[str, np.ndarray]:
    """Every array the per-sample messages carry, by Trace attribute (the e_* errors too),
    each checked to hold one value per sample."""
    n_total = len(trace)
    for name in TRACE_ARRAYS:
        shape = getattr(trace, name).shape
        if shape != (n_total,):
            raise RunError(f"trace array {name} has shape {shape}, expected ({n_total},)")
    return {attr: getattr(trace, attr) for _topic, _desc, table in _CUSTOM.values() for _f, attr, _t, _d in table}


def _check_finite(trace: Trace, columns: Mapping[str, np.ndarray], prefix: str) -> None:
    """``allow_nan=False`` for the templated messages, checked once per trace: the first
    non-finite value (by sample, then by topic and field) is refused, naming the sample, its
    time and the field."""
    first: tuple[int, str, str, float] | None = None
    for topic, _desc, table in _CUSTOM.values():
        for fname, attr, _t, _d in table:
            values = columns[attr]
            if values.dtype.kind != "f":
                continue  # integers and booleans are always finite
            bad = ~np.isfinite(values)
            if bad.any():
                n = int(np.argmax(bad))
                if first is None or n < first[0]:
                    first = (n, topic, fname, float(values[n]))
    if first is not None:
        n, topic, fname, value = first
        raise RunError(
            f"{trace.experiment.name}: sample {n} (t = {float(trace.t[n])!r} s) has a non-finite value on "
            f"{prefix + topic} ({fname} = {value!r}); the log takes finite numbers only"
        )


def _json_texts(values: list[Any], kind: str) -> list[str]:
    """The JSON text of each value of a column of numpy ``kind``, as _dumps writes it."""
    if kind == "b":
        return ["true" if v else "false" for v in values]
    if kind in "fiu":
        return list(map(repr, values))  # json writes floats and ints by their repr
    return [_dumps(v) for v in values]


def _sample_texts(
    block: Mapping[str, np.ndarray], values: Mapping[str, list[Any]], t_ns: Sequence[int]
) -> dict[str, list[str]]:
    """The slots of a block of samples as columns of JSON text: every logged column by Trace
    attribute (``block``, and the same as Python scalars in ``values``), the stamp (``sec``,
    ``nsec``) and the yaw quaternions (``qz``, ``qw`` of the robot, ``qz_ref``, ``qw_ref`` of
    the reference)."""
    texts: dict[str, list[str]] = {}
    # Formatting floats is most of the encoding: a column equal bit for bit to another (the
    # measured pose of a noise-free run, the applied command while unclipped) shares its text,
    # and a constant one (v_ref on a circle, a gain at its bound) is formatted once.
    by_bits: dict[tuple[str, bytes], list[str]] = {}
    for name, column in block.items():
        raw = column.tobytes()
        key = (column.dtype.str, raw)
        if key not in by_bits:
            kind = column.dtype.kind
            if raw == raw[: column.itemsize] * len(column):
                by_bits[key] = _json_texts(values[name][:1], kind) * len(column)
            else:
                by_bits[key] = _json_texts(values[name], kind)
        texts[name] = by_bits[key]
    texts["sec"] = [str(t // 1_000_000_000) for t in t_ns]
    texts["nsec"] = [str(t % 1_000_000_000) for t in t_ns]
    sin, cos = math.sin, math.cos
    for suffix in ("", "_ref"):
        half = [0.5 * theta for theta in values["theta" + suffix]]  # as _yaw_quaternion
        texts["qz" + suffix] = [repr(sin(h)) for h in half]
        texts["qw" + suffix] = [repr(cos(h)) for h in half]
    return texts


# --- the writer -------------------------------------------------------------------------


@dataclass
class _Channels:
    """The channels and per-run state of one trace inside the log."""

    prefix: str
    ids: dict[str, int]
    robot_frame: str
    reference_frame: str
    trail: list[str] = field(default_factory=list)  # /robot/path: the JSON text of each pose
    trail_stride: int = 1


_Message = tuple[int, int, int, str]  # (channel id, log time ns, sequence, JSON text)


class TraceLogWriter:
    """Writes one or more Traces into one MCAP file; use as a context manager.

    ``finish()`` always runs on leaving the ``with`` block, even on an exception, because an
    MCAP file without its footer cannot be indexed. Chunks are closed about once per
    simulated second (``chunk_seconds``), a deterministic split that depends on no byte count
    or clock.

    Parameters
    ----------
    output : path of the ``.mcap`` file to create (overwritten), or a binary stream.
    chunk_seconds : simulated seconds per chunk, s (> 0).

    Examples
    --------
    >>> with TraceLogWriter("compare.mcap") as log:          # doctest: +SKIP
    ...     log.add_many([(trace_c1, "/c1"), (trace_c2, "/c2")])
    """

    def __init__(self, output: str | Path | IO[bytes], *, chunk_seconds: float = 1.0) -> None:
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        if not chunk_seconds > 0:
            raise SpecError(f"chunk_seconds must be > 0, got {chunk_seconds!r}")
        self._chunk_ns = max(1, round(chunk_seconds * 1e9))
        self._path = Path(output) if isinstance(output, (str, Path)) else None
        self._own_stream = self._path is not None
        try:
            self._stream: IO[bytes] = open(self._path, "wb") if self._path else output  # type: ignore[assignment]
        except OSError as exc:
            raise OutputError(f"{self._path}: cannot write the log ({exc.strerror or exc})") from None
        self._writer = Writer(
            self._stream,
            chunk_size=4 * 1024 * 1024,  # a cap only; chunks normally close on simulated time
            compression=CompressionType.ZSTD,
            enable_data_crcs=True,
        )
        self._schemas: dict[str, int] = {}
        self._prefixes: set[str] = set()
        self._finished = False
        self._guard(self._writer.start, PROFILE, f"trapctl/{__version__}; {LIBRARY_IDENTIFIER}")

    # context manager
    def __enter__(self) -> TraceLogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.finish()
            return
        try:
            self.finish()  # still write the footer: a log cut short by Ctrl-C stays readable
        except Exception:  # noqa: BLE001 - e.g. the disk that failed the write fails the footer too
            pass  # the error already on its way out says what went wrong; don't mask it

    def _guard(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except OSError as exc:
            raise self._output_error(exc) from None

    def _output_error(self, exc: OSError) -> OutputError:
        where = self._path if self._path is not None else "log stream"
        return OutputError(f"{where}: cannot write the log ({exc.strerror or exc})")

    def finish(self) -> None:
        """Write the summary section and footer, and close the file if we opened it; idempotent."""
        if self._finished:
            return
        self._finished = True
        try:
            self._guard(self._writer.finish)
        finally:
            if self._own_stream:
                # close() flushes the buffer, so on a full disk it fails too: an OutputError,
                # never a bare OSError (the file is closed either way).
                self._guard(self._stream.close)

    # records
    def add_metadata(self, name: str, data: dict[str, Any], prefix: str = "") -> None:
        """A metadata record: nested ``data`` flattened to ``{"a.b": JSON text}``, tagged with
        the topic prefix it describes."""
        flat = _flatten(data)
        flat[PREFIX_KEY] = prefix
        self._guard(self._writer.add_metadata, name, dict(sorted(flat.items())))

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """An attachment with zero times: wall-clock time would break byte-for-byte
        reproducibility."""
        self._guard(self._writer.add_attachment, 0, 0, name, media_type, data)

    def _schema_id(self, name: str) -> int:
        if name not in self._schemas:
            data = _dumps(schema_for(name)).encode("utf-8")
            self._schemas[name] = self._guard(self._writer.register_schema, name, SCHEMA_ENCODING, data)
        return self._schemas[name]

    def _register(self, prefix: str) -> _Channels:
        _check_prefix(prefix)
        if prefix in self._prefixes:
            raise SpecError(f"topic prefix {prefix!r} is already in this log; give each trace its own")
        self._prefixes.add(prefix)
        ids = {
            topic: self._guard(self._writer.register_channel, prefix + topic, MESSAGE_ENCODING, self._schema_id(schema))
            for topic, schema in TOPIC_SCHEMAS.items()
        }
        robot, reference = frame_names(prefix)
        return _Channels(prefix=prefix, ids=ids, robot_frame=robot, reference_frame=reference)

    # traces
    def add(self, trace: Trace, prefix: str = "", *, summary: dict[str, Any] | None = None) -> None:
        """Log one trace under ``prefix`` (``""`` or e.g. ``"/c1"``)."""
        self.add_many([(trace, prefix)], summaries=[summary])

    def add_many(
        self,
        traces: Sequence[tuple[Trace, str]],
        *,
        summaries: Sequence[dict[str, Any] | None] | None = None,
    ) -> None:
        """Log several traces, each under its own prefix, merged in time order so the chunks
        of a comparison stay ordered. The resolved spec of each goes in a ``trapctl.spec``
        metadata record and a ``spec.yaml`` attachment; its summary, if given, in
        ``trapctl.summary``."""
        if summaries is not None and len(summaries) != len(traces):
            raise SpecError(f"{len(summaries)} summaries given for {len(traces)} traces")
        streams = []
        for index, (trace, prefix) in enumerate(traces):
            chans = self._register(prefix)
            self._write_spec(trace, prefix)
            streams.append(self._trace_messages(index, trace, chans))
        # heapq.merge keeps the merge streaming: one sample of each trace in memory at a time.
        merged = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=lambda item: (item[0], item[1]))
        add, flush, chunk_ns = self._writer.add_message, self._writer.flush, self._chunk_ns
        next_flush = None
        try:  # the per-message loop is the hot path: one try around it rather than _guard per call
            for t_ns, _index, batch in merged:
                if next_flush is None:
                    next_flush = (t_ns // chunk_ns + 1) * chunk_ns
                elif t_ns >= next_flush:
                    flush()
                    next_flush = (t_ns // chunk_ns + 1) * chunk_ns
                for channel_id, log_time, sequence, text in batch:
                    add(channel_id, log_time, text.encode("utf-8"), log_time, sequence)
        except OSError as exc:
            raise self._output_error(exc) from None
        for (_trace, prefix), summary in zip(traces, summaries or [None] * len(traces), strict=True):
            if summary is not None:
                self.add_metadata(SUMMARY_METADATA, summary, prefix)

    def _write_spec(self, trace: Trace, prefix: str) -> None:
        import yaml

        spec = trace.experiment.model_dump(mode="json")
        self.add_metadata(SPEC_METADATA, spec, prefix)
        name = f"{prefix.strip('/')}/spec.yaml" if prefix else "spec.yaml"
        text = yaml.safe_dump(spec, sort_keys=False)
        self.add_attachment(name, "application/yaml", text.encode("utf-8"))

    def _trace_messages(
        self, index: int, trace: Trace, ch: _Channels
    ) -> Iterator[tuple[int, int, list[_Message]]]:
        exp = trace.experiment
        t0_ns = ns_of(exp.sample_time)
        n_total = len(trace)
        last = n_total - 1
        trail_step = max(1, round(_TRAIL_STEP_S / exp.sample_time))
        publish_step = max(1, round(_TRAIL_PUBLISH_S / exp.sample_time))
        columns = _logged_columns(trace)
        _check_finite(trace, columns, ch.prefix)
        ids = ch.ids
        per_sample = [(ids[topic], template) for topic, template in _sample_templates(ch)]
        trail_pose = _Template.of(_pose_slots(""))
        robot_path = _Template.of({"timestamp": _STAMP_SLOTS, "frame_id": WORLD_FRAME, "poses": _slot("poses")})
        path_id, log_id = ids[ROBOT_PATH], ids[LOG]
        counts = {"infeasible": 0, "clipped": 0, "solver_failures": 0}
        was_clipped = False
        for start in range(0, n_total, _BLOCK):
            stop = min(start + _BLOCK, n_total)
            block = {name: arr[start:stop] for name, arr in columns.items()}
            values = {name: arr.tolist() for name, arr in block.items()}
            t_block = [n * t0_ns for n in range(start, stop)]
            texts = _sample_texts(block, values, t_block)
            bodies = [(channel_id, template.fill(texts)) for channel_id, template in per_sample]
            for i, t_ns in enumerate(t_block):
                n = start + i
                batch: list[_Message] = []
                if n == 0:
                    stamp = _stamp(t_ns)
                    batch.append((ids[REFERENCE_PATH], t_ns, n, self._reference_path(trace, stamp, ch.prefix)))
                    batch.append((ids[ROBOT_BODY], t_ns, n, _dumps(self._robot_body(ch, stamp))))
                    batch.append((log_id, t_ns, n, _dumps(_log(stamp, 2, ch.prefix, (
                        f"start: {exp.name}, controller {exp.controller.variant}, "
                        f"{exp.trajectory.type} trajectory, T0 = {exp.sample_time} s, "
                        f"{n_total} samples, v_max = {exp.limits.v_max} m/s, "
                        f"w_max = {exp.limits.w_max} rad/s"
                    )))))
                for channel_id, body in bodies:
                    batch.append((channel_id, t_ns, n, body[i]))
                on_trail = n % (trail_step * ch.trail_stride) == 0 or n == last
                if on_trail:
                    ch.trail.append(trail_pose.at(texts, i))
                    if len(ch.trail) > _TRAIL_MAX_POSES:
                        ch.trail = ch.trail[::2]
                        ch.trail_stride *= 2
                if n % publish_step == 0 or n == last:
                    # The trail ends at the robot, also between the (sparser) trail samples.
                    trail = ch.trail if on_trail else [*ch.trail, trail_pose.at(texts, i)]
                    poses = "[" + ",".join(trail) + "]"
                    path_msg = robot_path.format(poses=poses, sec=texts["sec"][i], nsec=texts["nsec"][i])
                    batch.append((path_id, t_ns, n, path_msg))
                feasible, clipped = values["feasible"][i], values["clipped"][i]
                if values["solver_failure"][i]:
                    counts["solver_failures"] += 1
                    batch.append((log_id, t_ns, n, _dumps(_log(_stamp(t_ns), 3, ch.prefix, (
                        f"solver failure at t = {values['t'][i]:.6g} s: {exp.controller.variant} found no "
                        f"feasible (k_v, k_w) although the exact solver exhibits one; fallback gains used, "
                        f"k_v = {values['k_v'][i]:.6g}, k_w = {values['k_w'][i]:.6g}"
                    )))))
                if not feasible or clipped:
                    t, v_cmd, w_cmd = values["t"][i], values["v_cmd"][i], values["w_cmd"][i]
                    if not feasible:
                        counts["infeasible"] += 1
                        batch.append((log_id, t_ns, n, _dumps(_log(_stamp(t_ns), 3, ch.prefix, (
                            f"infeasible at t = {t:.6g} s: no (k_v, k_w) in the box meets the limits; "
                            f"V_cmd = {v_cmd:.6g} m/s, W_cmd = {w_cmd:.6g} rad/s, "
                            f"applied V = {values['v'][i]:.6g}, W = {values['w'][i]:.6g}"
                        )))))
                    elif not was_clipped:
                        # One warning where a run of clipped samples starts, not one per sample.
                        batch.append((log_id, t_ns, n, _dumps(_log(_stamp(t_ns), 3, ch.prefix, (
                            f"command clipped to the limits from t = {t:.6g} s: "
                            f"V_cmd = {v_cmd:.6g} m/s, W_cmd = {w_cmd:.6g} rad/s"
                        )))))
                counts["clipped"] += bool(clipped)
                was_clipped = bool(clipped)
                if n == last:
                    batch.append((log_id, t_ns, n, _dumps(_log(_stamp(t_ns), 2, ch.prefix, (
                        f"end: {n_total} samples, {counts['infeasible']} infeasible, "
                        f"{counts['clipped']} clipped, {counts['solver_failures']} solver failures"
                    )))))
                yield t_ns, index, batch

    @staticmethod
    def _reference_path(trace: Trace, stamp: dict[str, int], prefix: str) -> str:
        """The /reference/path SceneUpdate: its ~2,000 points filled into a template."""
        from trapctl.reference import path_points

        exp = trace.experiment
        pts = np.asarray(path_points(exp.trajectory, float(trace.t[-1])), dtype=float).reshape(-1, 2)
        if not np.isfinite(pts).all():
            raise RunError(
                f"{exp.name}: sample 0 (t = {float(trace.t[0])!r} s) has a non-finite value on "
                f"{prefix + REFERENCE_PATH}; the log takes finite numbers only"
            )
        line = {
            "type": 0,  # LINE_STRIP
            "pose": _pose(0.0, 0.0, 0.0),
            "thickness": _PATH_THICKNESS,
            "scale_invariant": False,
            "points": _slot("points"),
            "color": {"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0},
            "colors": [],
            "indices": [],
        }
        update = _Template.of(_scene_update(stamp, WORLD_FRAME, "reference_path", lines=[line], frame_locked=False))
        point = _Template.of(_position(_slot("x"), _slot("y")))
        xy = {"x": _json_texts(pts[:, 0].tolist(), "f"), "y": _json_texts(pts[:, 1].tolist(), "f")}
        return update.format(points="[" + ",".join(point.fill(xy)) + "]")

    @staticmethod
    def _robot_body(ch: _Channels, stamp: dict[str, int]) -> dict[str, Any]:
        lx, ly, lz = _BODY_SIZE
        pose = _pose(0.0, 0.0, 0.0)
        pose["position"]["z"] = lz / 2  # the body stands on the ground plane
        cube = {
            "pose": pose,
            "size": {"x": lx, "y": ly, "z": lz},
            "color": {"r": 0.9, "g": 0.3, "b": 0.1, "a": 0.8},
        }
        return _scene_update(stamp, ch.robot_frame, "robot_body", cubes=[cube], frame_locked=True)


def _scene_update(
    stamp: dict[str, int], frame_id: str, entity_id: str, *, frame_locked: bool,
    lines: list[Any] | None = None, cubes: list[Any] | None = None,
) -> dict[str, Any]:
    # foxglove.SceneEntity requires every primitive list, even the empty ones.
    entity = {
        "timestamp": stamp,
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # 0: stays until replaced
        "frame_locked": frame_locked,
        "metadata": [],
        "arrows": [], "cubes": cubes or [], "spheres": [], "cylinders": [],
        "lines": lines or [], "triangles": [], "texts": [], "models": [],
    }
    return {"deletions": [], "entities": [entity]}


def _log(stamp: dict[str, int], level: int, prefix: str, message: str) -> dict[str, Any]:
    """A foxglove.Log record (level 2 INFO, 3 WARNING)."""
    return {"timestamp": stamp, "level": level, "message": message,
            "name": "trapctl" + prefix, "file": "", "line": 0}


def write_trace(
    trace: Trace, path: str | Path, *, summary: dict[str, Any] | None = None, prefix: str = ""
) -> Path:
    """Write one Trace to an MCAP file (DESIGN §6) and return its path.

    Parameters
    ----------
    trace : the run to log.
    path : the ``.mcap`` file to create (overwritten).
    summary : figures for the ``trapctl.summary`` metadata record (e.g. from compute_metrics).
    prefix : topic prefix, ``""`` or e.g. ``"/c1"``.
    """
    path = Path(path)
    with TraceLogWriter(path) as log:
        log.add(trace, prefix, summary=summary)
    return path


# --- reading ----------------------------------------------------------------------------


def _open_reader(stream: IO[bytes]) -> Any:
    from mcap.reader import make_reader

    return make_reader(stream)


def _mcap_errors() -> tuple[type[BaseException], ...]:
    # What a damaged or foreign file raises from the mcap reader or our JSON decoding.
    import struct

    from mcap.exceptions import McapError

    return (McapError, struct.error, EOFError, OSError, ValueError, KeyError, TypeError)


def _open(path: str | Path) -> IO[bytes]:
    path = Path(path)
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise LogError(f"{path}: file not found; give a run folder or an .mcap file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory; give an .mcap file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_metadata(path: str | Path, name: str, prefix: str = "") -> dict[str, Any] | None:
    """The metadata record ``name`` written for ``prefix``, unflattened; None if absent."""
    path = Path(path)
    with _open(path) as f:
        try:
            reader = _open_reader(f)
            for record in reader.iter_metadata():
                data = dict(record.metadata)
                if record.name == name and data.pop(PREFIX_KEY, "") == prefix:
                    return _unflatten(data)
        except TrapctlError:
            raise
        except _mcap_errors() as exc:
            raise LogError(f"{path}: not a readable MCAP log ({type(exc).__name__}: {exc})") from None
    return None


def log_prefixes(path: str | Path) -> list[str]:
    """The topic prefixes of the traces a log holds (``[""]`` for a run's ``run.mcap``,
    ``["/c1", "/c2", …]`` for a ``compare.mcap``), in the order they were written."""
    path = Path(path)
    found: list[str] = []
    with _open(path) as f:
        try:
            for record in _open_reader(f).iter_metadata():
                prefix = record.metadata.get(PREFIX_KEY, "")
                if record.name == SPEC_METADATA and prefix not in found:
                    found.append(prefix)
        except TrapctlError:
            raise
        except _mcap_errors() as exc:
            raise LogError(f"{path}: not a readable MCAP log ({type(exc).__name__}: {exc})") from None
    return found


def read_trace(path: str | Path, prefix: str = "") -> Trace:
    """Rebuild the full Trace of a log from the log alone.

    The experiment comes from the ``trapctl.spec`` metadata; every per-sample array from
    ``/robot/state``, ``/reference/state`` and ``/control`` (exactly, since JSON round-trips
    Python floats). ``solve_time`` is wall-clock and never logged: it comes back as zeros.

    Raises
    ------
    LogError
        The file is missing, is not MCAP, or lacks the trapctl records for ``prefix``.
    """
    from trapctl.spec import parse_spec

    path = Path(path)
    spec = read_metadata(path, SPEC_METADATA, prefix)
    if spec is None:
        where = f" for topic prefix {prefix!r}" if prefix else ""
        raise LogError(f"{path}: no {SPEC_METADATA} metadata{where}; not a trapctl log")
    try:
        experiment = parse_spec(spec, f"{path} ({SPEC_METADATA})")
    except SpecError as exc:
        raise LogError(f"{path}: the logged spec does not validate: {exc}") from None
    n_total = experiment.n_samples + 1
    arrays: dict[str, np.ndarray] = {}
    dtypes = {"boolean": np.bool_, "integer": np.int64, "number": np.float64}
    for table in _READ_BACK.values():
        for _f, attr, jtype, _d in table:
            arrays[attr] = np.zeros(n_total, dtype=dtypes[jtype])
    seen = {topic: np.zeros(n_total, dtype=bool) for topic in _READ_BACK}
    topics = {prefix + topic: topic for topic in _READ_BACK}
    with _open(path) as f:
        try:
            reader = _open_reader(f)
            for _schema, channel, message in reader.iter_messages(topics=list(topics)):
                topic = topics[channel.topic]
                n = message.sequence
                if not 0 <= n < n_total:
                    raise LogError(f"{path}: {channel.topic} has sample {n}, outside 0..{n_total - 1}")
                body = json.loads(message.data)
                for fname, attr, _t, _d in _READ_BACK[topic]:
                    arrays[attr][n] = body[fname] if fname in body else _ADDED_FIELDS[fname]
                seen[topic][n] = True
        except TrapctlError:
            raise
        except _mcap_errors() as exc:
            raise LogError(f"{path}: not a readable trapctl log ({type(exc).__name__}: {exc})") from None
    for topic, mask in seen.items():
        if not mask.all():
            missing = int(np.count_nonzero(~mask))
            raise LogError(f"{path}: {prefix + topic} misses {missing} of {n_total} samples; the log is incomplete")
    for name in _NOT_LOGGED:
        arrays[name] = np.zeros(n_total, dtype=np.float64)
    return Trace(experiment=experiment, **{name: arrays[name] for name in TRACE_ARRAYS})


def log_info(path: str | Path) -> dict[str, Any]:
    """Topics (schema, message count), total messages, time range, metadata and attachments.

    Returns
    -------
    dict
        ``topics``: {topic: {"schema": name, "messages": count}}; ``messages``; ``start_ns``,
        ``end_ns`` (log times) and ``duration_s``; ``metadata`` and ``attachments`` (names);
        ``library`` (the writer's header string).
    """
    path = Path(path)
    with _open(path) as f:
        try:
            reader = _open_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            topics: dict[str, dict[str, Any]] = {}
            if summary is not None and summary.statistics is not None:
                stats = summary.statistics
                for cid, channel in sorted(summary.channels.items()):
                    schema = summary.schemas.get(channel.schema_id)
                    topics[channel.topic] = {
                        "schema": schema.name if schema else "",
                        "messages": int(stats.channel_message_counts.get(cid, 0)),
                    }
                total, start, end = stats.message_count, stats.message_start_time, stats.message_end_time
                metadata = [m.name for m in summary.metadata_indexes]
                attachments = [a.name for a in summary.attachment_indexes]
            else:  # no summary section (truncated file): count by scanning
                total, start, end = 0, None, None
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    entry = topics.setdefault(channel.topic, {"schema": schema.name if schema else "", "messages": 0})
                    entry["messages"] += 1
                    total += 1
                    start = message.log_time if start is None else min(start, message.log_time)
                    end = message.log_time if end is None else max(end, message.log_time)
                metadata = [m.name for m in reader.iter_metadata()]
                attachments = [a.name for a in reader.iter_attachments()]
                start, end = start or 0, end or 0
        except TrapctlError:
            raise
        except _mcap_errors() as exc:
            raise LogError(f"{path}: not a readable MCAP log ({type(exc).__name__}: {exc})") from None
    return {
        "path": str(path),
        "library": header.library,
        "topics": dict(sorted(topics.items())),
        "messages": int(total),
        "start_ns": int(start),
        "end_ns": int(end),
        "duration_s": (int(end) - int(start)) / 1e9,
        "metadata": metadata,
        "attachments": attachments,
    }
