"""``trapctl reproduce``: rerun the paper's experiments and judge each of its claims."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from trapctl.cli.render import make_console, progress_bar

__all__ = ["reproduce"]


def reproduce(
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Folder to create (refused if it exists) [default: reproduce/<UTC time>]."),
    ] = None,
    plant: Annotated[
        str, typer.Option("--plant", help="kinematic, pioneer3at or both; or skid-steer or mujoco alone.")
    ] = "both",
    format_: Annotated[
        str, typer.Option("--format", help="md (report.md) or html (report.md and a self-contained report.html).")
    ] = "md",
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            "-s",
            help="Override a field of every §V experiment (limits.v_max=0.6) or of one "
            "controller (c1.fallback=k_max, c3.k_x=2); repeatable.",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
    bound: Annotated[
        bool,
        typer.Option(
            "--bound",
            help="Add gap_to_optimum (ISE / whole-run optimum − 1) to every §V run and "
            "the optimum's path to Figs. 2, 7, 14; needs trapctl[mpc].",
        ),
    ] = False,
    tuned: Annotated[
        list[Path] | None,
        typer.Option(
            "--tuned",
            metavar="DIR",
            help="A tune folder (trapctl tune) of c1, c2, c3, c4, euler or tanh: also run its tuned "
            "controller on the eight, labelled c2*, and judge claim 5 both ways, at the paper's "
            "defaults and with the tuned controllers; repeatable, one folder per controller.",
        ),
    ] = None,
) -> None:
    """Rerun the paper's experiments and judge each of its claims: reproduced, partly or not.

    Runs §V.A (circles r = 1.5, 2, 2.5 m), §V.B (square) and §V.C (the eight, C1-C4 plus euler
    and tanh) with C1 and C2 on each plant, and the appendix's convergence check (kinematic,
    ZOH); writes the run folders, the figures named after the paper's (Figs. 2-11, 14-17),
    results.json and report.md (report.html with --format html).

    With --tuned DIR… (tune folders, e.g. one per controller of C1-C4 tuned with the same
    budget), claim 5 (C1 has the lowest ISE of C1-C4 on the eight) is judged twice: with the
    paper's defaults and with each tuned controller in place of its variant.

    \b
    Example: trapctl reproduce --plant both --format html
    Example: trapctl reproduce --tuned tunes/c1 --tuned tunes/c2 --tuned tunes/c3 --tuned tunes/c4
    """
    from trapctl.errors import SpecError
    from trapctl.reproduce import PLANT_CHOICES, PLANTS
    from trapctl.reproduce import reproduce as run_reproduce

    choice = plant.strip().lower()
    if choice not in (*PLANT_CHOICES, "both"):
        raise SpecError(f"--plant {plant!r}: expected kinematic, pioneer3at, both, skid-steer or mujoco")
    if format_ not in ("md", "html"):
        raise SpecError(f"--format {format_!r}: expected md or html")
    plants = PLANTS if choice == "both" else (choice,)
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    from trapctl.reproduce import Tuned, check_tuned
    from trapctl.tune.store import load_tuned, tuned_budget

    tuned_controllers = [Tuned(load_tuned(folder)[1], str(folder), tuned_budget(folder)) for folder in tuned or []]
    check_tuned(tuned_controllers)
    kwargs: dict[str, Any] = {
        "out": out,
        "plants": plants,
        "fmt": format_,
        "overrides": list(set_ or []),
        "bound": bound,
        "tuned": tuned_controllers,
    }
    errors = make_console(stderr=True)
    if errors.is_terminal and not quiet:
        with progress_bar("reproduce", errors) as bar:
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
        table.add_row(
            f"{c['number']}. {c['id']}",
            c["where"],
            *(c["results"][p]["verdict"] if p in c["results"] else "—" for p in res["plants"]),
            c["verdict"],
        )
        t = c.get("tuned")
        if t:
            table.add_row(
                f"{c['number']}. {c['id']}, tuned ({', '.join(x['label'] for x in t['controllers'])})",
                c["where"],
                *(t["results"][p]["verdict"] if p in t["results"] else "—" for p in res["plants"]),
                t["verdict"],
            )
    console = make_console()
    if not console.is_terminal:
        console.width = 160
    console.print(table)
    console.print(f"report: {result.files[-1]}", soft_wrap=True)
    console.print(f"folder: {result.path}", soft_wrap=True)
