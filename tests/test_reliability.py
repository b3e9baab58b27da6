"""Reliability (issue 6): bad input, random scenarios, writes, determinism, long runs, and no
surprises from a spec. Interruption (SIGINT, SIGTERM, SIGKILL, ``trapctl clean``) is in
tests/test_interrupt.py.

Every check here can fail: the property tests generate the inputs (hypothesis, derandomized so CI
is deterministic, or a seeded numpy generator whose failures print the exact spec to rerun), and
each gap found outside this issue's files has a test of its own (they were strict xfails until
spec.py and gains.py were fixed).
"""

from __future__ import annotations

import collections
import json
import math
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
import types
import typing
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import annotated_types
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, Discriminator

from conftest import Result
from conftest import in_process as invoke
from trapctl.errors import SpecError
from trapctl.spec import Experiment, PluginController, PluginTrajectory, parse_spec, typing_members

ROOT = Path(__file__).resolve().parents[1]
SPEC = "spec.yaml"
# Derandomized: the same examples on every machine, no example database written to the tree.
PROPERTY = settings(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))


def prop(max_examples: int) -> settings:
    return settings(PROPERTY, max_examples=max_examples)


# --- running the CLI ------------------------------------------------------------------------


def subprocess_env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "COLUMNS": "200", "PYTHONDONTWRITEBYTECODE": "1", **extra}
    env.pop("PYTHONPATH", None)
    env.pop("TRAPCTL_DEBUG", None)
    return env


def invoke_subprocess(args: list[str], cwd: Path, timeout: float = 120, **popen: Any) -> Result:
    """``python -m trapctl ARGS`` in a fresh process."""
    p = subprocess.run(
        [sys.executable, "-m", "trapctl", *args], cwd=cwd, capture_output=True, text=True,
        stdin=subprocess.DEVNULL, env=popen.pop("env", subprocess_env()), timeout=timeout, **popen,
    )
    return Result(p.returncode, p.stdout, p.stderr)


def assert_one_line(r: Result, exit_code: int, needles: list[str]) -> str:
    """Exit code, one ``trapctl: …`` line on stderr holding every needle, no traceback."""
    assert r.exit_code == exit_code, (r.exit_code, r.stdout[-500:], r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-2000:]
    line = lines[0]
    assert line.startswith("trapctl: "), line
    for needle in needles:
        assert needle in line, (needle, line[:2000])
    assert "Traceback" not in r.stdout + r.stderr
    return line


def nothing_written(cwd: Path) -> None:
    """Neither a run folder nor a temporary one, nor even an empty runs/."""
    runs = cwd / "runs"
    assert not runs.exists() or not any(runs.iterdir()), sorted(p.name for p in runs.iterdir())


# --- 1. bad specs ------------------------------------------------------------------------------
#
# The leaves of the spec are read off the pydantic models, union members included, so a field
# or a controller added to spec.py is attacked here without touching this file.

TRIED: collections.Counter[str] = collections.Counter()  # invalid specs tried, by test


@dataclass(frozen=True)
class Leaf:
    """A leaf field of the spec: its path, type and bounds, and the union tags its block needs."""

    path: tuple[str, ...]
    annotation: Any
    metadata: tuple[Any, ...]
    tags: tuple[tuple[tuple[str, ...], str, str], ...]  # (block path, tag key, tag)

    @property
    def dotted(self) -> str:
        return ".".join(self.path)


# Valid values for the required fields of a block, so that the other fields can be attacked.
REQUIRED: dict[tuple[str, ...], Any] = {("trajectory", "points"): [[0.0, 0.0], [1.0, 0.0]]}


def _walk(model: type[BaseModel], path: tuple[str, ...], tags: tuple[Any, ...], out: list[Leaf], blocks: list[Any]) -> None:
    tag_key = tags[-1][1] if tags and tags[-1][0] == path else None
    for name, info in model.model_fields.items():
        here = path + (name,)
        ann = info.annotation
        if name == tag_key:
            continue  # the discriminator itself is attacked by the bad-tag strategy
        # A union by its tag field (discriminator="type"), or by a callable (the controller's,
        # whose plugin member validates through the plugin: tests/test_plugins.py).
        by_callable = any(isinstance(m, Discriminator) for m in info.metadata)
        if info.discriminator or by_callable:
            key = info.discriminator or "variant"
            for member in typing.get_args(ann):
                if typing.get_origin(member) is typing.Annotated:  # Annotated[Model, Tag(...)]
                    member = typing.get_args(member)[0]
                if member in (PluginController, PluginTrajectory):
                    continue
                tag = member.model_fields[key].default
                member_tags = tags + ((here, key, tag),)
                blocks.append((here, member, member_tags))
                _walk(member, here, member_tags, out, blocks)
            continue
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            blocks.append((here, ann, tags))
            _walk(ann, here, tags, out, blocks)
            continue
        out.append(Leaf(here, ann, tuple(info.metadata), tags))


def _catalog() -> tuple[list[Leaf], list[tuple[tuple[str, ...], type[BaseModel], tuple[Any, ...]]]]:
    leaves: list[Leaf] = []
    blocks: list[Any] = [((), Experiment, ())]
    _walk(Experiment, (), (), leaves, blocks)
    return leaves, blocks


LEAVES, BLOCKS = _catalog()


def base_spec(tags: tuple[Any, ...]) -> dict[str, Any]:
    """The smallest spec that puts each block of ``tags`` in its union member."""
    spec: dict[str, Any] = {}
    for block, key, tag in tags:
        node = spec
        for k in block:
            node = node.setdefault(k, {})
        node[key] = tag
        for req_path, value in REQUIRED.items():
            if req_path[:-1] == block and tag == "waypoints":
                node[req_path[-1]] = value
    return spec


