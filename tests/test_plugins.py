"""Controllers from outside trapctl: file targets (``variant: custom``) in this process, and the
example package ``examples/pure-pursuit`` installed for real (pip, no build isolation) into a
folder on PYTHONPATH, exercised through the command line as a user would."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import in_process

from trapctl import plugins
from trapctl.closedloop import simulate
from trapctl.errors import SpecError
from trapctl.metrics import ise
from trapctl.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pure-pursuit"


def write_plugin(folder: Path, body: str, name: str = "my_ctrl.py") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(body))
    return path


def custom_spec(folder: Path, cls: str, params: dict | None = None, **fields) -> Path:
    spec = {
        "name": "mine",
        "duration": fields.pop("duration", 5.0),
        "trajectory": fields.pop("trajectory", {"type": "circle"}),
        "robot": fields.pop("robot", {"model": "kinematic"}),
        "controller": {"variant": "custom", "target": f"my_ctrl.py:{cls}", "params": params or {}},
        **fields,
    }
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


FEEDFORWARD = """
    from pydantic import BaseModel
    from trapctl.controllers import Command

    class Params(BaseModel):
        scale: float = 1.0

    class FeedForward:
        '''The reference's own (V_ref, W_ref), scaled.'''
        Params = Params
        seen = []

        def __init__(self, setup):
            self.setup = setup
            FeedForward.seen = []

        def step(self, n, x, y, theta):
            s = self.setup
            FeedForward.seen.append((n, s.reference.t[n], s.sent.v[:n].copy(), s.sent.w[:n].copy()))
            k = s.params.scale
            return Command(k * float(s.reference.v[n]), k * float(s.reference.w[n]), iterations=3)

    class Pair(FeedForward):
        def step(self, n, x, y, theta):
            return (float(self.setup.reference.v[n]), float(self.setup.reference.w[n]))
