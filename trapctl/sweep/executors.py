"""The summary-only run and the executors that run batches of them (docs/architecture.md#sweeps).

One unit of work is :func:`run_one`: canonical spec JSON → result dict (``status`` ``ok`` with
the summary, or ``error`` with a one-line message). It never writes a file: workers return
their results and the driver alone writes (:mod:`trapctl.sweep.store`).

Executors share one interface, :func:`execute`: an iterator of batches in, an iterator of
result lists out as the batches finish, with a bounded number of batches in flight (so the
driver's memory does not grow with the sweep):

- ``local``: a ``concurrent.futures`` process pool with the ``spawn`` start method (safe with
  the driver's threads, the same on every OS); workers ignore SIGINT, so Ctrl-C reaches the
  driver alone, which terminates them and keeps every finished run. They die with the driver
  even when it is killed (SIGKILL, the OOM killer), and the multiprocessing resource tracker
  with them.
- ``ray``: one Ray task per batch; ``ray.init(address=...)`` joins a cluster (``auto``,
  ``ray://host:port``) or starts a local instance with ``workers`` CPUs, which is stopped on
  every way out (an error, Ctrl-C, SIGTERM, even one that lands while Ray starts). An already
  initialised Ray (e.g. by a test) is used as it is and left running.

:func:`cap_workers` bounds the worker count by the machine and the sweep.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections.abc import Generator, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from trapctl.errors import RunError, SpecError, one_line

__all__ = [
    "Task",
    "run_one",
    "run_batch",
    "batch_size",
    "batches",
    "execute",
    "usable_cores",
    "available_memory",
    "cap_workers",
    "ray_session",
    "EXECUTORS",
    "WORKERS_PER_CORE",
    "WORKER_MEMORY",
    "CONNECT_TIMEOUT_S",
]

Task = tuple[str, str]  # (run id, canonical spec JSON)
EXECUTORS = ("local", "ray")

#: Worker processes per usable core at most. A run is CPU-bound: past one worker per core more
#: processes only cost memory (~65 MB each) and switching; two leave room for the moments a
#: worker waits (its result going back, the driver writing).
WORKERS_PER_CORE = 2
#: Memory set aside per worker, bytes: a spawned worker peaks at ~65 MB after a 30 s pioneer3at
#: run with its MCAP log; the MPC controllers' solvers take more.
WORKER_MEMORY = 256 * 2**20
#: How long joining a Ray cluster may take to show that a Ray head answers at ``--address``, s.
CONNECT_TIMEOUT_S = 10.0


def usable_cores() -> int:
    """The cores this process may use (its affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def available_memory() -> int | None:
    """Memory available to new processes without swapping, bytes (``MemAvailable`` of
    /proc/meminfo on Linux, the free pages elsewhere), or None where the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def cap_workers(
    requested: int | None, runs: int, *, cores: int | None = None, memory: int | None = None
) -> tuple[int, str | None]:
    """The worker processes to start on this machine: ``requested`` (default: the usable
    cores), at most ``WORKERS_PER_CORE`` per usable core, one per run, and one per
    ``WORKER_MEMORY`` of available memory; at least 1.

    Returns the count and, when it is below an explicit ``requested``, why (the bound that
    holds, as a phrase: ``"at most 2 per usable core, 2 cores"``); ``cores`` and ``memory``
    (bytes) default to this machine's :func:`usable_cores` and :func:`available_memory`.
    """
    cores = usable_cores() if cores is None else max(1, cores)
    memory = available_memory() if memory is None else memory
    bounds = [
        (
            WORKERS_PER_CORE * cores,
            f"at most {WORKERS_PER_CORE} per usable core, {cores} {'core' if cores == 1 else 'cores'}",
        ),
        (max(1, runs), f"the sweep has {runs} {'run' if runs == 1 else 'runs'} to do"),
    ]
    if memory is not None:
        bounds.append(
            (
                max(1, memory // WORKER_MEMORY),
                f"{memory / 2**30:.1f} GiB of memory available, {WORKER_MEMORY >> 20} MiB per worker",
            )
        )
    want = requested or cores
    limit, why = min(bounds, key=lambda bound: bound[0])
    if want <= limit:
        return max(1, want), None
    return max(1, limit), (why if requested else None)


def run_one(spec_text: str, *, log: bool = False) -> dict[str, Any]:
    """Simulate one resolved spec and return its result (no file is written).

    ``{"status": "ok", "summary": {...}, "timing": {...}}``, or ``{"status": "error", "error":
    one line, ...}`` for any failure of the run itself (a controller error, a NaN command, an
    inadmissible combination that raises). With ``log``, ``"mcap"`` holds the run's MCAP bytes,
    for the driver to write.
    """
    import json
    import socket

    from trapctl.closedloop import simulate
    from trapctl.metrics import timing_metrics
    from trapctl.runs import build_summary
    from trapctl.spec import parse_spec

    t0 = time.perf_counter()
    c0 = time.process_time()
    out: dict[str, Any] = {"status": "ok", "error": None, "summary": None}
    timing: dict[str, Any] = {"worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        try:
            experiment = parse_spec(json.loads(spec_text), "spec")
        except Exception as exc:  # it validated in the driver: this worker's environment differs
            raise RunError(
                f"worker {timing['worker']}: {one_line(exc)} (the spec validated where the sweep started: "
                "a controller or trajectory plugin must be importable, with the same files, on every worker)"
            ) from None
        t1 = time.perf_counter()
        trace = simulate(experiment)
        t2 = time.perf_counter()
        summary = build_summary(trace)
        json.dumps(summary, allow_nan=False)  # a NaN figure is an error row, not a broken file
        out["summary"] = summary
        timing.update(simulate_s=t2 - t1, **timing_metrics(trace))
        if log:
            out["mcap"] = _mcap_bytes(trace, summary)
    except MemoryError:
        out.update(status="error", error="out of memory")
    except Exception as exc:  # noqa: BLE001 - any failure of one run is a row, not the end of the sweep
        out.update(status="error", error=one_line(exc), summary=None)
    timing["wall_s"] = time.perf_counter() - t0
    timing["cpu_s"] = time.process_time() - c0  # this process's CPU: the run's cost on a loaded machine
    out["timing"] = timing
    return out


def _mcap_bytes(trace: Any, summary: dict[str, Any]) -> bytes:
    # Written in memory: the same bytes as write_trace's file (tests/test_mcaplog.py), and no
    # file to read back other than through mcaplog's opener.
    import io

    from trapctl.mcaplog import TraceLogWriter

    buf = io.BytesIO()
    with TraceLogWriter(buf) as log:
        log.add(trace, summary=summary)
    return buf.getvalue()


def run_batch(tasks: list[Task], log: bool = False) -> list[dict[str, Any]]:
    """Run a batch of tasks in this process; one result per task, ``run_id`` added. A task
    whose id starts with ``optimum-`` solves that scenario's whole-run optimum instead."""
    results = []
    for rid, spec_text in tasks:
        if rid.startswith("optimum-"):  # a scenario's whole-run optimum (--bound, trapctl.sweep.bound)
            from trapctl.sweep.bound import optimum_one

            result = optimum_one(spec_text)
        else:
            result = run_one(spec_text, log=log)
        result["run_id"] = rid
        results.append(result)
    return results


def batch_size(n_runs: int, workers: int) -> int:
    """Runs per batch: about 8 batches per worker (the load stays balanced to the end), at
    most 32 runs (a Ctrl-C loses little), at least 1."""
    return max(1, min(32, math.ceil(n_runs / max(1, workers * 8))))


def batches(tasks: Iterable[Task], size: int) -> Iterator[list[Task]]:
    batch: list[Task] = []
    for task in tasks:
        batch.append(task)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _worker_init(driver: int) -> None:
    """Start of each pool worker: Ctrl-C goes to the driver alone (which stops the workers),
    and the worker dies with the driver, however the driver ends.

    Without this a worker whose driver was killed (SIGKILL, the OOM killer) computes its batch
    for nobody and then waits forever on its queue, and keeps the multiprocessing resource
    tracker alive with it. On Linux the kernel kills the worker when the driver's thread that
    started it exits (``prctl(PR_SET_PDEATHSIG)``; the pool starts its workers from the thread
    that submits, the one running the sweep); elsewhere a thread watches the parent process id.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
        if armed:
            if os.getppid() != driver:  # the driver died before prctl took effect
                os._exit(1)
            return

    def watch() -> None:
        while os.getppid() == driver:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="trapctl-driver-watch", daemon=True).start()


def _local(work: Iterator[list[Task]], workers: int, log: bool) -> Generator[list[dict[str, Any]], None, None]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )
    finished = False
    pending: set[Any] = set()
    try:

        def fill() -> None:
            while len(pending) < 2 * workers:
                batch = next(work, None)
                if batch is None:
                    return
                pending.add(pool.submit(run_batch, batch, log))

        fill()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                pending.discard(fut)
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    raise RunError(
                        "a worker process died (killed, or out of memory); the finished runs are "
                        "kept: continue with --resume"
                    ) from None
                yield result
            fill()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            # Interrupted (Ctrl-C, an error, the consumer closed us): the runs in flight are
            # lost anyway, so stop the workers now instead of waiting for their batches.
            for fut in pending:
                fut.cancel()
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)


# The HTTP/2 client preface and an empty SETTINGS frame: a gRPC server, as Ray's head (its GCS)
# and its Ray Client server are, answers with a SETTINGS frame of its own on stream 0.
_HTTP2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _http2_answer(sock: Any, timeout: float) -> str | None:
    """None if the peer answers the HTTP/2 preface within ``timeout`` s as a gRPC server does;
    else what it did instead, as a phrase."""

    deadline = time.monotonic() + timeout
    data = b""
    try:
        sock.sendall(_HTTP2_HELLO)
        while len(data) < 9:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            sock.settimeout(left)
            chunk = sock.recv(9 - len(data))
            if not chunk:
                raise ConnectionResetError
            data += chunk
    except (ConnectionResetError, BrokenPipeError):  # hung up before, or while, we spoke
        return "it closed the connection without an answer"
    except TimeoutError:
        return f"no answer within {timeout:g} s" + (f" after {len(data)} bytes" if data else "")
    except OSError as exc:
        return f"the connection failed ({exc.strerror or exc})"
    if data[3] == 4 and data[5:9] == bytes(4):  # frame type SETTINGS, stream 0
        return None
    shown = "".join(c if c.isprintable() else "." for c in data.decode("latin-1"))
    return f"it answers in another protocol ({shown!r} …)"


def _probe(address: str, timeout: float) -> None:
    """Refuse in about ``timeout`` s an ``--address`` where no Ray head answers. ``ray.init``
    retries for minutes where nothing listens, and waits without end where something listens
    that is not Ray (another program's port, a web server, a tunnel with nothing behind it)."""
    import socket
    import tempfile
    from pathlib import Path

    where, given = "", address
    if address == "auto":
        # As ray.init resolves it: RAY_ADDRESS, else the cluster this machine started last.
        # A stale record of a head that died would make ray.init wait forever.
        current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        if os.environ.get("RAY_ADDRESS"):
            address, where = os.environ["RAY_ADDRESS"], " (RAY_ADDRESS)"
        elif current.is_file():
            lines = current.read_text(encoding="utf-8", errors="replace").split()
            address, where = (lines[0] if lines else ""), f" (the last cluster recorded in {current})"
        if not address or address == "auto":
            return  # nothing recorded: ray.init says so at once
    hostport = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise SpecError(f"--address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    named = given if address == given else f"{given}: {address}{where}"  # auto: what it resolved to
    fix = "pass the address that `ray start --head` prints (HOST:6379 by default), or ray://HOST:10001 for Ray Client"
    try:
        sock = socket.create_connection((host.strip("[]"), int(port)), timeout=timeout)
    except OSError as exc:
        reason = "no answer" if isinstance(exc, socket.timeout) else (exc.strerror or str(exc))
        raise SpecError(
            f"--address {named}: nothing answers there ({reason}); start the head with `ray start --head` and {fix}"
        ) from None
    with sock:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return  # a TLS handshake first: the preface would not be understood
        answer = _http2_answer(sock, timeout)
    if answer is not None:
        slow = "; or give a longer --connect-timeout" if answer.startswith("no answer") else ""
        raise SpecError(f"--address {named}: something listens there but it is not a Ray head ({answer}); {fix}{slow}")


#: Set while a Ray that :func:`ray_session` started (or joined) runs: it shuts Ray down at the end.
_RAY_OWNED = threading.Event()
#: How long an interrupted start of a local Ray instance is waited for before it is left, s.
_RAY_START_WAIT_S = 120.0
_SIGNALS = tuple(sig for sig in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None)) if sig)


def _handlers() -> dict[int, Any]:
    """The Python handlers of SIGINT and SIGTERM (none outside the main thread, where they
    cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.getsignal(sig) for sig in _SIGNALS}


def _restore(handlers: dict[int, Any]) -> None:
    for sig, handler in handlers.items():
        if handler is not None:  # None: set outside Python, it cannot be put back
            signal.signal(sig, handler)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM wait until the block has run, then act as they would have: a Ray
    start or shutdown cut in the middle leaves Ray's processes running."""
    handlers = _handlers()
    caught: list[int] = []
    for sig in handlers:
        signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        _restore(handlers)
        for sig in dict.fromkeys(caught):
            handler = handlers[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), sig)


