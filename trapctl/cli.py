"""The ``trapctl`` command line: a thin Typer shell over the library.

Each command parses its arguments, calls the library, prints (rich) and exits. One handler,
:func:`_handled`, maps every :class:`~trapctl.errors.TrapctlError` to one line on stderr and
its exit code (2 bad spec or argument, 1 failed run or write, 130 interrupted, 143
terminated by SIGTERM); anything unexpected is a bug, still reported in one line (exit 1)
rather than a traceback. Importing this module stays cheap (no numpy, scipy, pydantic, mcap,
matplotlib): the commands import what they need, so ``trapctl --help`` is instant.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

from trapctl import __version__
from trapctl.errors import TrapctlError

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["app", "main"]

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM
EXIT_FAILED = 1
EXIT_MISMATCH = 1

app = typer.Typer(
    name="trapctl",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

F = TypeVar("F", bound=Callable[..., Any])


def _err(message: str) -> None:
    # One line, always: a multi-line message would read like a traceback.
    typer.echo("trapctl: " + " ".join(str(message).split()), err=True)


class _Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's time limit, ``kill``, ``timeout``) raised as an exception, so that
    the clean-up of Ctrl-C runs too: no temporary run folder is left behind."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated


def _catch_sigterm() -> Any:
    import signal

    try:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            return signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, AttributeError, OSError):  # not the main thread, or no SIGTERM here
        pass
    return None


def _restore_sigterm(previous: Any) -> None:
    if previous is not None:
        import signal

        signal.signal(signal.SIGTERM, previous)


def _handled(fn: F) -> F:
    """The one error handler: expected errors become one stderr line and an exit code.

    Anything else is a bug, and still one line (exit code 1) rather than a traceback; set
    ``TRAPCTL_DEBUG=1`` to see the traceback.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        previous = _catch_sigterm()
        try:
            return fn(*args, **kwargs)
        except TrapctlError as exc:
            _err(f"error: {exc}")
            raise typer.Exit(exc.exit_code) from None
        except _Terminated:
            _err("terminated")
            raise typer.Exit(EXIT_TERMINATED) from None
        except KeyboardInterrupt:
            _err("interrupted")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        except (typer.Exit, typer.Abort, typer.TyperException):
            raise
        except MemoryError:
            _err("error: out of memory; shorten the run (duration / sample_time) or free memory")
            raise typer.Exit(EXIT_FAILED) from None
        except Exception as exc:
            import os

            if os.environ.get("TRAPCTL_DEBUG"):
                raise
            text = " ".join(str(exc).split())
            text = text if len(text) <= 300 else text[:300] + " …"
            _err(f"internal error: {type(exc).__name__}: {text} "
                 f"(a bug in trapctl, please report it; TRAPCTL_DEBUG=1 shows the traceback)")
            raise typer.Exit(EXIT_FAILED) from None
        finally:
            _restore_sigterm(previous)

    return wrapper  # type: ignore[return-value]


