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
    """Print the JSON Schema of the experiment spec (for editors' YAML language servers),
    installed controller plugins included.

    Example: trapctl schema > trapctl.schema.json
    Example: trapctl schema --sweep > trapctl-sweep.schema.json
    """
    if sweep:
        from trapctl.sweep.model import SweepFile

        body = SweepFile.model_json_schema()
    else:
        from trapctl.spec import json_schema

        body = json_schema()  # with the installed controller plugins
    doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", **body}
    typer.echo(json.dumps(doc, indent=2))
