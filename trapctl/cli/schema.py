"""``trapctl schema``: the JSON Schema of the experiment spec (or of the sweep file)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

__all__ = ["schema"]


def schema(
    sweep: Annotated[
        bool, typer.Option("--sweep", help="Print the sweep file's schema instead (trapctl sweep).")
    ] = False,
) -> None:
    """Print the JSON Schema of the experiment spec (for editors' YAML language servers).

    Example: trapctl schema > trapctl.schema.json
    Example: trapctl schema --sweep > trapctl-sweep.schema.json
    """
    if sweep:
        from trapctl.sweep.model import SweepFile as Model
    else:
        from trapctl.spec import Experiment as Model  # type: ignore[assignment]

    doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", **Model.model_json_schema()}
    typer.echo(json.dumps(doc, indent=2))
