"""Writing a run's log (docs/architecture.md#mcap-log): :class:`TraceLogWriter` and
:func:`write_trace`, through the Foxglove SDK's MCAP writer.

The Foxglove SDK is imported inside the functions that need it: a module that imports this
one starts without it.
"""

from __future__ import annotations

import heapq
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from trapctl.errors import OutputError, RunError, SpecError, TrapctlError
from trapctl.mcaplog.schemas import (
    FOXGLOVE_LOG,
    FRAME_TRANSFORMS,
    JSON_TYPES,
    LOG_FORMAT,
    LOG_FORMAT_METADATA,
    MESSAGE_ENCODING,
    PHYSICS_TOPIC_SCHEMAS,
    POSE_IN_FRAME,
    PREFIX_KEY,
    PROFILE,
    SCENE_UPDATE,
    SCHEMA_ENCODING,
    SPEC_METADATA,
    SUMMARY_METADATA,
    TOPIC_SCHEMAS,
    ns_of,
    schema_for,
)
from trapctl.signals import HeldSignals
from trapctl.topics import (
    LOG,
    PHYSICS_FIELDS,
    REFERENCE_PATH,
    REFERENCE_POSE,
    ROBOT_BODY,
    ROBOT_PATH,
    ROBOT_PHYSICS,
    ROBOT_POSE,
    TF,
    WORLD_FRAME,
)
from trapctl.trace import TRACE_ARRAYS, Trace
from trapctl.version import __version__

__all__ = ["TraceLogWriter", "write_trace", "frame_names"]

# Pioneer 3-AT body, m (paper §V.B: 0.508 long, 0.497 wide, 0.277 high): drawn at base_link.
_BODY_SIZE = (0.508, 0.497, 0.277)
_PATH_THICKNESS = 0.03  # m, world units
_TRAIL_STEP_S = 0.5  # one robot-path point every half second of simulated time
_TRAIL_PUBLISH_S = 1.0  # a /robot/path segment once per simulated second
# The whole trail, sent once at the end of the run (so that a viewer that shows the last message
# of each topic shows it all), is thinned to at most this many points: the points every
# _TRAIL_STEP_S doubled until it fits, so it spans the whole run evenly at a bounded size.
_TRAIL_MAX_POSES = 500
_TRAIL_COLOR = (0.9, 0.33, 0.05)  # #e6550d, the layout's first controller colour
_REFERENCE_COLOR = (0.2, 0.6, 1.0)
# Points of a smooth /reference/path (one lap at most): 500 on a lap of the paper's 1.5 m circle
# are 19 mm apart and 0.03 mm from the arc; a fixed cost of every log, so no more than that.
_REFERENCE_POINTS = 500
_BLOCK = 1024  # samples turned into JSON text at a time: bounded memory, whatever the run length
_PREFIX_RE = re.compile(r"^(/[A-Za-z0-9_.-]+)*$")


def _dumps(obj: Any) -> str:
    # Canonical JSON: the one place that decides the bytes of every message and record.
    return json.dumps(obj, allow_nan=False, separators=(",", ":"), sort_keys=True)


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
    for topic, _desc, table in JSON_TYPES.values():
        body: dict[str, Any] = {"timestamp": _STAMP_SLOTS}
        for fname, attr, _t, _d in table:
            body[fname] = _slot(attr)
        payloads.append((topic, body))
    return [(topic, _Template.of(payload)) for topic, payload in payloads]


def _physics_template() -> _Template:
    """The /robot/physics message of a sample (a physics plant's trace only)."""
    body: dict[str, Any] = {"timestamp": _STAMP_SLOTS}
    for name, _desc in PHYSICS_FIELDS:
        body[name] = _slot(name)
    return _Template.of(body)


def _physics_columns(trace: Trace, prefix: str) -> dict[str, np.ndarray] | None:
    """A physics plant's per-sample arrays, checked for shape and finiteness; None for the other plants."""
    if trace.physics is None:
        return None
    columns = {name: np.asarray(trace.physics[name], dtype=np.float64) for name, _desc in PHYSICS_FIELDS}
    for name, values in columns.items():
        if values.shape != (len(trace),):
            raise RunError(f"physics array {name} has shape {values.shape}, expected ({len(trace)},)")
        bad = ~np.isfinite(values)
        if bad.any():
            n = int(np.argmax(bad))
            raise RunError(
                f"{trace.experiment.name}: sample {n} (t = {float(trace.t[n])!r} s) has a non-finite value on "
                f"{prefix + ROBOT_PHYSICS} ({name} = {float(values[n])!r}); the log takes finite numbers only"
            )
    return columns


def _logged_columns(trace: Trace) -> dict[str, np.ndarray]:
    """Every array the per-sample messages carry, by Trace attribute (the e_* errors too),
    each checked to hold one value per sample."""
    n_total = len(trace)
    for name in TRACE_ARRAYS:
        shape = getattr(trace, name).shape
        if shape != (n_total,):
            raise RunError(f"trace array {name} has shape {shape}, expected ({n_total},)")
    return {attr: getattr(trace, attr) for _topic, _desc, table in JSON_TYPES.values() for _f, attr, _t, _d in table}


