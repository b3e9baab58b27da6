"""Sweep file → points → runs, every run validated before anything executes (docs/architecture.md#sweeps).

- **Points**: the grid's Cartesian product (first axis slowest), each crossed with the random
  samples (``point = grid_index · samples + random_index``). Random axes draw from
  ``numpy.random.default_rng(sweep.seed)``: plain draws, or a Latin hypercube (per axis, one
  draw in each of ``samples`` equal quantile strata, strata shuffled).
- **Values** reach the spec through :func:`trapctl.spec.set_fields`, exactly as
  ``--set path=value`` (whole blocks included, so ``trajectory: {type: eight}`` switches the
  trajectory), after the controller's block. Shallower paths go first, so ``trajectory`` then
  ``trajectory.speed`` compose.
- **Controllers**: a variant name keeps the base's block when the base has that variant, else
  the variant's defaults; a mapping is a whole controller block.
- **Replica seeds**: ``SeedSequence([sweep.seed, point, replica])`` (63 bits), never the
  controller, so every controller at a point and replica sees the same noise: the pairing of
  the paired comparisons.
- **Run id**: the first 16 hex digits of SHA-256 of the resolved spec as canonical JSON (sorted
  keys, no spaces): the same run always has the same id. Runs are computed on demand
  (:class:`Runs`): an expansion holds one template per point and controller and one seed per
  point and replica, 8 bytes a run.
"""

from __future__ import annotations

import array
import hashlib
import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

from pydantic import ValidationError

from trapctl.errors import SpecError
from trapctl.spec import (
    Experiment,
    check_cost,
    format_validation_error,
    parse_spec,
    read_yaml,
    set_fields,
    with_absolute_files,
)
from trapctl.sweep.model import SweepFile

__all__ = [
    "Point",
    "Run",
    "Runs",
    "Expansion",
    "load_sweep",
    "expand",
    "canonical_json",
    "run_id",
    "replica_seed",
    "replica_seeds",
    "value_text",
]


@dataclass(frozen=True)
class Point:
    """One point of the sweep: its index and the value of every axis."""

    index: int
    values: dict[str, Any]

    def label(self) -> str:
        """``path=value, …`` (empty for a sweep without axes)."""
        return ", ".join(f"{k}={value_text(v)}" for k, v in self.values.items())

    def where(self) -> str:
        """``point 3 (limits.v_max=0.4, …)``, for messages."""
        label = self.label()
        return f"point {self.index} ({label})" if label else f"point {self.index}"


@dataclass(frozen=True, slots=True)
class Run:
    """One unit of work: (resolved spec, controller, seed). Built on demand by :class:`Runs`
    (a sweep of 10⁶ runs holds none of them), its spec text by :meth:`Expansion.spec_json`, so
    that a large sweep keeps one template per point and controller, not one spec per replica."""

    run_id: str
    point: int
    controller: str
    replica: int
    seed: int


@dataclass(frozen=True, eq=False)
class _Template:
    """A point's and controller's canonical spec around its seed's digits, with the SHA-256
    state of its head (each replica's id hashes only its seed and the tail)."""

    head: str
    tail: str
    hashed_head: Any  # hashlib.sha256 of head, copied per run
    tail_bytes: bytes


