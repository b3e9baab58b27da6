"""The search space of a study: which fields of the controller block are tuned, and over what.

A space is a tuple of :class:`Dim`, one per field, in the order of the study's parameters.
Each built-in controller has a default (:data:`trapctl.controllers.tunable.TUNABLE`), a
plugin may declare one (its class's ``TUNABLE``, :func:`declared_space`); a
``--space`` file replaces it whole. The file is a YAML mapping from a field path inside the
controller block (``k_v``, ``k_bounds.0``; ``controller.k_v`` is read the same) to a range,
in the syntax of a sweep's random axes plus integers:

.. code-block:: yaml

    k_v: {uniform: [0.5, 0.999]}
    r_v: {loguniform: [1.0e-7, 0.1]}
    horizon: {int: [5, 60]}
    solver: {choice: [exact, slsqp]}

:func:`check_space` refuses, before anything runs, a field the block does not have, a range of
the wrong kind for the field (a float range on an integer field), and a range whose ends are
not valid values of the field (each end is validated as the spec validates it). A rule between
fields (C1's k_min <= k_max) is not a range's: a draw that breaks it is a failed trial.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, TypeAdapter, ValidationError, model_validator

from trapctl import plugins
from trapctl.controllers.tunable import FLOAT, INT, LOG, TUNABLE
from trapctl.errors import SpecError
from trapctl.spec import NotBool, format_validation_error, read_yaml
from trapctl.sweep.model import Choice, LogUniform, Uniform

__all__ = [
    "CHOICE",
    "Dim",
    "Space",
    "IntRange",
    "PLUGIN_SPACE",
    "default_space",
    "declared_space",
    "read_space",
    "space_from_document",
    "space_document",
    "check_space",
    "field_value",
    "with_params",
    "distributions",
    "continuous",
]

CHOICE = "choice"
#: The attribute of a plugin's controller class that declares its search space.
PLUGIN_SPACE = "TUNABLE"
#: Fields of a block that name the controller rather than parametrise it.
_IDENTITY = ("variant", "target", "sha256")
_PREFIX = "controller."
#: A field path in the block: names, and list indices as digits (``k_bounds.0``).
FieldPath = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\.([A-Za-z_][A-Za-z0-9_]*|[0-9]+))*$")]


@dataclass(frozen=True)
class Dim:
    """One tuned field: ``path`` inside the controller block and its range.

    ``scale`` is ``float`` (uniform on [low, high]), ``log`` (uniform in the logarithm),
    ``int`` (the integers of [low, high]) or ``choice`` (one of ``choices``).
    """

    path: str
    scale: str
    low: float | None = None
    high: float | None = None
    choices: tuple[Any, ...] = ()
    #: Where a ``--space`` file gives it, for messages.
    line: int | None = field(default=None, compare=False)

    @property
    def column(self) -> str:
        """The parameter's name in trials.csv and the report: its spec path, ``controller.k_v``."""
        return _PREFIX + self.path

    def document(self) -> dict[str, Any]:
        """The range in the space file's syntax."""
        if self.scale == CHOICE:
            return {"choice": list(self.choices)}
        key = {FLOAT: "uniform", LOG: "loguniform", INT: "int"}[self.scale]
        return {key: [self.low, self.high]}

    def text(self) -> str:
        """``[0.5, 0.999]``, ``log [1e-07, 0.1]``, ``integers [5, 60]``, ``one of exact, slsqp``."""
        if self.scale == CHOICE:
            return "one of " + ", ".join(map(str, self.choices))
        lead = {FLOAT: "", LOG: "log ", INT: "integers "}[self.scale]
        return f"{lead}[{self.low:g}, {self.high:g}]"

    def contains(self, value: Any) -> bool:
        if self.scale == CHOICE:
            return any(type(value) is type(c) and value == c for c in self.choices)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.scale == INT and (not float(value).is_integer()):
            return False
        assert self.low is not None and self.high is not None
        return self.low <= value <= self.high


Space = tuple[Dim, ...]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class IntRange(_Model):
    """The integers of [lo, hi], each equally likely."""

    bounds: tuple[Annotated[int, NotBool], Annotated[int, NotBool]] = Field(
        ..., alias="int", description="[lo, hi], integers, lo < hi"
    )

    @model_validator(mode="after")
    def _ordered(self) -> IntRange:
        if not self.bounds[0] < self.bounds[1]:
            raise ValueError(f"[{self.bounds[0]}, {self.bounds[1]}] needs lo < hi")
        return self


_KINDS = ("uniform", "loguniform", "int", "choice")


def _kind(value: Any) -> str | None:
    if isinstance(value, dict):
        keys = [k for k in _KINDS if k in value]
        return keys[0] if len(keys) == 1 else None
    return next((k for k, m in zip(_KINDS, (Uniform, LogUniform, IntRange, Choice)) if isinstance(value, m)), None)


