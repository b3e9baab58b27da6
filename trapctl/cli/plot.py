"""``trapctl plot``: draw a run's, a comparison's or a sweep's figures from its folder, or its
interactive report.html (``--html``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trapctl.cli.app import completed
from trapctl.cli.options import DPI_OPTION, FORMAT_OPTION, figure_options

__all__ = ["plot"]


def plot(
    run_dir: Annotated[
        Path,
        typer.Argument(metavar="FOLDER", help="A finished run, compare or sweep folder.", show_default=False),
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", metavar="DIR", help="Folder for the figures [default: the folder itself]."),
    ] = None,
    fig_format: Annotated[str, FORMAT_OPTION] = "png",
    dpi: Annotated[float | None, DPI_OPTION] = None,
    html: Annotated[
        bool,
        typer.Option(
            "--html",
            help="Write the interactive, self-contained report.html of a compare or sweep folder "
            "instead of the static figures; needs trapctl[html].",
        ),
    ] = False,
) -> None:
    """Draw a run's figures (paths, errors, V and W, gains) from its log; of a compare folder,
    the comparison's figures (paths, errors, ISE, velocities of every controller); of a sweep
    folder, its statistics, figures and report.md from its run records. With --html, the
    compare or sweep folder's report.html instead.

    Example: trapctl plot runs/20250101-120000-circle-r1.5-c1 --format pdf
    Example: trapctl plot sweeps/20250101-120000-speed-limits --html
    """
    from trapctl.errors import SpecError

    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()
    fig_format, dpi = figure_options(fig_format, dpi)
    target = out or run_dir
    from trapctl.sweep.runner import is_sweep_folder

    if is_sweep_folder(run_dir):
        from trapctl.sweep.runner import folder_expansion, folder_rows

        expansion = folder_expansion(run_dir)
        rows = folder_rows(run_dir, expansion)
        _made(out)
        if html:
            from trapctl.sweep.html import write_html

            files = [write_html(target, expansion, rows)]
        else:
            from trapctl.sweep.stats import write_analysis

            files = write_analysis(target, expansion, rows, fmt=fig_format, dpi=dpi)
        _done(target, files)
        return
    from trapctl.compare import load_runs

    traces = load_runs([run_dir])
    compare_folder = run_dir.is_dir() and (run_dir / "comparison.json").is_file()
    if html:
        if not (compare_folder or len(traces) > 1):
            raise SpecError(f"--html: {run_dir} is a run folder; give a compare or sweep folder")
        from trapctl.compare import comparison_rows, write_report_html
        from trapctl.folders import json_object

        table = json_object(run_dir / "comparison.json") if compare_folder else None
        rows = table["rows"] if table is not None and isinstance(table.get("rows"), list) else comparison_rows(traces)
        name = next(iter(traces.values())).experiment.name
        _made(out)
        files = [write_report_html(target, rows, traces, f"Comparison: {name}")]
    elif len(traces) > 1 or compare_folder:  # a compare folder (or its compare.mcap): the comparison's figures
        from trapctl.plots import plot_comparison

        files = plot_comparison(traces, target, fmt=fig_format, dpi=dpi)
    else:
        from trapctl.plots import plot_run

        files = plot_run(next(iter(traces.values())), target, fmt=fig_format, dpi=dpi)
    _done(target, files)


def _made(out: Path | None) -> None:
    """--out DIR, made once the input has been read (a bad input leaves nothing behind)."""
    from trapctl.errors import OutputError

    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None


def _done(target: Path, files: list[Path]) -> None:
    completed(f"figures in {target}")
    for path in files:
        typer.echo(str(path))
