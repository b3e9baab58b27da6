"""The live view (issue 13, part 2): ``trapctl run --live`` over the Foxglove WebSocket protocol.

The server is the real Foxglove SDK in a real ``trapctl`` process; the client is written here
on the ``websockets`` package and speaks the protocol itself: JSON ``advertise`` in, JSON
``subscribe`` out, binary ``messageData`` frames in (opcode 0x01, subscription id u32, log
time u64, payload, little endian). The SDK names the protocol ``foxglove.sdk.v1`` (the
framing of ``foxglove.websocket.v1`` under a new name; the SDK refuses the old name), so the
client offers both, as the Foxglove app does. What it receives is checked against its schemas and against the run's ``run.mcap``
read with the MCAP reader.
"""

from __future__ import annotations

import asyncio
import base64
import json
import queue
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

import jsonschema
import websockets  # in the test extra, with foxglove-sdk: these tests run for real, never skip
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from trapctl.viewers.live import check_live_options, is_loopback

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "configs" / "square.yaml"  # corners: infeasible samples, so /log carries warnings
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
STATUS: list[str] = []  # the server's text frames after subscribing (status, unadvertise)


def start(cwd: Path, *args: str) -> tuple[subprocess.Popen[str], queue.Queue[str]]:
    p = subprocess.Popen([sys.executable, "-m", "trapctl", *args], cwd=cwd, stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            lines.put(line)
        lines.put("")  # EOF

    threading.Thread(target=pump, daemon=True).start()
    return p, lines


def wait_line(lines: queue.Queue[str], pattern: str, seen: list[str], timeout: float = 90) -> re.Match[str]:
    while True:
        line = lines.get(timeout=timeout)
        seen.append(line)
        if not line:
            raise AssertionError("trapctl ended before printing " + pattern + ":\n" + "".join(seen))
        m = re.search(pattern, line)
        if m:
            return m


def mcap_channels_and_messages(path: Path) -> tuple[dict[str, dict[str, Any]], list[tuple[str, int, bytes]]]:
    channels: dict[str, dict[str, Any]] = {}
    messages = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            channels[channel.topic] = {"encoding": channel.message_encoding, "schemaName": schema.name,
                                       "schemaEncoding": schema.encoding, "schema": schema_text(schema.encoding, schema.data)}
        for _s, channel, message in reader.iter_messages(log_time_order=False):
            messages.append((channel.topic, message.log_time, bytes(message.data)))
    return channels, messages


def schema_text(encoding: str, data: bytes) -> str:
    """A schema as the protocol advertises it: JSON Schema as text, a binary schema (protobuf's
    FileDescriptorSet) in base64."""
    return data.decode() if encoding == "jsonschema" else base64.b64encode(data).decode()


def decoder(channel: dict[str, Any]) -> Any:
    """check(data) for an advertised channel: JSON against its JSON Schema; protobuf parsed
    with the descriptors it advertises (google.protobuf), re-encoding to the same bytes."""
    if channel["encoding"] == "json":
        validator = jsonschema.Draft7Validator(json.loads(channel["schema"]))
        return lambda data: validator.validate(json.loads(data))
    assert (channel["encoding"], channel["schemaEncoding"]) == ("protobuf", "protobuf"), channel
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for proto in fds.file:
        pool.Add(proto)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))

    def check(data: bytes) -> None:
        assert cls.FromString(data).SerializeToString() == data

    return check


def run_ended(topic: str, data: bytes, received: list[tuple[str, int, bytes]]) -> bool:
    return topic.endswith("/log") and b"end: " in data  # the run's last foxglove.Log message


