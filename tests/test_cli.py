"""The command line, through Typer's CliRunner and through ``python -m trapctl`` subprocesses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

from trapctl import __version__
from conftest import Result
from conftest import in_process as invoke_runner

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SHORT = ["--set", "duration=5"]  # keep CLI runs fast


def invoke_subprocess(args: list[str], cwd: Path) -> Result:
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("PYTHONPATH", None)
    p = subprocess.run(
        [sys.executable, "-m", "trapctl", *args], cwd=cwd, capture_output=True, text=True,
        stdin=subprocess.DEVNULL, env=env, timeout=120,
    )
    return Result(p.returncode, p.stdout, p.stderr)


@pytest.fixture(params=["runner", "subprocess"])
def cli(request: pytest.FixtureRequest):
    return invoke_runner if request.param == "runner" else invoke_subprocess


@pytest.fixture(params=["runner", pytest.param("subprocess", marks=pytest.mark.slow)])
def cli_runner_first(request: pytest.FixtureRequest):
    """In-process by default, a real process too in the slow set. The default run still meets the
    real process for these paths: one line and exit 2 from a bad spec or option
    (test_reliability's test_bad_specs_through_a_real_process), usage errors and the main job
    (the tests above that take ``cli``)."""
    return invoke_runner if request.param == "runner" else invoke_subprocess


def run_folders(cwd: Path) -> list[Path]:
    runs = cwd / "runs"
    return sorted(runs.iterdir()) if runs.exists() else []


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# --- run, inspect ---------------------------------------------------------------------------


def test_run_writes_the_four_files_and_inspect_recomputes_the_summary(cli, tmp_path: Path) -> None:
    r = cli(["run", str(CONFIGS / "square.yaml"), *SHORT], tmp_path)
    assert r.exit_code == 0, r.stderr
    (folder,) = run_folders(tmp_path)
    # the name says what --set changed (issue 9): -<field>=<value> after <name>-<controller>
    assert folder.name.endswith("-square-c1-duration=5") and len(folder.name.split("-")[0]) == 8
    assert sorted(p.name for p in folder.iterdir()) == ["run.mcap", "spec.yaml", "summary.json", "timing.json"]
    assert str(folder.relative_to(tmp_path)) in r.stdout and "ise" in r.stdout
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["trapctl_version"] == __version__
    assert (summary["seed"], summary["controller"], summary["scenario"]) == (0, "c1", "square")
    assert summary["samples"] == 51
    timing = json.loads((folder / "timing.json").read_text())
    assert {"solve_time_median_s", "solve_time_max_s", "run_wall_time_s", "started_utc"} <= set(timing)
    assert not set(timing) & {"ise", "samples"} and not set(summary) & set(timing)
    spec = yaml.safe_load((folder / "spec.yaml").read_text())
    assert spec["duration"] == 5 and spec["controller"]["k_bounds"] == [0.94, 0.999]  # resolved

    r = cli(["inspect", str(folder), "--json"], tmp_path)
    assert r.exit_code == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["mismatches"] == []
    ise_log, ise_stored = out["recomputed"]["ise"], summary["ise"]
    assert ise_stored > 0 and abs(ise_log - ise_stored) <= 1e-12 * abs(ise_stored)
    assert out["log"]["topics"]["/control"]["messages"] == 51
    r = cli(["inspect", str(folder / "run.mcap")], tmp_path)
    assert r.exit_code == 0 and "/tf" in r.stdout and "ok" in r.stdout


def test_same_spec_twice_gives_identical_log_and_summary(tmp_path: Path) -> None:
    # Once in this process, once in another (another hash seed): nothing may depend on either.
    for name, invoke in (("a", invoke_runner), ("b", invoke_subprocess)):
        r = invoke(["run", str(CONFIGS / "eight.yaml"), *SHORT, "--out", f"out/{name}", "-q"], tmp_path)
        assert r.exit_code == 0, r.stderr
        assert r.stdout.strip() == f"out/{name}"
    a, b = tmp_path / "out" / "a", tmp_path / "out" / "b"
    assert (a / "run.mcap").read_bytes() == (b / "run.mcap").read_bytes()
    assert (a / "summary.json").read_bytes() == (b / "summary.json").read_bytes()
    assert (a / "spec.yaml").read_bytes() == (b / "spec.yaml").read_bytes()


def test_controller_seed_and_set_overrides(tmp_path: Path) -> None:
    r = invoke_runner(["run", str(CONFIGS / "circle.yaml"), "--controller", "c2", "--seed", "7",
                       "--set", "controller.k_v=0.9", *SHORT, "-o", "c2"], tmp_path)
    assert r.exit_code == 0, r.stderr
    spec = yaml.safe_load((tmp_path / "c2" / "spec.yaml").read_text())
    assert spec["controller"] == {"variant": "c2", "k_v": 0.9, "k_w": 0.94}
    assert spec["seed"] == 7
    assert json.loads((tmp_path / "c2" / "summary.json").read_text())["controller"] == "c2"


def test_out_is_refused_without_force_and_replaced_with_it(tmp_path: Path) -> None:
    args = ["run", str(CONFIGS / "circle.yaml"), *SHORT, "--out", "o", "-q"]
    assert invoke_runner(args, tmp_path).exit_code == 0
    r = invoke_runner(args, tmp_path)
    assert r.exit_code == 1 and "already exists" in r.stderr and "--force" in r.stderr
    (tmp_path / "o" / "plot.png").write_bytes(b"")  # not a name trapctl writes: the user's file
    r = invoke_runner([*args, "--force"], tmp_path)
    assert r.exit_code == 1 and "plot.png" in r.stderr and (tmp_path / "o" / "plot.png").exists()
    (tmp_path / "o" / "plot.png").unlink()
    assert invoke_runner(["plot", "o"], tmp_path).exit_code == 0  # trapctl's own figures go with the old run
    assert invoke_runner([*args, "--force"], tmp_path).exit_code == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["run.mcap", "spec.yaml", "summary.json", "timing.json"]
    keep = tmp_path / "precious"
    keep.mkdir()
    (keep / "thesis.tex").write_text("do not delete")
    r = invoke_runner(["run", str(CONFIGS / "circle.yaml"), *SHORT, "--out", "precious", "--force"], tmp_path)
    assert r.exit_code == 1 and "not a trapctl run folder" in r.stderr
    assert (keep / "thesis.tex").read_text() == "do not delete"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".partial-")]


def test_interrupted_or_failed_run_leaves_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import trapctl.mcaplog
    import trapctl.closedloop

    def interrupt(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(trapctl.closedloop, "simulate", interrupt)
    r = invoke_runner(["run", str(CONFIGS / "circle.yaml"), *SHORT], tmp_path)
    assert r.exit_code == 130 and r.stderr.strip() == "trapctl: interrupted"
    assert run_folders(tmp_path) == []
    monkeypatch.undo()

    def disk_full(*args: object, **kwargs: object) -> None:
        raise trapctl.errors.OutputError("run.mcap: cannot write the log (No space left on device)")

    monkeypatch.setattr(trapctl.mcaplog, "write_trace", disk_full)
    r = invoke_runner(["run", str(CONFIGS / "circle.yaml"), *SHORT], tmp_path)
    assert r.exit_code == 1 and "No space left" in r.stderr and "Traceback" not in r.stderr
    assert run_folders(tmp_path) == []


def test_clean_partial_removes_leftovers_only(tmp_path: Path) -> None:
    from trapctl.runs import clean

    (tmp_path / ".partial-x-1234").mkdir()
    (tmp_path / "20250101-000000-x-c1").mkdir()
    assert [p.name for p in clean(tmp_path).removed] == [".partial-x-1234"]
    assert [p.name for p in tmp_path.iterdir()] == ["20250101-000000-x-c1"]
    assert clean(tmp_path / "missing").removed == []


def test_inspect_flags_a_summary_that_disagrees_with_the_log(tmp_path: Path) -> None:
    assert invoke_runner(["run", str(CONFIGS / "circle.yaml"), *SHORT, "-o", "r", "-q"], tmp_path).exit_code == 0
    path = tmp_path / "r" / "summary.json"
    summary = json.loads(path.read_text())
    summary["ise"] *= 1 + 1e-9
    path.write_text(json.dumps(summary))
    r = invoke_runner(["inspect", "r"], tmp_path)
    assert r.exit_code == 1 and "ise" in r.stderr and "DIFFERS" in r.stdout


# --- validate, schema, version, help ------------------------------------------------------------


def test_validate_prints_resolved_specs(tmp_path: Path) -> None:
    configs = sorted(CONFIGS.glob("*.yaml"))
    assert {p.name for p in configs} >= {"circle.yaml", "circle-r2.yaml", "circle-r2.5.yaml", "square.yaml", "eight.yaml"}
    r = invoke_runner(["validate", *map(str, configs)], tmp_path)
    assert r.exit_code == 0, r.stderr
    assert r.stdout.count(": valid") == len(configs)
    docs = [d for d in yaml.safe_load_all(r.stdout.replace("# ", "---\n# ", 1)) if d]
    assert all("controller" in d for d in docs)
    bad = write(tmp_path / "bad.yaml", "duration: -1\n")
    r = invoke_runner(["validate", str(configs[0]), str(bad)], tmp_path)
    assert r.exit_code == 2 and "bad.yaml" in r.stderr and "duration" in r.stderr and ": valid" in r.stdout


@pytest.mark.parametrize("name", ["circle.yaml", "circle-r2.yaml", "circle-r2.5.yaml", "square.yaml", "eight.yaml"])
def test_configs_follow_the_paper(name: str) -> None:
    from trapctl.spec import load_spec

    exp = load_spec(CONFIGS / name)
    text = (CONFIGS / name).read_text()
    assert "§V." in text.splitlines()[0]  # names the paper's experiment
    assert (exp.sample_time, exp.limits.v_max, exp.limits.w_max, exp.duration) == (0.1, 0.55, 0.5, 90.0)
    assert exp.robot.model == "pioneer3at" and tuple(exp.robot.initial_pose) == (0.0, 0.0, 0.0)
    assert exp.controller.variant == "c1"


def test_schema_is_a_json_schema_that_accepts_the_configs(tmp_path: Path) -> None:
    r = invoke_runner(["schema"], tmp_path)
    assert r.exit_code == 0
    doc = json.loads(r.stdout)
    jsonschema.Draft202012Validator.check_schema(doc)
    validator = jsonschema.Draft202012Validator(doc)
    for path in CONFIGS.glob("*.yaml"):
        validator.validate(yaml.safe_load(path.read_text()))
    assert list(validator.iter_errors({"duration": 10, "bogus": 1}))  # unknown keys refused


def test_version_and_help(tmp_path: Path) -> None:
    r = invoke_subprocess(["--version"], tmp_path)
    assert r.exit_code == 0 and r.stdout.strip() == f"trapctl {__version__}"
    for command in ("run", "validate", "schema", "inspect"):
        r = invoke_runner([command, "--help"], tmp_path)
        assert r.exit_code == 0 and "Example: trapctl " + command in " ".join(r.stdout.split()), command
    r = invoke_runner(["--help"], tmp_path)
    assert r.exit_code == 0 and "Example: trapctl run configs/circle.yaml" in r.stdout


def test_bad_usage_exits_2(cli, tmp_path: Path) -> None:
    for args in (["run"], ["run", "x.yaml", "--bogus"], ["nosuchcommand"], ["run", "x.yaml", "--seed", "abc"]):
        r = cli(args, tmp_path)
        assert r.exit_code == 2, args
        assert "Traceback" not in r.stderr


def test_importing_the_cli_is_cheap() -> None:
    code = (
        "import sys, trapctl.cli\n"
        "heavy = [m for m in ('scipy', 'matplotlib', 'mcap', 'numpy', 'pydantic', 'rich', 'yaml') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == "", p.stdout + p.stderr


# --- bad input: one line naming file and field, exit 2 (1 for a failed write), nothing left ---

BAD_SPECS = {
    "missing file": (None, [], ["missing.yaml", "not found"]),
    "not yaml": ("name: [unclosed\nduration: 5\n", [], ["spec.yaml:", "not valid YAML"]),
    "not a mapping": ("- 1\n- 2\n", [], ["spec.yaml", "mapping"]),
    "wrong type": ("name: x\nsample_time: soon\n", [], ["spec.yaml:2", "sample_time"]),
    "out of range": ("limits:\n  v_max: -0.5\n", [], ["spec.yaml:2", "limits.v_max", "greater than 0"]),
    "unknown key": ("name: x\ndurration: 5\n", [], ["spec.yaml:2", "durration", "unknown key"]),
    "python tag": ("name: !!python/object/apply:os.system ['echo hacked > pwned']\n", [],
                   ["spec.yaml:1", "python tags are refused"]),
    "unknown variant in file": ("name: x\ncontroller:\n  variant: c9\n", [], ["spec.yaml:2", "controller", "c9"]),
    # An error caused by an option names the option, not the file (issue 9).
    "unknown variant option": ("name: x\n", ["--controller", "c9"], ["--controller c9: controller", "c9"]),
    "bad --set value": ("trajectory: {type: circle}\n", ["--set", "trajectory.radius=-2"],
                        ["--set trajectory.radius=-2: trajectory.radius"]),
    "bad --set syntax": ("name: x\n", ["--set", "radius"], ["--set", "radius", "path.to.field=value"]),
    "k_bounds reversed": ("controller: {variant: c1, k_bounds: [0.99, 0.95]}\n", [], ["spec.yaml", "controller", "k_min"]),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_input_gives_one_line_and_exit_2(cli_runner_first, case: str, tmp_path: Path) -> None:
    text, extra, needles = BAD_SPECS[case]
    spec = tmp_path / ("missing.yaml" if text is None else "spec.yaml")
    if text is not None:
        spec.write_text(text)
    r = cli_runner_first(["run", str(spec), *extra, *SHORT], tmp_path)
    assert r.exit_code == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("trapctl: error: "), r.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert "Traceback" not in r.stderr + r.stdout
    assert run_folders(tmp_path) == []
    assert not (tmp_path / "pwned").exists()
    if text is not None:
        v = cli_runner_first(["validate", str(spec)], tmp_path)
        assert v.exit_code == (0 if extra else 2)


def test_unwritable_out_gives_exit_1_and_leaves_nothing(cli_runner_first, tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("a file, not a folder")
    r = cli_runner_first(["run", str(CONFIGS / "circle.yaml"), *SHORT, "--out", str(blocker / "run")], tmp_path)
    assert r.exit_code == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "file.txt" in lines[0] and "cannot create" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_unwritable_runs_root_gives_exit_1(cli_runner_first, tmp_path: Path) -> None:
    (tmp_path / "runs").write_text("a file where the runs folder should be")
    r = cli_runner_first(["run", str(CONFIGS / "circle.yaml"), *SHORT], tmp_path)
    assert r.exit_code == 1 and "runs" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]


@pytest.mark.parametrize("target", ["nothing-here", "file.mcap", "emptydir"])
def test_inspect_bad_targets(cli_runner_first, target: str, tmp_path: Path) -> None:
    (tmp_path / "file.mcap").write_text("not mcap")
    (tmp_path / "emptydir").mkdir()
    r = cli_runner_first(["inspect", str(tmp_path / target)], tmp_path)
    assert r.exit_code == 2 and target in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_two_runs_in_one_second_get_numbered_folders(tmp_path: Path) -> None:
    from datetime import datetime, timezone

    from trapctl.runs import run_experiment, run_folder_name
    from trapctl.spec import parse_spec

    exp = parse_spec({"name": "twice", "duration": 1.0})
    taken = tmp_path / run_folder_name(exp, datetime.now(timezone.utc))
    taken.mkdir()  # as if a run had just finished this second
    (taken.with_name(taken.name + "-2")).mkdir()
    result = run_experiment(exp, root=tmp_path)
    assert result.path.parent == tmp_path
    assert result.path.name.startswith(run_folder_name(exp, datetime.now(timezone.utc))[:9])
    assert sorted(p.name for p in result.path.iterdir()) == ["run.mcap", "spec.yaml", "summary.json", "timing.json"]
    assert not list(taken.iterdir())  # the empty folder that held the name was not replaced


def test_the_lazy_group_says_what_typers_own_says() -> None:
    """`trapctl` (main) runs a group whose commands are built on first use; its help, each
    command's help and its usage errors are Typer's own group's, word for word."""
    import contextlib
    import io

    import typer.main

    from trapctl.cli import app
    from trapctl.cli.app import command_group

    def say(group: Any, args: list[str]) -> tuple[Any, str]:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            try:
                code = group.main(args, prog_name="trapctl", standalone_mode=False)
            except Exception as exc:  # Click's usage errors, as main() catches them
                code = f"{type(exc).__name__}: {exc}"
        return code, out.getvalue()

    eager = typer.main.get_command(app)
    for args in (["--help"], ["run", "--help"], ["sweep", "--help"], ["ruin"], ["run"], []):
        assert say(command_group(), args) == say(eager, args), args
    assert "Did you mean 'run'?" in str(say(command_group(), ["ruin"])[0])
