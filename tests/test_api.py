"""The public Python API (issue 9, item 1): names, semantics, and the documented example.

The example of the Python API page (docs/api.md) is run as a user meets it: extracted from the
page and run by a fresh interpreter in a temporary folder, twice.
"""

from __future__ import annotations

import inspect as pyinspect
import json
import pkgutil
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import trapctl
from trapctl.trace import TRACE_ARRAYS

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "configs" / "circle.yaml"
API_FUNCTIONS = ("load_spec", "override", "simulate", "compute_metrics", "summarize", "run",
                 "write_run", "read_trace", "plot_run", "verify_run")


def fresh(code: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=120)


# --- names ---------------------------------------------------------------------------------


def test_from_trapctl_import_simulate_is_the_function_in_a_fresh_interpreter() -> None:
    # On main this raised RecursionError, and after `import trapctl.simulate` it gave the module.
    code = (
        "import types\n"
        "from trapctl import simulate, Trace, load_spec\n"
        "assert isinstance(simulate, types.FunctionType), simulate\n"
        "import trapctl.closedloop, trapctl.runs, trapctl.compare, trapctl.plots\n"
        "from trapctl import simulate as again\n"
        "import trapctl\n"
        "assert isinstance(again, types.FunctionType) and isinstance(trapctl.simulate, types.FunctionType)\n"
        "assert isinstance(Trace, type) and Trace.__name__ == 'Trace'\n"
        "print('ok')\n"
    )
    p = fresh(code)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_no_public_name_is_a_module_even_after_every_module_is_imported() -> None:
    submodules = {m.name for m in pkgutil.walk_packages(trapctl.__path__)}
    names = [n for n in trapctl.__all__ if n != "__version__"]
    assert set(API_FUNCTIONS) <= set(names)
    # a module and a public name never share a spelling on the package
    assert not {n.split(".")[-1] for n in submodules} & set(names)
    code = (
        "import importlib, pkgutil, types, trapctl\n"
        "for m in pkgutil.walk_packages(trapctl.__path__, 'trapctl.'):\n"
        "    importlib.import_module(m.name)\n"
        "bad = [n for n in trapctl.__all__ if isinstance(getattr(trapctl, n), types.ModuleType)]\n"
        "print(bad)\n"
    )
    p = fresh(code)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr


def test_nothing_imports_the_old_simulate_module() -> None:
    # The closed loop is trapctl.closedloop; a branch written before the rename that still
    # imports trapctl.simulate fails only where that import runs, so look for it everywhere.
    old = re.compile(r"^\s*(from trapctl\.simulate import|import trapctl\.simulate\b)|trapctl\.simulate\.simulate",
                     re.M)
    offenders = [str(p.relative_to(ROOT)) for d in ("trapctl", "tests", "bench") for p in (ROOT / d).rglob("*.py")
                 if old.search(p.read_text(encoding="utf-8"))]
    assert offenders == []


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no_such_thing"):
        trapctl.no_such_thing  # noqa: B018
    assert set(API_FUNCTIONS) <= set(dir(trapctl))


@pytest.mark.parametrize("name", API_FUNCTIONS)
def test_api_functions_have_numpydoc_docstrings(name: str) -> None:
    fn = getattr(trapctl, name)
    assert isinstance(fn, types.FunctionType)
    doc = pyinspect.getdoc(fn) or ""
    params = [p for p in pyinspect.signature(fn).parameters]
    assert doc.splitlines()[0].endswith((".", ":")) or len(doc.splitlines()[0]) > 20
    if name in ("summarize", "write_run"):  # short forms that refer to their twin
        return
    assert "Parameters\n----------" in doc and "Returns\n-------" in doc, name
    for p in params:
        assert re.search(rf"^{p}\b", doc, re.M), f"{name}: parameter {p} is not documented"


# --- semantics -----------------------------------------------------------------------------


