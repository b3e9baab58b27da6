"""The sweep executors as processes: how many workers start, what joining a Ray cluster does
at an address where something else listens, and what is left when the driver ends by a
signal, SIGKILL included (trapctl.sweep.executors).

Every check runs the real thing: the CLI in a process of its own (its own session, so that
every process it starts can be found by its session id, and a Ctrl-C can go to its group as
a terminal sends it), real pool workers, a real local Ray instance, a real `ray start --head`.
The waits poll with generous deadlines (the machine is shared and often loaded); none is a
fixed sleep.
"""

from __future__ import annotations

import csv
import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from trapctl.sweep.executors import WORKER_MEMORY, WORKERS_PER_CORE, cap_workers

CIRCLE = {"type": "circle", "radius": 1.5, "speed": 0.3}
# 30 s runs of the pioneer3at loop (~0.3 s each): long enough to catch the workers alive.
LONG: dict[str, Any] = {
    "name": "long",
    "base": {"name": "long-base", "duration": 30.0, "trajectory": CIRCLE, "robot": {"model": "pioneer3at"}},
    "controllers": ["c1", "c2"],
    "grid": {"limits.w_max": [0.3, 0.35, 0.4, 0.45, 0.5]},
    "seeds": 4,
    "seed": 5,
}
LONG_RUNS = 5 * 2 * 4
# Twelve quick runs: a batch each at --workers 1000, each started at once (spawned on demand).
MANY: dict[str, Any] = {
    "name": "many",
    "base": {"name": "many-base", "duration": 5.0, "trajectory": CIRCLE, "robot": {"model": "kinematic"}},
    "controllers": ["c1", "c2"],
    "grid": {"limits.w_max": [0.3, 0.4, 0.5]},
    "seeds": 2,
    "seed": 5,
}
MANY_RUNS = 3 * 2 * 2
TINY: dict[str, Any] = {
    "name": "tiny",
    "base": {"name": "tiny-base", "duration": 3.0, "trajectory": CIRCLE, "robot": {"model": "kinematic"}},
    "controllers": ["c1", "c2"],
    "grid": {"limits.w_max": [0.3, 0.5]},
    "seeds": 2,
    "seed": 5,
}
TINY_RUNS = 2 * 2 * 2


def sweep_file(tmp_path: Path, doc: dict[str, Any]) -> Path:
    path = tmp_path / f"{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def trapctl(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "trapctl", *args], capture_output=True, text=True, timeout=timeout)


