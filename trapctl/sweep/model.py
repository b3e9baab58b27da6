"""The sweep file: a pydantic model of its own.

A sweep file is a different document from an experiment spec, so its model lives here and
not in :mod:`trapctl.spec` (which keeps every model *of the spec*). The spec itself is still
validated only by :func:`trapctl.spec.parse_spec`, and every axis value is applied with the
spec's own override machinery (:func:`trapctl.spec.set_fields`, the ``--set`` of
``trapctl run``).

.. code-block:: yaml

    name: speed-limits
    base: ../circle.yaml            # a spec file (relative to this file) or an inline spec
    controllers: [c1, c2]           # run at every point; default: the base's controller
    grid:                           # Cartesian product, first axis slowest
      limits.v_max: [0.3, 0.4, 0.55]
      trajectory: [{type: circle}, {type: eight}]   # whole blocks, as with --set
    random:                         # drawn from `seed`, crossed with the grid points
      samples: 20
      latin_hypercube: true
      axes:
        limits.w_max: {uniform: [0.3, 0.8]}
        sample_time: {loguniform: [0.02, 0.3]}
        robot.delay_samples: {choice: [0, 1, 2]}
    seeds: 30                       # Monte Carlo replicas per point
    seed: 0                         # the sweep seed: random axes and replica seeds
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

from trapctl.spec import NAME_PATTERN, NotBool

__all__ = ["Uniform", "LogUniform", "Choice", "Distribution", "RandomAxes", "SweepFile", "MAX_RUNS", "MAX_SPECS"]

MAX_RUNS = 1_000_000  # a sweep larger than this is a typo, not a study
# Specs validated before anything runs (points × controllers; the seeds of one spec cost
# little): ~80 µs each, so about 8 s at the limit on the reference machine.
MAX_SPECS = 100_000

_Num = Annotated[float, Field(allow_inf_nan=False), NotBool]
_AXIS_PATH = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
AxisPath = Annotated[str, Field(pattern=_AXIS_PATH)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Uniform(_Model):
    """Uniform on [lo, hi]."""

    uniform: tuple[_Num, _Num] = Field(..., description="[lo, hi], lo < hi")

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if not self.uniform[0] < self.uniform[1]:
            raise ValueError(f"[{self.uniform[0]:g}, {self.uniform[1]:g}] needs lo < hi")
        return self

    def ppf(self, u: float) -> float:
        lo, hi = self.uniform
        return lo + u * (hi - lo)


class LogUniform(_Model):
    """Log-uniform on [lo, hi], 0 < lo < hi: uniform in log(value)."""

    loguniform: tuple[_Num, _Num] = Field(..., description="[lo, hi], 0 < lo < hi")

    @model_validator(mode="after")
    def _ordered(self) -> LogUniform:
        lo, hi = self.loguniform
        if not 0 < lo < hi:
            raise ValueError(f"[{lo:g}, {hi:g}] needs 0 < lo < hi (log-uniform: both bounds positive)")
        return self

    def ppf(self, u: float) -> float:
        lo, hi = self.loguniform
        return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))


class Choice(_Model):
    """One of the listed values (any YAML values, whole blocks included), equally likely."""

    choice: list[Any] = Field(..., min_length=1, description="the values to choose from")

    def ppf(self, u: float) -> Any:
        return self.choice[min(int(u * len(self.choice)), len(self.choice) - 1)]


_KINDS = ("uniform", "loguniform", "choice")


def _kind(value: Any) -> str | None:
    """Which distribution a mapping is, by its one key (so that an error speaks of that one
    alone, not of every member of the union)."""
    if isinstance(value, dict):
        keys = [k for k in _KINDS if k in value]
        return keys[0] if len(keys) == 1 else None
    return next((k for k, m in zip(_KINDS, (Uniform, LogUniform, Choice)) if isinstance(value, m)), None)


Distribution = Annotated[
    Annotated[Uniform, Tag("uniform")] | Annotated[LogUniform, Tag("loguniform")] | Annotated[Choice, Tag("choice")],
    Discriminator(
        _kind,
        custom_error_type="distribution",
        custom_error_message="expected one of {uniform: [lo, hi]}, {loguniform: [lo, hi]} or {choice: [...]}",
    ),
]


class RandomAxes(_Model):
    """Random axes: ``samples`` draws of every axis from the sweep seed."""

    samples: Annotated[int, Field(ge=1, le=MAX_RUNS), NotBool] = Field(
        ..., description="number of random points (each crossed with every grid point)"
    )
    latin_hypercube: bool = Field(
        False,
        description="stratify: each axis's [0, 1) quantile range cut in `samples` equal strata, one draw per stratum",
    )
    axes: dict[AxisPath, Distribution] = Field(
        ...,
        min_length=1,
        description="dotted spec path → {uniform: [lo, hi]} | {loguniform: [lo, hi]} | {choice: [...]}",
    )


class SweepFile(_Model):
    """A sweep: a base spec, axes to vary, controllers and seeds."""

    name: Annotated[str, Field(pattern=NAME_PATTERN)] = Field(
        ..., description="sweep name: letters, digits, '.', '_', '-' (names the output folder)"
    )
    base: str | dict[str, Any] = Field(
        ..., description="a spec file (path relative to the sweep file) or an inline spec mapping"
    )
    controllers: list[str | dict[str, Any]] | None = Field(
        None,
        min_length=1,
        description="controllers to run at every point: a variant name (the base's own block "
        "if it has that variant, else the variant's defaults) or a whole controller block, with an "
        "optional `label` naming it in the tables (default: the variant, then variant-2, …); "
        "default: the base's controller",
    )
    grid: dict[AxisPath, Annotated[list[Any], Field(min_length=1)]] = Field(
        default_factory=dict,
        description="dotted spec path (as in --set) → list of values; the Cartesian product, first axis slowest",
    )
    random: RandomAxes | None = Field(None, description="random axes drawn from `seed`")
    seeds: Annotated[int, Field(ge=1, le=MAX_RUNS), NotBool] = Field(
        1, description="Monte Carlo replicas per point, each with its own derived spec seed"
    )
    seed: Annotated[int, Field(ge=0, le=2**63 - 1), NotBool] = Field(
        0, description="the sweep seed: random axes and every replica's spec seed derive from it"
    )

    @model_validator(mode="after")
    def _axes(self) -> SweepFile:
        paths = list(self.grid) + (list(self.random.axes) if self.random else [])
        seen: set[str] = set()
        for p in paths:
            if p in seen:
                raise ValueError(f"axis {p!r} is both a grid and a random axis; keep one")
            seen.add(p)
            if p == "seed":
                raise ValueError("'seed' cannot be an axis: use `seeds` (replicas) and the sweep `seed`")
            if p == "controller" or p == "controller.variant":
                # The run's controller column is the `controllers` entry: an axis that changed
                # the variant would run c2 in rows labelled c1.
                raise ValueError(
                    f"{p!r} cannot be an axis: list the variants under `controllers` (each is run at every point)"
                )
        for p, values in self.grid.items():
            keys = [repr(v) for v in values]
            if len(set(keys)) != len(keys):
                raise ValueError(f"grid axis {p!r} lists a value twice (the runs would be identical)")
        n_controllers = len(self.controllers) if self.controllers else 1
        n_specs = self.n_points * n_controllers
        if n_specs > MAX_SPECS:
            raise ValueError(
                f"{self.n_points} points × {n_controllers} controllers = {n_specs} specs "
                f"to validate is more than {MAX_SPECS}; shrink the grid or the random samples "
                f"(replicas are cheap: `seeds` may take the sweep to {MAX_RUNS} runs)"
            )
        n_runs = n_specs * self.seeds
        if n_runs > MAX_RUNS:
            raise ValueError(f"{n_runs} runs is more than {MAX_RUNS}; shrink the grid, samples or seeds")
        return self

    @property
    def n_points(self) -> int:
        """Grid points × random samples (1 for an empty grid and no random axes)."""
        n = 1
        for values in self.grid.values():
            n *= len(values)
        return n * (self.random.samples if self.random else 1)

    @property
    def axes(self) -> list[str]:
        """Every axis path, grid axes first, in file order."""
        return list(self.grid) + (list(self.random.axes) if self.random else [])
