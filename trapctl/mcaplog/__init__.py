"""Trace ⇄ MCAP (docs/architecture.md#mcap-log): a log that Foxglove, Rerun and any MCAP reader can decode.

The log is written by the Foxglove SDK (``foxglove-sdk``: its Rust MCAP writer, its typed
channels). Log format 2 (metadata record ``trapctl.log_format``, ``version`` 2):

- the Foxglove well-known types (``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``,
  ``foxglove.SceneUpdate``, ``foxglove.Log``) are protobuf, with
  the SDK's FileDescriptorSet embedded as each schema (``encoding="protobuf"``): Foxglove's 3D
  panel and Rerun's ``foxglove`` decoder both recognise them by name;
- our own types (``trapctl.*``) are JSON (``message_encoding="json"``) with a plain
  ``"type": "object"`` JSON Schema without ``$ref``, so Foxglove's plot panel draws every
  field by name.

Format 1 (the logs of trapctl before format 2, no ``trapctl.log_format`` record) had every
topic in JSON, ``/tf`` as two ``foxglove.FrameTransform`` messages per sample, and the sample
index as the message ``sequence``. The readers read both (:func:`log_format`).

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

The package: :mod:`~trapctl.mcaplog.schemas` (names, schemas, the format's rules),
:mod:`~trapctl.mcaplog.writer` (the writer), :mod:`~trapctl.mcaplog.opener` (:func:`open_log`,
the one way a log is opened for reading) and :mod:`~trapctl.mcaplog.reader` (the readers).
Import the names from here.
"""

from __future__ import annotations

from trapctl import topics
from trapctl.mcaplog.opener import log_reader, open_log
from trapctl.mcaplog.reader import (
    is_trapctl_log,
    log_format,
    log_info,
    log_prefixes,
    read_messages,
    read_metadata,
    read_trace,
)
from trapctl.mcaplog.schemas import (
    CONTROL_FIELDS,
    FOXGLOVE_SCHEMAS,
    LOG_FORMAT,
    LOG_FORMAT_METADATA,
    PREFIX_KEY,
    REFERENCE_STATE_FIELDS,
    ROBOT_STATE_FIELDS,
    SPEC_METADATA,
    SUMMARY_METADATA,
    TOPIC_SCHEMAS,
    TRACKING_ERROR_FIELDS,
    ns_of,
    schema_for,
)
from trapctl.mcaplog.writer import TraceLogWriter, frame_names, write_trace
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
    "ROBOT_STATE_FIELDS",
    "REFERENCE_STATE_FIELDS",
    "CONTROL_FIELDS",
    "TRACKING_ERROR_FIELDS",
    "frame_names",
    "ns_of",
]
