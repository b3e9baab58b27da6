"""Trace ⇄ MCAP (docs/architecture.md#mcap-log): a log that Foxglove, Rerun and any MCAP reader can decode.

The log is written by the Foxglove SDK (``foxglove-sdk``: its Rust MCAP writer, its typed
channels). Log format 2 (metadata record ``trapctl.log_format``, ``version`` 2):

- the Foxglove well-known types (``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``,
  ``foxglove.PosesInFrame``, ``foxglove.SceneUpdate``, ``foxglove.Log``) are protobuf, with
  the SDK's FileDescriptorSet embedded as each schema (``encoding="protobuf"``): Foxglove's 3D
  panel and Rerun's ``foxglove`` decoder both recognise them by name;
- our own types (``trapctl.*``) are JSON (``message_encoding="json"``) with a plain
  ``"type": "object"`` JSON Schema without ``$ref``, so Foxglove's plot panel draws every
  field by name.

Format 1 (the logs of trapctl before format 2, no ``trapctl.log_format`` record) had every
topic in JSON, ``/tf`` as two ``foxglove.FrameTransform`` messages per sample, and the sample
index as the message ``sequence``. The readers here read both (:func:`log_format`).

Rules that make the file reproducible and easy to replay:

- times are integer nanoseconds computed from the sample index, ``n * T0_ns`` with
  ``T0_ns = round(T0 * 1e9)``, never accumulated; ``log_time == publish_time`` is the sample's
  simulated time and every ``timestamp`` field equals it (the 3D panel looks transforms up by
  ``timestamp``); a reader finds a message's sample as ``log_time // T0_ns`` (the SDK numbers
  ``sequence`` per channel from 1);
- JSON numbers are plain (finite only, each float as the shortest text that reads back as the
  same double, compact separators, sorted keys), protobuf doubles are exact (only the sign of
  a zero is lost there: proto3 omits a field equal to 0.0), so the same Trace gives the same
  bytes;
- no wall-clock time anywhere (attachment ``create_time`` and ``log_time`` are 0), and zstd
  runs on the writing thread, so the bytes never depend on the machine.

Topics (each under an optional prefix such as ``/c1``, so several controllers can replay side
by side from one file) are listed in :data:`TOPIC_SCHEMAS`. The robot frame is
``base_link``, the reference frame ``reference``, both children of ``world`` on ``/tf``
(with a prefix ``/c1`` they are ``c1/base_link`` and ``c1/reference``).
"""

from __future__ import annotations

import heapq
import json
import math
import os
import re
import struct
import zlib
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from trapctl import topics
from trapctl.errors import LogError, OutputError, RunError, SpecError, TrapctlError
from trapctl.signals import HeldSignals
from trapctl.topics import (  # noqa: F401 - re-exported: the names stay mcaplog's too
    CONTROL,
    LOG,
    REFERENCE_PATH,
    REFERENCE_POSE,
    REFERENCE_STATE,
    ROBOT_BODY,
    ROBOT_PATH,
    ROBOT_POSE,
    ROBOT_STATE,
    TF,
    TRACKING_ERROR,
    WORLD_FRAME,
)
from trapctl.trace import TRACE_ARRAYS, Trace
from trapctl.version import __version__

__all__ = [
    "is_trapctl_log",
    *topics.__all__,
    "TOPIC_SCHEMAS",
    "FOXGLOVE_SCHEMAS",
    "SPEC_METADATA",
    "SUMMARY_METADATA",
    "PREFIX_KEY",
    "LOG_FORMAT_METADATA",
    "LOG_FORMAT",
    "log_format",
    "TraceLogWriter",
    "write_trace",
    "open_log",
    "log_reader",
    "read_trace",
    "read_metadata",
    "read_messages",
    "log_prefixes",
    "log_info",
    "schema_for",
    "frame_names",
    "ns_of",
]

# --- names: schemas, frames, metadata (topic names: trapctl.topics) ---------------------------

FRAME_TRANSFORMS = "foxglove.FrameTransforms"
POSE_IN_FRAME = "foxglove.PoseInFrame"
POSES_IN_FRAME = "foxglove.PosesInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"
FOXGLOVE_LOG = "foxglove.Log"
FOXGLOVE_SCHEMAS = (FRAME_TRANSFORMS, POSE_IN_FRAME, POSES_IN_FRAME, SCENE_UPDATE, FOXGLOVE_LOG)

ROBOT_STATE_SCHEMA = "trapctl.RobotState"
REFERENCE_STATE_SCHEMA = "trapctl.ReferenceState"
CONTROL_SCHEMA = "trapctl.Control"
TRACKING_ERROR_SCHEMA = "trapctl.TrackingError"