_Range = Annotated[
    Annotated[Uniform, Tag("uniform")]
    | Annotated[LogUniform, Tag("loguniform")]
    | Annotated[IntRange, Tag("int")]
    | Annotated[Choice, Tag("choice")],
    Discriminator(
        _kind,
        custom_error_type="range",
        custom_error_message="expected one of {uniform: [lo, hi]}, {loguniform: [lo, hi]}, {int: [lo, hi]} "
        "or {choice: [...]}",
    ),
]
_FILE = TypeAdapter(dict[FieldPath, _Range])


def _dim(path: str, rng: Any) -> Dim:
    if isinstance(rng, Uniform):
        return Dim(path, FLOAT, float(rng.uniform[0]), float(rng.uniform[1]))
    if isinstance(rng, LogUniform):
        return Dim(path, LOG, float(rng.loguniform[0]), float(rng.loguniform[1]))
    if isinstance(rng, IntRange):
        return Dim(path, INT, rng.bounds[0], rng.bounds[1])
    return Dim(path, CHOICE, choices=tuple(rng.choice))


def default_space(variant: str) -> Space:
    """A built-in variant's declared space (empty for one that declares none, e.g. a plugin:
    see :func:`declared_space`)."""
    return tuple(
        Dim(path, scale, low, high) if scale != INT else Dim(path, INT, int(low), int(high))
        for path, (low, high, scale) in TUNABLE.get(variant, {}).items()
    )


def declared_space(block: Mapping[str, Any]) -> tuple[Space, str]:
    """The space the controller of ``block`` (a resolved controller block) declares, and how
    messages name it.

    A built-in's is its entry of :data:`~trapctl.controllers.tunable.TUNABLE`. A plugin's is
    the :data:`PLUGIN_SPACE` attribute of its class, next to its ``Params``: a mapping from a
    field of ``Params`` to ``(low, high, scale)`` as the built-ins write it (``scale`` one of
    ``float``, ``log``, ``int``), tuned as ``params.<field>`` of the block. It is read like a
    ``--space`` file (a bad range is refused naming the plugin); :func:`check_space` then
    checks its fields and ends against ``Params`` as for the built-ins. A plugin without the
    attribute declares nothing (an empty space)."""
    variant = str(block.get("variant"))
    if variant in TUNABLE or "params" not in block:
        return default_space(variant), f"the default space of {variant}"
    target = block.get("target")
    loaded = plugins.load_target(str(target)) if target else plugins.load_entry_point(variant)
    source = f"the space {variant} declares ({loaded.origin}.{PLUGIN_SPACE})"
    declared = getattr(loaded.obj, PLUGIN_SPACE, None)
    if declared is None:
        return (), source
    if not isinstance(declared, Mapping):
        raise SpecError(f"{source}: expected a mapping of field: (low, high, scale), got {type(declared).__name__}")
    kinds = {FLOAT: "uniform", LOG: "loguniform", INT: "int"}
    document: dict[str, Any] = {}
    for key, value in declared.items():
        ok = isinstance(value, (tuple, list)) and len(value) == 3 and value[2] in kinds and isinstance(key, str)
        if not ok:
            raise SpecError(
                f"{source}: {key}: expected (low, high, scale) with scale one of {', '.join(kinds)}, got {value!r}"
            )
        document[f"params.{key}"] = {kinds[value[2]]: [value[0], value[1]]}
    return space_from_document(document, source), source