"""


def test_feedforward_from_the_reference_pose_tracks_a_circle_exactly(tmp_path: Path) -> None:
    """Independent truth: a unicycle started on the circle and driven with its (V_ref, W_ref)
    under a zero-order hold moves on the circle exactly (closed form), so the ISE is rounding."""
    write_plugin(tmp_path, FEEDFORWARD)
    for cls in ("FeedForward", "Pair"):
        exp = load_spec(custom_spec(tmp_path, cls, robot={"model": "kinematic", "initial_pose": [1.0, 0.5, 0.0]}))
        trace = simulate(exp)
        assert ise(trace) < 1e-20, cls
        assert trace.clipped.sum() == 0
    # The diagnostics a plugin returns reach the trace; its step time is measured when it gives none.
    assert set(trace.iterations.tolist()) == {0}  # Pair returns a bare pair
    exp = load_spec(custom_spec(tmp_path, "FeedForward"))
    trace = simulate(exp)
    assert set(trace.iterations.tolist()) == {3} and np.all(trace.solve_time > 0)


def test_setup_gives_time_and_the_commands_already_sent_and_the_saturator_clips(tmp_path: Path) -> None:
    write_plugin(tmp_path, FEEDFORWARD)
    exp = load_spec(custom_spec(tmp_path, "FeedForward", {"scale": 5.0}, limits={"v_max": 0.5, "w_max": 0.3}))
    trace = simulate(exp)
    cls = plugins.load_target(exp.controller.target).obj
    assert len(cls.seen) == exp.n_samples + 1
    for n, t, v_sent, w_sent in cls.seen:
        assert t == trace.t[n]
        # Before step(n), the applied (clipped) commands of every earlier sample are there.
        assert np.array_equal(v_sent, trace.v[:n]) and np.array_equal(w_sent, trace.w[:n])
    # 5 × 0.3 m/s = 1.5 > 0.5 and 5 × 0.2 rad/s = 1 > 0.3: every sample is clipped to the box.
    assert trace.clipped.all()
    assert np.all(trace.v == 0.5) and np.all(trace.w == 0.3)


def test_spec_records_the_file_and_its_hash_and_refuses_a_changed_file(tmp_path: Path) -> None:
    plugin = write_plugin(tmp_path, FEEDFORWARD)
    spec = custom_spec(tmp_path, "FeedForward", {"scale": 0.5})
    r = in_process(["run", str(spec), "--out", str(tmp_path / "run")], tmp_path)
    assert r.exit_code == 0, r.stderr
    recorded = yaml.safe_load((tmp_path / "run" / "spec.yaml").read_text())["controller"]
    assert recorded["target"] == f"{plugin.resolve()}:FeedForward"
    assert recorded["sha256"] == plugins.file_sha256(plugin)
    assert recorded["params"] == {"scale": 0.5}  # defaults filled in, the value kept
    # Rerun from the folder's own spec: the same numbers and the same log bytes.
    r = in_process(["run", str(tmp_path / "run" / "spec.yaml"), "--out", str(tmp_path / "again")], tmp_path)
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "run" / "run.mcap").read_bytes() == (tmp_path / "again" / "run.mcap").read_bytes()
    assert in_process(["inspect", str(tmp_path / "run")], tmp_path).exit_code == 0
    # The file changes: the recorded spec no longer says what would run.
    plugin.write_text(plugin.read_text() + "\n# edited\n")
    r = in_process(["run", str(tmp_path / "run" / "spec.yaml"), "--out", str(tmp_path / "third")], tmp_path)
    assert r.exit_code == 2
    assert "controller.target" in r.stderr and "changed since" in r.stderr and "remove sha256" in r.stderr
    assert not (tmp_path / "third").exists()


BROKEN = {
    "import error": (
        "import not_a_module_anywhere\n",
        "Ctl",
        1,
        ["my_ctrl.py", "ModuleNotFoundError", "not_a_module_anywhere"],
    ),
    "no such class": ("x = 1\n", "Ctl", 1, ["no attribute 'Ctl'"]),
    "raises in step": (
        "class Ctl:\n    def __init__(self, s): pass\n    def step(self, n, x, y, th):\n"
        "        if n == 7: raise ZeroDivisionError('boom')\n        return (0.1, 0.0)\n",
        "Ctl",
        1,
        ["controller custom", "sample 7", "ZeroDivisionError: boom"],
    ),
    "nan": (
        "class Ctl:\n    def __init__(self, s): pass\n    def step(self, n, x, y, th):\n"
        "        return (float('nan') if n == 3 else 0.1, 0.0)\n",
        "Ctl",
        1,
        ["sample 3", "non-finite"],
    ),
    "wrong type": (
        "class Ctl:\n    def __init__(self, s): pass\n    def step(self, n, x, y, th):\n        return 'fast'\n",
        "Ctl",
        1,
        ["sample 0", "returned str", "Command or a (V, W) pair"],
    ),
    "no step": ("class Ctl:\n    def __init__(self, s): pass\n", "Ctl", 1, ["no step(n, x, y, theta) method"]),
    "fails to build": (
        "class Ctl:\n    def __init__(self, s): raise KeyError('gain')\n",
        "Ctl",
        1,
        ["building it failed", "KeyError"],
    ),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_a_failing_plugin_is_one_line_exit_1_and_leaves_no_folder(tmp_path: Path, case: str) -> None:
    body, cls, code, needles = BROKEN[case]
    (tmp_path / "my_ctrl.py").write_text(body)
    spec = custom_spec(tmp_path, cls)
    r = in_process(["run", str(spec), "--out", str(tmp_path / "out")], tmp_path)
    assert r.exit_code == code, (r.exit_code, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".*out*"))


@pytest.mark.parametrize(
    "controller, field, words",
    [
        (
            {"variant": "custom", "target": "my_ctrl.py:FeedForward", "params": {"scale": "big"}},
            "controller.params.scale",
            "expected a number",
        ),
        (
            {"variant": "custom", "target": "my_ctrl.py:FeedForward", "params": {"gain": 1}},
            "controller.params.gain",
            "unknown key",
        ),
        ({"variant": "custom", "target": "nowhere.py:X"}, "controller.target", "no such file"),
        ({"variant": "custom", "target": "no-colon"}, "controller.target", "module:Class"),
        ({"variant": "custom"}, "controller.target", "custom needs a target"),
        ({"variant": "mine"}, "controller", "unknown variant 'mine'"),
    ],
)
def test_a_plugin_spec_that_does_not_validate_is_exit_2_naming_the_field(
    tmp_path: Path, controller: dict, field: str, words: str
) -> None:
    write_plugin(tmp_path, FEEDFORWARD.replace("class Params(BaseModel):", "class Params(BaseModel, extra='forbid'):"))
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump({"duration": 2.0, "controller": controller}))
    r = in_process(["validate", str(tmp_path / "spec.yaml")], tmp_path)
    assert r.exit_code == 2, r.stderr
    assert f"{field}: " in r.stderr and words in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_module_target_and_the_built_ins_door(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``package.module:Class`` from sys.path; a plugin cannot take a built-in's name."""
    write_plugin(tmp_path, FEEDFORWARD, name="ff_mod.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    exp = parse_spec({"duration": 2.0, "controller": {"variant": "custom", "target": "ff_mod:Pair"}})
    assert exp.controller.sha256 is None and exp.controller.target == "ff_mod:Pair"
    assert len(simulate(exp).t) == 21
    from trapctl.controllers import register

    with pytest.raises(ValueError, match="not a built-in variant"):
        register("mine")


def test_a_failing_plugin_in_a_sweep_is_an_error_row(tmp_path: Path) -> None:
    write_plugin(
        tmp_path,
        "class Ctl:\n    def __init__(self, s): self.s = s\n    def step(self, n, x, y, th):\n"
        "        if self.s.v_max < 0.4 and n == 2: raise RuntimeError('too slow')\n        return (0.2, 0.0)\n",
    )
    custom_spec(tmp_path, "Ctl")
    (tmp_path / "sweep.yaml").write_text(
        "name: s\nbase: spec.yaml\ncontrollers: [c2, custom]\ngrid:\n  limits.v_max: [0.3, 0.5]\n"
    )
    r = in_process(["sweep", str(tmp_path / "sweep.yaml"), "--out", str(tmp_path / "sw"), "--workers", "1"], tmp_path)
    rows = (tmp_path / "sw" / "results.csv").read_text().splitlines()
    header = rows[0].split(",")
    status = {
        (row.split(",")[header.index("controller")], row.split(",")[header.index("limits.v_max")]): row
        for row in rows[1:]
    }
    assert len(status) == 4, r.stderr
    bad = status[("custom", "0.3")]
    assert ",error," in bad and "sample 2" in bad and "too slow" in bad
    assert ",ok," in status[("custom", "0.5")] and ",ok," in status[("c2", "0.3")]


# --- the example package, installed ---------------------------------------------------------


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, str], Path]]:
    """examples/pure-pursuit installed by pip into a folder, and the environment that sees it."""
    site = tmp_path_factory.mktemp("site")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(site),
            str(EXAMPLE),
        ],
        check=True,
        capture_output=True,
        cwd=site,
    )
    env = {**os.environ, "PYTHONPATH": str(site), "COLUMNS": "200"}
    yield env, tmp_path_factory.mktemp("work")


