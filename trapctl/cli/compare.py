"""``trapctl compare``: controllers ranked on one scenario (a spec run with each, or finished
runs read from their logs), the table and the compare folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from trapctl.cli.app import completed
from trapctl.cli.options import (
    DPI_OPTION,
    FORMAT_OPTION,
    AllowLarge,
    as_overrides,
    figure_options,
    known_variants,
    variant_list,
)
from trapctl.cli.render import make_console, needed_width, print_table, whole_width
from trapctl.units import format_value, unit

__all__ = ["compare"]


def compare(
    targets: Annotated[
        list[Path],
        typer.Argument(
            metavar="SPEC | RUN_DIR",
            help="One YAML spec (run every controller on it), or finished run folders.",
            show_default=False,
        ),
    ],
    controllers: Annotated[
        str,
        typer.Option(
            "--controllers",
            metavar="V,V,…",
            help="Comma-separated variants to run on the spec (default: the paper's C1-C4).",
        ),
    ] = "c1,c2,c3,c4",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", metavar="DIR", help="Compare folder to create [default: runs/<UTC time>-<name>-compare]."
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", "-s", metavar="FIELD=VALUE", help="Override a field of the spec: path.to.field=value; repeatable."
        ),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", metavar="N", help="Override the spec's seed.")] = None,
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace an existing --out, if it is a compare folder trapctl wrote.")
    ] = False,
    mixed: Annotated[
        bool, typer.Option("--mixed", help="Compare finished runs even if their scenarios differ.")
    ] = False,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the figures.")] = True,
    html: Annotated[
        bool,
        typer.Option(
            "--html",
            help="Also write report.html: the table (sortable), the paths, V, W and gains over time, "
            "interactive and self-contained; needs trapctl[html].",
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
    allow_large: AllowLarge = False,
    fig_format: Annotated[str, FORMAT_OPTION] = "png",
    dpi: Annotated[float | None, DPI_OPTION] = None,
    bound: Annotated[
        bool,
        typer.Option(
            "--bound",
            help="Add the gap to the best known whole-run optimum (every run is one more start of it) and the largest gap its certified lower bound allows; needs trapctl[mpc].",
        ),
    ] = False,
    tuned: Annotated[
        list[Path] | None,
        typer.Option(
            "--tuned",
            metavar="DIR",
            help="A tune folder: also run its tuned controller, labelled by its variant and * (c2*); repeatable.",
        ),
    ] = None,
    wide: Annotated[bool, typer.Option("--wide", help="Show every column of the table, however wide.")] = False,
    columns: Annotated[
        str | None,
        typer.Option(
            "--columns",
            metavar="A,B,…",
            help="Columns to show after rank and controller, e.g. ise,iae,rmse,max_v "
            "(any metric of summary.json) [default: ise,iae,settle,steady,clipped,infeasible].",
        ),
    ] = None,
) -> None:
    """Compare controllers on one scenario: ranked table (ISE eq. 28 and the rest) and figures.

    With a spec, runs each controller on the same scenario, plant and seed, and writes a compare
    folder: one run folder per controller, compare.mcap (each controller under its own topic
    prefix), comparison.csv/.json/.md and the paper's figures. With run folders, rebuilds the
    same table and figures from their MCAP logs alone.

    \b
    Example: trapctl compare configs/eight.yaml --controllers c1,c2,c3,c4,euler,tanh
    Example: trapctl compare configs/eight.yaml --controllers c1,c2 --tuned tunes/c2
    Example: trapctl compare runs/A runs/B
    """
    from trapctl.compare import (
        compare_runs,
        figure_names,
        run_comparison,
        select_columns,
    )
    from trapctl.errors import SpecError

    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()
    fig_format, dpi = figure_options(fig_format, dpi)
    if columns is not None:  # a bad --columns must fail before anything runs or is written
        from trapctl.compare import BOUND_COLUMNS

        extra = [k for k, _, _ in BOUND_COLUMNS] if bound else []
        select_columns([dict.fromkeys(figure_names() + extra)], columns, wide)

    specs = [t for t in targets if t.suffix in (".yaml", ".yml") or t.is_file() and t.suffix != ".mcap"]
    if specs and len(targets) > 1:
        raise SpecError("compare: give either one spec or run folders, not both")
    if specs:
        if mixed:
            raise SpecError("compare: --mixed applies to finished runs; a spec gives one scenario")
        from trapctl.runs import override_tag
        from trapctl.spec import load_spec

        # `--set c2.k_v=0.97` sets a field of one controller's block, as reproduce takes it
        known_names = set(known_variants())
        general: list[str] = []
        per: dict[str, list[tuple[str, str]]] = {}
        for item in set_ or []:
            path, eq, value = item.partition("=")
            head, dot, rest = path.strip().partition(".")
            if eq and dot and rest and head in known_names:
                per.setdefault(head, []).append((f"--set {item}", f"controller.{rest}={value}"))
            else:
                general.append(item)
        overrides = as_overrides(None, seed, general)
        experiment = load_spec(specs[0], overrides, allow_large=allow_large)
        tag = override_tag(overrides)
        variants = variant_list(controllers)
        tuned_blocks = _tuned_blocks(tuned or [])
        known = set(known_variants())
        unknown = [v for v in variants if v not in known]
        if unknown:
            raise SpecError(
                f"--controllers: unknown variant {unknown[0]!r}; expected some of {', '.join(sorted(known))}"
            )
        common: dict[str, Any] = dict(
            variant_overrides=per,
            out=out,
            force=force,
            figures=plots,
            fig_format=fig_format,
            dpi=dpi,
            tag=tag,
            bound=bound,
            tuned=tuned_blocks,
            html=html,
        )
        errors = make_console(stderr=True)
        if errors.is_terminal and not quiet:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
            )

            with Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), console=errors, transient=True
            ) as bar:
                tasks = {
                    v: bar.add_task(f"{experiment.name} · {v}", total=experiment.n_samples + 1)
                    for v in [*variants, *tuned_blocks]
                }
                result = run_comparison(
                    experiment,
                    variants,
                    **common,
                    progress=lambda v, d, t: bar.update(
                        tasks[v]
                        if v in tasks
                        else tasks.setdefault(v, bar.add_task(f"{experiment.name} · {v}", total=t)),
                        completed=d,
                        total=t,
                    ),
                )
        else:
            result = run_comparison(experiment, variants, **common)
        title = f"{experiment.name}: {len(variants) + len(tuned_blocks)} controllers, ranked by ISE"
    else:
        if set_ or seed is not None or tuned:
            raise SpecError("compare: --set, --seed and --tuned apply to a spec, not to finished runs")
        result = compare_runs(
            targets,
            out=out,
            force=force,
            mixed=mixed,
            figures=plots,
            fig_format=fig_format,
            dpi=dpi,
            bound=bound,
            html=html,
        )
        title = f"{len(result.rows)} runs (from their logs), ranked by ISE"
    completed(f"compare folder {result.path}")
    if quiet:
        typer.echo(str(result.path))
        return
    _print_rows(result.rows, title, columns, wide)
    make_console().print(f"compare folder: {result.path}", soft_wrap=True)


def _tuned_blocks(folders: list[Path]) -> dict[str, dict[str, Any]]:
    """label → controller block of each tune folder; a second tuning of one variant is ``c2*-2``."""
    from trapctl.tune.store import load_tuned

    out: dict[str, dict[str, Any]] = {}
    for folder in folders:
        label, block = load_tuned(folder)
        base, k = label, 2
        while label in out:
            label, k = f"{base}-{k}", k + 1
        out[label] = block
    return out


def _two_line_header(head: str, shown: str) -> str:
    # "steady max ‖e‖" over "m" is 14 columns wide; "steady" / "max ‖e‖" / "m" is 7.
    words = head.split()
    if len(words) > 1:
        cut = min(range(1, len(words)), key=lambda i: max(len(" ".join(words[:i])), len(" ".join(words[i:]))))
        head = " ".join(words[:cut]) + "\n" + " ".join(words[cut:])
    return f"{head}\n{shown}" if shown else head


def _rows_table(rows: list[dict[str, Any]], title: str, columns: list[tuple[str, str, str]]) -> Any:
    from rich import box
    from rich.table import Table

    # No vertical rules: three spaces between columns leave room for every number at 80.
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    table.add_column("rank", justify="right", no_wrap=True)
    table.add_column("controller", no_wrap=True)
    for key, head, shown in columns:
        table.add_column(_two_line_header(head, shown or unit(key)), justify="right", no_wrap=True)
    for r in rows:
        table.add_row(str(r["rank"]), str(r["controller"]), *(format_value(r.get(k), key=k) for k, _, _ in columns))
    return table


def _print_rows(rows: list[dict[str, Any]], title: str, columns: str | None = None, wide: bool = False) -> None:
    """The ranked comparison table. By default the columns of DEFAULT_COLUMNS, dropping the
    last ones (and saying so) where the terminal is too narrow for them whole; ``--wide`` and
    ``--columns`` show what was asked, at the width it needs."""
    from trapctl.compare import select_columns

    chosen = select_columns(rows, columns, wide)
    console = make_console()
    table = _rows_table(rows, title, chosen)
    hidden: list[str] = []
    if columns is None and not wide:
        whole_width(table)
        while len(chosen) > 1 and needed_width(table, console) > console.width:
            hidden.insert(0, chosen.pop()[1])
            table = _rows_table(rows, title, chosen)
            whole_width(table)
    print_table(console, table)
    if hidden:
        console.print(
            f"not shown at {console.width} columns: {', '.join(hidden)} "
            f"(--wide or --columns shows them; comparison.md has every column)"
        )