def _ray_stop(ray: Any) -> None:
    with _signals_held():
        ray.shutdown()


def _ray_start(ray: Any, address: str | None, workers: int, connect_timeout: float, release: threading.Event) -> None:
    """``ray.init`` in a thread of its own, which then waits for ``release`` (to be set after
    ``ray.shutdown``); the caller's signal handlers are kept.

    Why a thread: in the main thread ray.init replaces the SIGTERM handler with ``sys.exit(15)``
    first thing, and a SIGTERM or Ctrl-C that lands while it runs stops it half way, with the
    processes it has started out of reach of ``ray.shutdown`` (its agents outlive the sweep by
    a minute or more). In a thread of its own it leaves the handlers alone, and an interruption
    waits for it to return (the caller then shuts Ray down). The thread lives until Ray is shut
    down: Ray's head processes die with the thread that started them (``PR_SET_PDEATHSIG``).
    Ray's core worker also puts a C handler in front of SIGTERM (a stack dump on stderr, then
    the previous handler): the caller's handlers go back in front afterwards.
    """
    import functools
    import logging

    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address:
        start = functools.partial(ray.init, address=address, **kwargs)
    else:
        # "local": always a new instance, never a cluster that RAY_ADDRESS or a stale
        # /tmp/ray record points to.
        start = functools.partial(ray.init, address="local", num_cpus=workers, include_dashboard=False, **kwargs)
    outcome: list[BaseException] = []
    started = threading.Event()

    def own() -> None:
        try:
            start()
        except BaseException as exc:  # noqa: BLE001 - handed over to the caller's thread
            outcome.append(exc)
        finally:
            started.set()
        release.wait()

    handlers = _handlers()
    try:
        threading.Thread(target=own, name="trapctl-ray", daemon=True).start()
        while not started.wait(0.1):
            pass
    except BaseException:  # Ctrl-C or SIGTERM while Ray starts: let it finish first
        with _signals_held():
            started.wait(connect_timeout if address else _RAY_START_WAIT_S)
        raise
    finally:
        _restore(handlers)
    if not outcome:
        return
    error = outcome[0]
    if isinstance(error, (ConnectionError, ValueError, RuntimeError)):
        if address:
            raise SpecError(f"--address {address}: cannot join the Ray cluster ({one_line(error)})") from None
        raise RunError(f"--executor ray: cannot start a local Ray instance ({one_line(error)})") from None
    raise error


