"""``trapctl layout``: the Foxglove layout for trapctl's logs, printed or written to a file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

__all__ = ["layout"]


def layout(
    prefixes: Annotated[
        str | None,
        typer.Option(
            "--prefixes", "-p", help="Controller prefixes of a comparison log, e.g. c1,c2 (default: a run log)."
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="File to write [default: print to stdout].")] = None,
    from_log: Annotated[
        Path | None,
        typer.Option("--from", help="Take prefixes and limits from this run folder, compare folder or .mcap log."),
    ] = None,
    v_max: Annotated[
        float | None, typer.Option("--v-max", help="V limit drawn at ±v_max, m/s [default: 0.55].")
    ] = None,
    w_max: Annotated[
        float | None, typer.Option("--w-max", help="W limit drawn at ±w_max, rad/s [default: 0.5].")
    ] = None,
) -> None:
    """Write the Foxglove layout for trapctl logs (Foxglove: Layouts → Import from file…).

    A 3D panel in frame world, plots of V and W with the limits, the gains, the errors, and
    the log. Without options it is the layout shipped with the package.

    Example: trapctl layout --from runs/20250101-120000-circle-c1 --out circle.layout.json
    """
    from trapctl.errors import OutputError, SpecError
    from trapctl.folders import atomic_write
    from trapctl.viewers.layout import (
        DEFAULT_V_MAX,
        DEFAULT_W_MAX,
        build_layout,
        layout_text,
        log_layout_inputs,
        parse_prefixes,
    )

    for name, value in (("--v-max", v_max), ("--w-max", w_max)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SpecError(f"{name} {value!r}: expected a limit > 0")
    names = parse_prefixes(prefixes)
    v_limits: list[float] = [DEFAULT_V_MAX]
    w_limits: list[float] = [DEFAULT_W_MAX]
    if from_log is not None:
        log_path = from_log
        if from_log.is_dir():
            log_path = next(
                (from_log / n for n in ("run.mcap", "compare.mcap") if (from_log / n).is_file()), from_log / "run.mcap"
            )
        found, v_limits, w_limits = log_layout_inputs(log_path)
        if prefixes is None:
            names = found
    layout_doc = build_layout(names, v_max=[v_max] if v_max else v_limits, w_max=[w_max] if w_max else w_limits)
    text = layout_text(layout_doc)
    if out is None:
        typer.echo(text, nl=False)
        return
    if out.is_dir():
        raise OutputError(f"{out}: is a directory; give a file name such as trapctl.layout.json")
    atomic_write(out, text.encode("utf-8"))  # never a half-written file
    typer.echo(str(out))
