"""Run a sweep: expansion → executor → sweep folder → statistics.

:func:`run_sweep` is the library entry point behind ``trapctl sweep``. It never prints; a
``progress(done, failed, total)`` callback reports as runs finish.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trapctl.sweep.executors import (
    CONNECT_TIMEOUT_S,
    batch_size,
    batches,
    cap_workers,
    execute,
    run_one,
    usable_cores,
)
from trapctl.sweep.expand import Expansion, Run
from trapctl.sweep.store import OPTIMA_DIR, SWEEP_FILE, SweepStore

__all__ = ["SweepResult", "run_sweep", "calibrate", "Progress", "folder_expansion", "folder_rows", "is_sweep_folder"]

Progress = Callable[[int, int, int], None]


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    path : the sweep folder.
    total : runs in the sweep.
    skipped : runs already done before this call (``--resume``).
    ran : runs finished by this call.
    failed : runs whose status is ``error``, over the whole sweep.
    complete : every run has a record (false after an interruption).
    files : the statistics, figures and report written (empty when incomplete).
    wall_s : wall time of this call, s.
    optima : with ``bound``, the scenarios' optima in the folder (``optima/``).
    optima_failed : of those, the solves that raised (their rows' ``optimum_status`` is ``error``).
    """

    path: Path
    total: int
    skipped: int
    ran: int
    failed: int
    complete: bool
    files: list[Path]
    wall_s: float
    optima: int = 0
    optima_failed: int = 0


def run_sweep(
    expansion: Expansion,
    out: str | Path,
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    log: bool = False,
    analyse: bool = True,
    progress: Progress | None = None,
    bound: bool = False,
    connect_timeout: float = CONNECT_TIMEOUT_S,
    fig_format: str = "png",
    dpi: float | None = None,
    html: bool = False,
) -> SweepResult:
    """Run every run of ``expansion`` not yet done in ``out``, writing as results arrive.

    ``workers`` (default: the usable cores) is capped by :func:`~trapctl.sweep.executors.cap_workers`
    unless the runs go to a Ray cluster at ``address``. ``connect_timeout``: how long the host at
    ``address`` may take to show it is a Ray head, s.

    ``progress`` counts the optima as units of work too (they run first). ``fig_format`` (png,
    svg, pdf) and ``dpi`` are the figures'. ``html``: also the interactive ``report.html``
    (:mod:`trapctl.sweep.html`; needs ``trapctl[html]``, checked before anything runs).

    ``bound``: also solve each scenario's whole-run optimum once, in the workers (needs
    ``trapctl[mpc]``), and add ``gap_to_optimum`` and the optimum's columns to the tables
    (:mod:`trapctl.sweep.bound`). A folder that already holds optima keeps them in its tables.

    On any interruption (Ctrl-C included) the finished runs stay and results.csv is rebuilt
    from them before the exception goes on; ``resume=True`` continues from there.

    Raises
    ------
    SpecError
        ``resume`` and the folder holds a different sweep (the message says what changed).
    OutputError
        The folder cannot be created or written.
    """
    from contextlib import nullcontext

    from trapctl.sweep.executors import ray_session

    if bound:  # before anything is written: a missing extra is one line, exit 2
        from trapctl.optimum import require_casadi

        require_casadi()
    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()
    # This machine's workers, capped as `trapctl sweep` reports it (a cluster brings its own).
    if executor == "ray" and address:
        n_workers = workers or usable_cores()
    else:
        n_workers = cap_workers(workers, len(expansion.runs))[0]
    # Join (or start) Ray first: an unreachable cluster leaves nothing on disk.
    with ray_session(address, n_workers, connect_timeout) if executor == "ray" else nullcontext():
        return _run(
            expansion,
            out,
            executor=executor,
            workers=n_workers,
            address=address,
            resume=resume,
            log=log,
            analyse=analyse,
            progress=progress,
            bound=bound,
            fig_format=fig_format,
            dpi=dpi,
            html=html,
        )


def _run(
    expansion: Expansion,
    out: str | Path,
    *,
    executor: str,
    workers: int,
    address: str | None,
    resume: bool,
    log: bool,
    analyse: bool,
    progress: Progress | None,
    bound: bool = False,
    fig_format: str = "png",
    dpi: float | None = None,
    html: bool = False,
) -> SweepResult:
    t0 = time.perf_counter()
    document = expansion.document()
    optima: dict[str, str] | None = None  # run id → optimum id, with --bound
    opt_tasks: dict[str, str] = {}
    if resume and not bound:
        from trapctl.sweep.store import OPTIMA_DIR

        bound = (Path(out) / OPTIMA_DIR).is_dir()  # a sweep started with --bound keeps its columns
    if bound:  # planned before anything is written
        from trapctl.sweep.bound import plan_optima

        opt_tasks, optima = plan_optima(expansion)
    store = SweepStore.resume(out, document) if resume else SweepStore.create(out, document, expansion.point_rows())
    with store:  # the folder's lock, until the tables are written
        return _fill(
            store,
            expansion,
            t0,
            executor=executor,
            workers=workers,
            address=address,
            log=log,
            analyse=analyse,
            progress=progress,
            opt_tasks=opt_tasks,
            optima=optima,
            fig_format=fig_format,
            dpi=dpi,
            html=html,
        )