class Runs(Sequence[Run]):
    """Every run of an expansion in order (point, then controller, then replica), computed on
    demand: the driver of a 10⁶-run sweep holds its templates and one array of seeds, not 10⁶
    run objects (docs/architecture.md#sweeps)."""

    def __init__(self, templates: list[_Template], labels: list[str], seeds: Any, n_seeds: int) -> None:
        self._templates = templates  # point-major, then controller (labels' order)
        self._labels = labels
        self._seeds = array.array("q", seeds.tobytes())  # 8 bytes each, point-major then replica
        self._n_seeds = n_seeds

    def __len__(self) -> int:
        return len(self._templates) * self._n_seeds

    def at(self, point: int, controller: str, replica: int) -> Run | None:
        """The run of (point, controller label, replica), or None when the sweep has none."""
        try:
            c = self._labels.index(controller)
        except ValueError:
            return None
        n_points = len(self._templates) // max(1, len(self._labels))
        if not (0 <= point < n_points and 0 <= replica < self._n_seeds):
            return None
        return self._run((point * len(self._labels) + c) * self._n_seeds + replica)

    def spec_json(self, run: Run) -> str:
        """The canonical resolved spec of ``run`` (what its id hashes)."""
        t = self._templates[run.point * len(self._labels) + self._labels.index(run.controller)]
        return f"{t.head}{run.seed}{t.tail}"

    def _run(self, i: int) -> Run:
        spec, replica = divmod(i, self._n_seeds)
        point, c = divmod(spec, len(self._labels))
        seed = self._seeds[point * self._n_seeds + replica]
        t = self._templates[spec]
        h = t.hashed_head.copy()
        h.update(b"%d" % seed)
        h.update(t.tail_bytes)
        return Run(h.hexdigest()[:16], point, self._labels[c], replica, seed)

    @overload
    def __getitem__(self, i: int) -> Run: ...
    @overload
    def __getitem__(self, i: slice) -> list[Run]: ...
    def __getitem__(self, i: int | slice) -> Run | list[Run]:
        if isinstance(i, slice):
            return [self._run(k) for k in range(*i.indices(len(self)))]
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("run index out of range")
        return self._run(i)

    def __iter__(self) -> Iterator[Run]:
        # _run's arithmetic, hoisted out of the inner loop (a sweep hands out 10⁶ runs this way)
        seeds, n_seeds, labels = self._seeds, self._n_seeds, self._labels
        for spec, t in enumerate(self._templates):
            point, c = divmod(spec, len(labels))
            label, head, tail, first = labels[c], t.hashed_head, t.tail_bytes, point * n_seeds
            for replica in range(n_seeds):
                seed = seeds[first + replica]
                h = head.copy()
                h.update(b"%d" % seed)
                h.update(tail)
                yield Run(h.hexdigest()[:16], point, label, replica, seed)


@dataclass
class Expansion:
    """A validated sweep: its points, controllers and runs (in expansion order)."""

    sweep: SweepFile
    source: str
    base: dict[str, Any]  # the resolved base spec (every default filled in)
    points: list[Point]
    controllers: list[str]  # labels, in file order
    runs: Runs
    base_input: dict[str, Any] = field(default_factory=dict)  # the base as given: overrides apply to it

    def spec_json(self, run: Run) -> str:
        """The canonical resolved spec of ``run`` (what its id hashes)."""
        return self.runs.spec_json(run)

    def document(self) -> dict[str, Any]:
        """The resolved sweep (``sweep.yaml``): the sweep with its base inlined. Every point's
        values go to ``points.csv`` (:meth:`point_rows`): a table, written and read in a
        fraction of the time a YAML list of 10⁵ points takes."""
        sweep = self.sweep.model_dump(mode="json")
        sweep["base"] = self.base
        return {
            "sweep": sweep,
            # The base as written (before defaults): what the axes were applied to, so that
            # `--resume DIR` alone expands exactly the same runs (a resolved block can hold
            # fields, e.g. a preset, that an axis value would conflict with).
            "base_input": self.base_input,
            "runs": len(self.runs),
            "controllers": self.controllers,
            "axes": self.sweep.axes,
        }

    def point_rows(self) -> list[dict[str, Any]]:
        """One row per point: its index and the value of every axis (``points.csv``)."""
        return [{"point": p.index, **p.values} for p in self.points]


