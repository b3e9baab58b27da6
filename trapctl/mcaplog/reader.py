"""Reading a trapctl log back (docs/architecture.md#mcap-log): the Trace, the metadata, the
messages, a summary of the file; log format 1 or 2.

Every reader opens the file with :func:`~trapctl.mcaplog.opener.open_log` and reads it with
:func:`~trapctl.mcaplog.opener.log_reader`.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trapctl.errors import LogError, SpecError
from trapctl.mcaplog.opener import log_reader, open_log
from trapctl.mcaplog.schemas import (
    CONTROL_FIELDS,
    LOG_FORMAT,
    LOG_FORMAT_METADATA,
    PREFIX_KEY,
    REFERENCE_STATE_FIELDS,
    ROBOT_STATE_FIELDS,
    SPEC_METADATA,
    ns_of,
)
from trapctl.topics import CONTROL, REFERENCE_STATE, ROBOT_STATE
from trapctl.trace import TRACE_ARRAYS, Trace

__all__ = [
    "read_trace",
    "read_metadata",
    "read_messages",
    "log_format",
    "log_prefixes",
    "log_info",
    "is_trapctl_log",
]

# The topics read_trace rebuilds the Trace from, and which arrays they carry.
_READ_BACK = {ROBOT_STATE: ROBOT_STATE_FIELDS, REFERENCE_STATE: REFERENCE_STATE_FIELDS, CONTROL: CONTROL_FIELDS}
_NOT_LOGGED = ("solve_time",)  # wall-clock: never in the log (docs/architecture.md#mcap-log)
# Fields added after the first logs were written, with the value a log without them means.
_ADDED_FIELDS: dict[str, Any] = {"solver_failure": False}


def _unflatten(flat: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for path, text in flat.items():
        keys = path.split(".")
        node = out
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = json.loads(text)
    return out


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
    return Trace(experiment, **{name: arrays[name] for name in TRACE_ARRAYS})  # type: ignore[arg-type]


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