def trapctl(env: dict[str, str], cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "trapctl", *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=600
    )


def test_the_installed_plugin_is_listed_and_validated(installed: tuple[dict[str, str], Path]) -> None:
    env, work = installed
    help_text = " ".join(trapctl(env, work, "--help").stdout.split())
    # --help reads no distribution's metadata: it sends to `trapctl schema`, which lists the plugin.
    assert "installed plugins (`trapctl schema` lists them)" in help_text and "pure-pursuit" not in help_text
    schema = json.loads(trapctl(env, work, "schema").stdout)
    entry = schema["$defs"]["Plugin_pure-pursuit"]
    assert set(entry["properties"]["params"]["properties"]) == {"lookahead", "speed_gain", "horizon"}
    (work / "pp.yaml").write_text("duration: 3\ncontroller: {variant: pure-pursuit}\n")
    (work / "bad.yaml").write_text("duration: 3\ncontroller: {variant: pure-pursuit, params: {lookahead: -1}}\n")
    assert trapctl(env, work, "validate", "pp.yaml").returncode == 0
    r = trapctl(env, work, "validate", "bad.yaml")
    assert r.returncode == 2 and "controller.params.lookahead: must be greater than 0" in r.stderr, r.stderr
    # Without the package on the path the variant is unknown, and the message says what exists.
    bare = {k: v for k, v in env.items() if k != "PYTHONPATH"}
    r = trapctl(bare, work, "validate", "pp.yaml")
    assert r.returncode == 2 and "unknown variant 'pure-pursuit'" in r.stderr