def _fill(
    store: SweepStore,
    expansion: Expansion,
    t0: float,
    *,
    executor: str,
    workers: int,
    address: str | None,
    log: bool,
    analyse: bool,
    progress: Progress | None,
    opt_tasks: dict[str, str],
    optima: dict[str, str] | None,
    fig_format: str = "png",
    dpi: float | None = None,
    html: bool = False,
) -> SweepResult:
    done = store.done_ids(expansion)  # ids of this sweep's runs only (records() checks each)
    total = len(expansion.runs)
    skipped = len(done)
    n_todo = total - skipped
    # The runs handed out and not yet written: bounded by the batches in flight, never the sweep.
    in_flight: dict[str, Run] = {}

    def tasks() -> Iterator[tuple[str, str]]:
        for run in expansion.runs:
            if run.run_id not in done:
                in_flight[run.run_id] = run
                yield run.run_id, expansion.spec_json(run)

    failed = 0
    finished = 0
    complete = False
    have = store.done_optima()
    opt_todo = {oid: text for oid, text in opt_tasks.items() if oid not in have}
    if opt_todo:
        from trapctl.optimum import require_casadi

        require_casadi()
        if progress is not None:
            runs_progress = progress
            n_opt = len(opt_todo)
            state = {"solved": 0}

            def progress(done: int, failed: int, total: int) -> None:  # the optima count as work too
                runs_progress(done + state["solved"], failed, total + n_opt)

    if progress is not None:
        progress(skipped, 0, total)
    # Each optimum is a batch of its own, first: one solve costs many runs.
    work = itertools.chain(([task] for task in opt_todo.items()), batches(tasks(), batch_size(n_todo, workers)))
    try:
        if n_todo or opt_todo:
            stream = execute(work, executor=executor, workers=workers, address=address, log=log)
            with closing(stream):
                for results in stream:
                    solved = [r for r in results if r["run_id"].startswith("optimum-")]
                    if solved:
                        store.write_optima(solved)
                        if opt_todo and progress is not None:
                            state["solved"] += len(solved)
                            progress(skipped + finished, failed, total)
                        results = [r for r in results if not r["run_id"].startswith("optimum-")]
                        if not results:
                            continue
                    store.write_results(expansion, {r["run_id"]: in_flight.pop(r["run_id"]) for r in results}, results)
                    finished += len(results)
                    failed += sum(r["status"] != "ok" for r in results)
                    if progress is not None:
                        progress(skipped + finished, failed, total)
        complete = True
    finally:
        # Also on Ctrl-C: the table shows every finished run.
        _, rows = store.write_table(expansion, optima)
    failed_total = sum(1 for r in rows if r["status"] != "ok")
    files: list[Path] = []
    if complete and analyse:
        from trapctl.sweep.stats import write_analysis

        files = write_analysis(store.path, expansion, rows, fmt=fig_format, dpi=dpi)
        if html:
            from trapctl.sweep.html import write_html

            files.append(write_html(store.path, expansion, rows))
    opt_records = store.optimum_records() if optima is not None else {}
    return SweepResult(
        path=store.path,
        total=total,
        skipped=skipped,
        ran=finished,
        failed=failed_total,
        complete=complete,
        files=files,
        wall_s=time.perf_counter() - t0,
        optima=len(opt_records),
        optima_failed=sum(1 for r in opt_records.values() if r.get("status") != "ok"),
    )


def calibrate(expansion: Expansion, runs: int = 4) -> float:
    """Wall seconds per run, the mean of ``runs`` runs spread evenly over the sweep (so the
    axes' extremes are in), in this process after one warm-up run (imports, caches)."""
    all_runs = expansion.runs
    k = min(len(all_runs), max(1, runs))
    picks = [all_runs[round(i * (len(all_runs) - 1) / max(1, k - 1))] for i in range(k)]
    run_one(expansion.spec_json(picks[0]))  # warm-up
    times = []
    for run in picks:
        t = time.perf_counter()
        run_one(expansion.spec_json(run))
        times.append(time.perf_counter() - t)
    return sum(times) / len(times)


def is_sweep_folder(path: str | Path) -> bool:
    """Whether ``path`` is a folder holding a resolved sweep (``sweep.yaml``)."""
    return Path(path).is_dir() and (Path(path) / SWEEP_FILE).is_file()


def folder_expansion(path: str | Path, *, allow_large: bool = True) -> Expansion:
    """The expansion of the sweep in the folder ``path``, from its own ``sweep.yaml`` (what
    ``--resume DIR`` continues and ``trapctl plot DIR`` draws).

    Raises
    ------
    SpecError
        No sweep.yaml there, or one that is not a resolved sweep (the message names the file).
    """
    from pydantic import ValidationError

    from trapctl.errors import SpecError
    from trapctl.spec import format_validation_error
    from trapctl.sweep.expand import expand
    from trapctl.sweep.model import SweepFile

    path = Path(path)
    document = SweepStore.stored_document(path)
    source = str(path / SWEEP_FILE)
    try:
        sweep_def = SweepFile.model_validate(document["sweep"])
    except ValidationError as err:
        raise SpecError(format_validation_error(err, source, model=SweepFile)) from None
    base_input = document.get("base_input")
    base_map = base_input if isinstance(base_input, dict) else dict(sweep_def.base)  # type: ignore[arg-type]
    return expand(sweep_def, base_map, source, allow_large=allow_large)


def folder_rows(path: str | Path, expansion: Expansion) -> list[dict[str, Any]]:
    """The rows of the sweep folder's results.csv, rebuilt from its run records as
    :meth:`SweepStore.write_table` builds them (with the optimum columns when the folder has
    ``optima/``), without writing anything."""
    from trapctl.sweep.store import table_rows

    store = SweepStore(Path(path))
    rows = table_rows(expansion, store.records(expansion))
    if (Path(path) / OPTIMA_DIR).is_dir():
        from trapctl.sweep.bound import add_optimum_columns, plan_optima

        add_optimum_columns(rows, plan_optima(expansion)[1], store.optimum_records())
    return rows
