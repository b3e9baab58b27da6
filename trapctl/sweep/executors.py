"""The summary-only run and the executors that run batches of them (DESIGN §8).

One unit of work is :func:`run_one`: canonical spec JSON → result dict (``status`` ``ok`` with
the summary, or ``error`` with a one-line message). It never writes a file: workers return
their results and the driver alone writes (:mod:`trapctl.sweep.store`).

Executors share one interface, :func:`execute`: an iterator of batches in, an iterator of
result lists out as the batches finish, with a bounded number of batches in flight (so the
driver's memory does not grow with the sweep):

- ``local``: a ``concurrent.futures`` process pool with the ``spawn`` start method (safe with
  the driver's threads, the same on every OS); workers ignore SIGINT, so Ctrl-C reaches the
  driver alone, which terminates them and keeps every finished run.
- ``ray``: one Ray task per batch; ``ray.init(address=...)`` joins a cluster (``auto``,
  ``ray://host:port``) or starts a local instance with ``workers`` CPUs. An already initialised
  Ray (e.g. by a test) is used as it is and left running.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from trapctl.errors import RunError, SpecError

__all__ = ["Task", "run_one", "run_batch", "batch_size", "batches", "execute", "usable_cores", "ray_session", "EXECUTORS"]

Task = tuple[str, str]  # (run id, canonical spec JSON)
EXECUTORS = ("local", "ray")


def usable_cores() -> int:
    """The cores this process may use (its affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if not text:
        text = type(exc).__name__
    elif not isinstance(exc, (SpecError, RunError)):
        text = f"{type(exc).__name__}: {text}"
    return text if len(text) <= 500 else text[:500] + " …"


def run_one(spec_text: str, *, log: bool = False) -> dict[str, Any]:
    """Simulate one resolved spec and return its result (no file is written).

    ``{"status": "ok", "summary": {...}, "timing": {...}}``, or ``{"status": "error", "error":
    one line, ...}`` for any failure of the run itself (a controller error, a NaN command, an
    inadmissible combination that raises). With ``log``, ``"mcap"`` holds the run's MCAP bytes,
    for the driver to write.
    """
    import json
    import socket

    from trapctl.metrics import timing_metrics
    from trapctl.runs import build_summary
    from trapctl.closedloop import simulate
    from trapctl.spec import Experiment

    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "ok", "error": None, "summary": None}
    timing: dict[str, Any] = {"worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        experiment = Experiment.model_validate(json.loads(spec_text))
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
        out.update(status="error", error=_one_line(exc), summary=None)
    timing["wall_s"] = time.perf_counter() - t0
    out["timing"] = timing
    return out


def _mcap_bytes(trace: Any, summary: dict[str, Any]) -> bytes:
    import tempfile
    from pathlib import Path

    from trapctl.mcaplog import write_trace

    with tempfile.TemporaryDirectory(prefix="trapctl-sweep-") as tmp:
        path = Path(tmp) / "run.mcap"
        write_trace(trace, path, summary=summary)
        return path.read_bytes()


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


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _local(work: Iterator[list[Task]], workers: int, log: bool) -> Iterator[list[dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_ignore_sigint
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


def _probe(address: str) -> None:
    """Refuse an unreachable ``host:port`` (or ``ray://host:port``) in seconds: ``ray.init``
    itself retries for minutes against an address where nothing listens."""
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
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise SpecError(f"--address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=5.0):
            pass
    except OSError as exc:
        raise SpecError(
            f"--address {given}: {address}{where}: nothing answers there ({exc.strerror or exc}); start the "
            f"head with `ray start --head` and pass the address it prints"
        ) from None


@contextmanager
def ray_session(address: str | None, workers: int) -> Iterator[Any]:
    """Ray, initialised: joined at ``address`` or started locally with ``workers`` CPUs, and
    shut down on exit if this call started it. An already initialised Ray is used as it is."""
    try:
        import ray
    except ImportError:
        raise SpecError("--executor ray needs Ray: pip install 'trapctl[ray]'") from None
    import logging

    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address:
        _probe(address)
    try:
        if address:
            ray.init(address=address, **kwargs)
        else:
            # "local": always a new instance, never a cluster that RAY_ADDRESS or a stale
            # /tmp/ray record points to.
            ray.init(address="local", num_cpus=workers, include_dashboard=False, **kwargs)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        if address:
            raise SpecError(f"--address {address}: cannot join the Ray cluster ({_one_line(exc)})") from None
        raise RunError(f"--executor ray: cannot start a local Ray instance ({_one_line(exc)})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _ray(
    work: Iterator[list[Task]], workers: int, address: str | None, log: bool
) -> Iterator[list[dict[str, Any]]]:
    with ray_session(address, workers) as ray:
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
                        raise RunError(f"a Ray task failed ({_one_line(exc)}); the finished runs are kept: "
                                       f"continue with --resume") from None
                fill()
        finally:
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
) -> Iterator[list[dict[str, Any]]]:
    """Run the batches; yield each batch's results as it finishes (in completion order).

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
        return _ray(it, workers, address, log)
    raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