@contextmanager
def ray_session(address: str | None, workers: int, connect_timeout: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """Ray, initialised: joined at ``address`` or started locally with ``workers`` CPUs, and
    shut down on every way out (a failed start, an error, Ctrl-C, SIGTERM) if this call
    started it. An already initialised Ray is used as it is.

    ``connect_timeout``: how long the host at ``address`` may take to show it is a Ray head, s.
    """
    try:
        import ray
    except ImportError:
        raise SpecError("--executor ray needs Ray: pip install 'trapctl[ray]'") from None

    if ray.is_initialized():
        yield ray
        return
    if address:
        _probe(address, connect_timeout)
    release = threading.Event()
    try:
        _RAY_OWNED.set()
        _ray_start(ray, address, workers, connect_timeout, release)
        yield ray
    finally:
        try:
            _ray_stop(ray)  # also whatever a failed or interrupted start left running
        finally:
            _RAY_OWNED.clear()
            release.set()


def _ray(
    work: Iterator[list[Task]], workers: int, address: str | None, log: bool, connect_timeout: float
) -> Generator[list[dict[str, Any]], None, None]:
    with ray_session(address, workers, connect_timeout) as ray:
        cpus = max(1, int(ray.cluster_resources().get("CPU", workers)))
        remote = ray.remote(num_cpus=1, max_retries=0)(run_batch)
        pending: list[Any] = []
        try:

            def fill() -> None:
                while len(pending) < 2 * cpus:
                    batch = next(work, None)
                    if batch is None:
                        return
                    pending.append(remote.remote(batch, log))

            fill()
            while pending:
                ready, rest = ray.wait(pending, num_returns=1)
                pending[:] = rest
                for ref in ready:
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        raise RunError(
                            f"a Ray task failed ({one_line(exc)}); the finished runs are kept: continue with --resume"
                        ) from None
                fill()
        finally:
            # Stopped early: ray_session shuts Ray down next, which ends the tasks (a local
            # instance stops; a cluster ends a job's tasks with its driver). Only in a Ray
            # initialised elsewhere, and left running, are they cancelled: a cancel that
            # crosses the reply of a finishing task kills the driver ("Check failed: ... Tried
            # to complete task that was not pending"; once in eight Ctrl-Cs on a local instance).
            if pending and not _RAY_OWNED.is_set():
                with _signals_held():
                    for ref in pending:
                        try:
                            ray.cancel(ref, force=True)
                        except Exception:  # noqa: BLE001 - best effort on the way out
                            pass


def execute(
    work: Iterable[list[Task]],
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    log: bool = False,
    connect_timeout: float = CONNECT_TIMEOUT_S,
) -> Generator[list[dict[str, Any]], None, None]:
    """Run the batches; yield each batch's results as it finishes (in completion order).

    ``workers`` is used as given (:func:`cap_workers` bounds it by the machine).
    ``connect_timeout``: with ``address``, how long a Ray head may take to answer, s.

    Close the iterator (``contextlib.closing``) to stop early: the workers are stopped and
    the results not yet yielded are dropped.
    """
    workers = workers or usable_cores()
    if workers < 1:
        raise SpecError("--workers: must be at least 1")
    it = iter(work)
    if executor == "local":
        return _local(it, workers, log)
    if executor == "ray":
        return _ray(it, workers, address, log, connect_timeout)
    raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
