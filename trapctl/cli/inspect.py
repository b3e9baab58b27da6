"""``trapctl inspect``: a log's topics and its summary recomputed from the log alone, beside the
stored one (:func:`trapctl.verify.verify_run`); on a folder of runs, the finished ones."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from trapctl.cli.app import EXIT_MISMATCH
from trapctl.cli.render import make_console, print_table, stderr_line
from trapctl.units import format_value

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["inspect"]


def inspect(
    target: Annotated[
        Path,
        typer.Argument(
            metavar="TARGET", help="A run folder or an .mcap log (a folder of runs: list them).", show_default=False
        ),
    ],
    prefix: Annotated[
        str,
        typer.Option(
            "--prefix",
            metavar="PREFIX",
            help="Topic prefix of the trace to read, e.g. c1 or /c1 (default: every trace in the log).",
        ),
    ] = "",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")] = False,
) -> None:
    """Show a log's topics, counts, time range, and its summary recomputed from the log alone.

    The recomputed figures stand beside the stored summary.json (or the log's summary metadata).
    On a folder of runs (e.g. runs/), list its finished run folders; unfinished .partial-*
    folders are ignored.

    Exit code 1 if a recomputed metric differs from the stored one (relative 1e-12).

    Example: trapctl inspect runs/20250101-120000-circle-r1.5-c1
    """
    from trapctl.verify import locate, verify_run

    if locate(target) is None:  # a folder without a log: a folder of runs
        _list_runs(target, as_json)
        return
    report = verify_run(target, prefix)
    info, traces, mismatches = report["log"], report["traces"], report["mismatches"]
    if as_json:
        if len(traces) == 1:
            doc = {"log": info, **next(iter(traces.values()))}
        else:
            doc = {"log": info, "prefixes": traces, "mismatches": mismatches}
        typer.echo(json.dumps(doc, indent=2, sort_keys=True))
    else:
        console = make_console()
        _print_log(console, info)
        if len(traces) > 1:
            console.print(
                f"{len(traces)} traces, one per topic prefix: {', '.join(traces)} "
                f"(--prefix {next(iter(traces)).strip('/')} shows one)",
                soft_wrap=True,
            )
        for p, r in traces.items():
            if r.get("recording"):
                source = r["recording"]
                console.print(
                    f"imported from the recording {source.get('recording')} ({source.get('container')}, "
                    f"SHA-256 {str(source.get('sha256'))[:16]}…): the figures are recomputed from the recorded "
                    f"pose in the log",
                    soft_wrap=True,
                )
            _print_figures(console, p, r)
    if mismatches:
        sources = sorted({r["stored_source"] for r in traces.values() if r["mismatches"]})
        stderr_line(
            f"error: {len(mismatches)} metric(s) differ between the log and {', '.join(sources)}: "
            f"{', '.join(mismatches)}"
        )
        raise typer.Exit(EXIT_MISMATCH)


def _list_runs(folder: Path, as_json: bool) -> None:
    """``inspect`` on a folder of runs: list the finished ones; partial folders are ignored."""
    from trapctl.errors import LogError
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, list_runs

    found = list_runs(folder)
    partial = sum(1 for p in folder.iterdir() if p.name.startswith(PARTIAL_PREFIX) and p.is_dir())
    note = (
        (f"; {partial} unfinished .partial-* folder(s) ignored (`trapctl clean {folder}` removes them)")
        if partial
        else ""
    )
    if not found:
        raise LogError(f"{folder}: no {LOG_FILE} here and no finished run folders in it{note}")
    if as_json:
        typer.echo(json.dumps({"runs": [str(p) for p in found], "partial_ignored": partial}, indent=2))
    else:
        for path in found:
            typer.echo(str(path))
    if note:
        stderr_line(note[2:])


def _print_log(console: Console, info: dict[str, Any]) -> None:
    from rich.table import Table

    console.print(f"log: {info['path']}  (log format {info['log_format']}, {info['library']})", soft_wrap=True)
    console.print(
        f"time: {info['start_ns'] / 1e9:g} s … {info['end_ns'] / 1e9:g} s "
        f"({info['duration_s']:g} s), {info['messages']} messages"
    )
    topics = Table(title="topics", title_justify="left")
    topics.add_column("topic")
    topics.add_column("schema")
    topics.add_column("messages", justify="right", no_wrap=True)
    for topic, entry in info["topics"].items():
        topics.add_row(topic, entry["schema"], str(entry["messages"]))
    print_table(console, topics)


def _print_figures(console: Console, prefix: str, report: dict[str, Any]) -> None:
    from rich.table import Table

    from trapctl.verify import NOT_COMPARED

    recomputed, stored = report["recomputed"], report["stored"]
    keys = list(recomputed) + [k for k in (stored or {}) if k not in recomputed]
    head = f"{prefix}: summary" if prefix else "summary"
    figures = Table(title=f"{head}: recomputed from the log vs {report['stored_source']}", title_justify="left")
    figures.add_column("metric")
    figures.add_column("from log", justify="right", no_wrap=True)
    figures.add_column("stored", justify="right", no_wrap=True)
    figures.add_column("", no_wrap=True)
    for key in keys:
        mark = "—" if stored is None or key in NOT_COMPARED else ("DIFFERS" if key in report["mismatches"] else "ok")
        figures.add_row(
            key, format_value(recomputed.get(key), digits=6), format_value((stored or {}).get(key), digits=6), mark
        )
    print_table(console, figures)