def space_from_document(data: Any, source: str, lines: dict[tuple[Any, ...], int] | None = None) -> Space:
    """A space from its mapping (a ``--space`` file's, or the one a study folder records)."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else type(data).__name__
        raise SpecError(
            f"{source}: a search space must be a YAML mapping of field: {{uniform: [lo, hi]}} …, got {kind}"
        )
    if not data:
        raise SpecError(f"{source}: no field to tune; list at least one, e.g. k_v: {{uniform: [0.5, 0.999]}}")
    try:
        ranges = _FILE.validate_python(data)
    except ValidationError as err:
        raise SpecError(format_validation_error(err, source, lines)) from None
    out: list[Dim] = []
    seen: dict[str, str] = {}
    for key, rng in ranges.items():
        path = key.removeprefix(_PREFIX)
        if path in seen:
            raise SpecError(f"{source}: {key}: the same field as {seen[path]}; give it once")
        seen[path] = key
        dim = replace(_dim(path, rng), line=(lines or {}).get((key,)))
        if dim.scale == CHOICE:
            bad = [c for c in dim.choices if not isinstance(c, (str, int, float, bool)) or c is None]
            if bad:
                raise SpecError(f"{source}: {key}: choices must be numbers, strings or booleans, not {bad[0]!r}")
            if len(set(map(repr, dim.choices))) != len(dim.choices):
                raise SpecError(f"{source}: {key}: a choice is listed twice")
        out.append(dim)
    return tuple(out)


def read_space(path: str | Path) -> Space:
    """Read a ``--space`` file (problems: one :class:`SpecError` naming the file, line and field)."""
    data, lines = read_yaml(Path(path))
    return space_from_document(data, str(path), lines)


def space_document(space: Space) -> dict[str, Any]:
    """The space as a ``--space`` file holds it (what study.yaml records)."""
    return {d.path: d.document() for d in space}


def _keys(path: str) -> list[str | int]:
    return [int(k) if k.isdigit() else k for k in path.split(".")]


def field_value(block: Mapping[str, Any], path: str) -> Any:
    """The value at ``path`` in a resolved block (``k_bounds.0`` indexes a list); KeyError if none."""
    node: Any = block
    for key in _keys(path):
        if isinstance(key, int) and isinstance(node, list) and 0 <= key < len(node):
            node = node[key]
        elif isinstance(key, str) and isinstance(node, dict) and key in node:
            node = node[key]
        else:
            raise KeyError(path)
    return node


def with_params(block: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``block`` with each ``path: value`` of ``params`` set (``block`` is unchanged)."""
    out: dict[str, Any] = dict(block)
    for path, value in params.items():
        keys = _keys(path)
        node: Any = out
        for key in keys[:-1]:
            child = node[key]
            child = list(child) if isinstance(child, list) else dict(child)
            node[key] = child
            node = child
        node[keys[-1]] = value
    return out


def _leaves(node: Any, prefix: str = "") -> list[str]:
    """The paths of every number and string of a block, for the message of an unknown field."""
    if isinstance(node, dict):
        return [p for k, v in node.items() if k not in _IDENTITY for p in _leaves(v, f"{prefix}{k}.")]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _leaves(v, f"{prefix}{i}.")]
    return [prefix[:-1]] if isinstance(node, (int, float, str)) else []


def check_space(
    space: Space, block: Mapping[str, Any], validate: Callable[[dict[str, Any], str], None], source: str
) -> None:
    """Refuse a space that cannot be tuned on ``block`` (the variant's resolved defaults).

    ``validate(block, label)`` raises a :class:`SpecError` for a block whose field the spec
    refuses; each end of a range is validated with the other fields at their defaults.
    ``source`` names the space in messages (the file, or ``the default space of c2``).
    """
    variant = block.get("variant")
    where = source
    if not space:
        raise SpecError(
            f"controller {variant} has nothing to tune: it declares no search space; give one with "
            "--space FILE (field: {uniform: [lo, hi]}, one line per field)"
            + ("" if variant in TUNABLE or "params" not in block else f", or declare {PLUGIN_SPACE} in the plugin")
        )
    for dim in space:
        source = where if dim.line is None else f"{where}:{dim.line}"
        if dim.path.split(".")[0] in _IDENTITY:
            raise SpecError(f"{source}: {dim.path}: names the controller; it cannot be tuned")
        try:
            value = field_value(block, dim.path)
        except KeyError:
            fields = ", ".join(_leaves(block)) or "none"
            raise SpecError(
                f"{source}: {dim.path}: {variant} has no field {dim.path!r} (its fields: {fields})"
            ) from None
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if dim.scale != CHOICE and not numeric:
            raise SpecError(
                f"{source}: {dim.path}: not a number ({value!r}); give a {{choice: [...]}} of its values instead"
            )
        if dim.scale in (FLOAT, LOG) and isinstance(value, int) and not isinstance(value, bool):
            raise SpecError(f"{source}: {dim.path}: an integer field; give {{int: [lo, hi]}}")
        ends = dim.choices if dim.scale == CHOICE else (dim.low, dim.high)
        for end in ends:
            try:
                validate(with_params(block, {dim.path: end}), f"{dim.path}={end!r}")
            except SpecError as exc:
                raise SpecError(
                    f"{source}: {dim.path}: {dim.text()} holds a value the field does not take: {exc}"
                ) from None


def distributions(space: Space) -> dict[str, Any]:
    """Optuna's distribution of every dimension, by field path (imports Optuna)."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    out: dict[str, Any] = {}
    for d in space:
        if d.scale == CHOICE:
            out[d.path] = CategoricalDistribution(list(d.choices))
        elif d.scale == INT:
            assert d.low is not None and d.high is not None
            out[d.path] = IntDistribution(int(d.low), int(d.high))
        else:
            assert d.low is not None and d.high is not None
            out[d.path] = FloatDistribution(float(d.low), float(d.high), log=d.scale == LOG)
    return out


def continuous(space: Space) -> bool:
    """Every dimension is a float range (uniform or log): what CMA-ES searches."""
    return all(d.scale in (FLOAT, LOG) for d in space)
