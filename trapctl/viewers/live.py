"""The live view: a run served over the Foxglove WebSocket protocol.

``trapctl run SPEC --live`` serves the run with a Foxglove WebSocket server (the maintained
implementation, the ``foxglove-sdk`` package: ``pip install 'trapctl[live]'``); Foxglove
connects with **Open connection → Foxglove WebSocket**, ``ws://127.0.0.1:8765``. The closed
loop runs far faster than real time (the 90 s circle runs in 0.3 s), so the run is
simulated and its ``run.mcap`` written first (still in its temporary folder); then the server
starts, and the log's messages are released to the clients at ``rate`` × real time of the
simulated clock (``rate = 0``: as fast as possible). The run folder is put in place after the
last one. The channels are the log's own (:mod:`trapctl.viewers.channels`): the same topics,
schemas and bytes, so the layout of ``trapctl layout`` serves both.

Details that make the view usable:

- By default the stream waits for the first client to subscribe (and for its subscriptions
  to settle), so nothing is sent before anyone listens; ``wait=False`` starts at once.
- Topics the log holds once (``/reference/path``, ``/robot/body``: sent at t = 0) are sent
  again to the clients whenever a new subscription to them arrives after they went out, so a
  viewer that joins late still sees the path and the robot.
- The server announces the simulated time (``Time`` capability) as the stream advances.
- After the last message the server stays up until its clients leave or ``linger_s`` passes,
  so the tail of the stream reaches them before the socket closes.
- Ctrl-C anywhere raises KeyboardInterrupt in the caller; :meth:`LiveView.stop` (called on
  leaving the ``with`` block) always closes the server, so the port is released.

Nothing here prints: the caller says what to show (``on_event``).
"""

from __future__ import annotations

import ipaddress
import math
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from trapctl.errors import SpecError
from trapctl.viewers.channels import ChannelDef, log_channels, log_messages

