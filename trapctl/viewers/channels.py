"""One set of channel definitions for the MCAP log and the live view (docs/architecture.md#mcap-log).

The live view does not encode anything itself: it serves the channels and messages of the run's
own ``run.mcap``, read back with the MCAP reader. So the WebSocket carries exactly the topics,
schemas (name, encoding, bytes), message encodings and message bytes the log holds, whatever
writer produced the log (the Foxglove SDK's protobuf and JSON channels since log format 2,
trapctl's JSON templates before), and there is no second copy of the encoding to
drift from the first.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from trapctl.errors import LogError

__all__ = ["ChannelDef", "log_channels", "log_messages"]


@dataclass(frozen=True)
class ChannelDef:
    """A channel as the log declares it.

    Attributes
    ----------
    topic : the topic, e.g. ``/control`` or ``/c1/control``.
    message_encoding : ``json`` or ``protobuf``.
    schema_name : e.g. ``trapctl.Control`` or ``foxglove.FrameTransforms``.
    schema_encoding : ``jsonschema`` or ``protobuf`` (a FileDescriptorSet).
    schema_data : the schema's bytes as embedded in the log.
    message_count : how many messages the log holds on it (1: sent once, at t = 0).
    """

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_count: int


def log_channels(path: str | Path) -> list[ChannelDef]:
    """The channels of a finished log, in channel-id order, from its summary section."""
    from trapctl.mcaplog import log_reader, open_log

    path = Path(path)
    with open_log(path) as f:  # inside: a summary that names what it lacks is a damaged log too
        summary = log_reader(f).get_summary()
        if summary is None or summary.statistics is None:
            raise LogError(f"{path}: the log has no summary section (unfinished); it cannot be served")
        counts = summary.statistics.channel_message_counts
        out = []
        for cid, channel in sorted(summary.channels.items()):
            schema = summary.schemas[channel.schema_id]
            out.append(
                ChannelDef(
                    topic=channel.topic,
                    message_encoding=channel.message_encoding,
                    schema_name=schema.name,
                    schema_encoding=schema.encoding,
                    schema_data=bytes(schema.data),
                    message_count=int(counts.get(cid, 0)),
                )
            )
    return out


def log_messages(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log time ns, message bytes)`` of every message of the log, in the order the
    writer wrote them (trapctl writes in log-time order), read record by record."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from trapctl.mcaplog import open_log

    topics: dict[int, str] = {}
    with open_log(path) as f:
        for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                yield topics[record.channel_id], record.log_time, bytes(record.data)