def test_load_spec_from_a_path_or_a_mapping_with_overrides() -> None:
    import yaml

    from_file = trapctl.load_spec(CIRCLE, ["duration=30", "trajectory.radius=2.0"])
    mapping = yaml.safe_load(CIRCLE.read_text())
    from_dict = trapctl.load_spec(mapping, {"duration": 30, "trajectory.radius": 2.0})
    assert from_file == from_dict
    assert from_file.duration == 30.0 and from_file.trajectory.radius == 2.0
    assert trapctl.load_spec(str(CIRCLE)) == trapctl.load_spec(mapping)
    # override() is --set on an experiment: same result, the original is unchanged
    base = trapctl.load_spec(CIRCLE)
    assert trapctl.override(base, ["duration=30", "trajectory.radius=2.0"]) == from_file
    assert base.duration == 90.0
    # switching a block's variant on a resolved experiment starts it from the new defaults
    c2 = trapctl.override(base, ["controller.variant=c2"])
    assert c2.controller.variant == "c2" and c2.controller.k_v == 0.94 and c2.trajectory == base.trajectory
    # a mapping takes the defaults for what it leaves out
    assert trapctl.load_spec({}) == trapctl.parse_spec({})


def test_bad_specs_and_overrides_raise_spec_error() -> None:
    with pytest.raises(trapctl.SpecError, match="duration"):
        trapctl.load_spec({"duration": "abc"})
    with pytest.raises(trapctl.SpecError, match=r"^override duration=-1: duration"):
        trapctl.load_spec(CIRCLE, {"duration": -1})  # the override is named, not the file
    with pytest.raises(trapctl.SpecError, match="path.to.field=value"):
        trapctl.override(trapctl.load_spec({}), ["duration"])
    with pytest.raises(ValueError):  # SpecError is a ValueError (python-control's habit)
        trapctl.load_spec(ROOT / "no-such-spec.yaml")
    with pytest.raises(trapctl.SpecError, match="path or a mapping"):
        trapctl.load_spec(42)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        trapctl.simulate(trapctl.load_spec({}), every=3)  # type: ignore[call-arg]


def test_simulate_write_run_read_trace_round_trip(tmp_path: Path) -> None:
    exp = trapctl.load_spec(CIRCLE, {"duration": 5, "controller.variant": "c2"})
    trace = trapctl.simulate(exp)
    assert len(trace) == 51 and trace.experiment.controller.variant == "c2"
    result = trapctl.write_run(trace, tmp_path / "a")
    assert result.path == tmp_path / "a" and result.trace is trace
    stored = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert stored == trapctl.summarize(trace) == result.summary
    metrics = trapctl.compute_metrics(trace)
    assert {k: stored[k] for k in metrics} == metrics
    # ISE by its definition, eq. (28)
    assert metrics["ise"] == pytest.approx(0.1 * float(np.sum(trace.e_x ** 2 + trace.e_y ** 2)), rel=1e-12)
    back = trapctl.read_trace(tmp_path / "a")
    for name in TRACE_ARRAYS:
        if name != "solve_time":  # wall clock: never logged
            assert np.array_equal(getattr(back, name), getattr(trace, name)), name
    assert back.experiment == exp
    assert np.array_equal(trapctl.read_trace(tmp_path / "a" / "run.mcap").x, trace.x)
    # run() simulates and writes the same bytes as write_run() of the same experiment
    again = trapctl.run(exp, tmp_path / "b")
    for name in ("run.mcap", "summary.json", "spec.yaml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert "simulate_wall_time_s" in again.timing and "simulate_wall_time_s" not in result.timing
    with pytest.raises(trapctl.OutputError, match="already exists"):
        trapctl.write_run(trace, tmp_path / "a")
    with pytest.raises(trapctl.LogError):
        trapctl.read_trace(tmp_path / "nothing-here.mcap")


# --- the documentation's example, as a user runs it --------------------------------------------


def api_page_example() -> str:
    """The first python block of the Python API page (docs/api.md)."""
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "the Python API page has no python example"
    return blocks[0]


@pytest.mark.slow  # a fresh interpreter (~5 s); the in-process API tests stay in the default run
def test_api_page_example_runs_in_a_fresh_interpreter(tmp_path: Path) -> None:
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    p = fresh(api_page_example(), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    # what the example says it does: a run folder, its figures, and a trace read back
    (folder,) = [d for d in (tmp_path / "runs").iterdir()]
    files = {f.name for f in folder.iterdir()}
    assert {"run.mcap", "summary.json", "spec.yaml", "timing.json"} <= files
    assert {"paths.png", "errors.png", "velocities.png", "gains.png"} <= files  # plot_run
    assert "ISE" in p.stdout
    # ... and runs again as written, over its own earlier output
    again = fresh(api_page_example(), cwd=tmp_path)
    assert again.returncode == 0 and again.stderr == "", again.stderr