def set_path(spec: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    node = spec
    for k in path[:-1]:
        node = node.setdefault(k, {})
    node[path[-1]] = value
    return spec


def bounds(metadata: tuple[Any, ...]) -> tuple[float, float, bool, bool]:
    """(lo, hi, lo_open, hi_open) of annotated_types constraints."""
    lo, hi, lo_open, hi_open = -math.inf, math.inf, False, False
    for m in metadata:
        for fi in getattr(m, "metadata", [m]):
            if isinstance(fi, annotated_types.Gt):
                lo, lo_open = float(fi.gt), True
            elif isinstance(fi, annotated_types.Ge):
                lo, lo_open = float(fi.ge), False
            elif isinstance(fi, annotated_types.Lt):
                hi, hi_open = float(fi.lt), True
            elif isinstance(fi, annotated_types.Le):
                hi, hi_open = float(fi.le), False
    return lo, hi, lo_open, hi_open


def unwrap(annotation: Any, metadata: tuple[Any, ...]) -> tuple[Any, tuple[Any, ...]]:
    """``Annotated[T, ...]`` -> (T, metadata + its constraints)."""
    while typing.get_origin(annotation) is typing.Annotated:
        base, *extra = typing.get_args(annotation)
        annotation, metadata = base, metadata + tuple(extra)
    return annotation, metadata


def flow(value: Any) -> str:
    """A Python value as one line of YAML."""
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a YAML double-quoted scalar, on one line
    text = yaml.safe_dump(value, default_flow_style=True, width=10**9).strip()
    return text[: -len("...")].strip() if text.endswith("...") else text


# Every spelling of a non-finite number a spec may hold (YAML floats, strings pydantic parses).
NON_FINITE = [".nan", ".NaN", ".NAN", ".inf", ".Inf", ".INF", "-.inf", "-.Inf", "+.inf", "-.INF",
              "1.0e999", "-1.0e999", "1e999", "NaN", "nan", "'nan'", '"inf"', '"-Infinity"', "infinity"]
WRONG_TYPE = ["fast", "'0.5 m/s'", '""', "null", "~", "[1, 2]", "[]", "{a: 1}", "{}", "0x1G", "1,5", "'one'"]
BOOLEANS = ["true", "false", "yes", "no", "on", "off", "True", "NO"]


def bad_number(annotation: Any, metadata: tuple[Any, ...]) -> st.SearchStrategy[str]:
    """YAML text of a value a number field must refuse: non-finite, wrong type, out of range."""
    lo, hi, lo_open, hi_open = bounds(metadata)
    is_int = annotation is int
    options: list[st.SearchStrategy[str]] = [st.sampled_from(NON_FINITE), st.sampled_from(WRONG_TYPE)]
    if math.isfinite(lo):
        if is_int:
            options.append(st.integers(max_value=int(math.ceil(lo)) - 1, min_value=-(10**30)).map(str))
        else:
            options.append(st.floats(max_value=lo, exclude_max=not lo_open, min_value=-1e300).map(repr))
    if math.isfinite(hi):
        if is_int:
            options.append(st.integers(min_value=int(math.floor(hi)) + 1, max_value=10**30).map(str))
        else:
            options.append(st.floats(min_value=hi, exclude_min=not hi_open, max_value=1e300).map(repr))
    if is_int:  # a fraction is no count
        options.append(st.floats(min_value=-1e6, max_value=1e6).filter(lambda x: x != int(x)).map(repr))
    return st.one_of(options)


def bad_value(annotation: Any, metadata: tuple[Any, ...]) -> st.SearchStrategy[str]:
    """YAML text of a value the field must refuse, by its type."""
    annotation, metadata = unwrap(annotation, metadata)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        # Optional (robot.dynamics: null means "the preset's"): the inner type's bad values
        # but null, which is valid here.
        (inner,) = [a for a in args if a is not type(None)]
        return bad_value(inner, metadata).filter(lambda text: text.strip() not in ("null", "~"))
    if annotation in (int, float):
        return bad_number(annotation, metadata)
    if origin is Literal:
        choices = typing.get_args(annotation)
        return st.one_of(
            st.text(max_size=12).filter(lambda s: s not in choices).map(flow),
            st.sampled_from(["1", "0.5", "null", "[ccw]", "{a: b}", ".nan"]),
        )
    if annotation is bool:
        return st.sampled_from(["maybe", "2", "-1", "0.5", "[]", "{}", "'perhaps'", ".nan", "null"])
    if origin is tuple:
        args = typing.get_args(annotation)
        n = len(args)
        good = ["0.5"] * n  # valid for every current element type (KBound, Float, theta1 > 0 …)
        wrong_length = st.integers(0, n + 3).filter(lambda k: k != n).map(lambda k: "[" + ", ".join(["0.5"] * k) + "]")

        @st.composite
        def one_bad_element(draw: st.DrawFn) -> str:
            i = draw(st.integers(0, n - 1))
            elem_ann, elem_meta = unwrap(args[i], ())
            items = list(good)
            items[i] = draw(bad_number(elem_ann, elem_meta))
            return "[" + ", ".join(items) + "]"

        return st.one_of(wrong_length, one_bad_element(), st.sampled_from(["0.5", "fast", "{x: 1}", ".nan", "null"]))
    if origin is list:  # list of points
        (elem,) = typing.get_args(annotation)
        return st.one_of(
            st.sampled_from(["[]", "[[0, 0]]", "0.5", "fast", "null", "{a: 1}"]),
            bad_value(elem, ()).map(lambda bad: f"[[0, 0], {bad}, [2, 0]]"),
        )
    if annotation is str:
        return bad_names().map(flow)
    raise AssertionError(f"no bad values for {annotation!r}: teach tests/test_reliability.py this type")


def bad_names() -> st.SearchStrategy[str]:
    """Run names the spec must refuse: path separators, dot names, spaces, control characters,
    non-ASCII letters, too long, empty."""
    pattern = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
    tricky = ["../escape", "..", ".", "a/b", "/etc/passwd", "runs/../../x", ".hidden", "a\nb", "abc\n",
              "a b", "é", "x" * 65, "", "C:\\x", "a\\b", "-x", "_x", "x\x00", "ŝpec", "١٢٣"]
    return st.one_of(st.sampled_from(tricky), st.text(max_size=70).filter(lambda s: not pattern.fullmatch(s)))


@dataclass(frozen=True)
class BadSpec:
    """One invalid spec: the file's bytes, extra CLI arguments, and what the message must name."""

    content: bytes
    extra: tuple[str, ...]
    needles: tuple[str, ...]


PLACEHOLDER = "BAD_VALUE_PLACEHOLDER"


def spec_text(spec: dict[str, Any], raw: dict[str, str] | None = None) -> bytes:
    text = yaml.safe_dump(spec, sort_keys=False, width=10**9)
    for placeholder, value in (raw or {}).items():
        text = text.replace(placeholder, value)
    return text.encode("utf-8")


@st.composite
def bad_field_values(draw: st.DrawFn) -> BadSpec:
    """A leaf set to a value it must refuse, in the file or through ``--set``."""
    leaf = draw(st.sampled_from(LEAVES))
    bad = draw(bad_value(leaf.annotation, leaf.metadata))
    spec = base_spec(leaf.tags)
    if draw(st.booleans()):
        return BadSpec(spec_text(set_path(spec, leaf.path, PLACEHOLDER), {PLACEHOLDER: bad}), (), (SPEC, leaf.dotted))
    # Through --set, the error names the option, not the file (issue 9).
    return BadSpec(spec_text(spec) if spec else b"name: x\n", ("--set", f"{leaf.dotted}={bad}"),
                   (f"--set {leaf.dotted}=", leaf.dotted))


@st.composite
def unknown_keys(draw: st.DrawFn) -> BadSpec:
    path, model, tags = draw(st.sampled_from(BLOCKS))
    key = draw(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,15}", fullmatch=True).filter(lambda k: k not in model.model_fields))
    spec = base_spec(tags)
    set_path(spec, path + (key,), draw(st.sampled_from([1, 0.5, "x", [1], None])))
    return BadSpec(spec_text(spec), (), (SPEC, ".".join(path + (key,)), "unknown key"))


UNION_BLOCKS = [(path, model, tags) for path, model, tags in BLOCKS if tags and tags[-1][0] == path]


@st.composite
def bad_tags(draw: st.DrawFn) -> BadSpec:
    """An unknown trajectory type, controller variant or robot model; or a block with no tag."""
    path, _model, tags = draw(st.sampled_from(UNION_BLOCKS))
    key = tags[-1][1]
    known = {t for p, _m, ts in UNION_BLOCKS if p == path for t in [ts[-1][2]]}
    spec = base_spec(tags[:-1])
    value = draw(st.one_of(st.text(max_size=10).filter(lambda s: s not in known), st.sampled_from([1, None, [1], 2.5])))
    set_path(spec, path + (key,), value)
    return BadSpec(spec_text(spec), (), (SPEC, ".".join(path)))


@st.composite
def cross_field(draw: st.DrawFn) -> BadSpec:
    """Values that are fine alone but not together, and the named out-of-range classics."""
    unit = st.floats(min_value=1e-6, max_value=1 - 1e-6)
    kind = draw(st.sampled_from(["k_min>k_max", "k>=1", "k<=0", "duration<T0", "too many samples",
                                 "negative T0", "negative duration", "coincident waypoints", "theta1<=0"]))
    if kind == "k_min>k_max":
        a, b = draw(unit), draw(unit)
        assume(a != b)
        spec, needle = {"controller": {"variant": "c1", "k_bounds": [max(a, b), min(a, b)]}}, "controller"
    elif kind == "k>=1":
        k = draw(st.floats(min_value=1.0, max_value=1e6))
        variant, field = draw(st.sampled_from([("c1", "k_bounds"), ("c2", "k_v"), ("c2", "k_w"), ("euler", "k_theta")]))
        value: Any = [0.5, k] if field == "k_bounds" else k
        spec, needle = {"controller": {"variant": variant, field: value}}, f"controller.{field}"
    elif kind == "k<=0":
        k = draw(st.floats(min_value=-1e6, max_value=0.0))
        spec, needle = {"controller": {"variant": "c1", "k_bounds": [k, 0.9]}}, "controller.k_bounds"
    elif kind == "duration<T0":
        T0 = draw(st.floats(min_value=0.01, max_value=10))
        d = draw(st.floats(min_value=1e-6, max_value=T0, exclude_max=True))
        spec, needle = {"sample_time": T0, "duration": d}, "duration"
    elif kind == "too many samples":
        T0 = draw(st.floats(min_value=1e-5, max_value=1e-3))
        spec, needle = {"sample_time": T0, "duration": T0 * draw(st.floats(min_value=1.01e7, max_value=1e9))}, "duration"
    elif kind == "negative T0":
        spec, needle = {"sample_time": draw(st.floats(min_value=-1e9, max_value=0.0))}, "sample_time"
    elif kind == "negative duration":
        spec, needle = {"duration": draw(st.floats(min_value=-1e9, max_value=0.0))}, "duration"
    elif kind == "coincident waypoints":
        p = [draw(st.floats(-100, 100)), draw(st.floats(-100, 100))]
        loop = draw(st.booleans())
        points = [p, [p[0] + 1, p[1]], p] if loop else [p, list(p)]
        spec, needle = {"trajectory": {"type": "waypoints", "points": points, "loop": loop}}, "trajectory"
    else:
        theta = [0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590]
        theta[draw(st.integers(0, 1))] = draw(st.floats(min_value=-10, max_value=0.0))
        spec, needle = {"robot": {"model": "pioneer3at", "dynamics": theta}}, "robot"
    return BadSpec(spec_text(spec), (), (SPEC, needle))


@st.composite
def bad_names_spec(draw: st.DrawFn) -> BadSpec:
    name = draw(bad_names())
    if draw(st.booleans()):
        return BadSpec(spec_text({"name": name}), (), (SPEC, "name"))
    return BadSpec(b"duration: 1\n", ("--set", "name=" + json.dumps(name)), ("name",))


PYTHON_TAGS = [
    "!!python/object/apply:os.system ['touch {sentinel}']",
    "!!python/object/apply:subprocess.call [['touch', '{sentinel}']]",
    "!!python/object/new:os.system ['touch {sentinel}']",
    "!!python/object/apply:builtins.exec [\"open('{sentinel}', 'w')\"]",
    "!!python/name:os.system",
    "!!python/module:os",
    "!!python/object:builtins.object {{}}",
    "!!python/tuple [1, 2]",
    "!!python/object/apply:builtins.eval [\"__import__('os').system('touch {sentinel}')\"]",
]


@st.composite
def bad_files(draw: st.DrawFn, sentinel: str) -> BadSpec:
    """Files that are not a spec at all: not a mapping, empty, binary, huge, broken YAML,
    python tags, keys that are not strings."""
    kind = draw(st.sampled_from(["not a mapping", "empty", "binary", "control characters", "utf-16",
                                 "huge", "broken yaml", "python tag", "python tag via --set", "odd keys"]))
    if kind == "not a mapping":
        value = draw(st.one_of(st.lists(st.integers(), max_size=5), st.integers(), st.floats(allow_nan=False),
                               st.text(max_size=20), st.booleans(), st.none(), st.lists(st.dictionaries(st.text(max_size=3), st.integers(), max_size=2), max_size=2)))
        assume(not isinstance(value, dict))
        return BadSpec(yaml.safe_dump(value).encode(), (), (SPEC, "mapping"))
    if kind == "empty":
        return BadSpec(draw(st.sampled_from([b"", b"\n", b"   \n\n", b"# only a comment\n", b"---\n", b"...\n", b"--- \n...\n", b"~\n", b"null\n"])), (), (SPEC,))
    if kind == "binary":
        data = draw(st.binary(min_size=1, max_size=4000))
        data = data + b"\xff\xfe" if draw(st.booleans()) else b"name: x\n" + data + b"\xc3\x28"
        return BadSpec(data, (), (SPEC,))
    if kind == "control characters":
        chars = st.characters(categories=["Cc"], exclude_characters="\t\n\r\x85")  # NEL is a YAML line break
        return BadSpec(("duration: 5\n" + draw(st.text(alphabet=chars, min_size=1, max_size=20))).encode(), (), (SPEC,))
    if kind == "utf-16":
        return BadSpec("name: x\nduration: 5\n".encode(draw(st.sampled_from(["utf-16", "utf-16-le", "utf-32"]))), (), (SPEC,))
    if kind == "huge":
        size = draw(st.integers(1_000_001, 2_500_000))
        head = b"name: huge\nduration: 5\n"
        filler = draw(st.sampled_from([b"#", b"a", b" "]))
        return BadSpec(head + b"# " + filler * (size - len(head) - 3) + b"\n", (), (SPEC, "too large"))
    if kind == "broken yaml":
        text = "name: x\nduration: 5\nlimits:\n  v_max: 0.5\ntrajectory: {type: circle, start: [1, 2]}\n"
        pos = draw(st.integers(0, len(text)))
        junk = draw(st.sampled_from(["[", "{", "]", "}", ": :", "\t", "&", "*", "!", "%", "@", "`", "'", '"', "|\n x", "- ", "? "]))
        mutated = text[:pos] + junk + text[pos:]
        try:
            yaml.safe_load(mutated)
        except yaml.YAMLError:
            return BadSpec(mutated.encode(), (), (SPEC,))
        assume(False)
    if kind == "python tag":
        tag = draw(st.sampled_from(PYTHON_TAGS)).format(sentinel=sentinel)
        where = draw(st.sampled_from(["name", "duration", "limits.v_max", "controller", "top", "key"]))
        if where == "top":
            text = tag + "\n"
        elif where == "key":
            text = f"? {tag}\n: 1\n"
        elif "." in where:
            block, field = where.split(".")
            text = f"{block}:\n  {field}: {tag}\n"
        else:
            text = f"{where}: {tag}\n"
        return BadSpec(text.encode(), (), (SPEC, "python"))
    if kind == "python tag via --set":
        tag = draw(st.sampled_from(PYTHON_TAGS)).format(sentinel=sentinel)
        return BadSpec(b"duration: 1\n", ("--set", "name=" + tag), ("--set", "name"))
    key = draw(st.sampled_from(["1", "~", "null", "true", "1.5", "[a, b]", "{a: 1}", "? [a]\n", "2024-01-01"]))
    text = f"{key}: 1\n" if not key.startswith("?") else f"{key}: 1\n"
    return BadSpec(text.encode(), (), (SPEC,))


def check_refused(bad: BadSpec, command: str, work: Path, sentinel: Path | None = None) -> None:
    """The CLI refuses ``bad``: exit 2, one line naming the file (or --set) and the field, no
    traceback, nothing under runs/, no side effect."""
    (work / SPEC).write_bytes(bad.content)
    args = [command, SPEC, *bad.extra] if command == "validate" and not bad.extra else ["run", SPEC, *bad.extra]
    r = invoke(args, work)
    assert_one_line(r, 2, list(bad.needles))
    assert r.stderr.startswith("trapctl: error: ")
    if args[0] == "validate":
        assert r.stdout == ""
    nothing_written(work)
    if sentinel is not None:
        assert not sentinel.exists(), "a YAML tag ran code"


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("bad-specs")


COMMANDS = st.sampled_from(["run", "validate"])


@prop(450)
@given(bad=bad_field_values(), command=COMMANDS)
def test_bad_field_values_exit_2_naming_the_field(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["fields"] += 1
    check_refused(bad, command, work)


@prop(120)
@given(bad=unknown_keys(), command=COMMANDS)
def test_unknown_keys_exit_2_naming_the_key(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["unknown keys"] += 1
    check_refused(bad, command, work)


@prop(80)
@given(bad=bad_tags(), command=COMMANDS)
def test_unknown_types_variants_models_exit_2(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["tags"] += 1
    check_refused(bad, command, work)


@prop(150)
@given(bad=cross_field(), command=COMMANDS)
def test_inconsistent_and_out_of_range_values_exit_2(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["cross-field"] += 1
    check_refused(bad, command, work)


@prop(100)
@given(bad=bad_names_spec(), command=COMMANDS)
def test_bad_run_names_exit_2(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["names"] += 1
    check_refused(bad, command, work)


SENTINEL = Path(tempfile.gettempdir()) / f"trapctl-reliability-pwned-{os.getpid()}"


@prop(220)
@given(bad=bad_files(str(SENTINEL)), command=COMMANDS)
def test_files_that_are_no_spec_exit_2(work: Path, bad: BadSpec, command: str) -> None:
    TRIED["files"] += 1
    check_refused(bad, command, work, SENTINEL)


def test_at_least_1000_invalid_specs_were_refused() -> None:
    expected = {"fields", "unknown keys", "tags", "cross-field", "names", "files"}
    if set(TRIED) != expected:
        pytest.skip("run the whole module to count the invalid specs")
    assert sum(TRIED.values()) >= 1000, TRIED


# A sample of the same through `python -m trapctl`, a fresh process each (entry point, real
# stderr and exit status), run four at a time.
SUBPROCESS_SAMPLE: list[tuple[str, bytes, list[str], list[str]]] = [
    ("nan", b"limits:\n  v_max: .nan\n", [], ["spec.yaml:2", "limits.v_max", "finite"]),
    ("-inf", b"trajectory: {type: line, speed: -.inf}\n", [], ["spec.yaml:1", "trajectory.speed"]),
    ("negative T0", b"sample_time: -0.1\n", ["--controller", "c2"], ["spec.yaml:1", "sample_time"]),
    ("k_min > k_max", b"controller: {variant: c1, k_bounds: [0.999, 0.94]}\n", [], ["spec.yaml", "k_bounds"]),
    ("k = 1", b"controller: {variant: c2, k_v: 1}\n", [], ["spec.yaml", "controller.k_v"]),
    ("unknown nested key", b"robot:\n  model: pioneer3at\n  noise: {position_sd: 0.1}\n", [], ["spec.yaml:3", "robot.noise.position_sd", "unknown key"]),
    ("non-mapping", b"[1, 2, 3]\n", [], ["spec.yaml", "mapping"]),
    ("empty", b"", [], ["spec.yaml", "empty"]),
    ("binary", bytes(range(256)) * 4, [], ["spec.yaml", "UTF-8"]),
    ("huge", b"name: x\n" + b"#" * 1_500_000 + b"\n", [], ["spec.yaml", "too large"]),
    ("python tag", f"duration: !!python/object/apply:os.system ['touch {SENTINEL}']\n".encode(), [], ["spec.yaml:1", "python"]),
    # An error an option caused names the option, not the file (issue 9).
    ("--set nan", b"name: x\n", ["--set", "limits.w_max=.NaN"], ["--set limits.w_max=.NaN: limits.w_max"]),
    ("--set escape", b"name: x\n", ["--set", "name=../../outside"], ["--set name=../../outside: name"]),
    ("--seed negative", b"name: x\n", ["--seed", "-3"], ["--seed -3: seed"]),
]


@pytest.mark.slow
def test_bad_specs_through_a_real_process(tmp_path: Path) -> None:
    def one(case: tuple[str, bytes, list[str], list[str]]) -> tuple[str, Result, Path]:
        label, content, extra, _needles = case
        cwd = tmp_path / re.sub(r"\W", "_", label)
        cwd.mkdir()
        (cwd / SPEC).write_bytes(content)
        return label, invoke_subprocess(["run", SPEC, *extra], cwd, timeout=60), cwd

    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(one, SUBPROCESS_SAMPLE))
    for (label, result, cwd), case in zip(results, SUBPROCESS_SAMPLE, strict=True):
        assert_one_line(result, 2, ["trapctl: error: ", *case[3]])
        nothing_written(cwd)
    assert not SENTINEL.exists()


# Known gaps in trapctl/spec.py (not this issue's files): each test states the behaviour the
# issue asks for and fails today; the fix is in the issue-6 report. strict=True: once spec.py is
# fixed these XPASS, which fails the suite until the marker is removed.


def test_deeply_nested_yaml_exits_2(tmp_path: Path) -> None:
    (tmp_path / SPEC).write_text("name: " + "[" * 5000 + "]" * 5000 + "\n")
    assert_one_line(invoke(["validate", SPEC], tmp_path), 2, [SPEC])


@pytest.mark.parametrize("text", ["name: &a [*a]\n", "trajectory: &t {type: waypoints, points: [*t, *t]}\n"])
def test_recursive_alias_exits_2(tmp_path: Path, text: str) -> None:
    (tmp_path / SPEC).write_text(text)
    assert_one_line(invoke(["validate", SPEC], tmp_path), 2, [SPEC])


def _limited(memory_bytes: int) -> Any:
    def pre() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    return pre


def test_alias_bomb_is_refused_at_once(tmp_path: Path) -> None:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    (tmp_path / SPEC).write_text("\n".join(lines) + "\n")
    try:
        r = invoke_subprocess(["validate", SPEC], tmp_path, timeout=5, preexec_fn=_limited(2 << 30))
    except subprocess.TimeoutExpired:
        pytest.fail("validate of a 380-byte alias bomb did not finish in 5 s")
    assert_one_line(r, 2, [SPEC, "aliases expand to more than"])


def test_endless_input_is_refused_without_reading_it_all(tmp_path: Path) -> None:
    # /dev/zero never ends: a reader that checks the size after reading runs out of memory.
    # (Since issue 15 a device is refused before it is read at all; a large file still is
    # refused after MAX_SPEC_BYTES + 1 bytes.)
    r = invoke_subprocess(["validate", "/dev/zero"], tmp_path, timeout=30, preexec_fn=_limited(1 << 30))
    assert_one_line(r, 2, ["/dev/zero", "not a regular file"])
    with open(tmp_path / "big.yaml", "wb") as f:
        f.truncate(50_000_000)  # sparse: costs no disk
    r = invoke_subprocess(["validate", "big.yaml"], tmp_path, timeout=30, preexec_fn=_limited(1 << 30))
    assert_one_line(r, 2, ["big.yaml", "too large"])


NUMBER_LEAVES = [leaf for leaf in LEAVES if unwrap(leaf.annotation, ())[0] in (int, float)
                 or typing.get_origin(unwrap(leaf.annotation, ())[0]) is tuple]


@prop(60)
@given(leaf=st.sampled_from(NUMBER_LEAVES), word=st.sampled_from(BOOLEANS))
def test_a_boolean_is_no_number(work: Path, leaf: Leaf, word: str) -> None:
    ann, _ = unwrap(leaf.annotation, ())
    value = word if typing.get_origin(ann) is not tuple else "[" + ", ".join([word] + ["0.5"] * (len(typing.get_args(ann)) - 1)) + "]"
    spec = set_path(base_spec(leaf.tags), leaf.path, PLACEHOLDER)
    check_refused(BadSpec(spec_text(spec, {PLACEHOLDER: value}), (), (SPEC, leaf.dotted)), "validate", work)


@pytest.mark.parametrize("text, choice", [("trajectory: {radius: 2}\n", "circle"),
                                          ("controller: {k_v: 0.9}\n", "c2"), ("robot: {hold: foh}\n", "kinematic")])
def test_a_block_without_its_tag_names_the_choices(tmp_path: Path, text: str, choice: str) -> None:
    (tmp_path / SPEC).write_text(text)
    assert_one_line(invoke(["validate", SPEC], tmp_path), 2, [SPEC, text.split(":")[0], choice])


def test_validate_refuses_a_sample_time_the_log_cannot_time(tmp_path: Path) -> None:
    (tmp_path / SPEC).write_text("sample_time: 1.0e-10\nduration: 1.0e-9\nrobot: {model: kinematic}\n")
    assert_one_line(invoke(["validate", SPEC], tmp_path), 2, [SPEC, "sample_time"])


def test_a_sample_time_the_log_cannot_time_leaves_nothing(tmp_path: Path) -> None:
    # What holds today: the run is refused (exit 2) and nothing is left, not even runs/.
    (tmp_path / SPEC).write_text("sample_time: 1.0e-10\nduration: 1.0e-9\nrobot: {model: kinematic}\n")
    assert_one_line(invoke(["run", SPEC], tmp_path), 2, ["sample_time"])
    nothing_written(tmp_path)
    assert not (tmp_path / "runs").exists()


def test_the_message_stays_short_for_many_problems(tmp_path: Path) -> None:
    points = "[" + ", ".join(["[a, b]"] * 5_000) + "]"
    (tmp_path / SPEC).write_text(f"trajectory: {{type: waypoints, points: {points}}}\n")
    line = assert_one_line(invoke(["validate", SPEC], tmp_path), 2, [SPEC, "trajectory.points"])
    assert len(line) < 2000, len(line)


def test_an_internal_error_is_one_line_not_a_traceback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The safety net of the CLI's one handler: a bug is still one line and exit code 1.
    import trapctl.closedloop

    def broken(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("float division by zero\n  in a place that should not divide")

    monkeypatch.setattr(trapctl.closedloop, "simulate", broken)
    r = invoke(["run", str(ROOT / "configs" / "circle.yaml"), "--set", "duration=1"], tmp_path)
    assert_one_line(r, 1, ["internal error", "ZeroDivisionError", "float division by zero", "report"])
    nothing_written(tmp_path)
    assert not (tmp_path / "runs").exists()


# --- 2. random scenarios -------------------------------------------------------------------------
#
# random_spec draws one valid experiment from a numpy Generator: references within and far beyond
# admissibility, initial poses near and far, limits from 1e-6 to 1e3, k bounds up to the edges of
# (0, 1), both plants with noise, delay and perturbed dynamics, any seed. The controller block is
# drawn from the pydantic model itself (bounds read off the field constraints), so a variant that
# joins the Controller union is exercised with random parameters without touching this file.
# Experiment i of a variant uses the generator seeded [SEED, variant index, i]: a failure prints
# its spec, which reruns alone.


def controller_models() -> dict[str, type[BaseModel]]:
    """The built-in variants' models (a plugin's parameters are its own: tests/test_plugins.py)."""
    out: dict[str, type[BaseModel]] = {}
    for cls in typing_members("controller"):
        if cls is PluginController:
            continue
        (tag,) = typing.get_args(cls.model_fields["variant"].annotation)
        out[tag] = cls
    return out


VARIANTS = sorted(controller_models())


def _edge(bound: float, open_: bool, towards_above: bool) -> float:
    if not open_:
        return bound
    step = max(abs(bound), 1.0) * 1e-9
    return bound + step if towards_above else bound - step


def _random_number(rng: np.random.Generator, default: float, metadata: tuple[Any, ...], is_int: bool) -> float | int:
    lo, hi, lo_open, hi_open = bounds(metadata)
    if is_int:
        lo_i = int(lo) if math.isfinite(lo) else min(0, int(default))
        hi_i = int(min(hi, max(lo_i + 3, 2 * default + 1)))  # counts multiply the run time: keep them small
        return int(rng.integers(lo_i, hi_i + 1))
    u = rng.random()
    if u < 0.08 and math.isfinite(lo):
        return _edge(lo, lo_open, True)
    if u < 0.16 and math.isfinite(hi):
        return _edge(hi, hi_open, False)
    if math.isfinite(lo) and math.isfinite(hi) and hi - lo <= 10.0:
        return float(rng.uniform(_edge(lo, lo_open, True), _edge(hi, hi_open, False)))
    # Unbounded or wide: a log-uniform factor of up to 100 either way around the default.
    value = math.copysign((abs(default) or 1.0) * 10.0 ** rng.uniform(-2.0, 2.0), default or 1.0)
    if value < lo or (lo_open and value <= lo):
        value = _edge(lo, lo_open, True)
    if value > hi or (hi_open and value >= hi):
        value = _edge(hi, hi_open, False)
    return value


def _random_value(rng: np.random.Generator, annotation: Any, default: Any, metadata: tuple[Any, ...]) -> Any:
    annotation, metadata = unwrap(annotation, metadata)
    origin = typing.get_origin(annotation)
    if origin is Literal:
        choices = typing.get_args(annotation)
        return choices[int(rng.integers(len(choices)))]
    if annotation is bool:
        return bool(rng.integers(2))
    if annotation in (int, float):
        return _random_number(rng, default, metadata, annotation is int)
    if origin is tuple:
        values = [_random_value(rng, a, d, ()) for a, d in zip(typing.get_args(annotation), default, strict=True)]
        if rng.random() < 0.7:
            values.sort()  # ordered pairs such as [k_min, k_max] are the common valid case
        if len(values) == 2 and rng.random() < 0.1:
            values[1] = values[0]  # k_min == k_max is allowed
        return values
    return default  # nested models and anything else: the default


def random_controller(rng: np.random.Generator, variant: str) -> dict[str, Any]:
    model = controller_models()[variant]
    out: dict[str, Any] = {"variant": variant}
    for name, info in model.model_fields.items():
        if name == "variant" or info.is_required() or rng.random() < 0.3:
            continue
        out[name] = _random_value(rng, info.annotation, info.get_default(call_default_factory=True), tuple(info.metadata))
    if out.get("solver") == "slsqp":
        # scipy SLSQP costs ~10x the exact solver per sample (times the starts): a minority.
        if rng.random() < 0.8:
            out["solver"] = "exact"
        else:
            out["multistart"] = min(int(out.get("multistart", 0)), 1)
    return out


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(10.0 ** rng.uniform(math.log10(lo), math.log10(hi)))


def _point(rng: np.random.Generator, far: bool) -> list[float]:
    span = 1e3 if far else 5.0
    return [float(rng.uniform(-span, span)), float(rng.uniform(-span, span))]


def _random_trajectory(rng: np.random.Generator, v_max: float) -> dict[str, Any]:
    kind = ["circle", "square", "eight", "line", "waypoints"][int(rng.integers(5))]
    far = rng.random() < 0.05
    # Reference speeds within admissibility, at the limit, and far beyond it.
    if rng.random() < 0.3:
        speed = float(v_max * rng.choice([0.5, 0.99, 1.0, 2.0, 10.0]))
    else:
        speed = _log_uniform(rng, 0.01, 3.0)
    heading = float(rng.uniform(-20.0, 20.0))
    turn = "ccw" if rng.random() < 0.5 else "cw"
    if kind == "circle":
        return {"type": kind, "radius": _log_uniform(rng, 0.02, 50.0), "speed": speed,
                "start": _point(rng, far), "heading": heading, "direction": turn}
    if kind == "square":
        return {"type": kind, "side": _log_uniform(rng, 0.02, 20.0), "speed": speed,
                "start": _point(rng, far), "heading": heading, "direction": turn}
    if kind == "eight":
        return {"type": kind, "start": _point(rng, far), "amplitude_x": _log_uniform(rng, 0.02, 20.0),
                "amplitude_y": _log_uniform(rng, 0.02, 20.0), "period": _log_uniform(rng, 0.3, 300.0)}
    if kind == "line":
        return {"type": kind, "start": _point(rng, far), "heading": heading, "speed": speed}
    while True:
        points = [_point(rng, far) for _ in range(int(rng.integers(2, 7)))]
        loop = bool(rng.integers(2))
        closed = points + ([points[0]] if loop else [])
        if all(math.dist(a, b) > 1e-6 for a, b in zip(closed, closed[1:])):
            return {"type": kind, "points": points, "speed": speed, "loop": loop}


def _random_robot(rng: np.random.Generator) -> dict[str, Any]:
    far = rng.random() < 0.05
    pose = [*_point(rng, far), float(rng.uniform(-50.0, 50.0) if far else rng.uniform(-7.0, 7.0))]
    if rng.random() < 0.5:
        return {"model": "kinematic", "initial_pose": pose, "hold": "zoh" if rng.random() < 0.5 else "foh"}
    robot: dict[str, Any] = {"model": "pioneer3at", "initial_pose": pose}
    if rng.random() < 0.3:
        theta = [0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590]
        robot["dynamics"] = [t * float(rng.uniform(0.3, 3.0)) for t in theta]
    if rng.random() < 0.3:
        robot["v_limit"] = _log_uniform(rng, 0.05, 5.0)
        robot["w_limit"] = _log_uniform(rng, 0.05, 10.0)
    if rng.random() < 0.3:
        robot["substeps"] = int(rng.integers(1, 41))
    if rng.random() < 0.4:
        robot["delay_samples"] = int(rng.integers(0, 6))
    if rng.random() < 0.4:
        robot["noise"] = {"position_std": _log_uniform(rng, 1e-4, 0.5), "heading_std": _log_uniform(rng, 1e-4, 0.5)}
    return robot


def random_spec(rng: np.random.Generator, variant: str, max_duration: float = 3.0, max_samples: int = 60) -> dict[str, Any]:
    """One random experiment mapping for ``variant`` (may be invalid: callers validate and redraw)."""
    u = rng.random()
    T0 = 0.1 if u < 0.5 else float(rng.choice([0.05, 0.2, 0.5])) if u < 0.7 else _log_uniform(rng, 0.01, 1.0)
    duration = max(T0, min(float(rng.uniform(0.5, max_duration)), max_samples * T0))
    if rng.random() < 0.05:
        limits = {"v_max": float(rng.choice([1e-6, 1e3])), "w_max": float(rng.choice([1e-6, 1e3]))}
    else:
        limits = {"v_max": _log_uniform(rng, 0.01, 5.0), "w_max": _log_uniform(rng, 0.01, 10.0)}
    return {
        "name": f"random-{variant}",
        "sample_time": T0,
        "duration": duration,
        "limits": limits,
        "trajectory": _random_trajectory(rng, limits["v_max"]),
        "controller": random_controller(rng, variant),
        "robot": _random_robot(rng),
        "seed": int(rng.integers(0, 2**63 - 1)),
    }


def trace_problems(trace: Any) -> list[str]:
    """What is wrong with a Trace: lengths, non-finite values, limits, clipping, gain bounds."""
    from trapctl.trace import TRACE_ARRAYS

    exp = trace.experiment
    n = exp.n_samples + 1
    out: list[str] = []
    for name in TRACE_ARRAYS:
        a = getattr(trace, name)
        if a.shape != (n,):
            out.append(f"{name} has shape {a.shape}, expected ({n},)")
        elif a.dtype.kind == "f" and not np.isfinite(a).all():
            out.append(f"{name} is not finite at samples {np.flatnonzero(~np.isfinite(a))[:5].tolist()}")
    if out:
        return out
    v_max, w_max = exp.limits.v_max, exp.limits.w_max
    if np.abs(trace.v).max() > v_max:  # no tolerance: the applied command is clipped exactly
        out.append(f"|V| = {np.abs(trace.v).max()!r} > v_max = {v_max!r}")
    if np.abs(trace.w).max() > w_max:
        out.append(f"|W| = {np.abs(trace.w).max()!r} > w_max = {w_max!r}")
    if not (np.array_equal(trace.v, np.clip(trace.v_cmd, -v_max, v_max))
            and np.array_equal(trace.w, np.clip(trace.w_cmd, -w_max, w_max))):
        out.append("the applied command is not the clipped command")
    if not np.array_equal(trace.clipped, (trace.v != trace.v_cmd) | (trace.w != trace.w_cmd)):
        out.append("clipped does not mark exactly the clipped samples")
    if not np.array_equal(trace.t, np.arange(n) * exp.sample_time):
        out.append("t is not n·T0")
    if (trace.iterations < 0).any():
        out.append("negative solver iterations")
    if exp.controller.variant == "c1":
        k_min, k_max = exp.controller.k_bounds
        for k in ("k_v", "k_w"):
            g = getattr(trace, k)
            if g.min() < k_min or g.max() > k_max:
                out.append(f"{k} in [{g.min()!r}, {g.max()!r}] leaves the box [{k_min!r}, {k_max!r}]")
    return out


SEED = 20250601


def run_batch(variant: str, start: int, stop: int, max_duration: float, max_samples: int, seed: int = SEED) -> dict[str, Any]:
    """Simulate experiments start..stop-1 of ``variant``; report failures with their specs.

    Every 25th also goes through summary.json's encoding, every 250th through the MCAP log and
    back (an independent reader rebuilds the same Trace).
    """
    from trapctl.mcaplog import read_trace, write_trace
    from trapctl.runs import build_summary
    from trapctl.closedloop import simulate

    index = VARIANTS.index(variant)
    failures: list[str] = []
    samples = redrawn = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(start, stop):
            rng = np.random.default_rng([seed, index, i])
            while True:
                spec = random_spec(rng, variant, max_duration, max_samples)
                try:
                    exp = parse_spec(spec)
                    break
                except SpecError:
                    redrawn += 1
            samples += exp.n_samples + 1
            try:
                trace = simulate(exp)
                problems = trace_problems(trace)
                if not problems and i % 25 == 0:
                    json.dumps(build_summary(trace), allow_nan=False)
                if not problems and i % 250 == 0:
                    path = write_trace(trace, Path(tmp) / "r.mcap")
                    back = read_trace(path)
                    problems += [f"{k} differs after the MCAP round trip" for k, a in trace.arrays().items()
                                 if k != "solve_time" and not np.array_equal(a, getattr(back, k))]
            except Exception as exc:  # noqa: BLE001 - any exception is a finding, reported with its spec
                problems = [f"{type(exc).__name__}: {exc}"]
            if problems:
                failures.append(f"{variant} experiment {i}: {'; '.join(problems)}\n  spec: {json.dumps(spec)}")
                if len(failures) >= 5:
                    break
    return {"experiments": stop - start, "samples": samples, "redrawn": redrawn, "failures": failures}


def run_scenarios(variant: str, count: int, max_duration: float, max_samples: int, seed: int = SEED) -> dict[str, Any]:
    """``count`` experiments of ``variant`` split over the CPU cores (fork), or in this process."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    workers = min(2, os.cpu_count() or 1)
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return run_batch(variant, 0, count, max_duration, max_samples, seed)
    cut = [count * k // workers for k in range(workers + 1)]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        parts = list(pool.map(run_batch, [variant] * workers, cut[:-1], cut[1:],
                              [max_duration] * workers, [max_samples] * workers, [seed] * workers))
    return {"experiments": sum(p["experiments"] for p in parts), "samples": sum(p["samples"] for p in parts),
            "redrawn": sum(p["redrawn"] for p in parts), "failures": [f for p in parts for f in p["failures"]]}


# 10 000 experiments in the slow set, split over the variants by cost (below), and the first
# 150 of each variant in the default run (the same generator, the same checks: the property in a
# faster form; c1's first 20 only, ~1.5 s where 50 took 4 s of the 2-minute budget).
# The second slow test adds longer runs; TRAPCTL_SCENARIOS=N adds N short experiments per
# variant for a soak run (e.g. 100000 overnight).
# Issue 14: variants that run a solver over a preview every sample cost far more per experiment
# (nmpc and ltv-mpc ~0.5 s: IPOPT / OSQP; preview-gn ~30 ms): fixed counts each (default run,
# the 10 000 split, the second slow test's short and longer runs); the split of the 10 000 is
# over the other variants only, so their share is unchanged.
# c1 (~0.15 s an experiment: its per-sample NLP, slsqp with up to 64 starts among the draws)
# takes 500 of the 10 000 and the other fixed-law variants share the rest (~4 ms each), so the
# 10 000 cost ~1.5 minutes rather than ~4. The second slow test's extra short experiments
# repeated the 10 000 with another seed (another ~4 minutes of CI); they run on demand now
# (TRAPCTL_SCENARIOS=N, e.g. 100000 overnight), and its longer runs always.
COSTLY = {"nmpc": (8, 40, 60, 2), "ltv-mpc": (8, 40, 60, 2), "preview-gn": (150, 1000, 1000, 10)}
SLOW_C1 = 500
_CHEAP = [v for v in VARIANTS if v not in COSTLY and v != "c1"]
PER_VARIANT = math.ceil((10_000 - SLOW_C1) / len(_CHEAP))
FAST_PER_VARIANT = 150
SLOW_PER_VARIANT = int(os.environ.get("TRAPCTL_SCENARIOS", "0"))


FAST_C1 = 20


def _counts(variant: str) -> tuple[int, int, int, int]:
    if variant == "c1":
        return (FAST_C1, SLOW_C1, SLOW_PER_VARIANT, 10)  # 10 longer runs: ~3.4 s each
    if variant in COSTLY:
        fast, slow, more, longer = COSTLY[variant]
        return (fast, slow, more if "TRAPCTL_SCENARIOS" in os.environ else 0, longer)
    return (FAST_PER_VARIANT, PER_VARIANT, SLOW_PER_VARIANT, 20)


def test_the_slow_split_is_10000_experiments() -> None:
    assert sum(_counts(v)[1] for v in VARIANTS if v not in COSTLY) >= 10_000


@pytest.mark.parametrize("variant", VARIANTS)
def test_random_experiments_keep_the_limits_and_stay_finite(variant: str) -> None:
    count = _counts(variant)[0]
    report = run_scenarios(variant, count, max_duration=3.0, max_samples=60)
    assert report["experiments"] == count
    assert report["failures"] == [], "\n".join(report["failures"])


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_10000_random_experiments_keep_the_limits_and_stay_finite(variant: str) -> None:
    count = _counts(variant)[1]
    report = run_scenarios(variant, count, max_duration=3.0, max_samples=60)
    assert report["experiments"] == count
    assert report["failures"] == [], "\n".join(report["failures"])


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_random_experiments_more_and_longer(variant: str) -> None:
    _, _, more, longer_count = _counts(variant)
    if more:
        report = run_scenarios(variant, more, max_duration=3.0, max_samples=60, seed=SEED + 1)
        assert report["failures"] == [], "\n".join(report["failures"])
    longer = run_scenarios(variant, longer_count, max_duration=60.0, max_samples=600, seed=SEED + 2)
    assert longer["failures"] == [], "\n".join(longer["failures"])


def test_the_generator_covers_what_the_issue_lists() -> None:
    # The random scenarios must reach beyond admissibility, both plants, noise, delay, both
    # FOH and ZOH, every trajectory, and equal k bounds; else the test above proves little.
    seen: collections.Counter[str] = collections.Counter()
    for i in range(2000):
        variant = VARIANTS[i % len(VARIANTS)]
        spec = random_spec(np.random.default_rng([SEED, VARIANTS.index(variant), i]), variant)
        seen[spec["trajectory"]["type"]] += 1
        seen[spec["robot"]["model"]] += 1
        speed = spec["trajectory"].get("speed", 0.0)
        seen["beyond v_max" if speed > spec["limits"]["v_max"] else "within v_max"] += 1
        seen["noise"] += "noise" in spec["robot"]
        seen["delay"] += spec["robot"].get("delay_samples", 0) > 0
        seen[spec["robot"].get("hold", "")] += 1
        k = spec["controller"].get("k_bounds")
        seen["k_min == k_max"] += bool(k) and k[0] == k[1]
        seen["far start"] += abs(spec["robot"]["initial_pose"][0]) > 100
    for what in ["circle", "square", "eight", "line", "waypoints", "kinematic", "pioneer3at", "zoh", "foh",
                 "beyond v_max", "within v_max", "noise", "delay", "k_min == k_max", "far start"]:
        assert seen[what] >= 10, (what, seen)


@pytest.mark.parametrize("k_bounds", [[0.32, 0.999999999], [0.3217020128753311, 0.999999999]])
def test_c1_gains_stay_inside_the_box(k_bounds: list[float]) -> None:
    from trapctl.closedloop import simulate

    # A reference 10x faster than v_max: every sample is infeasible and takes the fallback.
    exp = parse_spec({"duration": 1, "limits": {"v_max": 0.1}, "trajectory": {"type": "line", "speed": 1.0},
                      "controller": {"variant": "c1", "k_bounds": k_bounds}, "robot": {"model": "kinematic"}})
    tr = simulate(exp)
    assert not tr.feasible.any()
    assert max(tr.k_v.max(), tr.k_w.max()) <= k_bounds[1] and min(tr.k_v.min(), tr.k_w.min()) >= k_bounds[0]


def test_c1_slsqp_with_equal_k_bounds() -> None:
    from trapctl.closedloop import simulate

    exp = parse_spec({"duration": 1.0, "controller": {"variant": "c1", "solver": "slsqp", "k_bounds": [0.95, 0.95]},
                      "robot": {"model": "kinematic"}})
    assert trace_problems(simulate(exp)) == []


# --- 3. writes: unwritable and full output locations ------------------------------------------

CIRCLE = ROOT / "configs" / "circle.yaml"


def test_unwritable_location_under_proc(tmp_path: Path) -> None:
    for out in ("/proc/trapctl-no-such/run", "/proc/self/trapctl-run"):
        r = invoke(["run", str(CIRCLE), "--set", "duration=1", "--out", out], tmp_path)
        assert_one_line(r, 1, ["trapctl: error: ", out, "cannot create"])
        assert not Path(out).exists()
    nothing_written(tmp_path)


def _file_size_limit(limit: int) -> Any:
    def pre() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit raise EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return pre


@pytest.mark.parametrize("limit, failing", [(100, "spec.yaml"), (700, "summary.json"), (20_000, "run.mcap")])
def test_a_full_disk_leaves_no_half_written_run(tmp_path: Path, limit: int, failing: str) -> None:
    # RLIMIT_FSIZE makes every write past `limit` bytes fail with EFBIG, like a full disk: first in
    # spec.yaml (~600 B), then in summary.json (~900 B), then midway through run.mcap.
    out = tmp_path / "new" / "parents" / "run"
    r = invoke_subprocess(["run", str(CIRCLE), "--set", "duration=20", "--out", str(out), "-q"], tmp_path,
                          preexec_fn=_file_size_limit(limit))
    line = assert_one_line(r, 1, ["trapctl: error: ", "File too large", "nothing was kept"])
    assert str(out) in line and failing in line and ".partial-" not in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "the run left files or folders behind"


def _can_mount_tmpfs(where: Path) -> bool:
    try:
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(where)], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return p.returncode == 0


def test_a_really_full_disk(tmp_path: Path) -> None:
    disk = tmp_path / "tiny"
    disk.mkdir()
    if not _can_mount_tmpfs(disk):
        pytest.skip("cannot mount a tmpfs here (needs root and CAP_SYS_ADMIN); the RLIMIT_FSIZE test covers it")
    try:
        r = invoke_subprocess(["run", str(CIRCLE), "--set", "duration=30", "--out", str(disk / "runs" / "r"), "-q"], tmp_path)
        line = assert_one_line(r, 1, ["trapctl: error: ", str(disk / "runs" / "r"), "No space left on device"])
        assert "nothing was kept" in line
        assert list(disk.iterdir()) == []
        # And the disk is usable again: a short run fits.
        r = invoke_subprocess(["run", str(CIRCLE), "--set", "duration=1", "--out", str(disk / "r"), "-q"], tmp_path)
        assert r.exit_code == 0, r.stderr
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=10)


# --- 4. determinism: two processes, same bytes, nothing of the host inside -----------------------

NOISY = """\
name: determinism
sample_time: 0.1
duration: 20
limits: {v_max: 0.55, w_max: 0.5}
trajectory: {type: square, side: 2.0, speed: 0.3, start: [1.0, 1.0]}
controller: {variant: c1}
robot:
  model: pioneer3at
  initial_pose: [0, 0, 0]
  delay_samples: 2
  noise: {position_std: 0.01, heading_std: 0.02}
seed: 12345
"""


def mcap_contents(path: Path) -> tuple[bytes, list[int]]:
    """Everything a reader sees in an MCAP file, decompressed: header, schemas, channels,
    messages, metadata, attachments; and every message and attachment time."""
    from mcap.reader import make_reader

    parts: list[bytes] = []
    times: list[int] = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        parts.append(json.dumps([reader.get_header().profile, reader.get_header().library]).encode())
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            parts += [schema.name.encode(), schema.data, channel.topic.encode(), json.dumps(channel.metadata).encode(), message.data]
            times += [message.log_time, message.publish_time]
        for record in reader.iter_metadata():
            parts.append(json.dumps([record.name, record.metadata]).encode())
        for att in reader.iter_attachments():
            parts += [att.name.encode(), att.media_type.encode(), att.data]
            times += [att.log_time, att.create_time]
    return b"\n".join(parts), times


def _numbers(obj: Any) -> Iterator[float]:
    if isinstance(obj, bool):
        return
    if isinstance(obj, (int, float)):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)


def test_same_spec_two_processes_same_bytes_and_nothing_of_the_host(tmp_path: Path) -> None:
    began = time.time()
    outs = []
    for k, hash_seed in ((1, "1"), (2, "2")):
        cwd = tmp_path / f"host-{k}"
        home = tmp_path / f"home-{k}"
        cwd.mkdir()
        home.mkdir()
        (cwd / SPEC).write_text(NOISY)
        env = subprocess_env(PYTHONHASHSEED=hash_seed, HOME=str(home), TZ=["UTC", "Asia/Kolkata"][k - 1],
                             LC_ALL="C.UTF-8", USER=f"user{k}")
        # One through an absolute --out, one into ./runs/ with an automatic name.
        args = ["run", SPEC, "-q"] + (["--out", str(cwd / "out")] if k == 1 else [])
        r = invoke_subprocess(args, cwd, env=env)
        assert r.exit_code == 0, r.stderr
        outs.append((cwd / r.stdout.strip()) if k == 2 else cwd / "out")
    ended = time.time()
    a, b = outs
    for name in ("run.mcap", "summary.json", "spec.yaml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "timing.json").read_bytes() != (b / "timing.json").read_bytes()  # wall clock lives there

    contents, times = mcap_contents(a / "run.mcap")
    blobs = {"run.mcap": (a / "run.mcap").read_bytes(), "run.mcap decompressed": contents,
             "summary.json": (a / "summary.json").read_bytes()}
    # Wall-clock text: dates and times of day of the runs, in the forms a program would write.
    # (No bare digit strings: an 8-digit date would turn up by chance among 100 000 floats.)
    stamps: set[str] = set()
    for t in range(int(began) - 1, int(ended) + 2):
        for tm in (time.gmtime(t), time.localtime(t)):
            stamps |= {time.strftime(fmt, tm) for fmt in ("%Y-%m-%d", "%Y/%m/%d", "%d/%m/%Y", "%H:%M:%S", "%Y%m%d-%H%M%S")}
    forbidden = {"host name": socket.gethostname(), "tmp dir": str(tmp_path), "cwd": str(a.parent),
                 "home": str(Path.home()), "repo": str(ROOT), "python": sys.prefix}
    forbidden |= {f"wall clock {s}": s for s in stamps}
    for what, needle in forbidden.items():
        if len(needle) < 5 or needle.startswith("localhost"):
            continue  # too short to mean anything (a host called "ci" would match any text)
        for label, blob in blobs.items():
            assert needle.encode() not in blob, f"{what} ({needle!r}) appears in {label}"
    summary_digits = blobs["summary.json"]
    for t in range(int(began) - 1, int(ended) + 2):
        assert time.strftime("%Y%m%d", time.gmtime(t)).encode() not in summary_digits
    # No epoch time as a number anywhere (s, ms, µs or ns), and every record time is simulated.
    epoch = [(began - 86400) * f for f in (1, 1e3, 1e6, 1e9)], [(ended + 86400) * f for f in (1, 1e3, 1e6, 1e9)]
    from mcap.reader import make_reader

    from trapctl import read_messages

    # Every message decoded, JSON and protobuf alike (protobuf with the file's own descriptors).
    values: list[Any] = [body for _topic, _t, body in read_messages(a / "run.mcap")]
    with open(a / "run.mcap", "rb") as f:
        reader = make_reader(f)
        values += [{k: json.loads(v) for k, v in r.metadata.items() if k != "trapctl.topic_prefix"} for r in reader.iter_metadata()]
    values.append(json.loads(summary_digits))
    for value in values:
        for x in _numbers(value):
            assert not any(lo <= abs(x) <= hi for lo, hi in zip(*epoch, strict=True)), f"{x!r} looks like a wall-clock time"
    duration_ns = 20 * 10**9
    assert times and all(0 <= t <= duration_ns for t in times), "a record time that is not simulated time"
    summary = json.loads((a / "summary.json").read_text())
    assert not {"started_utc", "run_wall_time_s", "solve_time_median_s"} & set(summary)


# --- 5. long runs --------------------------------------------------------------------------------

LONG = """\
name: long-circle
sample_time: 0.1
duration: 3600
limits: {v_max: 0.55, w_max: 0.5}
trajectory: {type: circle, radius: 1.5, speed: 0.3, start: [1.0, 0.5]}
controller: {variant: c1}
robot: {model: kinematic, initial_pose: [0, 0, 0]}
"""


# Measures the peak RSS of its child from a small process: a child forked from pytest (hundreds
# of MB by now) would inherit pytest's high-water mark into its own ru_maxrss until it execs.
_MEASURE = """
import os, subprocess, sys
p = subprocess.Popen(sys.argv[2:])
_pid, status, usage = os.wait4(p.pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_measured(args: list[str], cwd: Path, timeout: float = 300) -> tuple[int, str, str, int]:
    """Run ``python -m trapctl ARGS``; (exit code, stdout, stderr, peak RSS in bytes of that
    process alone)."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "rss"
        p = subprocess.run([sys.executable, "-c", _MEASURE, str(report), sys.executable, "-m", "trapctl", *args],
                           cwd=cwd, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                           env=subprocess_env(), timeout=timeout)
        rss = int(report.read_text()) * (1 if sys.platform == "darwin" else 1024)
    return p.returncode, p.stdout, p.stderr, rss


@pytest.mark.parametrize("minutes", [pytest.param(60, marks=pytest.mark.slow), 15])
def test_an_hour_of_circles_with_c1(tmp_path: Path, minutes: int) -> None:
    """3 600 s, ~115 laps: θ passes ±π hundreds of times. No W spike, the error stays settled
    (it does not creep up lap after lap), θ stays unwrapped, memory stays bounded. The default
    run checks the same on a quarter of an hour (~29 laps); the slow set, the hour."""
    from trapctl.mcaplog import read_trace

    (tmp_path / SPEC).write_text(LONG.replace("duration: 3600", f"duration: {minutes * 60}"))
    code, _out, err, rss = run_measured(["run", SPEC, "--out", "long", "-q"], tmp_path)
    assert code == 0, err
    assert rss < 250 * 2**20, f"peak RSS {rss / 2**20:.0f} MB"
    tr = read_trace(tmp_path / "long" / "run.mcap")
    assert len(tr) == minutes * 600 + 1
    laps = (tr.theta_ref[-1] - tr.theta_ref[0]) / (2 * math.pi)
    assert laps > 100 * minutes / 60
    settled = tr.t >= 60.0
    # The circle needs W_ref = 0.2 rad/s: after settling, W follows it exactly — a wrap glitch
    # would be a spike of 2π/T0 ≈ 63 rad/s, clipped to the 0.5 rad/s limit.
    assert np.abs(tr.w - tr.w_ref)[settled].max() < 1e-6
    assert np.abs(np.diff(tr.w[settled])).max() < 1e-6
    assert np.abs(tr.v - tr.v_ref)[settled].max() < 1e-4
    assert not tr.clipped[settled].any() and tr.feasible.all()
    e = tr.e_norm
    first = e[(tr.t >= 60) & (tr.t < 600)].max()
    assert first < 1e-3
    for start in range(600, minutes * 60, 300):  # every later five minutes: no worse than the first ten
        window = e[(tr.t >= start) & (tr.t < start + 300)].max()
        assert window <= first * (1 + 1e-6) + 1e-12, (start, window, first)
    assert np.abs(tr.e_theta[settled]).max() < 1e-3
    # The heading is integrated, never wrapped: after ~115 laps it is ~720 rad, like θ_ref.
    assert abs(tr.theta[-1] - tr.theta_ref[-1]) < 1e-3 and tr.theta_ref[-1] > 700 * minutes / 60


# --- 6. no surprises from a spec -----------------------------------------------------------------


def test_the_package_never_uses_an_unsafe_yaml_loader() -> None:
    unsafe = re.compile(r"yaml\.(load|load_all|unsafe_load|full_load)\s*\(|Loader\s*=\s*yaml\.(Loader|UnsafeLoader|FullLoader)|yaml\.Loader\b")
    hits = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p in sorted((ROOT / "trapctl").rglob("*.py"))
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if unsafe.search(line)]
    assert hits == []


@pytest.mark.slow  # several processes (~3 s)
def test_a_python_tag_does_not_run(tmp_path: Path) -> None:
    # The side effect would create `marker`; the spec is refused and the file never appears,
    # in the file, through --set, in validate, run and compare.
    marker = tmp_path / "marker"
    (tmp_path / SPEC).write_text(f"name: !!python/object/apply:os.system ['touch {marker}']\n")
    (tmp_path / "ok.yaml").write_text("duration: 1\nrobot: {model: kinematic}\n")
    attempts = [
        ["run", SPEC], ["validate", SPEC], ["compare", SPEC, "--controllers", "c1", "--no-plots"],
        ["run", "ok.yaml", "--set", f"name=!!python/object/apply:os.system ['touch {marker}']"],
        ["run", "ok.yaml", "--set", f"duration=!!python/object/apply:subprocess.check_call [['touch', '{marker}']]"],
    ]
    for args in attempts:
        r = invoke_subprocess(args, tmp_path, timeout=60)
        assert_one_line(r, 2, ["trapctl: error: "])
    assert not marker.exists(), "a spec ran code"
    nothing_written(tmp_path)


@prop(300)
@given(name=st.text(max_size=70) | bad_names() | st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", fullmatch=True))
def test_a_name_either_is_refused_or_stays_one_folder_inside_the_output(name: str) -> None:
    from datetime import datetime, timezone

    from trapctl.runs import PARTIAL_PREFIX, run_folder_name

    try:
        exp = parse_spec({"name": name, "duration": 1})
    except SpecError as exc:
        assert "name" in str(exc)
        return
    root = Path("/runs-root")
    for folder in (run_folder_name(exp, datetime.now(timezone.utc)), f"{PARTIAL_PREFIX}{exp.name}-0123abcd"):
        assert "/" not in folder and "\\" not in folder and folder not in (".", "..") and "\x00" not in folder
        assert (root / folder).parent == root and Path(os.path.normpath(root / folder)).parent == root
    # An independent statement of the rule, so that loosening spec.py's pattern fails here.
    assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", exp.name)


@pytest.mark.parametrize("how", ["file", "--set"])
@pytest.mark.parametrize("name", ["../escape", "../../tmp/escape", "a/../../escape", "/tmp/escape", "..", "sub/dir"])
def test_a_run_name_cannot_escape_the_output_folder(tmp_path: Path, how: str, name: str) -> None:
    base = tmp_path / "base"
    base.mkdir()
    if how == "file":
        (base / SPEC).write_text(f"name: {json.dumps(name)}\nduration: 1\n")
        args = ["run", SPEC]
    else:
        (base / SPEC).write_text("duration: 1\n")
        args = ["run", SPEC, "--set", f"name={name}"]
    assert_one_line(invoke(args, base), 2, ["name"])
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["base", SPEC]