__all__ = ["LiveView", "DEFAULT_HOST", "DEFAULT_PORT", "is_loopback", "check_live_options", "require_sdk"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
_SETTLE_S = 0.3  # a client's subscriptions arrive in a burst: start once none came for this long
_LINGER_S = 2.0
_BACKLOG = 1 << 16  # messages queued per client: a whole short run at rate 0 fits

Event = Callable[[str, dict[str, Any]], None]


def require_sdk() -> Any:
    """The ``foxglove`` module, or a SpecError naming the install command."""
    try:
        import foxglove
    except ImportError:
        raise SpecError(
            "--live needs the Foxglove SDK: pip install 'trapctl[live]' (the foxglove-sdk package)"
        ) from None
    return foxglove


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_live_options(host: str, port: int, rate: float) -> None:
    """Refuse a bad ``--host``, ``--port`` or ``--rate`` before anything runs."""
    if not host or any(c.isspace() for c in host):
        raise SpecError(f"--host {host!r}: expected an address such as 127.0.0.1 or 0.0.0.0")
    if not 0 <= port <= 65535:
        raise SpecError(f"--port {port}: expected 0..65535 (0 picks a free port)")
    if not (math.isfinite(rate) and rate >= 0):
        raise SpecError(
            f"--rate {rate!r}: expected a factor of real time >= 0 (1 = real time, 0 = as fast as possible)"
        )
    try:  # an address or a name that resolves (999.1.1.1 is neither): before any warning or run
        socket.getaddrinfo(host, None, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise SpecError(
            f"--host {host}: not an address or host name this machine knows ({reason}); "
            f"give e.g. 127.0.0.1 (this machine only) or 0.0.0.0 (every network)"
        ) from None


class _Listener:
    """Server callbacks (run on the SDK's threads): who subscribes to what."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscribed = threading.Event()
        self.last_subscribe = 0.0
        self.active: set[tuple[int, int]] = set()  # (client id, channel id)
        self.late: list[int] = []  # channel ids subscribed to since the stream started

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.active.add((client.id, channel.id))
            self.last_subscribe = time.monotonic()
            self.late.append(channel.id)
        self.subscribed.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.active.discard((client.id, channel.id))

    def take_late(self) -> list[int]:
        with self.lock:
            late, self.late = self.late, []
        return late

    def clients(self) -> int:
        with self.lock:
            return len({cid for cid, _ch in self.active})


class LiveView:
    """A Foxglove WebSocket server that streams a trapctl log; use as a context manager.

    Parameters
    ----------
    host : address to bind (default loopback only).
    port : TCP port; 0 picks a free one (see :attr:`port`).
    rate : simulated seconds per real second; 0 sends as fast as possible.
    wait : wait for a client's subscriptions before streaming.
    linger_s : after the stream, how long to wait for the clients to leave, s.
    on_event : ``on_event(kind, info)`` for ``"serving"`` (``url``), ``"waiting"``,
        ``"streaming"``, ``"progress"``
        (``done``, ``total`` messages) and ``"done"``.
    """

    def __init__(
        self,
        *,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        rate: float = 1.0,
        wait: bool = True,
        linger_s: float = _LINGER_S,
        on_event: Event | None = None,
    ) -> None:
        check_live_options(host, port, rate)
        self.host, self.rate, self.wait, self.linger_s = host, rate, wait, linger_s
        self._requested_port = port
        self._on_event = on_event or (lambda kind, info: None)
        self._fox = require_sdk()
        self._context = self._fox.Context()
        self._listener = _Listener()
        self._server: Any = None
        self._channels: dict[str, Any] = {}

    # lifecycle
    def check_port(self) -> None:
        """Refuse, before anything runs, a ``--host``/``--port`` that cannot be bound (the
        server itself binds only once the log exists, see :meth:`serve_log`)."""
        try:  # port 0 too: binding it proves the address is one of this machine's
            infos = socket.getaddrinfo(self.host, self._requested_port, type=socket.SOCK_STREAM)
            family, kind, proto, _name, address = infos[0]
            with socket.socket(family, kind, proto) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
                probe.bind(address)
        except OSError as exc:
            raise self._bind_error(str(exc.strerror or exc)) from None

    def _bind_error(self, text: str) -> SpecError:
        hint = (
            "choose another --port, or --port 0 for a free one"
            if "in use" in text.lower()
            else "check --host and --port"
        )
        return SpecError(f"--host {self.host} --port {self._requested_port}: cannot serve ({text}); {hint}")

    def _start(self) -> None:
        from foxglove.websocket import Capability

        try:
            self._server = self._fox.start_server(
                name="trapctl",
                host=self.host,
                port=self._requested_port,
                capabilities=[Capability.Time],
                server_listener=self._listener,
                context=self._context,
                message_backlog_size=_BACKLOG,
            )
        except RuntimeError as exc:  # FoxgloveError: the bind failed
            raise self._bind_error(str(exc)) from None

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def stop(self) -> None:
        """Close the channels and the server (idempotent): the port is free afterwards."""
        for channel in self._channels.values():
            try:
                channel.close()
            except Exception:  # noqa: BLE001 - closing is best effort; stop() below frees the port
                pass
        self._channels = {}
        if self._server is not None:
            server, self._server = self._server, None
            server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    # streaming
    def _advertise(self, defs: list[ChannelDef]) -> dict[int, ChannelDef]:
        fox = self._fox
        by_id: dict[int, ChannelDef] = {}
        for d in defs:
            schema = fox.Schema(name=d.schema_name, encoding=d.schema_encoding, data=d.schema_data)
            channel = fox.Channel(d.topic, schema=schema, message_encoding=d.message_encoding, context=self._context)
            self._channels[d.topic] = channel
            by_id[channel.id()] = d
        return by_id

    def _wait_for_client(self) -> None:
        self._on_event("waiting", {"url": self.url})
        listener = self._listener
        while not listener.subscribed.wait(0.1):  # short waits: Ctrl-C is handled between them
            pass
        while time.monotonic() - listener.last_subscribe < _SETTLE_S:
            time.sleep(0.05)

    def serve_log(self, path: str | Path) -> int:
        """Advertise the channels of the log at ``path`` and stream its messages; return how
        many were sent."""
        defs = log_channels(path)
        # Every channel exists before the server starts: a client then gets them all in its
        # first advertise. (A channel added while a client is connected is advertised before
        # the SDK can route a subscription to it: one that fast is refused, "Unknown channel".)
        by_id = self._advertise(defs)
        self._start()
        self._on_event("serving", {"url": self.url})
        once = {d.topic for d in defs if d.message_count == 1}
        total = sum(d.message_count for d in defs)
        if self.wait:
            self._wait_for_client()
        self._listener.take_late()  # subscriptions so far will see the stream from its start
        self._on_event("streaming", {"url": self.url, "messages": total, "rate": self.rate})
        sent_once: dict[str, tuple[int, bytes]] = {}
        channels = self._channels
        server = self._server
        t_wall0: float | None = None
        t_log0 = 0
        last_time = -1
        sent = 0
        for topic, log_time, data in log_messages(path):
            if t_wall0 is None:
                t_wall0, t_log0 = time.perf_counter(), log_time
            if self.rate > 0:
                delay = t_wall0 + (log_time - t_log0) / 1e9 / self.rate - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            for channel_id in self._listener.take_late():
                d = by_id.get(channel_id)
                if d is not None and d.topic in sent_once:
                    # A late subscriber: the path and the body went out at t = 0, send them again.
                    t_once, body = sent_once[d.topic]
                    channels[d.topic].log(body, log_time=t_once)
            if log_time != last_time:
                server.broadcast_time(log_time)
                last_time = log_time
            channels[topic].log(data, log_time=log_time)
            if topic in once:
                sent_once[topic] = (log_time, data)
            sent += 1
            if sent % 256 == 0:
                self._on_event("progress", {"done": sent, "total": total})
        self._on_event("progress", {"done": sent, "total": total})
        self._linger()
        self._on_event("done", {"messages": sent})
        return sent

    def _linger(self) -> None:
        if not self._listener.subscribed.is_set():
            return
        deadline = time.monotonic() + self.linger_s
        while self._listener.clients() and time.monotonic() < deadline:
            time.sleep(0.05)
