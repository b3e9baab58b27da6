"""Run folders (DESIGN §5): one self-describing folder per run, written atomically.

A run folder ``runs/<UTC YYYYmmdd-HHMMSS>-<name>-<controller>[-<field>=<value>…]/`` (the
overrides of the command line, :func:`override_tag`) holds

- ``spec.yaml``: the resolved spec (every default filled in), enough to redo the run;
- ``summary.json``: the reproducible figures (compute_metrics) with the trapctl version, seed,
  controller and scenario name: the same spec gives the same bytes;
- ``run.mcap``: the Foxglove-ready log (DESIGN §6);
- ``timing.json``: the wall-clock figures (solve times, run time, start time), the only file
  that differs between two runs of the same spec.

Everything is written into a temporary sibling folder ``.partial-<name>-XXXXXXXX`` and renamed
into place when complete, so an interrupted or failed run never leaves a folder that looks
complete; on any exception (KeyboardInterrupt included) the temporary folder is removed, and
so are the parent folders the run created. The files and folders are flushed to disk (fsync)
before the rename, so not even a crash of the machine can leave a complete-looking folder of
empty files. A run that is killed outright (SIGKILL) leaves its ``.partial-*`` folder, which
nothing reads and :func:`clean` removes; while a run is writing, it holds a lock on its
temporary folder (``flock``), so ``clean`` never removes a live run's folder.
File names are fixed constants, so nothing is written outside the run folder.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl import __version__
from trapctl.errors import OutputError, RunError, TrapctlError
from trapctl.folders import PARTIAL_PREFIX, in_use, locked_temp, place, preflight, still_there, try_flock, unlock

if TYPE_CHECKING:
    from trapctl.spec import Experiment
    from trapctl.trace import Trace

__all__ = [
    "SPEC_FILE",
    "SUMMARY_FILE",
    "LOG_FILE",
    "TIMING_FILE",
    "RUN_FILES",
    "PARTIAL_PREFIX",
    "DEFAULT_ROOT",
    "RunResult",
    "run_folder_name",
    "override_tag",
    "build_summary",
    "spec_yaml",
    "run_experiment",
    "write_run",
    "CleanResult",
    "clean",
    "clean_partial",
    "list_runs",
    "lock_partial",
]

SPEC_FILE = "spec.yaml"
SUMMARY_FILE = "summary.json"
LOG_FILE = "run.mcap"
TIMING_FILE = "timing.json"
RUN_FILES = (SPEC_FILE, SUMMARY_FILE, LOG_FILE, TIMING_FILE)
DEFAULT_ROOT = Path("runs")

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class RunResult:
    """What a finished run left behind.

    Attributes
    ----------
    path : the run folder.
    summary : the contents of summary.json.
    timing : the contents of timing.json.
    trace : the simulated trace.
    """

    path: Path
    summary: dict[str, Any]
    timing: dict[str, Any]
    trace: Trace


def run_folder_name(experiment: Experiment, started: datetime, tag: str = "") -> str:
    """``<UTC YYYYmmdd-HHMMSS>-<name>-<controller>[<tag>]``; the name is already restricted to
    ``[A-Za-z0-9._-]`` by the spec, and ``tag`` comes from :func:`override_tag`, so the result
    is one safe path component."""
    stamp = started.astimezone(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-{experiment.name}-{experiment.controller.variant}{tag}"


_TAG_MAX = 80  # characters of the override part of a folder name; longer: a digest instead
# Overrides that the name already shows (name, controller variant) or that cannot change it.
_UNTAGGED = {("name",), ("controller",), ("controller", "variant")}


def override_tag(overrides: Sequence[str | tuple[str, str]]) -> str:
    """The folder-name suffix that says which fields the command line overrode.

    The spec's ``name`` names the scenario of the file; once ``--set trajectory.radius=2.0``
    changes it, a folder called ``…-circle-r1.5-c1`` would lie. So every override except of the
    name and the controller variant (the folder already shows both) adds
    ``-<last path component>=<value>``, in the order given: ``--set trajectory.radius=2.0
    --seed 3`` gives ``-radius=2.0-seed=3``. Characters outside ``[A-Za-z0-9._-]`` in a value
    become ``_``; a suffix longer than 80 characters becomes ``-set-<8 hex digits>`` (a digest
    of the overrides). ``overrides`` are ``path=value`` strings, as ``--set`` takes them, or
    ``(label, "path=value")`` pairs as the command line labels them for its errors.
    """
    import hashlib
    import re

    texts = [item[1] if isinstance(item, tuple) else str(item) for item in overrides]
    parts: list[str] = []
    for text_item in texts:
        path, sep, value = text_item.partition("=")
        keys = tuple(k for k in path.strip().split(".") if k)
        if not sep or not keys or keys in _UNTAGGED:
            continue
        text = re.sub(r"[^A-Za-z0-9._-]+", "_", value.strip()).strip("_") or "null"
        key = re.sub(r"[^A-Za-z0-9._-]+", "_", keys[-1])
        parts.append(f"-{key}={text}")
    tag = "".join(parts)
    if len(tag) > _TAG_MAX:
        digest = hashlib.sha256("\n".join(texts).encode("utf-8")).hexdigest()[:8]
        tag = f"-set-{digest}"
    return tag


def spec_yaml(experiment: Experiment) -> str:
    """The resolved spec as YAML (every default filled in), readable by ``load_spec``.

    Remembered for the last few specs: a run writes it twice (spec.yaml and the log's
    attachment), and PyYAML's dump is a few ms, a tenth of a short run's log."""
    key = experiment.model_dump_json()
    text = _SPEC_YAML.get(key)
    if text is None:
        import yaml

        # libyaml's emitter when present (4x faster for 70 000 waypoints); it writes the same
        # bytes as the pure-Python one for every spec (tests/test_safety.py checks), so a run
        # folder does not depend on which one the machine has.
        dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
        text = yaml.dump(experiment.model_dump(mode="json"), Dumper=dumper, sort_keys=False)
        if len(_SPEC_YAML) >= 16:
            _SPEC_YAML.clear()
        _SPEC_YAML[key] = text
    return text


_SPEC_YAML: dict[str, str] = {}  # spec_yaml's memory: the spec as JSON -> its YAML text


def build_summary(trace: Trace) -> dict[str, Any]:
    """summary.json: every reproducible figure of the run plus what identifies it.

    Deterministic for a given spec: no wall-clock figure enters it (those go to timing.json).
    """
    from trapctl.metrics import compute_metrics

    exp = trace.experiment
    summary: dict[str, Any] = {
        "scenario": exp.name,
        "controller": exp.controller.variant,
        "trajectory": exp.trajectory.type,
        "robot": exp.robot.model,
        "seed": exp.seed,
        "trapctl_version": __version__,
    }
    summary.update(compute_metrics(trace))
    return summary


def _json_text(data: dict[str, Any], what: str) -> str:
    try:
        return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise RunError(f"{what}: cannot be written as plain JSON ({exc})") from None


def _write_text(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def write_run(folder: Path, trace: Trace) -> dict[str, Any]:
    """Write the reproducible files of ``trace`` (spec.yaml, summary.json, run.mcap) into
    ``folder``, which must exist; return the summary."""
    from trapctl.mcaplog import write_trace

    summary = build_summary(trace)
    _write_text(folder / SPEC_FILE, spec_yaml(trace.experiment))
    _write_text(folder / SUMMARY_FILE, _json_text(summary, SUMMARY_FILE))
    write_trace(trace, folder / LOG_FILE, summary=summary)
    return summary


def _make_temp(final: Path, name: str, made: dict[str, Any] | None = None) -> tuple[Path, list[Path], int | None]:
    """Create and lock the temporary sibling of ``final``; every failure names ``final``.

    Returns the temporary folder, the parent folders created for it (deepest first), which a
    failed run removes again if they are still empty, and the lock (see
    :func:`trapctl.folders.locked_temp`). ``made`` learns all three (``"tmp"``, ``"created"``,
    ``"lock"``) *before* they exist on disk, so a Ctrl-C that lands between the ``mkdir`` and
    the caller's ``try`` still finds what to remove.
    """
    parent = final.parent
    what = f"{final}: cannot create the run folder"
    made = {} if made is None else made
    try:
        created = [p for p in (parent, *parent.parents) if not p.exists() and not p.is_symlink()]
        made["created"] = created
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{what}: {parent} is a file, not a folder") from None
    except OSError as exc:
        raise OutputError(f"{what}: {exc.filename or parent}: {exc.strerror or exc}") from None
    try:
        tmp, fd = locked_temp(parent, name, what, made)
    except OutputError:
        _remove_empty(created)
        raise
    return tmp, created, fd


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders a failed run created, deepest first, as long as they are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


def _lock(folder: Path) -> int | None:
    """Hold an exclusive ``flock`` on ``folder`` until :func:`_unlock` (or the process dies,
    even by SIGKILL): the mark of a temporary folder that a live process is writing."""
    return try_flock(folder)[0]


_unlock = unlock
_in_use = in_use


@contextmanager
def lock_partial(folder: str | Path) -> Iterator[None]:
    """Hold the lock that tells :func:`clean` a live process is writing ``folder`` (a
    ``.partial-*`` folder), for as long as the ``with`` block runs."""
    fd = _lock(Path(folder))
    try:
        yield
    finally:
        _unlock(fd)


def _fsync(path: Path, *, strict: bool = True) -> None:
    """Flush a file or folder to disk, so the rename never lands before the data.

    ``strict=False``: best effort (after the rename the run is complete either way).
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        if strict:
            raise OutputError(f"{path}: cannot flush to disk ({exc.strerror or exc})") from None
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        # Folders cannot be fsynced on some systems (EINVAL, EBADF); that is no write error.
        if strict and exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF, errno.EACCES):
            raise OutputError(f"{path}: cannot flush to disk ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _place(tmp: Path, final: Path, *, force: bool, numbered: bool) -> Path:
    """Rename the finished temporary folder to ``final`` (:func:`trapctl.folders.place`):
    numbered when the name is automatic, else refused or, with ``force``, replaced atomically
    when it is provably a run folder trapctl wrote."""
    return place(tmp, final, force=force, numbered=numbered, kind="run")


def run_experiment(
    experiment: Experiment,
    *,
    out: str | Path | None = None,
    root: str | Path = DEFAULT_ROOT,
    force: bool = False,
    progress: Progress | None = None,
    trace: Trace | None = None,
    tag: str = "",
    before_place: Callable[[Path], None] | None = None,
) -> RunResult:
    """Simulate ``experiment`` and write its run folder atomically.

    Parameters
    ----------
    experiment : the validated spec.
    out : the run folder to create; default ``<root>/<UTC stamp>-<name>-<controller>``.
    root : parent of automatically named run folders.
    force : replace an existing ``out`` if it is provably a run folder trapctl wrote (see
        :func:`trapctl.folders.why_not_ours`), atomically; never another directory.
    progress : ``progress(done, total)`` passed on to :func:`trapctl.closedloop.simulate`.
    trace : a trace of ``experiment`` already simulated: write its folder, simulate nothing
        (timing.json then has no ``simulate_wall_time_s``).
    tag : appended to the automatic folder name (:func:`override_tag`); ignored with ``out``.
    before_place : ``before_place(folder)`` is called with the temporary folder once every file
        is written, before it is renamed into place (the live view streams ``run.mcap`` from
        there); if it raises (Ctrl-C included), the run is discarded like any failed run.

    Raises
    ------
    OutputError
        The folder cannot be created or written, or ``out`` exists without ``force``.
    """
    from trapctl.metrics import timing_metrics
    from trapctl.closedloop import simulate

    started = datetime.now(timezone.utc)
    if out is None:
        final = Path(root) / run_folder_name(experiment, started, tag)
        numbered = True
    else:
        final = Path(out)
        numbered = False
        preflight(final, force=force, kind="run")  # before simulating: don't wait for a run that cannot land
    # The temporary folder is a sibling, so the final rename stays on one file system. It is
    # made inside the try: a Ctrl-C right after its mkdir must remove it too (`made` knows it).
    made: dict[str, Any] = {"tmp": None, "created": [], "lock": None}
    try:
        tmp, _created, _lock_fd = _make_temp(final, experiment.name, made)
        t_start = time.perf_counter()
        simulated = trace is None
        if trace is None:
            trace = simulate(experiment, progress=progress)
        t_simulated = time.perf_counter()
        summary = write_run(tmp, trace)
        timing: dict[str, Any] = {"started_utc": started.strftime("%Y-%m-%dT%H:%M:%SZ")}
        if simulated:
            timing["simulate_wall_time_s"] = t_simulated - t_start
        timing["run_wall_time_s"] = time.perf_counter() - t_start
        timing.update(timing_metrics(trace))
        _write_text(tmp / TIMING_FILE, _json_text(timing, TIMING_FILE))
        if before_place is not None:
            before_place(tmp)
        for entry in sorted(tmp.iterdir()):
            _fsync(entry)
        _fsync(tmp)
        still_there(tmp, made["lock"], f"{final}: cannot create the run folder")
        path = _place(tmp, final, force=force, numbered=numbered)
        _fsync(path.parent, strict=False)
    except BaseException as exc:
        tmp_made: Path | None = made["tmp"]
        if tmp_made is not None:
            shutil.rmtree(tmp_made, ignore_errors=True)
        _remove_empty(made["created"])
        tmp_text = str(tmp_made) if tmp_made is not None else str(final)
        if isinstance(exc, OutputError):
            # Name the run folder the user asked for, not the temporary one that is gone now.
            raise OutputError(f"{str(exc).replace(tmp_text, str(final))}; nothing was kept") from None
        if isinstance(exc, OSError) and not isinstance(exc, TrapctlError):
            where = f"{exc.filename}: " if exc.filename else ""
            where = where.replace(tmp_text, str(final))
            raise OutputError(f"{final}: cannot write the run: {where}{exc.strerror or exc}; nothing was kept") from None
        raise
    finally:
        _unlock(made["lock"])
    return RunResult(path=path, summary=summary, timing=timing, trace=trace)


@dataclass(frozen=True)
class CleanResult:
    """What :func:`clean` did: the partial folders it removed and those a live run holds."""

    removed: list[Path]
    in_use: list[Path]


def clean(root: str | Path = DEFAULT_ROOT) -> CleanResult:
    """Remove the ``.partial-*`` folders that killed or crashed runs left in ``root``.

    A folder that a running ``trapctl run`` still holds (its lock) is kept and reported in
    ``in_use``. A missing ``root`` has nothing to clean.
    """
    root = Path(root)
    removed: list[Path] = []
    in_use: list[Path] = []
    if not root.is_dir():
        return CleanResult(removed, in_use)
    for entry in sorted(root.iterdir()):
        if entry.name.startswith(PARTIAL_PREFIX) and entry.is_dir() and not entry.is_symlink():
            if _in_use(entry):
                in_use.append(entry)
                continue
            shutil.rmtree(entry, ignore_errors=True)
            if entry.exists():
                raise OutputError(f"{entry}: cannot remove it (check its permissions)")
            removed.append(entry)
    return CleanResult(removed, in_use)


def clean_partial(root: str | Path = DEFAULT_ROOT) -> list[Path]:
    """Remove the ``.partial-*`` folders that killed runs left in ``root``; return them.

    The folders of runs still writing are kept (see :func:`clean`).
    """
    return clean(root).removed


def list_runs(root: str | Path) -> list[Path]:
    """The finished run and compare folders directly in ``root``, sorted by name.

    A finished run folder holds ``run.mcap``, a compare folder ``comparison.json``; the
    ``.partial-*`` folders of unfinished runs are never listed.
    """
    root = Path(root)
    if not root.is_dir():
        return []
    return [
        entry for entry in sorted(root.iterdir())
        if not entry.name.startswith(PARTIAL_PREFIX) and entry.is_dir()
        and ((entry / LOG_FILE).is_file() or (entry / "comparison.json").is_file())
    ]
