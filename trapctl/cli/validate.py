"""``trapctl validate``: check specs and print each one resolved, or its errors."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trapctl.cli.options import AllowLarge
from trapctl.cli.render import stderr_line

__all__ = ["validate"]


def validate(
    specs: Annotated[list[Path], typer.Argument(metavar="SPEC", help="YAML experiment specs.", show_default=False)],
    allow_large: AllowLarge = False,
) -> None:
    """Check specs; print each resolved spec (every default filled in) or its errors.

    Exit code 0 when every spec is valid, 2 otherwise.

    Example: trapctl validate configs/*.yaml
    """
    from trapctl.errors import SpecError
    from trapctl.spec import load_spec, spec_yaml

    failed = 0
    for path in specs:
        try:
            experiment = load_spec(path, allow_large=allow_large)
        except SpecError as exc:
            stderr_line(f"error: {exc}")
            failed += 1
            continue
        typer.echo(f"# {path}: valid")
        typer.echo(spec_yaml(experiment), nl=False)
    if failed:
        raise typer.Exit(2)