def _console(stderr: bool = False) -> Console:
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"trapctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version_callback, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Experiments with the velocity-limited trapezoidal trajectory-tracking controller
    (Serrano, Godoy, Rómoli, Scaglia).

    Example: trapctl run configs/circle.yaml
    """


# --- run ------------------------------------------------------------------------------------

_UNITS = {
    "ise": "m²·s",
    "iae": "m·s",
    "rmse": "m",
    "final_error": "m",
    "steady_state_max_error": "m",
    "max_abs_v": "m/s",
    "max_abs_v_cmd": "m/s",
    "max_abs_w": "rad/s",
    "max_abs_w_cmd": "rad/s",
    "max_abs_v_robot": "m/s",
    "max_abs_w_robot": "rad/s",
    "reference_max_v": "m/s",
    "reference_max_abs_w": "rad/s",
}


def _unit(key: str) -> str:
    return _UNITS.get(key, "s" if key.endswith("_s") else "")


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _overrides(controller: str | None, seed: int | None, sets: list[str] | None) -> list[str]:
    """--controller and --seed as --set overrides, so they are validated exactly like the file.
    --controller comes first: ``--controller c2 --set controller.k_v=0.9`` works."""
    out: list[str] = []
    if controller is not None:
        out.append("controller=" + json.dumps({"variant": controller}))  # JSON is YAML, safely quoted
    if seed is not None:
        out.append(f"seed={seed}")
    return out + list(sets or [])


@app.command()
@_handled
def run(
    spec: Annotated[Path, typer.Argument(help="YAML experiment spec.", show_default=False)],
    controller: Annotated[
        str | None,
        typer.Option("--controller", "-c", help="Replace the spec's controller with {variant: V}, e.g. c1, c2, c3, c4, euler or tanh."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Run folder to create \\[default: runs/<UTC time>-<name>-<controller>]."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field: path.to.field=value (value in YAML); repeatable."),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Override the spec's seed.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or table; print only the folder.")] = False,
    force: Annotated[bool, typer.Option("--force", "-f", help="Replace an existing --out run folder.")] = False,
) -> None:
    """Simulate a spec and write its run folder (spec.yaml, summary.json, run.mcap, timing.json).

    Example: trapctl run configs/circle.yaml --controller c2 --set duration=30
    """
    from trapctl.runs import DEFAULT_ROOT, run_experiment
    from trapctl.spec import load_spec

    experiment = load_spec(spec, _overrides(controller, seed, set_))
    if quiet:
        result = run_experiment(experiment, out=out, root=DEFAULT_ROOT, force=force)
        typer.echo(str(result.path))
        return
    from rich.table import Table

    errors = _console(stderr=True)
    if errors.is_terminal:  # a bar is noise in a log file or a pipe
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        with Progress(
            TextColumn(f"simulating {experiment.name}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=errors,
            transient=True,
        ) as bar:
            task = bar.add_task("simulate", total=experiment.n_samples + 1)
            result = run_experiment(
                experiment,
                out=out,
                root=DEFAULT_ROOT,
                force=force,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
            )
    else:
        result = run_experiment(experiment, out=out, root=DEFAULT_ROOT, force=force)
    table = Table(title=f"{experiment.name} · {experiment.controller.variant}", title_justify="left")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for key, value in result.summary.items():
        table.add_row(key, _fmt(value), _unit(key))
    console = _console()
    console.print(table)
    console.print(f"run folder: {result.path}", soft_wrap=True)


# --- validate, schema -------------------------------------------------------------------


@app.command()
@_handled
def validate(
    specs: Annotated[list[Path], typer.Argument(help="YAML experiment specs.", show_default=False)],
) -> None:
    """Check specs; print each resolved spec (every default filled in) or its errors.

    Exit code 0 when every spec is valid, 2 otherwise.

    Example: trapctl validate configs/*.yaml
    """
    from trapctl.errors import SpecError
    from trapctl.runs import spec_yaml
    from trapctl.spec import load_spec

    failed = 0
    for path in specs:
        try:
            experiment = load_spec(path)
        except SpecError as exc:
            _err(f"error: {exc}")
            failed += 1
            continue
        typer.echo(f"# {path}: valid")
        typer.echo(spec_yaml(experiment), nl=False)
    if failed:
        raise typer.Exit(2)


@app.command()
@_handled
def schema(
    sweep: Annotated[bool, typer.Option("--sweep", help="Print the sweep file's schema instead (trapctl sweep).")] = False,
) -> None:
    """Print the JSON Schema of the experiment spec (for editors' YAML language servers).

    Example: trapctl schema > trapctl.schema.json
    Example: trapctl schema --sweep > trapctl-sweep.schema.json
    """
    if sweep:
        from trapctl.sweep.model import SweepFile as Model
    else:
        from trapctl.spec import Experiment as Model

    doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", **Model.model_json_schema()}
    typer.echo(json.dumps(doc, indent=2))


# --- inspect ------------------------------------------------------------------------------

_NOT_COMPARED = {"trapctl_version"}  # a log made by another trapctl version is still valid


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or a == b
    return a == b


@app.command()
@_handled
def inspect(
    target: Annotated[
        Path, typer.Argument(help="A run folder or an .mcap log (a folder of runs: list them).", show_default=False)
    ],
    prefix: Annotated[str, typer.Option("--prefix", help="Topic prefix of the trace to read, e.g. /c1.")] = "",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")] = False,
) -> None:
    """Show a log's topics, counts, time range, and its summary recomputed from the log alone.

    The recomputed figures stand beside the stored summary.json (or the log's summary metadata).
    On a folder of runs (e.g. runs/), list its finished run folders; unfinished .partial-*
    folders are ignored.

    Exit code 1 if a recomputed figure differs from the stored one (relative 1e-12).

    Example: trapctl inspect runs/20250101-120000-circle-r1.5-c1
    """
    from trapctl.errors import LogError
    from trapctl.mcaplog import SUMMARY_METADATA, log_info, read_metadata, read_trace
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, SUMMARY_FILE, build_summary

    log_path = target / LOG_FILE if target.is_dir() else target
    summary_path = target / SUMMARY_FILE if target.is_dir() else target.with_name(SUMMARY_FILE)
    if target.is_dir() and target.name.startswith(PARTIAL_PREFIX):
        raise LogError(f"{target}: an unfinished run folder (the run was killed or is still "
                       f"running); `trapctl clean {target.parent}` removes it")
    if target.is_dir() and not log_path.exists():
        _list_runs(target, as_json)
        return
    info = log_info(log_path)
    recomputed = build_summary(read_trace(log_path, prefix))
    stored: dict[str, Any] | None
    if summary_path.is_file() and not prefix:
        source = str(summary_path)
        try:
            stored = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise LogError(f"{summary_path}: not a readable summary ({exc})") from None
        if not isinstance(stored, dict):
            raise LogError(f"{summary_path}: not a JSON object")
    else:
        source = f"{log_path} ({SUMMARY_METADATA} metadata)"
        stored = read_metadata(log_path, SUMMARY_METADATA, prefix)
    keys = list(recomputed) + [k for k in (stored or {}) if k not in recomputed]
    mismatches = [
        k for k in keys
        if k not in _NOT_COMPARED and stored is not None and not _same(recomputed.get(k), stored.get(k))
    ]
    if as_json:
        typer.echo(json.dumps(
            {"log": info, "recomputed": recomputed, "stored": stored, "stored_source": source,
             "mismatches": mismatches},
            indent=2, sort_keys=True,
        ))
    else:
        _print_inspect(info, keys, recomputed, stored, source, mismatches)
    if mismatches:
        _err(f"error: {len(mismatches)} figure(s) differ between the log and {source}: {', '.join(mismatches)}")
        raise typer.Exit(EXIT_MISMATCH)


def _list_runs(folder: Path, as_json: bool) -> None:
    """``inspect`` on a folder of runs: list the finished ones; partial folders are ignored."""
    from trapctl.errors import LogError
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, list_runs

    found = list_runs(folder)
    partial = sum(1 for p in folder.iterdir() if p.name.startswith(PARTIAL_PREFIX) and p.is_dir())
    note = (f"; {partial} unfinished .partial-* folder(s) ignored (`trapctl clean {folder}` "
            f"removes them)") if partial else ""
    if not found:
        raise LogError(f"{folder}: no {LOG_FILE} here and no finished run folders in it{note}")
    if as_json:
        typer.echo(json.dumps({"runs": [str(p) for p in found], "partial_ignored": partial}, indent=2))
    else:
        for path in found:
            typer.echo(str(path))
    if note:
        _err(note[2:])


@app.command()
@_handled
def clean(
    runs_dir: Annotated[
        Path, typer.Argument(help="The folder of run folders.", show_default=True)
    ] = Path("runs"),
) -> None:
    """Remove the unfinished .partial-* folders that killed runs left; print each one removed.

    Folders of runs that are still writing are kept. Finished runs are never touched.

    Example: trapctl clean runs
    """
    from trapctl.errors import SpecError
    from trapctl.runs import clean as clean_runs

    if runs_dir.exists() and not runs_dir.is_dir():
        raise SpecError(f"{runs_dir}: not a folder; give the folder that holds the run folders")
    result = clean_runs(runs_dir)
    for path in result.removed:
        typer.echo(f"removed {path}")
    for path in result.in_use:
        typer.echo(f"kept {path} (a run is still writing it)")
    if not result.removed and not result.in_use:
        typer.echo(f"nothing to clean in {runs_dir}")


def _print_inspect(
    info: dict[str, Any], keys: list[str], recomputed: dict[str, Any],
    stored: dict[str, Any] | None, source: str, mismatches: list[str],
) -> None:
    from rich.table import Table

    console = _console()
    console.print(f"log: {info['path']}  ({info['library']})", soft_wrap=True)
    console.print(
        f"time: {info['start_ns'] / 1e9:g} s … {info['end_ns'] / 1e9:g} s "
        f"({info['duration_s']:g} s), {info['messages']} messages"
    )
    topics = Table(title="topics", title_justify="left")
    topics.add_column("topic")
    topics.add_column("schema")
    topics.add_column("messages", justify="right")
    for topic, entry in info["topics"].items():
        topics.add_row(topic, entry["schema"], str(entry["messages"]))
    console.print(topics)
    figures = Table(title=f"summary: recomputed from the log vs {source}", title_justify="left")
    figures.add_column("figure")
    figures.add_column("from log", justify="right")
    figures.add_column("stored", justify="right")
    figures.add_column("")
    for key in keys:
        mark = "—" if stored is None or key in _NOT_COMPARED else ("DIFFERS" if key in mismatches else "ok")
        figures.add_row(key, _fmt(recomputed.get(key)), _fmt((stored or {}).get(key)), mark)
    console.print(figures)


# --- compare, plot ---------------------------------------------------------------------


def _print_rows(rows: list[dict[str, Any]], title: str) -> None:
    from rich.table import Table

    from trapctl.compare import COLUMNS

    table = Table(title=title, title_justify="left")
    table.add_column("rank", justify="right")
    table.add_column("controller")
    for _key, head, unit in COLUMNS:
        table.add_column(f"{head}\n{unit}", justify="right")
    for r in rows:
        table.add_row(str(r["rank"]), r["controller"],
                      *(f"{r[k]:.4g}" if isinstance(r[k], float) else _fmt(r[k]) for k, _, _ in COLUMNS))
    console = _console()
    if not console.is_terminal:  # a pipe or a file: don't squeeze the table into 80 columns
        console.width = 200
    console.print(table)


@app.command()
@_handled
def compare(
    targets: Annotated[
        list[Path],
        typer.Argument(help="One YAML spec (run every controller on it), or finished run folders.", show_default=False),
    ],
    controllers: Annotated[
        str,
        typer.Option("--controllers", help="Comma-separated variants to run on the spec (default: the paper's C1-C4)."),
    ] = "c1,c2,c3,c4",
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Compare folder to create \\[default: runs/<UTC time>-<name>-compare]."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field of the spec: path.to.field=value; repeatable."),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Override the spec's seed.")] = None,
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace an existing --out; compare runs of different scenarios.")
    ] = False,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the figures (PNG).")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
) -> None:
    """Compare controllers on one scenario: ranked table (ISE eq. 28 and the rest) and figures.

    With a spec, runs each controller on the same scenario, plant and seed, and writes a compare
    folder: one run folder per controller, compare.mcap (each controller under its own topic
    prefix), comparison.csv/.json/.md and the paper's figures. With run folders, rebuilds the
    same table and figures from their MCAP logs alone.

    Example: trapctl compare configs/eight.yaml --controllers c1,c2,c3,c4,euler,tanh
    Example: trapctl compare runs/A runs/B
    """
    from trapctl.compare import compare_runs, run_comparison
    from trapctl.errors import SpecError

    specs = [t for t in targets if t.suffix in (".yaml", ".yml") or t.is_file() and t.suffix != ".mcap"]
    if specs and len(targets) > 1:
        raise SpecError("compare: give either one spec or run folders, not both")
    if specs:
        from trapctl.spec import load_spec

        experiment = load_spec(specs[0], _overrides(None, seed, set_))
        variants = [v.strip() for v in controllers.split(",") if v.strip()]
        known = set(_variants())
        unknown = [v for v in variants if v not in known]
        if unknown:
            raise SpecError(f"--controllers: unknown variant {unknown[0]!r}; expected some of {', '.join(sorted(known))}")
        errors = _console(stderr=True)
        if errors.is_terminal and not quiet:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                          console=errors, transient=True) as bar:
                tasks = {v: bar.add_task(f"{experiment.name} · {v}", total=experiment.n_samples + 1)
                         for v in variants}
                result = run_comparison(
                    experiment, variants, out=out, force=force, figures=plots,
                    progress=lambda v, d, t: bar.update(tasks[v], completed=d, total=t),
                )
        else:
            result = run_comparison(experiment, variants, out=out, force=force, figures=plots)
        title = f"{experiment.name}: {len(variants)} controllers, ranked by ISE"
    else:
        if set_ or seed is not None:
            raise SpecError("compare: --set and --seed apply to a spec, not to finished runs")
        result = compare_runs(targets, out=out, force=force, figures=plots)
        title = f"{len(targets)} runs (from their logs), ranked by ISE"
    if quiet:
        typer.echo(str(result.path))
        return
    _print_rows(result.rows, title)
    _console().print(f"compare folder: {result.path}", soft_wrap=True)


def _variants() -> list[str]:
    from trapctl.spec import union_tags

    return list(union_tags()["controller"][1])


@app.command()
@_handled
def plot(
    run_dir: Annotated[Path, typer.Argument(help="A finished run folder.", show_default=False)],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Folder for the PNGs [default: the run folder].")] = None,
) -> None:
    """Draw a run's figures (paths, errors, V and W, gains) from its log, as PNG files.

    Example: trapctl plot runs/20250101-120000-circle-r1.5-c1
    """
    from trapctl.compare import load_runs
    from trapctl.plots import plot_run

    trace = next(iter(load_runs([run_dir]).values()))
    for path in plot_run(trace, out or run_dir):
        typer.echo(str(path))


# --- sweep ------------------------------------------------------------------------------


@app.command()
@_handled
def sweep(
    sweep_file: Annotated[
        Path | None,
        typer.Argument(help="YAML sweep file (optional with --resume: the folder's own sweep.yaml).", show_default=False),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Sweep folder to create \\[default: sweeps/<UTC time>-<name>]."),
    ] = None,
    executor: Annotated[str, typer.Option("--executor", "-e", help="local (process pool) or ray.")] = "local",
    workers: Annotated[
        int | None, typer.Option("--workers", "-w", help="Worker processes \\[default: the usable cores].")
    ] = None,
    address: Annotated[
        str | None,
        typer.Option("--address", help="Ray cluster to join: auto, or ray://host:port \\[default: a local Ray].")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="Continue the sweep in this folder (done runs are skipped).")
    ] = None,
    log: Annotated[bool, typer.Option("--log", help="Also write each run's MCAP log (logs/<run id>.mcap).")] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the runs, a time estimate and the first points; write nothing.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the folder.")] = False,
) -> None:
    """Run a grid, random or Monte Carlo study: many runs from one sweep file, with statistics.

    Writes a sweep folder as it goes: sweep.yaml, one record per run (runs/), results.csv
    (one row per run, sorted by run id), timing.jsonl, and at the end stats.csv, figures and
    report.md. Exit code 1 if any run failed (its row has status error), 130 on Ctrl-C (every
    finished run is kept: continue with --resume).

    Example: trapctl sweep configs/sweeps/speed-limits.yaml
    Example: trapctl sweep configs/sweeps/noise.yaml --executor ray --address auto
    """
    from trapctl.errors import SpecError
    from trapctl.sweep.executors import EXECUTORS, usable_cores
    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.runner import calibrate, run_sweep
    from trapctl.sweep.store import SWEEP_FILE, SweepStore, default_folder

    if executor not in EXECUTORS:
        raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise SpecError("--workers: must be at least 1")
    if address is not None and executor != "ray":
        raise SpecError("--address: only with --executor ray")
    if resume is not None and out is not None:
        raise SpecError("--resume DIR continues in DIR; do not also give --out")
    if sweep_file is not None:
        sweep_def, base = load_sweep(sweep_file)
        expansion = expand(sweep_def, base, str(sweep_file))
    elif resume is not None:
        from pydantic import ValidationError

        from trapctl.spec import format_validation_error
        from trapctl.sweep.model import SweepFile

        stored = SweepStore.stored_document(resume)["sweep"]
        source = str(resume / SWEEP_FILE)
        try:
            sweep_def = SweepFile.model_validate(stored)
        except ValidationError as err:
            raise SpecError(format_validation_error(err, source)) from None
        expansion = expand(sweep_def, dict(sweep_def.base), source)  # type: ignore[arg-type]
    else:
        raise SpecError("give a sweep file (or --resume DIR)")
    n_workers = workers or usable_cores()
    name = expansion.sweep.name
    if dry_run:
        per_run = calibrate(expansion)
        slots = n_workers
        estimate = per_run * len(expansion.runs) / slots
        typer.echo(f"{name}: {len(expansion.runs)} runs = {len(expansion.points)} points × "
                   f"{len(expansion.controllers)} controllers ({', '.join(expansion.controllers)}) × "
                   f"{expansion.sweep.seeds} {'seed' if expansion.sweep.seeds == 1 else 'seeds'}")
        typer.echo(f"calibration: {per_run * 1e3:.1f} ms per run in a warm process; estimate "
                   f"{_duration(estimate)} on {slots} worker(s) (plus a few seconds of start-up)")
        for point in expansion.points[:5]:
            typer.echo(f"  point {point.index}: {point.label() or '(the base)'}")
        if len(expansion.points) > 5:
            typer.echo(f"  … {len(expansion.points) - 5} more points")
        return
    target = resume if resume is not None else (out or default_folder(name))
    total = len(expansion.runs)
    errors = _console(stderr=True)
    try:
        if errors.is_terminal and not quiet:
            result = _sweep_with_bar(run_sweep, expansion, target, errors, executor=executor,
                                     workers=n_workers, address=address, resume=resume is not None, log=log)
        else:
            result = run_sweep(expansion, target, executor=executor, workers=n_workers, address=address,
                               resume=resume is not None, log=log)
    except KeyboardInterrupt as exc:
        if not (target / SWEEP_FILE).is_file():
            raise
        terminated = isinstance(exc, _Terminated)
        _err(f"{'terminated' if terminated else 'interrupted'}: the finished runs are kept in {target}; "
             f"continue with `trapctl sweep --resume {target}`")
        raise typer.Exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED) from None
    if quiet:
        typer.echo(str(result.path))
    else:
        console = _console()
        skipped = f" ({result.skipped} already done)" if result.skipped else ""
        console.print(f"{name}: {result.total} runs{skipped}, {result.ran} run now in "
                      f"{_duration(result.wall_s)}; {result.failed} failed")
        for path in result.files:
            console.print(f"  {path}", soft_wrap=True)
        console.print(f"sweep folder: {result.path}", soft_wrap=True)
    if result.failed:
        _err(f"error: {result.failed} of {total} runs failed (status error in "
             f"{result.path / 'results.csv'})")
        raise typer.Exit(EXIT_FAILED)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _sweep_with_bar(run_sweep: Callable[..., Any], expansion: Any, target: Path, errors: Console,
                    **kwargs: Any) -> Any:
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    state = {"t0": time.perf_counter(), "first": None}

    with Progress(
        TextColumn(f"sweep {expansion.sweep.name}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed[/red]"), TextColumn("{task.fields[rate]}"),
        TextColumn("ETA"), TimeRemainingColumn(), console=errors, transient=True,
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


# --- reproduce ----------------------------------------------------------------------------


@app.command()
@_handled
def reproduce(
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Folder to create (refused if it exists) \\[default: reproduce/<UTC time>]."),
    ] = None,
    plant: Annotated[
        str, typer.Option("--plant", help="kinematic, pioneer3at or both.")
    ] = "both",
    format_: Annotated[
        str, typer.Option("--format", help="md (report.md) or html (report.md and a self-contained report.html).")
    ] = "md",
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field of every §V experiment (limits.v_max=0.6) or of one "
                     "controller (c1.fallback=k_max, c3.k_x=2); repeatable."),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
) -> None:
    """Rerun the paper's experiments and judge each of its claims: reproduced, partly or not.

    Runs §V.A (circles r = 1.5, 2, 2.5 m), §V.B (square) and §V.C (the eight, C1-C4 plus euler
    and tanh) with C1 and C2 on each plant, and the appendix's convergence check (kinematic,
    ZOH); writes the run folders, the figures named after the paper's (Figs. 2-11, 14-17),
    results.json and report.md (report.html with --format html).

    Example: trapctl reproduce --plant both --format html
    """
    from trapctl.errors import SpecError
    from trapctl.reproduce import PLANTS, reproduce as run_reproduce

    choice = plant.strip().lower()
    if choice not in (*PLANTS, "both"):
        raise SpecError(f"--plant {plant!r}: expected kinematic, pioneer3at or both")
    if format_ not in ("md", "html"):
        raise SpecError(f"--format {format_!r}: expected md or html")
    plants = PLANTS if choice == "both" else (choice,)
    kwargs: dict[str, Any] = {"out": out, "plants": plants, "fmt": format_, "overrides": list(set_ or [])}
    errors = _console(stderr=True)
    if errors.is_terminal and not quiet:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("reproduce"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TextColumn("{task.description}"), console=errors, transient=True) as bar:
            task = bar.add_task("", total=None)
            result = run_reproduce(
                **kwargs, progress=lambda what, d, t: bar.update(task, description=what, completed=d, total=t)
            )
    else:
        result = run_reproduce(**kwargs)
    if quiet:
        typer.echo(str(result.path))
        return
    from rich.table import Table

    res = result.results
    table = Table(title="The paper's claims in simulation", title_justify="left")
    table.add_column("claim")
    table.add_column("where")
    for p in res["plants"]:
        table.add_column(p)
    table.add_column("overall")
    for c in res["claims"]:
        table.add_row(f"{c['number']}. {c['id']}", c["where"],
                      *(c["results"][p]["verdict"] if p in c["results"] else "—" for p in res["plants"]),
                      c["verdict"])
    console = _console()
    if not console.is_terminal:
        console.width = 160
    console.print(table)
    console.print(f"report: {result.files[-1]}", soft_wrap=True)
    console.print(f"folder: {result.path}", soft_wrap=True)


def main() -> None:
    """Console-script entry point (``trapctl``)."""
    code: Any = 0
    try:
        app(prog_name="trapctl")
    except SystemExit as exc:
        code = exc.code
    except KeyboardInterrupt:  # outside a command (e.g. during start-up)
        _err("interrupted")
        code = EXIT_INTERRUPTED
    finally:
        # The command has its exit code: a Ctrl-C or SIGTERM during interpreter shutdown must
        # not turn it into death by signal (exit -2) after the run folder was written.
        import signal

        for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
            if sig is not None:
                try:
                    signal.signal(sig, signal.SIG_IGN)
                except (ValueError, OSError):
                    pass
        # CPython marks a KeyboardInterrupt "unhandled" when it escapes code run by exec() of a
        # string (dataclasses build their methods that way, so any lazy import can be the spot),
        # even if we catch it later, and then exits by SIGINT (-2) instead of our 130. Each
        # exec() of a string clears that mark first.
        exec("None")  # noqa: S102 - a constant, to reset the interpreter's flag
    raise SystemExit(code)
