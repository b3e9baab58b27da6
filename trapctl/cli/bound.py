"""``trapctl bound``: a scenario's best known whole-run optimum and a certified lower bound."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from trapctl.cli.options import AllowLarge, as_overrides, known_variants, variant_list
from trapctl.cli.render import make_console, progress_bar
from trapctl.units import format_value, unit

if TYPE_CHECKING:
    from trapctl.optimum import ModelChoice

__all__ = ["bound"]


def bound(
    spec: Annotated[Path, typer.Argument(help="YAML experiment spec (its controller is ignored).", show_default=False)],
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field: path.to.field=value (value in YAML); repeatable."),
    ] = None,
    kinematic: Annotated[
        bool,
        typer.Option(
            "--kinematic",
            help="pioneer3at specs: the kinematic ZOH optimum (a reference metric, not of this plant) instead of the optimum through the velocity loop.",
        ),
    ] = False,
    warm: Annotated[
        str | None,
        typer.Option(
            "--warm",
            metavar="V,V,…",
            show_default=False,
            help="Controllers whose runs start IPOPT, besides the cold start [default: c2,c1,preview-gn].",
        ),
    ] = None,
    time_limit: Annotated[
        float | None,
        typer.Option(
            "--time-limit",
            min=0.1,
            show_default=False,
            help="Wall seconds for one IPOPT start; when it acts, the start's status is Maximum_WallTime_Exceeded [default: 60].",
        ),
    ] = None,
    allow_large: AllowLarge = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """The best known whole-run optimum, and a certified lower bound on the true one.

    One NLP over the whole run (CasADi + IPOPT, multiple shooting, the plant's exact discrete
    model), solved from several starts: a cold start and the simulated runs of --warm. The NLP
    is not convex, so IPOPT's answer is a local optimum: the least ISE found is an upper bound
    on the true optimum. The lower bound is a relaxation (only the speed limit kept) solved
    through its dual: the true optimum lies between the two. Needs pip install 'trapctl[mpc]'.

    Example: trapctl bound configs/square.yaml --set robot.model=kinematic
    """
    from trapctl.errors import SpecError
    from trapctl.optimum import (
        DEFAULT_TIME_LIMIT,
        DEFAULT_WARM,
        check_optimum_cost,
        require_casadi,
        whole_run_optimum,
    )
    from trapctl.spec import load_spec

    experiment = load_spec(spec, as_overrides(None, None, set_), allow_large=allow_large)
    starts = list(DEFAULT_WARM) if warm is None else variant_list(warm)
    unknown = [v for v in starts if v not in set(known_variants())]
    if unknown:
        raise SpecError(
            f"--warm: unknown variant {unknown[0]!r}; expected some of {', '.join(sorted(known_variants()))}"
        )
    model: ModelChoice = "kinematic" if kinematic else "auto"
    if not allow_large:
        check_optimum_cost(experiment, str(spec), model)
    require_casadi()
    errors = make_console(stderr=True)
    kwargs: dict[str, Any] = {
        "model": model,
        "warm_controllers": starts,
        "time_limit": DEFAULT_TIME_LIMIT if time_limit is None else time_limit,
    }
    if errors.is_terminal:
        with progress_bar(f"optimum of {experiment.name} ({experiment.n_samples} samples)", errors) as bar:
            task = bar.add_task("", total=None)
            opt = whole_run_optimum(
                experiment,
                **kwargs,
                progress=lambda what, d, t: bar.update(task, description=what, completed=d, total=t),
            )
    else:
        opt = whole_run_optimum(experiment, **kwargs)
    data = {"scenario": experiment.name, **opt.summary(), "label": opt.label, "solve_time_s": opt.solve_time}
    if as_json:
        typer.echo(json.dumps(data, indent=2, sort_keys=True, allow_nan=False))
        return
    from rich.table import Table

    table = Table(title=f"{experiment.name} · {opt.label}", title_justify="left")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    names = {"ise": "best known optimum (ISE)", "ise_nlp": "its NLP objective", "lower_bound": "certified lower bound"}
    for key, value in data.items():
        if key not in ("scenario", "label", "starts"):
            table.add_row(names.get(key, key), format_value(value, digits=6), unit(key))
    console = make_console()
    console.print(table)
    starts_table = Table(title="starts (each start's own ISE, and IPOPT's from it)", title_justify="left")
    for head in ("start", "start ISE", "solved ISE", "IPOPT status", "iterations"):
        starts_table.add_column(head, justify="left" if head in ("start", "IPOPT status") else "right")
    for st in opt.starts:
        starts_table.add_row(
            st.label,
            format_value(st.start_ise, digits=6),
            format_value(st.ise, digits=6),
            st.status,
            str(st.iterations),
        )
    console.print(starts_table)