@pytest.mark.slow  # about 15 s: the whole-run optimum and a sweep on two processes
def test_the_installed_plugin_runs_through_compare_with_the_bound_and_a_sweep(
    installed: tuple[dict[str, str], Path],
) -> None:
    pytest.importorskip("casadi")
    env, work = installed
    (work / "e.yaml").write_text("name: e\nduration: 20\ntrajectory: {type: eight}\nrobot: {model: kinematic}\n")
    r = trapctl(env, work, "compare", "e.yaml", "--controllers", "c1,c2,pure-pursuit", "--bound", "--out", "cmp")
    assert r.returncode == 0, r.stderr
    table = json.loads((work / "cmp" / "comparison.json").read_text())
    rows = {row["controller"]: row for row in table["rows"]}
    assert set(rows) == {"c1", "c2", "pure-pursuit"}
    # Every run is a feasible point of the whole-run problem: none lies below the best known
    # optimum, nor below the certified lower bound under it.
    opt = table["optimum"]
    assert opt["lower_bound"] <= opt["ise"]
    for row in rows.values():
        assert row["ise"] >= opt["ise"] * (1 - 1e-9) and row["gap_to_optimum"] >= -1e-9
    assert rows["pure-pursuit"]["optimum_ise"] == opt["ise"]
    (work / "sw.yaml").write_text(
        "name: sw\nbase: e.yaml\ncontrollers: [c2, pure-pursuit, {variant: pure-pursuit, params: {lookahead: 1.2}}]\n"
        "grid:\n  limits.w_max: [0.3, 0.5]\n"
    )
    r = trapctl(env, work, "sweep", "sw.yaml", "--out", "sw", "--workers", "2")
    assert r.returncode == 0, r.stderr
    lines = (work / "sw" / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    got = sorted(
        (row.split(",")[header.index("controller")], row.split(",")[header.index("status")]) for row in lines[1:]
    )
    assert got == sorted([(c, "ok") for c in ("c2", "pure-pursuit", "pure-pursuit-2") for _ in range(2)])
    ises = {row.split(",")[header.index("controller")]: float(row.split(",")[header.index("ise")]) for row in lines[1:]}
    assert math.isfinite(ises["pure-pursuit"]) and ises["pure-pursuit"] != ises["pure-pursuit-2"]


@pytest.mark.slow
def test_the_installed_plugin_runs_on_ray(installed: tuple[dict[str, str], Path]) -> None:
    pytest.importorskip("ray")
    env, work = installed
    (work / "r.yaml").write_text(
        "name: r\nduration: 5\ncontroller: {variant: pure-pursuit}\nrobot: {model: kinematic}\n"
    )
    (work / "rs.yaml").write_text(
        "name: rs\nbase: r.yaml\ncontrollers: [c2, pure-pursuit]\ngrid:\n  limits.v_max: [0.4, 0.5]\n"
    )
    r = trapctl(env, work, "sweep", "rs.yaml", "--out", "rs", "--executor", "ray", "--workers", "2")
    assert r.returncode == 0, r.stderr
    lines = (work / "rs" / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert sorted(row.split(",")[header.index("status")] for row in lines[1:]) == ["ok"] * 4


def test_spec_error_for_a_plugin_is_a_spec_error() -> None:
    with pytest.raises(SpecError, match="controller: unknown variant 'nope'; expected one of c1, .*, custom"):
        parse_spec({"controller": {"variant": "nope"}})


# --- trajectory plugins ----------------------------------------------------------------------

CIRCLE_PLUGIN = """
    import numpy as np
    from pydantic import BaseModel, Field

    class Params(BaseModel, extra="forbid"):
        radius: float = Field(1.5, gt=0)
        speed: float = 0.3
        start: tuple[float, float] = (1.0, 0.5)

    class Circle:
        '''A ccw circle from `start` heading +x, written from its closed form.'''
        Params = Params

        def __init__(self, p):
            self.p = p
            self.period = 2 * np.pi * p.radius / p.speed

        def at(self, t):
            p = self.p
            w = p.speed / p.radius
            x = p.start[0] + p.radius * np.sin(w * t)
            y = p.start[1] + p.radius * (1 - np.cos(w * t))
            return x, y, w * t, np.full_like(t, p.speed), np.full_like(t, w)

    class Broken(Circle):
        def at(self, t):
            x, y, th, v, w = super().at(t)
            return x, np.where(t > 1.0, np.nan, y), th, v, w
"""


def test_a_trajectory_plugin_matches_the_built_in_it_restates(tmp_path: Path) -> None:
    """A circle written by hand as a plugin gives the built-in circle's reference and, for
    c1 and c2 on both plants, the same ISE (to rounding: the two closed forms differ in form)."""
    write_plugin(tmp_path, CIRCLE_PLUGIN)
    (tmp_path / "spec.yaml").write_text(
        yaml.safe_dump(
            {
                "duration": 40.0,
                "trajectory": {"type": "custom", "target": "my_ctrl.py:Circle", "params": {"radius": 2.0}},
            }
        )
    )
    for variant in ("c1", "c2"):
        for model in ("kinematic", "pioneer3at"):
            mine = load_spec(tmp_path / "spec.yaml", [f"controller.variant={variant}", f"robot.model={model}"])
            built = parse_spec({**mine.model_dump(mode="json"), "trajectory": {"type": "circle", "radius": 2.0}})
            a, b = simulate(mine), simulate(built)
            assert np.allclose(a.x_ref, b.x_ref, atol=1e-12) and np.allclose(a.w_ref, b.w_ref, atol=1e-15)
            assert ise(a) == pytest.approx(ise(b), rel=1e-9), (variant, model)
    from trapctl.reference import path_points, period

    assert period(mine.trajectory) == pytest.approx(2 * math.pi * 2.0 / 0.3)
    assert path_points(mine.trajectory, 1e4).shape[0] == 2000


def test_a_trajectory_plugin_that_fails_names_itself(tmp_path: Path) -> None:
    write_plugin(tmp_path, CIRCLE_PLUGIN)
    spec = {"duration": 3.0, "trajectory": {"type": "custom", "target": "my_ctrl.py:Broken"}}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    r = in_process(["run", "spec.yaml", "--out", "o"], tmp_path)
    assert r.exit_code == 1 and "trajectory custom" in r.stderr and "y is not finite at t = 1.1 s" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
    spec["trajectory"] = {"type": "custom", "target": "my_ctrl.py:Circle", "params": {"radius": -1}}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    r = in_process(["validate", "spec.yaml"], tmp_path)
    assert r.exit_code == 2 and "trajectory.params.radius: must be greater than 0" in r.stderr, r.stderr


def test_a_worker_without_the_plugin_says_so() -> None:
    """A sweep's specs are validated where it starts; a worker (a process, a Ray node) that
    cannot load the plugin gives an error row that says what differs."""
    from trapctl.sweep.executors import run_one

    out = run_one(json.dumps({"duration": 1.0, "controller": {"variant": "pure-pursuit"}}))
    assert out["status"] == "error"
    assert "unknown variant 'pure-pursuit'" in out["error"] and "must be importable" in out["error"]
    assert out["error"].startswith("worker ")


# --- a plugin's declared search space (trapctl tune) ----------------------------------------


def _example_spec(folder: Path, duration: float = 3.0) -> Path:
    """A short kinematic circle with the example's pure-pursuit class as a file target."""
    spec = {
        "name": "pp",
        "duration": duration,
        "trajectory": {"type": "circle", "radius": 1.5, "speed": 0.3},
        "controller": {"variant": "custom", "target": f"{EXAMPLE / 'trapctl_pure_pursuit.py'}:PurePursuit"},
        "robot": {"model": "kinematic"},
    }
    path = folder / "pp.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def test_the_example_plugin_declares_its_space_and_tune_uses_it(tmp_path: Path) -> None:
    """With no --space, the study searches what the plugin's TUNABLE declares, as params.<field>,
    each range checked against its Params like a built-in's (every end a valid value, the
    default inside)."""
    pytest.importorskip("optuna")
    from trapctl.tune.space import declared_space, field_value
    from trapctl.tune.study import make_study

    exp = load_spec(_example_spec(tmp_path))
    PurePursuit = plugins.load_target(str(exp.controller.target)).obj  # the class the spec names
    study = make_study([exp], "custom", trials=2)
    assert [(d.path, d.scale, d.low, d.high) for d in study.space] == [
        (f"params.{k}", scale, low, high) for k, (low, high, scale) in PurePursuit.TUNABLE.items()
    ]
    assert study.default_in_space()  # the plugin's defaults are trial 0
    for dim in study.space:
        field = PurePursuit.Params.model_fields[dim.path.removeprefix("params.")]
        assert dim.contains(field.default) and field_value(study.base, dim.path) == field.default
    assert declared_space(study.base)[1].endswith("trapctl_pure_pursuit.py:PurePursuit.TUNABLE)")


@pytest.mark.parametrize(
    "declared, message",
    [
        ('{"lookahead": (0.1, 20.0, "log")}', "params.lookahead: log [0.1, 20] holds a value the field does not take"),
        ('{"nope": (0.1, 1.0, "float")}', "custom has no field 'params.nope'"),
        ('{"lookahead": (1.0, 0.5, "log")}', "lookahead"),
        ('{"lookahead": (0.1, 1.0, "cubic")}', "expected (low, high, scale) with scale one of float, log, int"),
        ('{"horizon": (1.0, 5.0, "float")}', "params.horizon: an integer field; give {int: [lo, hi]}"),
        ('[("lookahead", 0.1, 1.0)]', "expected a mapping of field: (low, high, scale), got list"),
        ("{}", "no field to tune"),
    ],
)
def test_a_bad_declared_space_is_one_line_exit_2_naming_the_plugin(tmp_path: Path, declared: str, message: str) -> None:
    pytest.importorskip("optuna")
    src = (EXAMPLE / "trapctl_pure_pursuit.py").read_text()
    start = src.index("    TUNABLE = {")
    end = src.index("    }\n", start) + len("    }\n")
    write_plugin(tmp_path, src[:start] + f"    TUNABLE = {declared}\n" + src[end:], "pp_ctrl.py")
    spec = yaml.safe_load(_example_spec(tmp_path).read_text())
    spec["controller"]["target"] = "pp_ctrl.py:PurePursuit"
    (tmp_path / "pp.yaml").write_text(yaml.safe_dump(spec))
    before = sorted(os.listdir(tmp_path))
    r = in_process(["tune", "pp.yaml", "--controller", "custom", "--trials", "2", "--out", "t"], tmp_path)
    assert r.exit_code == 2, r
    assert message in r.stderr and "pp_ctrl.py:PurePursuit.TUNABLE" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == before


def test_a_plugin_that_declares_no_space_says_how_to_give_one(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    write_plugin(tmp_path, """
        from trapctl.controllers import Command
        class Still:
            def __init__(self, setup): pass
            def step(self, n, x, y, theta): return Command(0.0, 0.0)
    """)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(
        {"name": "s", "duration": 2.0, "robot": {"model": "kinematic"},
         "controller": {"variant": "custom", "target": "my_ctrl.py:Still"}}))
    r = in_process(["tune", "s.yaml", "--controller", "custom", "--out", "t"], tmp_path)
    assert r.exit_code == 2 and "controller custom has nothing to tune" in r.stderr, r
    assert "--space" in r.stderr and "declare TUNABLE in the plugin" in r.stderr, r.stderr
    assert not (tmp_path / "t").exists()


@pytest.mark.slow
def test_the_installed_plugin_is_tuned_over_its_declared_space(installed: tuple[dict[str, str], Path]) -> None:
    pytest.importorskip("optuna")
    env, work = installed
    (work / "tc.yaml").write_text(
        "name: tc\nduration: 3\ntrajectory: {type: circle, radius: 1.5, speed: 0.3}\n"
        "controller: {variant: pure-pursuit}\nrobot: {model: kinematic}\n"
    )
    r = trapctl(env, work, "tune", "tc.yaml", "--controller", "pure-pursuit", "--trials", "3", "--batch", "3",
                "--workers", "1", "--out", "tuned", "--quiet")
    assert r.returncode == 0, r.stderr
    study = yaml.safe_load((work / "tuned" / "study.yaml").read_text())
    assert study["space"] == {
        "params.lookahead": {"loguniform": [0.1, 3.0]},
        "params.speed_gain": {"loguniform": [0.05, 10.0]},
    }
    best = yaml.safe_load((work / "tuned" / "best.yaml").read_text())
    assert best["variant"] == "pure-pursuit" and 0.1 <= best["params"]["lookahead"] <= 3.0