TOPIC_SCHEMAS: dict[str, str] = {
    TF: FRAME_TRANSFORMS,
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

SPEC_METADATA = "trapctl.spec"
SUMMARY_METADATA = "trapctl.summary"
PREFIX_KEY = "trapctl.topic_prefix"  # in every trapctl metadata record: which prefix it describes
LOG_FORMAT_METADATA = "trapctl.log_format"  # {"version": LOG_FORMAT, "writer": "trapctl/x.y.z"}
LOG_FORMAT = 2
"""The log format this version writes (see the module docstring); 1 = no such record."""
MESSAGE_ENCODING = "json"  # our own topics; the Foxglove types are protobuf (the SDK's encoding)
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
    (
        "solver_failure",
        "solver_failure",
        "boolean",
        "the solver found no feasible point although the exact solver exhibits one (not infeasible)",
    ),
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
_NOT_LOGGED = ("solve_time",)  # wall-clock: never in the log (docs/architecture.md#mcap-log)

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
    """The JSON Schema embedded in the log under ``name`` (a trapctl type; the Foxglove types
    are protobuf, their schemas come from the SDK)."""
    if name in _CUSTOM:
        _topic, desc, table = _CUSTOM[name]
        return _custom_schema(name, desc, table)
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


def _check_prefix(prefix: str) -> str:
    if not _PREFIX_RE.match(prefix):
        raise SpecError(f"topic prefix {prefix!r}: expected '' or '/name' (letters, digits, '.', '_', '-')")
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


# --- per-sample messages ------------------------------------------------------------------------
#
# Two kinds of message per sample:
#
# - the Foxglove well-known types (/tf, /robot/pose, /reference/pose, and /robot/path,
#   /reference/path, /robot/body, /log) are the SDK's own message classes
#   (``foxglove.messages``), logged on its typed channels, which encode them in protobuf in
#   Rust; one position and one quaternion object per pose serve /tf and the pose topics;
# - our own types (/control, /robot/state, /reference/state, /tracking/error) are JSON with a
#   JSON Schema on the SDK's generic channel. Building dicts and calling json.dumps for each
#   was most of a run's time, so each is a template instead: the payload, built as it would be
#   but with _slot(name) for each per-sample value, is encoded once by _dumps (so key order and
#   constant parts are exactly _dumps's), and each sample fills the slots with the JSON text of
#   its values. A float's text is repr, which is what json writes; it is computed once per
#   sample and shared by every message that carries it.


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

    def fill(self, texts: Mapping[str, Sequence[str]]) -> list[bytes]:
        """One message (UTF-8 JSON) per sample from columns of JSON text, by slot name."""
        text = self.text
        return [(text % values).encode("utf-8") for values in zip(*(texts[name] for name in self.slots))]


def _sample_templates() -> list[tuple[str, _Template]]:
    """The JSON messages of every sample, in log order: the four trapctl.* records."""
    payloads: list[tuple[str, dict[str, Any]]] = []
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
    """``allow_nan=False`` for the templated messages (and the poses, which carry the same
    values), checked once per trace: the first non-finite value (by sample, then by topic and
    field) is refused, naming the sample, its time and the field."""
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
    """The JSON text of each value of a column of numpy ``kind`` (a float: the shortest text
    that reads back as the same double)."""
    if kind == "b":
        return ["true" if v else "false" for v in values]
    if not values:
        return []
    if kind == "f":
        # The shortest text that reads back as the same double, as json's repr, written by
        # orjson (Rust, ryu) ten times faster: 2.5e-07 is 2.5e-7 there, the same number.
        # Formatting floats was a third of the log's time. (Finite: _check_finite ran.)
        import orjson

        return orjson.dumps(values).decode("ascii")[1:-1].split(",")
    if kind in "iu":
        return str(values)[1:-1].split(", ")  # list.__str__ writes each int by its repr, in C
    return [_dumps(v) for v in values]


def _sample_texts(
    block: Mapping[str, np.ndarray], values: Mapping[str, list[Any]], t_ns: Sequence[int]
) -> dict[str, list[str]]:
    """The slots of a block of samples as columns of JSON text: every logged column by Trace
    attribute (``block``, and the same as Python scalars in ``values``) and the stamp
    (``sec``, ``nsec``)."""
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
    return texts


def _yaw_halves(theta: list[float]) -> tuple[list[float], list[float]]:
    """(sin θ/2, cos θ/2) of each heading: the z and w of its yaw quaternion (a rotation about
    z only, the robot is planar; unit norm to rounding for any unwrapped θ)."""
    sin, cos = math.sin, math.cos
    half = [0.5 * th for th in theta]
    return [sin(h) for h in half], [cos(h) for h in half]


# --- the writer -------------------------------------------------------------------------


@dataclass
class _Channels:
    """The channels and per-run state of one trace inside the log."""

    prefix: str
    channels: dict[str, Any]  # topic (before the prefix) -> SDK channel
    robot_frame: str
    reference_frame: str
    trail: list[Any] = field(default_factory=list)  # /robot/path: a foxglove Pose per kept sample
    trail_stride: int = 1


# (a channel's bound log method, SDK message object or JSON bytes): logged in this order at
# the sample's time.
_Message = tuple[Any, Any]


class _Sink:
    """The binary stream the SDK's MCAP writer writes to, keeping what went wrong in it.

    The SDK turns anything its Python stream raises into one generic error, so we keep the
    first OSError (to report the OS's words, e.g. ``No space left on device``) and the first
    interrupt a stream of the caller's raised (it must stay an interrupt, not become a write
    error; Ctrl-C and SIGTERM themselves are held by :class:`~trapctl.signals.HeldSignals`
    while the SDK runs, since a signal handler can raise at the entry of a callback, before any
    ``try``).
    A buffered file writes its buffer out on ``seek`` too, so that is watched as well;
    ``tell`` is the stream's own."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.error: OSError | None = None
        self.interrupt: BaseException | None = None
        self.tell = stream.tell

    def _keep(self, exc: BaseException) -> None:
        if isinstance(exc, OSError):
            self.error = self.error or exc
        elif not isinstance(exc, Exception):  # KeyboardInterrupt, SystemExit, a signal's own
            self.interrupt = self.interrupt or exc

    def write(self, data: bytes) -> int:
        try:
            return self.stream.write(data)
        except BaseException as exc:
            self._keep(exc)
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        if offset == 0 and whence == 1:
            # "Where am I?": the writer asks this for every record it indexes. A buffered
            # file answers tell() from its buffer; its seek() would write the buffer out first.
            return self.tell()
        try:
            return self.stream.seek(offset, whence)
        except BaseException as exc:
            self._keep(exc)
            raise

    def flush(self) -> None:
        try:
            self.stream.flush()
        except BaseException as exc:
            self._keep(exc)
            raise


class TraceLogWriter:
    """Writes one or more Traces into one MCAP file; use as a context manager.

    The file is written by the Foxglove SDK's MCAP writer (``foxglove.open_mcap``) through
    the SDK's channels, on a :class:`foxglove.Context` of its own (so nothing reaches another
    sink of the process, such as a live server). ``finish()`` always runs on leaving the
    ``with`` block, even on an exception, because an MCAP file without its footer cannot be
    indexed. Chunks are closed about once per simulated second (``chunk_seconds``), a
    deterministic split that depends on no byte count or clock; zstd runs on this thread
    (``compression_threads=0``), so the bytes never depend on a thread count.

    Parameters
    ----------
    output : path of the ``.mcap`` file to create (overwritten), or a seekable binary stream.
    chunk_seconds : simulated seconds per chunk, s (> 0).

    Examples
    --------
    >>> with TraceLogWriter("compare.mcap") as log:          # doctest: +SKIP
    ...     log.add_many([(trace_c1, "/c1"), (trace_c2, "/c2")])
    """

    def __init__(self, output: str | Path | IO[bytes], *, chunk_seconds: float = 1.0) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if not chunk_seconds > 0:
            raise SpecError(f"chunk_seconds must be > 0, got {chunk_seconds!r}")
        self._chunk_ns = max(1, round(chunk_seconds * 1e9))
        self._path = Path(output) if isinstance(output, (str, Path)) else None
        self._own_stream = self._path is not None
        try:
            self._stream: IO[bytes] = open(self._path, "wb") if self._path else output  # type: ignore[assignment]
        except OSError as exc:
            raise OutputError(f"{self._path}: cannot write the log ({exc.strerror or exc})") from None
        self._sink = _Sink(self._stream)
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd,
            profile=PROFILE,
            chunk_size=4 * 1024 * 1024,  # a cap only; chunks normally close on simulated time
            compression_threads=0,
        )
        self._prefixes: set[str] = set()
        self._channels: list[Any] = []  # every SDK channel made, to release in finish()
        self._finished = False
        try:
            self._writer = self._guard(foxglove.open_mcap, self._sink, context=self._context, writer_options=options)
        except BaseException:
            if self._own_stream:
                self._stream.close()
            raise
        self.add_metadata(LOG_FORMAT_METADATA, {"version": LOG_FORMAT, "writer": f"trapctl/{__version__}"})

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
            with HeldSignals():
                return fn(*args, **kwargs)
        except TrapctlError:
            raise
        except OSError as exc:
            raise self._output_error(exc) from None
        except RuntimeError as exc:  # the SDK's FoxgloveError (a RuntimeError): a write failed
            if self._sink.interrupt is not None:
                raise self._sink.interrupt from None
            if self._sink.error is not None:
                raise self._output_error(self._sink.error) from None
            where = self._path if self._path is not None else "log stream"
            raise OutputError(f"{where}: cannot write the log ({exc})") from None

    def _raise_kept(self) -> None:
        if self._sink.interrupt is not None:
            raise self._sink.interrupt
        if self._sink.error is not None:
            raise self._output_error(self._sink.error)

    def _output_error(self, exc: OSError) -> OutputError:
        where = self._path if self._path is not None else "log stream"
        return OutputError(f"{where}: cannot write the log ({exc.strerror or exc})")

    def finish(self) -> None:
        """Write the summary section and footer, and close the file if we opened it; idempotent."""
        if self._finished:
            return
        self._finished = True
        try:
            self._guard(self._writer.close)
            self._raise_kept()  # a write failed, or was interrupted, and the SDK went on
        finally:
            self._release_channels()
            if self._own_stream:
                # close() flushes the buffer, so on a full disk it fails too: an OutputError,
                # never a bare OSError (the file is closed either way).
                self._guard(self._stream.close)

    def _release_channels(self) -> None:
        """Close our channels and drop the generic ones from the SDK's module-level registry
        (``foxglove.channel._channels_by_id``, which keeps every ``foxglove.Channel`` ever
        made: about 7 kB per log, without this, in a process that writes thousands)."""
        import foxglove.channel

        registry = getattr(foxglove.channel, "_channels_by_id", {})
        for channel in self._channels:
            channel.close()
            if isinstance(channel, foxglove.channel.Channel):
                registry.pop(channel.id(), None)
        self._channels = []

    # records
    def add_metadata(self, name: str, data: dict[str, Any], prefix: str = "") -> None:
        """A metadata record: nested ``data`` flattened to ``{"a.b": JSON text}``, tagged with
        the topic prefix it describes."""
        flat = _flatten(data)
        flat[PREFIX_KEY] = prefix
        self._guard(self._writer.write_metadata, name, dict(sorted(flat.items())))

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """An attachment with zero times: wall-clock time would break byte-for-byte
        reproducibility."""
        self._guard(self._writer.attach, log_time=0, create_time=0, name=name, media_type=media_type, data=data)

    def _register(self, prefix: str) -> _Channels:
        import foxglove
        from foxglove import channels as typed

        _check_prefix(prefix)
        if prefix in self._prefixes:
            raise SpecError(f"topic prefix {prefix!r} is already in this log; give each trace its own")
        self._prefixes.add(prefix)
        ctx = self._context
        kinds = {
            FRAME_TRANSFORMS: typed.FrameTransformsChannel,
            POSE_IN_FRAME: typed.PoseInFrameChannel,
            POSES_IN_FRAME: typed.PosesInFrameChannel,
            SCENE_UPDATE: typed.SceneUpdateChannel,
            FOXGLOVE_LOG: typed.LogChannel,
        }
        channels: dict[str, Any] = {}
        for topic, schema in TOPIC_SCHEMAS.items():
            if schema in kinds:
                channels[topic] = kinds[schema](prefix + topic, context=ctx)
            else:
                data = _dumps(schema_for(schema)).encode("utf-8")
                channels[topic] = foxglove.Channel(
                    prefix + topic,
                    schema=foxglove.Schema(name=schema, encoding=SCHEMA_ENCODING, data=data),
                    message_encoding=MESSAGE_ENCODING,
                    context=ctx,
                )
        self._channels += channels.values()
        robot, reference = frame_names(prefix)
        return _Channels(prefix=prefix, channels=channels, robot_frame=robot, reference_frame=reference)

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
        flush, chunk_ns = self._writer.flush, self._chunk_ns
        next_flush = None
        # The per-message loop is the hot path: one try around it rather than _guard per call,
        # and the signals held for all of it, acted on between chunks.
        try:
            with HeldSignals() as held:
                for t_ns, _index, batch in merged:
                    if next_flush is None:
                        next_flush = (t_ns // chunk_ns + 1) * chunk_ns
                    elif t_ns >= next_flush:
                        held.deliver()
                        flush()
                        next_flush = (t_ns // chunk_ns + 1) * chunk_ns
                    for log, message in batch:
                        log(message, log_time=t_ns)
        except TrapctlError:
            raise
        except (OSError, RuntimeError) as exc:  # RuntimeError: the SDK's FoxgloveError
            self._guard(_reraise, exc)
        self._raise_kept()
        for (_trace, prefix), summary in zip(traces, summaries or [None] * len(traces), strict=True):
            if summary is not None:
                self.add_metadata(SUMMARY_METADATA, summary, prefix)

    def _write_spec(self, trace: Trace, prefix: str) -> None:
        from trapctl.spec import spec_yaml  # the same text as the run folder's spec.yaml

        spec = trace.experiment.model_dump(mode="json")
        self.add_metadata(SPEC_METADATA, spec, prefix)
        name = f"{prefix.strip('/')}/spec.yaml" if prefix else "spec.yaml"
        self.add_attachment(name, "application/yaml", spec_yaml(trace.experiment).encode("utf-8"))

    def _trace_messages(self, index: int, trace: Trace, ch: _Channels) -> Iterator[tuple[int, int, list[_Message]]]:
        from foxglove.messages import (
            FrameTransform,
            FrameTransforms,
            Pose,
            PoseInFrame,
            PosesInFrame,
            Quaternion,
            Timestamp,
            Vector3,
        )

        exp = trace.experiment
        t0_ns = ns_of(exp.sample_time)
        n_total = len(trace)
        last = n_total - 1
        trail_step = max(1, round(_TRAIL_STEP_S / exp.sample_time))
        publish_step = max(1, round(_TRAIL_PUBLISH_S / exp.sample_time))
        columns = _logged_columns(trace)
        _check_finite(trace, columns, ch.prefix)
        # The generic channel's log() only dispatches on the payload's type before handing bytes
        # to its BaseChannel (its documented ``base``); our JSON payloads are bytes already.
        logs = {topic: getattr(channel, "base", channel).log for topic, channel in ch.channels.items()}
        per_sample = [(logs[topic], template) for topic, template in _sample_templates()]
        tf, robot_pose, reference_pose = logs[TF], logs[ROBOT_POSE], logs[REFERENCE_POSE]
        robot_path, log = logs[ROBOT_PATH], logs[LOG]
        world, robot_frame, reference_frame = WORLD_FRAME, ch.robot_frame, ch.reference_frame
        counts = {"infeasible": 0, "clipped": 0, "solver_failures": 0}
        was_clipped = False
        for start in range(0, n_total, _BLOCK):
            stop = min(start + _BLOCK, n_total)
            block = {name: arr[start:stop] for name, arr in columns.items()}
            values = {name: arr.tolist() for name, arr in block.items()}
            t_block = [n * t0_ns for n in range(start, stop)]
            texts = _sample_texts(block, values, t_block)
            # The JSON messages of each sample, as one tuple per sample beside their channels'.
            json_logs = tuple(log_json for log_json, _t in per_sample)
            json_rows = list(zip(*(template.fill(texts) for _l, template in per_sample)))
            qz, qw = _yaw_halves(values["theta"])
            qz_ref, qw_ref = _yaw_halves(values["theta_ref"])
            x, y, x_ref, y_ref = values["x"], values["y"], values["x_ref"], values["y_ref"]
            for i, t_ns in enumerate(t_block):
                n = start + i
                stamp = Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
                # The SDK's messages are immutable: one position and one rotation per frame serve
                # /tf, the pose topics and the trail.
                position, rotation = Vector3(x=x[i], y=y[i]), Quaternion(z=qz[i], w=qw[i])
                ref_position, ref_rotation = Vector3(x=x_ref[i], y=y_ref[i]), Quaternion(z=qz_ref[i], w=qw_ref[i])
                pose = Pose(position=position, orientation=rotation)
                ref = Pose(position=ref_position, orientation=ref_rotation)
                batch: list[_Message] = [] if n else self._first_messages(trace, ch, stamp, logs)
                # One FrameTransforms carries both frames (one message, not two).
                batch += (
                    (
                        tf,
                        FrameTransforms(
                            transforms=[
                                FrameTransform(
                                    timestamp=stamp,
                                    parent_frame_id=world,
                                    child_frame_id=robot_frame,
                                    translation=position,
                                    rotation=rotation,
                                ),
                                FrameTransform(
                                    timestamp=stamp,
                                    parent_frame_id=world,
                                    child_frame_id=reference_frame,
                                    translation=ref_position,
                                    rotation=ref_rotation,
                                ),
                            ]
                        ),
                    ),
                    (robot_pose, PoseInFrame(timestamp=stamp, frame_id=world, pose=pose)),
                    (reference_pose, PoseInFrame(timestamp=stamp, frame_id=world, pose=ref)),
                )
                batch += zip(json_logs, json_rows[i])
                on_trail = n % (trail_step * ch.trail_stride) == 0 or n == last
                if on_trail:
                    ch.trail.append(pose)
                    if len(ch.trail) > _TRAIL_MAX_POSES:
                        ch.trail = ch.trail[::2]
                        ch.trail_stride *= 2
                if n % publish_step == 0 or n == last:
                    # The trail ends at the robot, also between the (sparser) trail samples.
                    trail = ch.trail if on_trail else [*ch.trail, pose]
                    batch.append((robot_path, PosesInFrame(timestamp=stamp, frame_id=world, poses=trail)))
                feasible, clipped = values["feasible"][i], values["clipped"][i]
                if values["solver_failure"][i]:
                    counts["solver_failures"] += 1
                    batch.append(
                        (
                            log,
                            _log(
                                stamp,
                                3,
                                ch.prefix,
                                (
                                    f"solver failure at t = {values['t'][i]:.6g} s: {exp.controller.variant} found no "
                                    f"feasible (k_v, k_w) although the exact solver exhibits one; fallback gains used, "
                                    f"k_v = {values['k_v'][i]:.6g}, k_w = {values['k_w'][i]:.6g}"
                                ),
                            ),
                        )
                    )
                if not feasible or clipped:
                    t, v_cmd, w_cmd = values["t"][i], values["v_cmd"][i], values["w_cmd"][i]
                    if not feasible:
                        counts["infeasible"] += 1
                        batch.append(
                            (
                                log,
                                _log(
                                    stamp,
                                    3,
                                    ch.prefix,
                                    (
                                        f"infeasible at t = {t:.6g} s: no (k_v, k_w) in the box meets the limits; "
                                        f"V_cmd = {v_cmd:.6g} m/s, W_cmd = {w_cmd:.6g} rad/s, "
                                        f"applied V = {values['v'][i]:.6g}, W = {values['w'][i]:.6g}"
                                    ),
                                ),
                            )
                        )
                    elif not was_clipped:
                        # One warning where a run of clipped samples starts, not one per sample.
                        batch.append(
                            (
                                log,
                                _log(
                                    stamp,
                                    3,
                                    ch.prefix,
                                    (
                                        f"command clipped to the limits from t = {t:.6g} s: "
                                        f"V_cmd = {v_cmd:.6g} m/s, W_cmd = {w_cmd:.6g} rad/s"
                                    ),
                                ),
                            )
                        )
                counts["clipped"] += bool(clipped)
                was_clipped = bool(clipped)
                if n == last:
                    batch.append(
                        (
                            log,
                            _log(
                                stamp,
                                2,
                                ch.prefix,
                                (
                                    f"end: {n_total} samples, {counts['infeasible']} infeasible, "
                                    f"{counts['clipped']} clipped, {counts['solver_failures']} solver failures"
                                ),
                            ),
                        )
                    )
                yield t_ns, index, batch

    def _first_messages(self, trace: Trace, ch: _Channels, stamp: Any, logs: dict[str, Any]) -> list[_Message]:
        """What only sample 0 logs, before its per-sample messages: the reference path, the
        robot body and the start line on /log."""
        exp = trace.experiment
        return [
            (logs[REFERENCE_PATH], self._reference_path(trace, stamp, ch.prefix)),
            (logs[ROBOT_BODY], self._robot_body(ch, stamp)),
            (
                logs[LOG],
                _log(
                    stamp,
                    2,
                    ch.prefix,
                    (
                        f"start: {exp.name}, controller {exp.controller.variant}, "
                        f"{exp.trajectory.type} trajectory, T0 = {exp.sample_time} s, "
                        f"{len(trace)} samples, v_max = {exp.limits.v_max} m/s, "
                        f"w_max = {exp.limits.w_max} rad/s"
                    ),
                ),
            ),
        ]

    @staticmethod
    def _reference_path(trace: Trace, stamp: Any, prefix: str) -> Any:
        """The /reference/path SceneUpdate: the whole reference as one LINE_STRIP."""
        from foxglove.messages import Color, LinePrimitive, LinePrimitiveLineType, Point3

        from trapctl.reference import path_points

        exp = trace.experiment
        pts = np.asarray(path_points(exp.trajectory, float(trace.t[-1])), dtype=float).reshape(-1, 2)
        if not np.isfinite(pts).all():
            raise RunError(
                f"{exp.name}: sample 0 (t = {float(trace.t[0])!r} s) has a non-finite value on "
                f"{prefix + REFERENCE_PATH}; the log takes finite numbers only"
            )
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            pose=_identity_pose(),
            thickness=_PATH_THICKNESS,
            scale_invariant=False,
            points=[Point3(x=px, y=py) for px, py in pts.tolist()],
            color=Color(r=0.2, g=0.6, b=1.0, a=1.0),
        )
        return _scene_update(stamp, WORLD_FRAME, "reference_path", lines=[line], frame_locked=False)

    @staticmethod
    def _robot_body(ch: _Channels, stamp: Any) -> Any:
        from foxglove.messages import Color, CubePrimitive, Pose, Quaternion, Vector3

        lx, ly, lz = _BODY_SIZE
        # The body stands on the ground plane.
        pose = Pose(position=Vector3(x=0.0, y=0.0, z=lz / 2), orientation=Quaternion(w=1.0))
        cube = CubePrimitive(pose=pose, size=Vector3(x=lx, y=ly, z=lz), color=Color(r=0.9, g=0.3, b=0.1, a=0.8))
        return _scene_update(stamp, ch.robot_frame, "robot_body", cubes=[cube], frame_locked=True)


def _reraise(exc: BaseException) -> None:
    raise exc


def _identity_pose() -> Any:
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(position=Vector3(), orientation=Quaternion(w=1.0))


def _scene_update(
    stamp: Any,
    frame_id: str,
    entity_id: str,
    *,
    frame_locked: bool,
    lines: list[Any] | None = None,
    cubes: list[Any] | None = None,
) -> Any:
    from foxglove.messages import Duration, SceneEntity, SceneUpdate

    entity = SceneEntity(
        timestamp=stamp,
        frame_id=frame_id,
        id=entity_id,
        lifetime=Duration(0, 0),  # 0: stays until replaced
        frame_locked=frame_locked,
        cubes=cubes or [],
        lines=lines or [],
    )
    return SceneUpdate(entities=[entity])


def _log(stamp: Any, level: int, prefix: str, message: str) -> Any:
    """A foxglove.Log record (level 2 INFO, 3 WARNING)."""
    from foxglove.messages import Log, LogLevel

    levels = {2: LogLevel.Info, 3: LogLevel.Warning}
    return Log(timestamp=stamp, level=levels[level], message=message, name="trapctl" + prefix, file="", line=0)


def write_trace(trace: Trace, path: str | Path, *, summary: dict[str, Any] | None = None, prefix: str = "") -> Path:
    """Write one Trace to an MCAP file (docs/architecture.md#mcap-log) and return its path.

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


def log_reader(stream: IO[bytes]) -> Any:
    """The mcap library's reader of a log opened by :func:`open_log`, checking the CRC of every
    chunk it decompresses (``validate_crcs``; the library never checks the summary CRC, and
    the data section CRC only in a full linear pass: :func:`open_log` checks both)."""
    from mcap.reader import make_reader

    return make_reader(stream, validate_crcs=True)


def _mcap_errors() -> tuple[type[BaseException], ...]:
    # What a damaged or foreign file raises from the mcap reader, zstd, or our JSON decoding.
    import struct

    from mcap.exceptions import McapError

    errors: tuple[type[BaseException], ...] = (
        McapError,
        struct.error,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        TypeError,
        IndexError,
        RecursionError,
        OverflowError,
    )
    try:
        import zstandard

        errors += (zstandard.ZstdError,)
    except ImportError:  # pragma: no cover - zstandard is a dependency
        pass
    return errors


_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = struct.Struct("<BQQQI")  # opcode, length 20, summary_start, summary_offset_start, summary_crc
_DATA_END = struct.Struct("<BQI")  # opcode, length 4, data_section_crc
_OP_FOOTER, _OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX, _OP_DATA_END = 0x02, 0x05, 0x06, 0x07, 0x0F  # MCAP opcodes
_CRC_BLOCK = 1 << 20  # bytes read at a time while checking a CRC
_CANNOT = "the run cannot be read back from it"


def _damage(path: Path, exc: BaseException, stream: IO[bytes] | None = None) -> LogError:
    """One line saying, in the user's terms, why ``path`` cannot be read as a log."""
    from mcap.exceptions import EndOfFile, InvalidMagic, McapError

    text = " ".join(str(exc).split())
    text = text if len(text) <= 200 else text[:200] + " …"
    low = text.lower()
    if isinstance(exc, InvalidMagic):
        return LogError(f"{path}: not an MCAP file; give a run folder or a run.mcap log")
    if type(exc).__name__ in ("ZstdError", "CRCValidationError") or "zstd" in low or "decompress" in low:
        where = (_damaged_chunk(stream) if stream is not None else None) or "a compressed chunk"
        return LogError(f"{path}: the MCAP log is damaged: {where} does not decode or fails its checksum; {_CANNOT}")
    if isinstance(exc, (EOFError, EndOfFile, struct.error)):
        return LogError(f"{path}: the MCAP log is truncated or damaged (a record ends past its end); {_CANNOT}")
    if isinstance(exc, OSError):
        return LogError(f"{path}: cannot read ({exc.strerror or exc})")
    if isinstance(exc, McapError):
        return LogError(f"{path}: the MCAP log is damaged ({text or type(exc).__name__}); {_CANNOT}")
    return LogError(
        f"{path}: the MCAP log holds records trapctl cannot read "
        f"({type(exc).__name__}: {text}); it is damaged or was not written by trapctl"
    )


def _open(path: Path) -> IO[bytes]:
    """A log file for reading: a regular file only (a FIFO would block forever) that starts
    like an MCAP file."""
    from trapctl.folders import SpecialFileError, open_regular

    try:
        f = open_regular(path)
    except FileNotFoundError:
        raise LogError(f"{path}: file not found; give a run folder or an .mcap file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory; give an .mcap file") from None
    except SpecialFileError as exc:
        raise LogError(f"{path}: {exc.kind}, not a log file; give a run folder or a run.mcap log") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        head = f.read(len(_MAGIC))
        f.seek(0)
    except OSError as exc:
        f.close()
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head != _MAGIC:
        f.close()
        what = "an empty file, not an MCAP log" if not head else "not an MCAP file"
        raise LogError(f"{path}: {what}; give a run folder or a run.mcap log")
    return f


@contextmanager
def open_log(path: str | Path) -> Iterator[IO[bytes]]:
    """The one way to open an MCAP log for reading (run.mcap, compare.mcap): every reader of a
    log goes through it, and reads it with :func:`log_reader`.

    The file must be a regular file (a FIFO would block forever), start and end like an MCAP
    file, and its summary section and data section must match their CRCs (the footer's
    ``summary_crc``, the data end record's ``data_section_crc``), so that a flipped byte is
    refused rather than read as a slightly different run. Inside the ``with`` block, what a
    damaged or foreign log raises (the mcap library, zstd, decoding) becomes a LogError too.

    Raises
    ------
    LogError
        One line naming the file and what is wrong: not found, not a regular file, not an
        MCAP file, truncated, or damaged (naming the chunk, by number and byte offset, where
        it can).
    """
    path = Path(path)
    with _open(path) as f:
        try:
            _check_crcs(f, path)
            f.seek(0)
            yield f
        except TrapctlError:
            raise
        except _mcap_errors() as exc:
            raise _damage(path, exc, f) from None


def _crc(stream: IO[bytes], start: int, end: int) -> int:
    """The CRC32 of the bytes ``start``..``end`` (end excluded) of ``stream``."""
    stream.seek(start)
    crc, left = 0, end - start
    while left > 0:
        block = stream.read(min(left, _CRC_BLOCK))
        if not block:
            break  # shorter than it was a moment ago: the CRC cannot match
        crc, left = zlib.crc32(block, crc), left - len(block)
    return crc


def _check_crcs(stream: IO[bytes], path: Path) -> None:
    """Refuse a log whose footer is missing or whose summary or data section fails its CRC
    (MCAP spec: the summary CRC covers the summary section and the footer up to the CRC; the
    data section CRC every byte from the start of the file to the data end record)."""
    size = os.fstat(stream.fileno()).st_size
    footer_at = size - _FOOTER.size - len(_MAGIC)
    stream.seek(max(footer_at, 0))
    tail = stream.read(_FOOTER.size + len(_MAGIC))
    if footer_at < len(_MAGIC) or tail[_FOOTER.size :] != _MAGIC or tail[0] != _OP_FOOTER:
        raise LogError(
            f"{path}: the MCAP log is truncated or damaged: it does not end with an MCAP footer "
            f"(cut short, or its writer was stopped before it finished); {_CANNOT}"
        )
    _op, length, summary_start, _offsets, summary_crc = _FOOTER.unpack_from(tail)
    summary_at = summary_start or footer_at  # no summary section: the CRC covers the footer alone
    if length != _FOOTER.size - 9 or not len(_MAGIC) < summary_at <= footer_at:
        raise LogError(f"{path}: the MCAP log is damaged: its footer does not point into the file; {_CANNOT}")
    if summary_crc and _crc(stream, summary_at, footer_at + _FOOTER.size - 4) != summary_crc:
        raise LogError(
            f"{path}: the MCAP log is damaged: its summary section (bytes {summary_at}.."
            f"{size}) fails its checksum; {_CANNOT}"
        )
    data_end = _data_end(stream, summary_at)
    if data_end is not None:
        at, data_crc = data_end
        if data_crc == 0 or _crc(stream, 0, at) == data_crc:
            return  # intact (or written without a CRC: then log_reader checks each chunk it reads)
    chunk = _damaged_chunk(stream)
    if chunk is not None:
        where = f"in {chunk}"
    elif data_end is None:
        where = "at its end (no data end record before the summary section)"
    else:
        where = "outside its chunks (in its header, metadata or attachments)"
    raise LogError(f"{path}: the MCAP log is damaged: its data section fails its checksum {where}; {_CANNOT}")


def _data_end(stream: IO[bytes], end: int) -> tuple[int, int] | None:
    """(offset, data section CRC) of the data end record that ends at ``end``, where the
    summary section starts (or the footer, without one); None if there is none. Its bytes are
    covered by neither CRC, so it must be exactly where the records lead."""
    if end >= len(_MAGIC) + _DATA_END.size:
        stream.seek(end - _DATA_END.size)
        opcode, length, crc = _DATA_END.unpack(stream.read(_DATA_END.size))
        if opcode == _OP_DATA_END and length == _DATA_END.size - 9:
            return end - _DATA_END.size, crc
    # Not the plain 13-byte record there (a longer one from a newer writer, or damage): walk the
    # records from the start, by their lengths.
    at, head = len(_MAGIC), struct.Struct("<BQ")
    while at + head.size <= end:
        stream.seek(at)
        opcode, length = head.unpack(stream.read(head.size))
        if opcode == _OP_DATA_END:
            if at + head.size + length != end or length < 4:
                return None
            (crc,) = struct.unpack("<I", stream.read(4))
            return at, crc
        at += head.size + length
    return None


def _damaged_chunk(stream: IO[bytes]) -> str | None:
    """ "chunk K of N (at byte B)" for the first chunk of the summary's chunk indexes that fails
    its CRC, does not decode, differs from its index, or whose message index does not match
    its messages; None if every chunk holds (or there is no readable summary)."""
    from mcap.reader import make_reader

    try:
        stream.seek(0)
        summary = make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - no summary to locate anything with
        return None
    if summary is None:
        return None
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for k, index in enumerate(indexes, 1):
        try:
            intact = _chunk_intact(stream, index)
        except Exception:  # noqa: BLE001 - whatever a damaged chunk raises
            intact = False
        if not intact:
            return f"chunk {k} of {len(indexes)} (at byte {index.chunk_start_offset})"
    return None


def _chunk_intact(stream: IO[bytes], index: Any) -> bool:
    """The chunk at ``index`` is what its chunk index says, decodes, matches its CRC, and each
    message index entry after it points at a message of its channel at its log time."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import get_chunk_data_stream

    stream.seek(index.chunk_start_offset)
    records = ReadDataStream(stream)
    if records.read1() != _OP_CHUNK or records.read8() != index.chunk_length - 9:
        return False
    chunk = Chunk.read(records)
    if (
        chunk.compression,
        len(chunk.data),
        chunk.uncompressed_size,
        chunk.message_start_time,
        chunk.message_end_time,
    ) != (
        index.compression,
        index.compressed_size,
        index.uncompressed_size,
        index.message_start_time,
        index.message_end_time,
    ):
        return False
    data, size = get_chunk_data_stream(chunk, validate_crc=True)
    body = data.read(size)
    messages: dict[int, tuple[int, int]] = {}  # offset in the chunk -> (channel, log time)
    at = 0
    while at < size:
        opcode, length = struct.unpack_from("<BQ", body, at)
        if opcode == _OP_MESSAGE:
            channel, _sequence, log_time = struct.unpack_from("<HIQ", body, at + 9)
            messages[at] = (channel, log_time)
        at += 9 + length
    if at != size:
        return False
    start = index.chunk_start_offset + index.chunk_length
    for channel, offset in index.message_index_offsets.items():
        if not start <= offset < start + index.message_index_length:
            return False
        stream.seek(offset)
        records = ReadDataStream(stream)
        if records.read1() != _OP_MESSAGE_INDEX:
            return False
        records.read8()
        entry = MessageIndex.read(records)
        if entry.channel_id != channel or any(messages.get(o) != (channel, t) for t, o in entry.records):
            return False
    return True


def read_metadata(path: str | Path, name: str, prefix: str = "") -> dict[str, Any] | None:
    """The metadata record ``name`` written for ``prefix``, unflattened; None if absent."""
    with open_log(path) as f:
        return _metadata(log_reader(f), name, prefix)


def _metadata(reader: Any, name: str, prefix: str) -> dict[str, Any] | None:
    for record in reader.iter_metadata():
        data = dict(record.metadata)
        if record.name == name and data.pop(PREFIX_KEY, "") == prefix:
            return _unflatten(data)
    return None


def log_format(path: str | Path) -> int:
    """The log format version of a trapctl log: its ``trapctl.log_format`` record's
    ``version``, or 1 for the logs written before that record existed (all JSON).

    Raises
    ------
    LogError
        The file is unreadable, or was written by a newer trapctl (a version this one does
        not know).
    """
    with open_log(path) as f:
        return _log_format(log_reader(f), Path(path))


def _log_format(reader: Any, path: Path) -> int:
    # One open log serves every query of a reader (each open checks the CRCs of the whole file).
    record = _metadata(reader, LOG_FORMAT_METADATA, "")
    if record is None:
        return 1
    version = record.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise LogError(f"{path}: {LOG_FORMAT_METADATA} has version {version!r}; expected a whole number >= 1")
    if version > LOG_FORMAT:
        raise LogError(
            f"{path}: log format {version}, newer than this trapctl reads (up to {LOG_FORMAT}); "
            f"upgrade trapctl (pip install -U trapctl)"
        )
    return version


def log_prefixes(path: str | Path) -> list[str]:
    """The topic prefixes of the traces a log holds (``[""]`` for a run's ``run.mcap``,
    ``["/c1", "/c2", …]`` for a ``compare.mcap``), in the order they were written."""
    found: list[str] = []
    with open_log(path) as f:
        for record in log_reader(f).iter_metadata():
            prefix = record.metadata.get(PREFIX_KEY, "")
            if record.name == SPEC_METADATA and prefix not in found:
                found.append(prefix)
    return found


def read_trace(path: str | Path, prefix: str = "") -> Trace:
    """Rebuild the full Trace of a log from the log alone (log format 1 or 2).

    The experiment comes from the ``trapctl.spec`` metadata; every per-sample array from
    ``/robot/state``, ``/reference/state`` and ``/control`` (exactly, since JSON round-trips
    Python floats), each message placed at sample ``log_time // T0_ns`` (in format 1 that is
    also its ``sequence``). ``solve_time`` is wall-clock and never logged: it comes back as
    zeros.

    Raises
    ------
    LogError
        The file is missing, is not MCAP, or lacks the trapctl records for ``prefix``.
    """
    from trapctl.spec import parse_spec

    path = Path(path)
    with open_log(path) as f:
        reader = log_reader(f)
        version = _log_format(reader, path)
        spec = _metadata(reader, SPEC_METADATA, prefix)
        if spec is None:
            where = f" for topic prefix {prefix!r}" if prefix else ""
            raise LogError(f"{path}: no {SPEC_METADATA} metadata{where}; not a trapctl log")
        try:
            # A csv trajectory's file is named relative to the log's folder (a run folder's
            # trajectory.csv); its recorded SHA-256 is checked, so its size was accepted once.
            experiment = parse_spec(spec, f"{path} ({SPEC_METADATA})", base_dir=path.parent, allow_large=True)
        except SpecError as exc:
            raise LogError(f"{path}: the logged spec does not validate: {exc}") from None
        n_total = experiment.n_samples + 1
        t0_ns = ns_of(experiment.sample_time)
        arrays: dict[str, np.ndarray] = {}
        dtypes = {"boolean": np.bool_, "integer": np.int64, "number": np.float64}
        for table in _READ_BACK.values():
            for _f, attr, jtype, _d in table:
                arrays[attr] = np.zeros(n_total, dtype=dtypes[jtype])
        seen = {topic: np.zeros(n_total, dtype=bool) for topic in _READ_BACK}
        topics = {prefix + topic: topic for topic in _READ_BACK}
        for _schema, channel, message in reader.iter_messages(topics=list(topics)):
            topic = topics[channel.topic]
            n, off = divmod(message.log_time, t0_ns)
            if version == 1:  # format 1 numbered the messages by sample
                n, off = message.sequence, message.log_time - message.sequence * t0_ns
            if off or not 0 <= n < n_total:
                raise LogError(
                    f"{path}: {channel.topic} has a message at {message.log_time} ns, not a sample "
                    f"time n * {t0_ns} ns with n in 0..{n_total - 1}"
                )
            body = json.loads(message.data)
            for fname, attr, _t, _d in _READ_BACK[topic]:
                arrays[attr][n] = body[fname] if fname in body else _ADDED_FIELDS[fname]
            seen[topic][n] = True
    for topic, mask in seen.items():
        if not mask.all():
            missing = int(np.count_nonzero(~mask))
            raise LogError(f"{path}: {prefix + topic} misses {missing} of {n_total} samples; the log is incomplete")
    for name in _NOT_LOGGED:
        arrays[name] = np.zeros(n_total, dtype=np.float64)
    return Trace(experiment=experiment, **{name: arrays[name] for name in TRACE_ARRAYS})


def read_messages(path: str | Path, topics: Sequence[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log time ns, message as a dict)`` of every message of a log (or of ``topics``),
    in log-time order, whatever its encoding: JSON as it is, protobuf decoded with the
    descriptors embedded in the file (google.protobuf), every field present, a
    ``google.protobuf.Timestamp`` or ``Duration`` as ``{"sec", "nsec"}`` (as in JSON), enums
    as numbers.

    Raises
    ------
    LogError
        The file is unreadable, or a message does not decode with its schema.
    """
    path = Path(path)
    decoders: dict[int, Any] = {}
    with open_log(path) as f:
        reader = log_reader(f)
        for schema, channel, message in reader.iter_messages(topics=list(topics) if topics is not None else None):
            if channel.message_encoding == "json":
                yield channel.topic, message.log_time, json.loads(message.data)
                continue
            if channel.message_encoding != "protobuf" or schema is None or schema.encoding != "protobuf":
                raise LogError(
                    f"{path}: {channel.topic} is {channel.message_encoding!r} with schema encoding "
                    f"{schema.encoding if schema else None!r}; trapctl reads json and protobuf"
                )
            if schema.id not in decoders:
                decoders[schema.id] = _protobuf_class(schema.name, bytes(schema.data))
            msg = decoders[schema.id]()
            msg.ParseFromString(message.data)
            yield channel.topic, message.log_time, _proto_dict(msg)