def canonical_json(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def run_id(spec_text: str) -> str:
    """The first 16 hex digits of SHA-256 of the canonical resolved spec."""
    return hashlib.sha256(spec_text.encode("utf-8")).hexdigest()[:16]


def replica_seed(sweep_seed: int, point: int, replica: int) -> int:
    """The spec seed of a replica: 63 bits of SeedSequence([sweep seed, point, replica])."""
    import numpy as np

    state = np.random.SeedSequence([sweep_seed, point, replica]).generate_state(1, dtype=np.uint64)
    return int(state[0]) >> 1


# numpy's SeedSequence (M. E. O'Neill's seed_seq alternative, pool of 4 32-bit words).
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R, _MASK32 = 0xCA01F9DD, 0x4973F715, 0xFFFFFFFF


def _uint32_words(n: int) -> list[int]:
    """An int as SeedSequence reads it: 32-bit words, least significant first ([0] for 0)."""
    words = [n & _MASK32]
    n >>= 32
    while n:
        words.append(n & _MASK32)
        n >>= 32
    return words


def replica_seeds(sweep_seed: int, n_points: int, seeds: int) -> list[int]:
    """:func:`replica_seed` of every (point, replica), point-major: the same numbers, computed
    for all at once with numpy (a sweep of 10⁶ runs would spend ~25 s in SeedSequence).

    SeedSequence's entropy here is the words of the three ints; while they fit its pool of
    four words (a sweep seed below 2⁶⁴, points and replicas below 2³²) mixing them is the
    same arithmetic on every run, done here on arrays; otherwise each seed is derived one by one.
    """
    return _seed_array(sweep_seed, n_points, seeds).tolist()


def _seed_array(sweep_seed: int, n_points: int, seeds: int) -> Any:
    """:func:`replica_seeds` as a numpy array of int64 (8 bytes per run)."""
    import numpy as np

    words = _uint32_words(sweep_seed)
    if len(words) > 2 or n_points * seeds == 0 or max(n_points, seeds) > _MASK32:
        one_by_one = [replica_seed(sweep_seed, p, r) for p in range(n_points) for r in range(seeds)]
        return np.array(one_by_one, dtype=np.int64)
    n = n_points * seeds
    u32 = np.uint32
    entropy = [np.full(n, w, dtype=u32) for w in words]
    entropy += [np.repeat(np.arange(n_points, dtype=u32), seeds), np.tile(np.arange(seeds, dtype=u32), n_points)]
    entropy += [np.zeros(n, dtype=u32)] * (4 - len(entropy))
    const = _INIT_A

    def hashmix(value: Any) -> Any:
        nonlocal const
        value = value ^ u32(const)
        const = (const * _MULT_A) & _MASK32
        value = value * u32(const)
        return value ^ (value >> u32(16))

    def mix(x: Any, y: Any) -> Any:
        result = u32(_MIX_L) * x - u32(_MIX_R) * y
        return result ^ (result >> u32(16))

    with np.errstate(over="ignore"):  # uint32 arithmetic wraps, as in the C original
        pool = [hashmix(e) for e in entropy]
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        const = _INIT_B
        state = []
        for word in pool[:2]:  # generate_state(1, uint64): two 32-bit words, low first
            word = word ^ u32(const)
            const = (const * _MULT_B) & _MASK32
            word = word * u32(const)
            state.append(word ^ (word >> u32(16)))
    seed64 = state[0].astype(np.uint64) | (state[1].astype(np.uint64) << np.uint64(32))
    return (seed64 >> np.uint64(1)).astype(np.int64)


def value_text(value: Any) -> str:
    """A value as ``--set`` reads it: one-line YAML (flow style), floats exactly (repr)."""
    import math

    import yaml

    # The common scalars without a YAML dump (expansion calls this per point and axis);
    # the same text PyYAML's representer gives, so safe_load reads the same value back.
    if isinstance(value, bool) or value is None:
        pass
    elif isinstance(value, int):
        return str(value)
    elif isinstance(value, float) and math.isfinite(value):
        text = repr(value)
        return text.replace("e", ".0e") if "e" in text and "." not in text else text
    text = yaml.safe_dump(value, default_flow_style=True, width=10**9, sort_keys=False)
    text = text.strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    elif text.endswith("..."):
        text = text[:-3].strip()
    return text


def load_sweep(path: str | Path) -> tuple[SweepFile, dict[str, Any]]:
    """Read and validate a sweep file; return it and its base spec mapping (read from the
    base file when ``base`` is a path). Problems raise one SpecError naming the file and the
    field."""
    path = Path(path)
    data, lines = read_yaml(path)
    if not isinstance(data, dict):
        kind = "empty" if data is None else type(data).__name__
        raise SpecError(f"{path}: a sweep file must be a YAML mapping (name, base, grid …), got {kind}")
    sweep_keys = set(SweepFile.model_fields)
    spec_keys = set(Experiment.model_fields) - sweep_keys
    if not data.keys() & (sweep_keys - {"name", "seed"}) and data.keys() & spec_keys:
        raise SpecError(
            f"{path}: an experiment spec, not a sweep file: run it with `trapctl run {path}`, or "
            f"sweep it from a sweep file with `base: {path.name}` and a grid (trapctl schema --sweep)"
        )
    try:
        sweep = SweepFile.model_validate(data)
    except ValidationError as err:
        raise SpecError(format_validation_error(err, str(path), lines, model=SweepFile)) from None
    if isinstance(sweep.base, str):
        base_path = (path.parent / sweep.base) if not Path(sweep.base).is_absolute() else Path(sweep.base)
        base_data, base_lines = read_yaml(base_path)
        parse_spec(base_data, str(base_path), base_lines, base_dir=base_path.parent)  # the base alone must be valid
        return sweep, with_absolute_files(base_data, base_path.parent)
    base = with_absolute_files(dict(sweep.base), path.parent)
    parse_spec(base, f"{path}: base")
    return sweep, base


_SEED_MARK = -(2**62) - 12345  # no spec seed (they are >= 0): marks where the seed's digits go


def _split_at_seed(dumped: dict[str, Any]) -> tuple[str, str]:
    """The canonical JSON of a resolved spec as (text before the seed's digits, text after):
    each replica's spec is then ``head + str(seed) + tail``, byte for byte what
    :func:`canonical_json` gives with that seed, without encoding the spec once per replica."""
    text = canonical_json({**dumped, "seed": _SEED_MARK})
    head, mark, tail = text.partition(f'"seed":{_SEED_MARK}')
    assert mark and str(_SEED_MARK) not in tail, "the seed mark is unique"  # no spec value is near -2**62
    return head + '"seed":', tail


def _random_values(sweep: SweepFile) -> list[dict[str, Any]]:
    import numpy as np

    if sweep.random is None:
        return [{}]
    rnd = sweep.random
    rng = np.random.default_rng(sweep.seed)
    n = rnd.samples
    quantiles: dict[str, Any] = {}
    for path in rnd.axes:  # file order: the draws are part of the sweep's definition
        if rnd.latin_hypercube:
            quantiles[path] = (rng.permutation(n) + rng.random(n)) / n
        else:
            quantiles[path] = rng.random(n)
    return [{p: _plain(d.ppf(float(quantiles[p][i]))) for p, d in rnd.axes.items()} for i in range(n)]


def _plain(value: Any) -> Any:
    return float(value) if isinstance(value, float) else value


def _grid_values(sweep: SweepFile) -> Iterator[dict[str, Any]]:
    import itertools

    paths = list(sweep.grid)
    for combo in itertools.product(*(sweep.grid[p] for p in paths)):
        yield dict(zip(paths, combo))


def _controller_blocks(sweep: SweepFile, base_variant: str) -> list[tuple[str, Any]]:
    """(label, override value or None for "keep the base's block") per controller entry."""
    import re

    entries = sweep.controllers if sweep.controllers is not None else [base_variant]
    out: list[tuple[str, Any]] = []
    used: dict[str, int] = {}
    for i, entry in enumerate(entries):
        variant = entry if isinstance(entry, str) else str(entry.get("variant", "c1"))
        used[variant] = used.get(variant, 0) + 1
        label = variant if used[variant] == 1 else f"{variant}-{used[variant]}"
        if isinstance(entry, str):
            out.append((label, None if entry == base_variant else {"variant": entry}))
            continue
        block = dict(entry)
        given = block.pop("label", None)  # the name of a configured variant in the tables
        if given is not None:
            if not (isinstance(given, str) and re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", given)):
                raise SpecError(
                    f"controllers[{i}].label: {given!r}: expected 1 to 64 letters, digits, '.', '_' or '-' "
                    "(it names the run's rows and topics)"
                )
            label = given
        out.append((label, block))
    labels = [label for label, _ in out]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        raise SpecError(f"controllers: the label {twice[0]!r} names two entries; give each a label of its own")
    return out


def expand(sweep: SweepFile, base: dict[str, Any], source: str = "<sweep>", *, allow_large: bool = True) -> Expansion:
    """Every point and run of ``sweep`` over ``base``, each validated as a spec.

    Each controller's block is set first, then the point's values
    (:func:`trapctl.spec.set_fields`, the ``--set`` of ``trapctl run`` with the value as the
    sweep file gave it), so that an axis inside the controller block (``controller.k_bounds``)
    reaches every controller, or is refused for one that has no such field.

    With ``allow_large=False`` each run is also held to the limits of ``trapctl run``
    (:func:`trapctl.spec.check_cost`: integration steps, and samples through the log size that
    also bounds a worker's memory), before anything executes.

    Raises
    ------
    SpecError
        A value or path that makes an invalid spec: the message names the point, its values
        (hence the axis) and the field, e.g. ``sweep.yaml: point 3 (limits.v_max=-1),
        controller c2: limits.v_max: Input should be greater than 0``.
    """
    base_exp = parse_spec(base, f"{source}: base")
    base_resolved = base_exp.model_dump(mode="json")
    controllers = _controller_blocks(sweep, base_exp.controller.variant)
    order = sorted(sweep.axes, key=lambda p: p.count("."))  # blocks before their fields
    randoms = _random_values(sweep)
    points: list[Point] = []
    templates: list[_Template] = []
    same_spec: dict[tuple[str, str, str], Point] = {}  # (controller, spec but its seed) -> first point
    same_run: dict[tuple[str, str], tuple[Point, str]] = {}  # spec but its seed -> first (point, controller)
    seeds = _seed_array(sweep.seed, sweep.n_points, sweep.seeds)
    n_seeds = sweep.seeds
    bases = [
        (label, base if block is None else set_fields(base, [(f"{source}: controller {label}:", "controller", block)]))
        for label, block in controllers
    ]

    index = 0
    for gvals in _grid_values(sweep):
        for rvals in randoms:
            values = {**gvals, **rvals}
            point = Point(index, values)
            points.append(point)
            fields = [("", path, values[path]) for path in order]
            for label, cbase in bases:
                # Messages are built only on failure (labels cost a YAML dump per axis): the
                # failing call is repeated with its full source, and raises the same error.
                try:
                    d = set_fields(cbase, fields)
                except SpecError:
                    for path, value in ((f[1], f[2]) for f in fields):
                        cbase = set_fields(
                            cbase, [(f"{source}: {point.where()}: axis {path}={value_text(value)}", path, value)]
                        )
                    raise  # pragma: no cover - the loop above raises
                try:
                    exp = parse_spec(d, "")
                except SpecError:
                    parse_spec(d, f"{source}: {point.where()}, controller {label}")
                    raise  # pragma: no cover
                if not allow_large:
                    try:
                        check_cost(exp, "")
                    except SpecError:
                        check_cost(exp, f"{source}: {point.where()}, controller {label}")
                        raise  # pragma: no cover
                head, tail = _split_at_seed(exp.model_dump(mode="json"))
                twin = same_spec.setdefault((label, head, tail), point)
                if twin is not point:
                    differ = [p for p in order if twin.values.get(p) != values.get(p)]
                    raise SpecError(
                        f"{source}: {point.where()} and {twin.where()} give controller {label} the same "
                        f"experiment: {' and '.join(differ) or 'their values'} "
                        f"{'does' if len(differ) == 1 else 'do'} not apply there (a field its block does not "
                        "have); remove the value or split the sweep"
                    )
                # Two runs are the same run when their specs but the seed are the same and so are
                # their seeds: another controller entry at this point (the seeds of a point are
                # the same for every controller), or one at another point that draws a seed twice.
                first_point, first_label = same_run.setdefault((head, tail), (point, label))
                if first_label != label:
                    mine = seeds[index * n_seeds : (index + 1) * n_seeds]
                    theirs = seeds[first_point.index * n_seeds : (first_point.index + 1) * n_seeds]
                    if first_point is point or set(mine.tolist()) & set(theirs.tolist()):
                        raise SpecError(
                            f"{source}: point {index} controller {label} and point {first_point.index} "
                            f"controller {first_label} resolve to the same run; remove the duplicate"
                        )
                templates.append(_Template(head, tail, hashlib.sha256(head.encode("utf-8")), tail.encode("utf-8")))
            index += 1
    runs = Runs(templates, [c for c, _ in controllers], seeds, n_seeds)
    return Expansion(sweep, source, base_resolved, points, [c for c, _ in controllers], runs, base_input=base)