async def receive_all(url: str, n_channels: int, stop: Any = run_ended) -> tuple[dict[int, Any], list[tuple[str, int, bytes]]]:
    """Connect, wait for ``n_channels`` advertised channels, subscribe to all, collect the
    messageData frames until ``stop(topic, data, received)`` (default: the run's final /log
    message) or the server closes."""
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=60) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels: dict[int, Any] = {}
        while len(channels) < n_channels:
            msg = await asyncio.wait_for(ws.recv(), 60)
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc["op"] == "advertise":
                    channels.update({c["id"]: c for c in doc["channels"]})
        subs = [{"id": 100 + i, "channelId": cid} for i, cid in enumerate(sorted(channels))]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        topic_of = {s["id"]: channels[s["channelId"]]["topic"] for s in subs}
        received: list[tuple[str, int, bytes]] = []
        while True:
            try:
                msg = await asyncio.wait_for(ws.recv(), 60)
            except websockets.ConnectionClosed:
                break
            if isinstance(msg, str):
                STATUS.append(msg)
            if isinstance(msg, bytes) and msg[0] == OP_MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
                topic = topic_of[sub_id]
                received.append((topic, log_time, msg[13:]))
                if stop(topic, msg[13:], received):
                    break
        return channels, received


def test_live_run_serves_what_the_log_holds(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # 8 s: past the square's first corner (6.7 s), so /log carries infeasible-sample warnings.
    p, lines = start(tmp_path, "run", str(SPEC), "--set", "duration=8", "--live", "--port", "0",
                     "--rate", "0", "--out", str(out), "-q")
    seen: list[str] = []
    try:
        url = wait_line(lines, r"serving (ws://127\.0\.0\.1:\d+)", seen)[1]
        channels, received = asyncio.run(receive_all(url, n_channels=11))
        assert p.stdout is not None
        stdout = p.stdout.read()
        p.wait(timeout=120)
    finally:
        p.kill() if p.poll() is None else None
    assert p.returncode == 0, "".join(seen)
    assert stdout.strip() == str(out)
    logged_channels, logged = mcap_channels_and_messages(out / "run.mcap")
    # The same topics, encodings and schemas as the log.
    advertised = {c["topic"]: {k: c[k] for k in ("encoding", "schemaName", "schemaEncoding", "schema")}
                  for c in channels.values()}
    assert advertised == logged_channels
    # Every message decodes against its advertised schema ...
    validators = {c["topic"]: decoder(c) for c in channels.values()}
    for topic, _t, data in received:
        validators[topic](data)
    # ... and the stream is the log: every message, same bytes and log times, in order per topic.
    missing = Counter(m[0] for m in logged) - Counter(m[0] for m in received)
    assert len(received) == len(logged), (missing, STATUS)
    for topic in logged_channels:
        assert [m for m in received if m[0] == topic] == [m for m in logged if m[0] == topic], topic
    assert any(b"infeasible" in data for topic, _t, data in received if topic == "/log")


def test_a_late_viewer_still_gets_the_path_and_ctrl_c_exits_130_and_frees_the_port(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "live"
    p, lines = start(tmp_path, "run", str(SPEC), "--set", "duration=60", "--set", "robot.model=kinematic", "--live",
                     "--port", "0", "--rate", "5", "--no-wait", "--out", str(out))
    seen: list[str] = []
    try:
        url = wait_line(lines, r"serving (ws://127\.0\.0\.1:\d+)", seen)[1]
        port = int(url.rsplit(":", 1)[1])
        wait_line(lines, r"live: streaming \d+ messages", seen)
        # Join late: follow /tf until t >= 1 s has gone out (so the t = 0 messages have too),
        # then subscribe to the path and the body, sent once at t = 0: they come again.
        once_t = asyncio.run(join_late(url, once=("/reference/path", "/robot/body"), after_ns=1_000_000_000))
        assert once_t == {"/reference/path": 0, "/robot/body": 0}  # as the log holds them
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
        while (line := lines.get(timeout=60)):  # the rest of stderr, to its end
            seen.append(line)
    finally:
        p.kill() if p.poll() is None else None
    assert p.returncode == 130, "".join(seen)
    assert "interrupted" in "".join(seen)
    assert not out.exists()
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
    assert_port_free(port)


async def join_late(url: str, once: tuple[str, ...], after_ns: int) -> dict[str, int]:
    """Subscribe to /tf, wait for a message at or after ``after_ns``, then subscribe to the
    ``once`` topics; return the log time of the first message received on each."""
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=60) as ws:
        ids: dict[str, int] = {}
        while not {"/tf", *once} <= set(ids):
            msg = await asyncio.wait_for(ws.recv(), 60)
            if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                ids.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": ids["/tf"]}]}))
        topic_of = {1: "/tf"}
        first: dict[str, int] = {}
        while set(first) != set(once):
            msg = await asyncio.wait_for(ws.recv(), 60)
            if not (isinstance(msg, bytes) and msg[0] == OP_MESSAGE_DATA):
                continue
            sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
            topic = topic_of[sub_id]
            if topic == "/tf" and log_time >= after_ns and len(topic_of) == 1:
                subs = [{"id": 2 + i, "channelId": ids[t]} for i, t in enumerate(once)]
                topic_of.update({2 + i: t for i, t in enumerate(once)})
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif topic in once:
                first.setdefault(topic, log_time)
        return first


def assert_port_free(port: int) -> None:
    with socket.socket() as s:  # nothing listens any more, and the port can be bound again
        assert s.connect_ex(("127.0.0.1", port)) != 0
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


def test_ctrl_c_while_waiting_for_a_viewer_exits_130(tmp_path: Path) -> None:
    out = tmp_path / "live"
    p, lines = start(tmp_path, "run", str(SPEC), "--set", "duration=2", "--live", "--port", "0", "--out", str(out))
    seen: list[str] = []
    try:
        port = int(wait_line(lines, r"serving ws://127\.0\.0\.1:(\d+)", seen)[1])
        wait_line(lines, r"waiting for a Foxglove client", seen)
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
    finally:
        p.kill() if p.poll() is None else None
    assert p.returncode == 130, "".join(seen)
    assert sorted(x.name for x in tmp_path.iterdir()) == []
    assert_port_free(port)


def test_bad_live_options_are_one_line_and_exit_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from trapctl.cli import app

    monkeypatch.chdir(tmp_path)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        for args, word in ((["--rate", "-1"], "--rate"), (["--rate", "nan"], "--rate"), (["--port", "70000"], "--port"),
                           (["--port", str(taken)], "--port"), (["--host", "no such host"], "--host"),
                           # Refused before the warning about serving beyond this machine, and
                           # before the run, also with --port 0 (192.0.2.1: TEST-NET-1, nobody's).
                           (["--host", "999.1.1.1"], "--host 999.1.1.1"),
                           (["--host", "999.1.1.1", "--port", "0"], "--host 999.1.1.1"),
                           (["--host", "192.0.2.1", "--port", "0"], "--host 192.0.2.1")):
            out = tmp_path / "r"
            r = CliRunner().invoke(app, ["run", str(SPEC), "--set", "duration=1", "--live", "--no-wait",
                                         "--out", str(out), *args])
            assert r.exit_code == 2, (args, r.stderr)
            assert r.stderr.count("\n") == 1 and word in r.stderr, (args, r.stderr)
            assert not out.exists()
    r = CliRunner().invoke(app, ["run", str(SPEC), "--rate", "2", "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "--live" in r.stderr, r.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == []


def test_option_checks() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.1.2.3")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")
    check_live_options("127.0.0.1", 0, 0.0)
    for host, port, rate in (("", 1, 1.0), ("a b", 1, 1.0), ("h", -1, 1.0), ("h", 1, float("nan")), ("h", 1, float("inf"))):
        with pytest.raises(ValueError):
            check_live_options(host, port, rate)
    with pytest.raises(ValueError, match=r"^--host 999\.1\.1\.1: not an address or host name"):
        check_live_options("999.1.1.1", 0, 1.0)


def test_the_log_readers_of_the_live_view_refuse_a_fifo(tmp_path: Path) -> None:
    """A real process with a time-out: a plain open() of a FIFO waits for a writer for ever."""
    import os

    os.mkfifo(tmp_path / "fifo.mcap")
    code = ("from trapctl.errors import LogError\n"
            "from trapctl.viewers.channels import log_channels, log_messages\n"
            "for read in (log_channels, lambda p: list(log_messages(p))):\n"
            "    try:\n"
            "        read('fifo.mcap')\n"
            "    except LogError as exc:\n"
            "        print(exc)\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, timeout=60)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert p.stdout.splitlines() == ["fifo.mcap: a FIFO, not a log file; give a run folder or a run.mcap log"] * 2