def _protobuf_class(name: str, file_descriptor_set: bytes) -> Any:
    """The message class ``name`` built from a schema's FileDescriptorSet (as the MCAP spec
    embeds protobuf schemas)."""
    try:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    except ImportError:
        raise LogError("decoding protobuf topics needs the protobuf package: pip install protobuf") from None
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for proto in fds.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


_TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


def _repeated(fd: Any) -> bool:
    # protobuf >= 6 has FieldDescriptor.is_repeated; `label` is deprecated there.
    flag = getattr(fd, "is_repeated", None)
    return bool(flag) if flag is not None else fd.label == fd.LABEL_REPEATED


def _proto_dict(msg: Any) -> Any:
    desc = msg.DESCRIPTOR
    if desc.full_name in _TIME_TYPES:
        return {"sec": msg.seconds, "nsec": msg.nanos}
    out: dict[str, Any] = {}
    for fd in desc.fields:
        value = getattr(msg, fd.name)
        is_message = fd.message_type is not None
        if _repeated(fd):
            out[fd.name] = [_proto_dict(v) for v in value] if is_message else list(value)
        else:
            out[fd.name] = _proto_dict(value) if is_message else value
    return out


def log_info(path: str | Path) -> dict[str, Any]:
    """Topics (schema, message count), total messages, time range, metadata and attachments.

    Returns
    -------
    dict
        ``topics``: {topic: {"schema": name, "messages": count}}; ``messages``; ``start_ns``,
        ``end_ns`` (log times) and ``duration_s``; ``metadata`` and ``attachments`` (names);
        ``library`` (the writer's header string); ``log_format`` (1 or 2, see
        :func:`log_format`).
    """
    path = Path(path)
    with open_log(path) as f:
        reader = log_reader(f)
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
        version = _log_format(reader, path)
    return {
        "path": str(path),
        "log_format": version,
        "library": header.library,
        "topics": dict(sorted(topics.items())),
        "messages": int(total),
        "start_ns": int(start),
        "end_ns": int(end),
        "duration_s": (int(end) - int(start)) / 1e9,
        "metadata": metadata,
        "attachments": attachments,
    }


def is_trapctl_log(path: Path) -> bool:
    """A log trapctl wrote: an intact MCAP file (:func:`open_log`) holding trapctl's spec
    metadata. The run and compare folder rules ask it before a folder may be replaced."""
    try:
        with open_log(path) as f:
            return any(m.name == SPEC_METADATA for m in log_reader(f).iter_metadata())
    except Exception:  # noqa: BLE001 - any damage means: not provably ours
        return False
