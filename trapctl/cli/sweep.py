"""``trapctl sweep``: a grid, random or Monte Carlo study run from one sweep file, with its
statistics (or its plan and a time estimate, with ``--dry-run``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from trapctl.cli.app import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_TERMINATED
from trapctl.cli.options import DPI_OPTION, FORMAT_OPTION, Address, AllowLarge, Executor, Workers, figure_options
from trapctl.cli.render import make_console, stderr_line
from trapctl.signals import Terminated

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["sweep"]


def sweep(
    sweep_file: Annotated[
        Path | None,
        typer.Argument(
            help="YAML sweep file (optional with --resume: the folder's own sweep.yaml).", show_default=False
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Sweep folder to create [default: sweeps/<UTC time>-<name>]."),
    ] = None,
    executor: Executor = "local",
    workers: Workers = None,
    address: Address = None,
    connect_timeout: Annotated[
        float | None,
        typer.Option(
            "--connect-timeout",
            metavar="SECONDS",
            help="With --address: how long the host may take to answer as a Ray head [default: 10].",
        ),
    ] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="Continue the sweep in this folder (done runs are skipped).")
    ] = None,
    log: Annotated[bool, typer.Option("--log", help="Also write each run's MCAP log (logs/<run id>.mcap).")] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the runs, a time estimate and the first points; write nothing.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the folder.")] = False,
    bound: Annotated[
        bool,
        typer.Option(
            "--bound",
            help="Also solve each scenario's whole-run optimum once and add gap_to_optimum "
            "(ISE / optimum − 1) to the tables; needs trapctl[mpc].",
        ),
    ] = False,
    allow_large: AllowLarge = False,
    fig_format: Annotated[str, FORMAT_OPTION] = "png",
    dpi: Annotated[float | None, DPI_OPTION] = None,
    html: Annotated[
        bool,
        typer.Option(
            "--html",
            help="Also write report.html: the results table, metrics vs each axis and the heatmaps, "
            "interactive and self-contained; needs trapctl[html].",
        ),
    ] = False,
) -> None:
    """Run a grid, random or Monte Carlo study: many runs from one sweep file, with statistics.

    Writes a sweep folder as it goes: sweep.yaml, one record per run (runs/), results.csv
    (one row per run, sorted by run id), timing.jsonl, and at the end stats.csv, figures and
    report.md. Exit code 1 if any run failed (its row has status error), 130 on Ctrl-C, 143 on
    SIGTERM (every finished run is kept: continue with --resume).

    Example: trapctl sweep configs/sweeps/speed-limits.yaml
    Example: trapctl sweep configs/sweeps/noise.yaml --executor ray --address auto
    """
    from trapctl.errors import SpecError
    from trapctl.sweep.executors import CONNECT_TIMEOUT_S, EXECUTORS, cap_workers, usable_cores
    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.runner import calibrate, folder_expansion, run_sweep
    from trapctl.sweep.store import SWEEP_FILE, default_folder

    if executor not in EXECUTORS:
        raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    fig_format, fig_dpi = figure_options(fig_format, dpi)
    if workers is not None and workers < 1:
        raise SpecError("--workers: must be at least 1")
    if address is not None and executor != "ray":
        raise SpecError("--address: only with --executor ray")
    if connect_timeout is not None and address is None:
        raise SpecError("--connect-timeout: only with --address (joining a Ray cluster)")
    if connect_timeout is not None and not (0 < connect_timeout <= 3600):
        raise SpecError(f"--connect-timeout {connect_timeout:g}: expected seconds in (0, 3600]")
    if resume is not None and out is not None:
        raise SpecError("--resume DIR continues in DIR; do not also give --out")
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()
    if sweep_file is not None:
        sweep_def, base = load_sweep(sweep_file)
        expansion = expand(sweep_def, base, str(sweep_file), allow_large=allow_large)
    elif resume is not None:
        expansion = folder_expansion(resume, allow_large=allow_large)
    else:
        raise SpecError("give a sweep file (or --resume DIR)")
    if executor == "ray" and address:
        n_workers = workers or usable_cores()  # a cluster's CPUs, not this machine's, run the sweep
    else:
        n_workers, capped = cap_workers(workers, len(expansion.runs))
        if capped:
            stderr_line(f"note: --workers {workers} capped to {n_workers} ({capped})")
    name = expansion.sweep.name
    if dry_run:
        per_run = calibrate(expansion)
        slots = n_workers
        estimate = per_run * len(expansion.runs) / slots
        typer.echo(
            f"{name}: {len(expansion.runs)} runs = {len(expansion.points)} points × "
            f"{len(expansion.controllers)} controllers ({', '.join(expansion.controllers)}) × "
            f"{expansion.sweep.seeds} {'seed' if expansion.sweep.seeds == 1 else 'seeds'}"
        )
        typer.echo(
            f"calibration: {per_run * 1e3:.1f} ms per run in a warm process; estimate "
            f"{_duration(estimate)} on {slots} worker(s) (plus a few seconds of start-up)"
        )
        if bound:
            from trapctl.sweep.bound import plan_optima

            typer.echo(
                f"--bound: plus {len(plan_optima(expansion)[0])} whole-run optima, one per scenario "
                f"(0.1-0.5 s each for a 90 s kinematic run, a few s through the pioneer3at velocity loop)"
            )
        for point in expansion.points[:5]:
            typer.echo(f"  point {point.index}: {point.label() or '(the base)'}")
        if len(expansion.points) > 5:
            typer.echo(f"  … {len(expansion.points) - 5} more points")
        return
    target = resume if resume is not None else (out or default_folder(name))
    total = len(expansion.runs)
    timeout = CONNECT_TIMEOUT_S if connect_timeout is None else connect_timeout
    errors = make_console(stderr=True)
    options: dict[str, Any] = dict(
        executor=executor,
        workers=n_workers,
        address=address,
        resume=resume is not None,
        log=log,
        bound=bound,
        connect_timeout=timeout,
        fig_format=fig_format,
        dpi=fig_dpi,
        html=html,
    )
    try:
        if errors.is_terminal and not quiet:
            result = _sweep_with_bar(run_sweep, expansion, target, errors, **options)
        else:
            result = run_sweep(expansion, target, **options)
    except KeyboardInterrupt as exc:
        if not (target / SWEEP_FILE).is_file():
            raise
        terminated = isinstance(exc, Terminated)
        stderr_line(
            f"{'terminated' if terminated else 'interrupted'}: the finished runs are kept in {target}; "
            f"continue with `trapctl sweep --resume {target}`"
        )
        raise typer.Exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED) from None
    if quiet:
        typer.echo(str(result.path))
    else:
        console = make_console()
        skipped = f" ({result.skipped} already done)" if result.skipped else ""
        console.print(
            f"{name}: {result.total} runs{skipped}, {result.ran} run now in "
            f"{_duration(result.wall_s)}; {result.failed} failed"
        )
        for path in result.files:
            console.print(f"  {path}", soft_wrap=True)
        console.print(f"sweep folder: {result.path}", soft_wrap=True)
    if result.optima_failed:
        stderr_line(
            f"warning: {result.optima_failed} of {result.optima} whole-run optima failed (optimum_status error "
            f"in results.csv; the message in {result.path / 'optima'})"
        )
    if result.failed:
        stderr_line(f"error: {result.failed} of {total} runs failed (status error in {result.path / 'results.csv'})")
        raise typer.Exit(EXIT_FAILED)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _sweep_with_bar(run_sweep: Callable[..., Any], expansion: Any, target: Path, errors: Console, **kwargs: Any) -> Any:
    import time

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    state: dict[str, Any] = {"t0": time.perf_counter(), "first": None}

    with Progress(
        TextColumn(f"sweep {expansion.sweep.name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed[/red]"),
        TextColumn("{task.fields[rate]}"),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=errors,
        transient=True,
    ) as bar:
        task = bar.add_task("sweep", total=len(expansion.runs), failed=0, rate="")

        def progress(done: int, failed: int, total: int) -> None:
            if state["first"] is None:
                state["first"] = done  # runs skipped by --resume do not count in the rate
                state["t0"] = time.perf_counter()
            elapsed = time.perf_counter() - state["t0"]
            ran = done - state["first"]
            rate = f"{ran / elapsed:.1f} runs/s" if ran and elapsed > 0 else ""
            bar.update(task, completed=done, total=total, failed=failed, rate=rate)

        return run_sweep(expansion, target, progress=progress, **kwargs)