def start(*args: str) -> subprocess.Popen[str]:
    """The CLI in a session of its own: the session id is its pid, and every process it starts
    (pool workers, the resource tracker, Ray's head, agents and workers) keeps it."""
    return subprocess.Popen([sys.executable, "-m", "trapctl", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def processes() -> Iterator[tuple[int, int, int, str]]:
    """(pid, parent pid, session id, command line) of every live process (no zombies)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if stat[0] != "Z":
            yield int(entry), int(stat[1]), int(stat[3]), cmdline


def in_session(sid: int) -> list[str]:
    return [cmd for pid, _, s, cmd in processes() if s == sid and pid != sid]


def wait_for(condition: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout} s: {what}")


def records(out: Path) -> int:
    return len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def finish(proc: subprocess.Popen[str], timeout: float = 120) -> tuple[str, str, float]:
    """Wait for ``proc``; its stdout, its stderr and how long it took, s."""
    t0 = time.monotonic()
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"still running {timeout} s after the signal; stderr: {err[-2000:]}") from None
    return out, err, time.monotonic() - t0


def nothing_left(sid: int, timeout: float = 60) -> None:
    """Every process of the driver's session ends within ``timeout`` s of the driver."""
    try:
        wait_for(lambda: not in_session(sid), timeout, "every process of the sweep's session ended")
    except AssertionError:
        left = in_session(sid)
        for pid, _, s, _ in list(processes()):
            if s == sid and pid != sid:
                os.kill(pid, signal.SIGKILL)
        raise AssertionError(f"{len(left)} processes outlived the driver: {[c[:80] for c in left]}") from None


# --- how many workers ---------------------------------------------------------------------


def test_cap_workers_is_the_least_of_cores_runs_and_memory() -> None:
    gib = 2**30
    # 1000 asked on 2 cores with plenty of memory: 2 per core.
    assert cap_workers(1000, 60, cores=2, memory=64 * gib) == (
        2 * WORKERS_PER_CORE, f"at most {WORKERS_PER_CORE} per usable core, 2 cores")
    # More workers than runs: one per run.
    assert cap_workers(8, 3, cores=8, memory=64 * gib) == (3, "the sweep has 3 runs to do")
    # Little memory on many cores: one worker per WORKER_MEMORY.
    n, why = cap_workers(64, 1000, cores=64, memory=4 * WORKER_MEMORY + 1)
    assert n == 4 and why is not None and "GiB of memory available" in why
    # Within every bound: as asked, and nothing to say.
    assert cap_workers(3, 100, cores=2, memory=64 * gib) == (3, None)
    # The default (the usable cores) is bounded too, silently: it was not asked for.
    assert cap_workers(None, 2, cores=8, memory=64 * gib) == (2, None)
    assert cap_workers(None, 100, cores=8, memory=64 * gib) == (8, None)
    # Never 0, even with no memory to spare or an empty sweep.
    assert cap_workers(4, 0, cores=2, memory=0)[0] == 1


@pytest.mark.slow
def test_workers_1000_starts_at_most_the_cap_and_says_so(tmp_path: Path) -> None:
    cores = len(os.sched_getaffinity(0))
    bound = min(MANY_RUNS, WORKERS_PER_CORE * cores)  # independent of trapctl's own reading
    out = tmp_path / "many"
    proc = start("sweep", str(sweep_file(tmp_path, MANY)), "--out", str(out), "--workers", "1000", "--quiet")
    most = 0
    while proc.poll() is None:
        most = max(most, sum("multiprocessing.spawn" in cmd and "spawn_main" in cmd for cmd in in_session(proc.pid)))
        time.sleep(0.05)
    _, err, _ = finish(proc)
    assert proc.returncode == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("trapctl: note: --workers 1000 capped to "), err
    n = int(lines[0].split("capped to ")[1].split()[0])
    assert 1 <= n <= bound
    assert 1 <= most <= n  # the workers that ran (each started on demand)
    assert len(read_csv(out / "results.csv")) == MANY_RUNS


# --- joining a Ray cluster ----------------------------------------------------------------


class Listener:
    """A TCP server on 127.0.0.1 that is not Ray: ``mode`` ``silent`` accepts and never
    answers, ``http`` answers as an HTTP/1.1 server, ``close`` hangs up at once."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.held: list[socket.socket] = []
        threading.Thread(target=self.serve, daemon=True).start()

    def serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            if self.mode == "close":
                conn.close()
            elif self.mode == "http":
                conn.recv(1024)
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
                conn.close()
            else:
                self.held.append(conn)

    def close(self) -> None:
        self.sock.close()
        for conn in self.held:
            conn.close()


@pytest.mark.parametrize(("mode", "options", "said"), [
    pytest.param("silent", ["--connect-timeout", "2"], "no answer within 2 s", marks=pytest.mark.slow),  # waits 2 s
    pytest.param("http", [], "another protocol ('HTTP/1.1", marks=pytest.mark.slow),  # ~3 s; "close" stays
    ("close", [], "closed the connection"),
])
def test_an_address_where_something_else_listens_is_refused_in_seconds(
    tmp_path: Path, mode: str, options: list[str], said: str
) -> None:
    pytest.importorskip("ray")
    server = Listener(mode)
    out = tmp_path / "joined"
    address = f"127.0.0.1:{server.port}"
    try:
        t0 = time.monotonic()
        proc = trapctl("sweep", str(sweep_file(tmp_path, TINY)), "--out", str(out), "--executor", "ray",
                       "--address", address, *options, timeout=120)
        took = time.monotonic() - t0
    finally:
        server.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"trapctl: error: --address {address}: something listens there but it is not a Ray head")
    assert said in lines[0] and "ray start --head" in lines[0]
    assert took < 60  # start-up and the 2 s bound, on a loaded machine
    assert not out.exists()


def test_connect_timeout_is_checked(tmp_path: Path) -> None:
    path = str(sweep_file(tmp_path, TINY))
    alone = trapctl("sweep", path, "--connect-timeout", "5", "--dry-run")
    assert alone.returncode == 2 and "--connect-timeout: only with --address" in alone.stderr
    zero = trapctl("sweep", path, "--executor", "ray", "--address", "127.0.0.1:1", "--connect-timeout", "0")
    assert zero.returncode == 2 and "--connect-timeout 0: expected seconds" in zero.stderr


@pytest.fixture()
def ray_head(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A Ray head of its own (`ray start --head --block`), stopped by its own process: never
    `ray stop`, which would stop every Ray instance on the machine."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    with socket.create_server(("127.0.0.1", 0)) as probe:
        port = probe.getsockname()[1]
    temp = tmp_path_factory.mktemp("rh")
    head = subprocess.Popen([str(ray_cli), "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
                             "--include-dashboard=false", "--disable-usage-stats", "--temp-dir", str(temp)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def up() -> bool:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
        except OSError:
            return False
        return True

    try:
        wait_for(up, 120, "the Ray head listens")
        yield f"127.0.0.1:{port}"
    finally:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        nothing_left(head.pid)


@pytest.mark.slow  # a Ray head of its own: ~15 s
def test_a_ray_head_is_joined_at_the_address_it_listens_on(tmp_path: Path, ray_head: str) -> None:
    out = tmp_path / "joined"
    proc = trapctl("sweep", str(sweep_file(tmp_path, TINY)), "--out", str(out), "--executor", "ray",
                   "--address", ray_head, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    rows = read_csv(out / "results.csv")
    assert len(rows) == TINY_RUNS and all(r["status"] == "ok" for r in rows)


# --- what the driver leaves when it ends --------------------------------------------------


def test_sigkill_of_the_driver_takes_its_workers_and_the_resource_tracker(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = start("sweep", str(sweep_file(tmp_path, LONG)), "--out", str(out), "--workers", "2", "--quiet")
    try:
        def started() -> bool:
            cmds = in_session(proc.pid)
            return (sum("spawn_main" in c for c in cmds) == 2 and any("resource_tracker" in c for c in cmds)
                    and records(out) >= 1)  # the workers are mid-sweep

        wait_for(started, 120, "two pool workers and the resource tracker, one run done")
    finally:
        proc.kill()
        finish(proc)
    nothing_left(proc.pid, timeout=30)


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The long sweep, uninterrupted, on local workers."""
    tmp = tmp_path_factory.mktemp("whole")
    out = tmp / "sweep"
    proc = trapctl("sweep", str(sweep_file(tmp, LONG)), "--out", str(out), "--workers", "2", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


SIGNALS = [
    pytest.param(signal.SIGTERM, 143, "terminated", False, id="SIGTERM"),
    pytest.param(signal.SIGINT, 130, "interrupted", True, id="Ctrl-C"),  # to the group, as a terminal does
]


@pytest.mark.slow  # a local Ray instance and two sweeps: ~40 s
@pytest.mark.parametrize(("sig", "code", "word", "group"), SIGNALS)
def test_a_signal_mid_sweep_under_ray_stops_ray_and_the_folder_resumes(
    tmp_path: Path, whole: Path, sig: int, code: int, word: str, group: bool
) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "cut"
    path = str(sweep_file(tmp_path, LONG))
    proc = start("sweep", path, "--out", str(out), "--executor", "ray", "--workers", "2", "--quiet")
    try:
        wait_for(lambda: records(out) >= 4, 180, "four runs done under Ray")
    finally:
        (os.killpg if group else os.kill)(proc.pid, sig)
        _, err, took = finish(proc)
    assert proc.returncode == code, err
    assert err.splitlines() == [f"trapctl: {word}: the finished runs are kept in {out}; continue with "
                                f"`trapctl sweep --resume {out}`"], err
    assert took < 60
    nothing_left(proc.pid)
    table = read_csv(out / "results.csv")
    assert 4 <= len(table) == records(out) < LONG_RUNS
    resumed = trapctl("sweep", path, "--resume", str(out), "--workers", "2", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "results.csv").read_bytes() == (whole / "results.csv").read_bytes()


@pytest.mark.slow  # a local Ray instance: ~15 s
@pytest.mark.parametrize(("sig", "code", "word", "group"), SIGNALS)
def test_a_signal_while_ray_starts_leaves_no_ray_process(
    tmp_path: Path, sig: int, code: int, word: str, group: bool
) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "early"
    proc = start("sweep", str(sweep_file(tmp_path, LONG)), "--out", str(out), "--executor", "ray", "--workers", "2")
    try:
        # The raylet is up: ray.init has started processes and has not returned yet.
        wait_for(lambda: any("raylet" in c for c in in_session(proc.pid)), 180, "Ray's raylet started")
    finally:
        (os.killpg if group else os.kill)(proc.pid, sig)
        _, err, took = finish(proc)
    assert proc.returncode == code, err
    # Almost always before the sweep folder exists; on a loaded machine ray.init may have
    # returned between the raylet's start and the signal.
    kept = f": the finished runs are kept in {out}; continue with `trapctl sweep --resume {out}`"
    assert err.splitlines() == [f"trapctl: {word}{kept if out.exists() else ''}"], err
    assert took < 120
    nothing_left(proc.pid)