def _check_finite(trace: Trace, columns: Mapping[str, np.ndarray], prefix: str) -> None:
    """``allow_nan=False`` for the templated messages (and the poses, which carry the same
    values), checked once per trace: the first non-finite value (by sample, then by topic and
    field) is refused, naming the sample, its time and the field."""
    first: tuple[int, str, str, float] | None = None
    for topic, _desc, table in JSON_TYPES.values():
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
    segment: list[Any] = field(default_factory=list)  # /robot/path: the points since the last segment
    segments: int = 0  # /robot/path segments sent so far (each an entity of its own)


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

    def _register(self, prefix: str, *, physics: bool = False) -> _Channels:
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
            SCENE_UPDATE: typed.SceneUpdateChannel,
            FOXGLOVE_LOG: typed.LogChannel,
        }
        channels: dict[str, Any] = {}
        topics = {**TOPIC_SCHEMAS, **PHYSICS_TOPIC_SCHEMAS} if physics else TOPIC_SCHEMAS
        for topic, schema in topics.items():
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
            chans = self._register(prefix, physics=trace.physics is not None)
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
            Point3,
            Pose,
            PoseInFrame,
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
        physics = _physics_columns(trace, ch.prefix)
        physics_template = _physics_template() if physics is not None else None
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
            if physics is not None and physics_template is not None:
                p_block = {name: arr[start:stop] for name, arr in physics.items()}
                p_texts = _sample_texts(p_block, {k: a.tolist() for k, a in p_block.items()}, t_block)
                json_rows = [(*row, extra) for row, extra in zip(json_rows, physics_template.fill(p_texts))]
                json_logs_here = (*json_logs, logs[ROBOT_PHYSICS])
            else:
                json_logs_here = json_logs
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
                batch += zip(json_logs_here, json_rows[i])
                publish = n % publish_step == 0 or n == last
                if n % trail_step == 0 or publish:
                    ch.segment.append(Point3(x=x[i], y=y[i]))
                if publish and n:
                    # O(1) per sample: each segment carries only the points since the last one
                    # (from the last one's end, so they join), as an entity of its own that the
                    # 3D panel keeps beside the others; the end replaces them by the whole trail.
                    trail = self._whole_trail(trace, trail_step, stamp) if n == last else self._segment(ch, stamp)
                    batch.append((robot_path, trail))
                    ch.segment = [ch.segment[-1]]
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
        from foxglove.messages import Point3

        from trapctl.reference import path_points

        exp = trace.experiment
        pts = np.asarray(path_points(exp.trajectory, float(trace.t[-1]), _REFERENCE_POINTS), dtype=float).reshape(-1, 2)
        if not np.isfinite(pts).all():
            raise RunError(
                f"{exp.name}: sample 0 (t = {float(trace.t[0])!r} s) has a non-finite value on "
                f"{prefix + REFERENCE_PATH}; the log takes finite numbers only"
            )
        line = _line_strip([Point3(x=px, y=py) for px, py in pts.tolist()], _REFERENCE_COLOR)
        return _scene_update(stamp, WORLD_FRAME, "reference_path", lines=[line], frame_locked=False)

    @staticmethod
    def _robot_body(ch: _Channels, stamp: Any) -> Any:
        from foxglove.messages import Color, CubePrimitive, Pose, Quaternion, Vector3

        lx, ly, lz = _BODY_SIZE
        # The body stands on the ground plane.
        pose = Pose(position=Vector3(x=0.0, y=0.0, z=lz / 2), orientation=Quaternion(w=1.0))
        cube = CubePrimitive(pose=pose, size=Vector3(x=lx, y=ly, z=lz), color=Color(r=0.9, g=0.3, b=0.1, a=0.8))
        return _scene_update(stamp, ch.robot_frame, "robot_body", cubes=[cube], frame_locked=True)

    @staticmethod
    def _segment(ch: _Channels, stamp: Any) -> Any:
        """The /robot/path SceneUpdate of one simulated second: the trail's points since the
        last segment as a LINE_STRIP entity ``robot_path/<k>`` that stays until the end."""
        ch.segments += 1
        return _scene_update(
            stamp,
            WORLD_FRAME,
            f"robot_path/{ch.segments}",
            lines=[_line_strip(ch.segment, _TRAIL_COLOR)],
            frame_locked=False,
        )

    @staticmethod
    def _whole_trail(trace: Trace, trail_step: int, stamp: Any) -> Any:
        """The last /robot/path SceneUpdate: every segment deleted and the whole trail as one
        LINE_STRIP entity ``robot_path``, a point every ``trail_step`` samples (doubled until at
        most _TRAIL_MAX_POSES points) and the last sample."""
        from foxglove.messages import Point3, SceneEntityDeletion, SceneEntityDeletionType

        last = len(trace) - 1
        stride = trail_step
        while last // stride + 1 > _TRAIL_MAX_POSES:
            stride *= 2
        samples = [*range(0, last, stride), last]
        points = [Point3(x=px, y=py) for px, py in zip(trace.x[samples].tolist(), trace.y[samples].tolist())]
        everything = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All, id="")
        return _scene_update(
            stamp,
            WORLD_FRAME,
            "robot_path",
            lines=[_line_strip(points, _TRAIL_COLOR)],
            frame_locked=False,
            deletions=[everything],
        )


def _line_strip(points: list[Any], rgb: tuple[float, float, float]) -> Any:
    """A LINE_STRIP through ``points`` in world units, opaque ``rgb``."""
    from foxglove.messages import Color, LinePrimitive, LinePrimitiveLineType

    r, g, b = rgb
    return LinePrimitive(
        type=LinePrimitiveLineType.LineStrip,
        pose=_identity_pose(),
        thickness=_PATH_THICKNESS,
        scale_invariant=False,
        points=points,
        color=Color(r=r, g=g, b=b, a=1.0),
    )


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
    deletions: list[Any] | None = None,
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
    return SceneUpdate(deletions=deletions or [], entities=[entity])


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
