"""Safety (issue 15, and 9.8/9.11): never lose a user's files, never misreport a finished run.

Each test names the item it proves. The CLI runs in real processes where the behaviour depends
on the process (pipes, FIFOs, encodings, signals); the subprocesses inherit PYTHONPATH, so the
file can be pointed at another checkout (``PYTHONPATH=/work/main pytest tests/test_safety.py``)
to see each test fail on the code before the fix.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import typing
from pathlib import Path
from typing import Any

import annotated_types as at
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from conftest import in_process as invoke
from trapctl.errors import SpecError, TrapctlError

SPEC = "name: s\nduration: 2\nrobot: {model: kinematic}\n"
FMAX = sys.float_info.max


def trapctl(args: list[str], cwd: Path, *, timeout: float = 120, env: dict[str, str] | None = None,
            **kw: Any) -> subprocess.CompletedProcess[str]:
    """``python -m trapctl`` in a real process (PYTHONPATH passed through)."""
    full = {**os.environ, "COLUMNS": "200", **(env or {})}
    if "stdout" not in kw and "stderr" not in kw:
        kw["capture_output"] = True
    return subprocess.run([sys.executable, "-m", "trapctl", *args], cwd=cwd, text=True,
                          stdin=subprocess.DEVNULL, env=full, timeout=timeout, **kw)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    return lines[0]


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def partials(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".partial-*")]


@pytest.fixture
def work(tmp_path: Path) -> Path:
    (tmp_path / "spec.yaml").write_text(SPEC)
    return tmp_path


def make_run(work: Path, out: str, *extra: str) -> Path:
    code, _o, err = invoke(["run", "spec.yaml", "--out", out, "-q", *extra], work)
    assert code == 0, err
    return work / out


# --- 1. run --force replaces only what is provably a run folder -----------------------------


@pytest.mark.parametrize("files", [
    {"thesis.pdf": b"%PDF-1.4 my thesis", "photo.png": b"\x89PNG my photo"},
    {"spec.yaml": SPEC.encode()},  # only the user's own spec
    {"run.mcap": b"not a log", "summary.json": b"{}"},  # names alone prove nothing
])
def test_run_force_refuses_a_folder_that_is_not_a_run(work: Path, files: dict[str, bytes]) -> None:
    folder = work / "mine"
    folder.mkdir()
    for name, data in files.items():
        (folder / name).write_bytes(data)
    code, _o, err = invoke(["run", "spec.yaml", "--out", "mine", "--force", "-q"], work)
    line = one_line(err)
    assert code == 1 and "refusing to replace" in line
    assert all(name in line for name in files)  # the line lists what is there
    assert tree(folder) == files and not partials(work)


def test_run_force_refuses_a_run_folder_holding_anything_else(work: Path) -> None:
    run = make_run(work, "o")
    (run / "notes.txt").write_text("my notes")
    code, _o, err = invoke(["run", "spec.yaml", "--out", "o", "--force", "-q"], work)
    assert code == 1 and "notes.txt" in one_line(err)
    (run / "notes.txt").unlink()
    (run / "paths.png").write_bytes(b"\x89PNG\r\n\x1a\n a picture the user drew")  # trapctl's name, not its file
    code, _o, err = invoke(["run", "spec.yaml", "--out", "o", "--force", "-q"], work)
    assert code == 1 and "paths.png" in one_line(err) and (run / "paths.png").exists()
    (run / "paths.png").unlink()
    (run / "summary.json").write_text('{"mine": 1}\n')
    code, _o, err = invoke(["run", "spec.yaml", "--out", "o", "--force", "-q"], work)
    assert code == 1 and "summary.json" in one_line(err)


def test_run_force_replaces_a_run_folder_with_trapctl_figures_and_an_empty_folder(work: Path) -> None:
    """9.11: the figures `plot` drew into a run folder belong to that run and go with it."""
    run = make_run(work, "o")
    code, out, err = invoke(["plot", "o"], work)
    assert code == 0, err
    drawn = {Path(line).name for line in out.split()}
    assert "paths.png" in drawn and drawn <= {p.name for p in run.iterdir()}
    make_run(work, "o", "--force", "--set", "duration=3")
    assert sorted(p.name for p in run.iterdir()) == ["run.mcap", "spec.yaml", "summary.json", "timing.json"]
    assert json.loads((run / "summary.json").read_text())["samples"] == 31
    (work / "empty").mkdir()
    make_run(work, "empty", "--force")
    assert not partials(work)


# --- 2. compare --force replaces only a compare folder trapctl wrote -------------------------


def test_compare_force_refuses_a_folder_with_a_comparison_json(work: Path) -> None:
    make_run(work, "a")
    folder = work / "cmp"
    folder.mkdir()
    (folder / "comparison.json").write_text('{"scenario": "mine", "rows": []}')
    (folder / "data.csv").write_text("my data")
    code, _o, err = invoke(["compare", "a", "--out", "cmp", "--force", "--no-plots", "-q"], work)
    line = one_line(err)
    assert code == 1 and "data.csv" in line and "comparison.json" in line
    assert (folder / "data.csv").read_text() == "my data" and not partials(work)


def test_compare_force_replaces_its_own_folders_of_runs(work: Path) -> None:
    make_run(work, "a")
    make_run(work, "b", "--controller", "c2")
    for args in (["a", "b"], ["b"]):
        code, _o, err = invoke(["compare", *args, "--out", "logs", "--force", "--no-plots", "-q"], work)
        assert code == 0, err
    assert json.loads((work / "logs" / "comparison.json").read_text())["runs"] == ["b"]
    assert not partials(work)


@pytest.mark.slow
def test_compare_force_replaces_its_own_folders(work: Path) -> None:
    code, _o, err = invoke(["compare", "spec.yaml", "--controllers", "c1,c2", "--out", "cmp", "-q"], work)
    assert code == 0, err
    code, _o, err = invoke(["compare", "spec.yaml", "--controllers", "c2,c3", "--out", "cmp", "--force", "-q"], work)
    assert code == 0, err
    assert {"c2", "c3", "comparison.json", "compare.mcap", "paths.png"} <= {p.name for p in (work / "cmp").iterdir()}
    assert not (work / "cmp" / "c1").exists() and not partials(work)


# --- 3. compare --force is atomic ------------------------------------------------------------


def test_ctrl_c_while_compare_force_replaces_keeps_the_old_folder(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the names cannot be exchanged in one step (not Linux, an old kernel), the
    replacement takes two renames; a Ctrl-C between them puts the old folder back."""
    import trapctl.folders

    monkeypatch.setattr(trapctl.folders, "_exchange", lambda a, b: False)
    code, _o, err = invoke(["compare", "spec.yaml", "--controllers", "c1,c2", "--out", "cmp", "--no-plots", "-q"], work)
    assert code == 0, err
    before = tree(work / "cmp")
    real = os.rename

    def rename(src: Any, dst: Any) -> None:
        if Path(str(src)).name.startswith(".partial-s-compare-") and Path(str(dst)).name == "cmp":
            raise KeyboardInterrupt  # between moving the old one aside and the new one in
        real(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    code, _o, err = invoke(["compare", "spec.yaml", "--controllers", "c3", "--out", "cmp", "--force", "--no-plots", "-q"], work)
    monkeypatch.undo()
    assert code == 130 and tree(work / "cmp") == before
    assert sorted(p.name for p in work.iterdir()) == ["cmp", "spec.yaml"]


def test_concurrent_compare_force_onto_one_out(work: Path) -> None:
    make_run(work, "a")
    make_run(work, "b", "--controller", "c2")
    procs = [subprocess.Popen([sys.executable, "-m", "trapctl", "compare", "a", "b", "--out", "cmp", "--force",
                               "--no-plots", "-q"], cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env={**os.environ}) for _ in range(3)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]  # type: ignore[union-attr]
    for p in procs:
        p.stdout.close()  # type: ignore[union-attr]
        p.stderr.close()  # type: ignore[union-attr]
    assert all(code == 0 for code, _ in results), results
    assert sorted(p.name for p in (work / "cmp").iterdir()) == [
        "compare.mcap", "comparison.csv", "comparison.json", "comparison.md"]
    assert not partials(work)


def _force_round(work: Path, commands: list[list[str]], out: Path, marker: str) -> list[str]:
    """Start every command at once, each replacing ``out`` with ``--force``, while this
    process reads ``out/marker`` without pause; return what went wrong (nothing, when
    replacement is atomic: every command exits 0 and the name always holds a whole folder)."""
    import threading

    problems: list[str] = []
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            try:
                json.loads((out / marker).read_bytes())
            except (OSError, ValueError) as exc:
                problems.append(f"reader: {exc!r}")
                return

    reader = threading.Thread(target=read)
    reader.start()
    try:
        procs = [subprocess.Popen([sys.executable, "-m", "trapctl", *c, "--out", out.name, "--force", "-q"],
                                  cwd=work, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for c in commands]
        for p in procs:
            _out, err = p.communicate(timeout=300)
            if p.returncode != 0:
                problems.append(f"exit {p.returncode}: {err.strip()}")
    finally:
        stop.set()
        reader.join()
    return problems


@pytest.mark.slow
def test_concurrent_force_onto_one_out_under_load(work: Path) -> None:
    """Concurrent ``run --force`` and ``compare --force`` onto one ``--out``, round after
    round, beside a CPU burner: every process succeeds, a reader never finds the name empty or
    half made, and nothing is left behind. ``TRAPCTL_STRESS_ROUNDS`` sets the rounds (200 to
    prove a fix: the window was hit about once in 20 rounds)."""
    rounds = int(os.environ.get("TRAPCTL_STRESS_ROUNDS", "3"))
    make_run(work, "a")
    make_run(work, "b", "--controller", "c2")
    make_run(work, "same")
    code, _o, err = invoke(["compare", "a", "b", "--no-plots", "--out", "cmp", "-q"], work)
    assert code == 0, err
    burner = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
    try:
        for k in range(rounds):
            problems = _force_round(work, [["run", "spec.yaml"]] * 4, work / "same", "summary.json")
            problems += _force_round(work, [["compare", "a", "b", "--no-plots"]] * 3, work / "cmp", "comparison.json")
            assert not problems, f"round {k + 1} of {rounds}: {problems}"
    finally:
        burner.kill()
        burner.wait()
    assert sorted(p.name for p in (work / "cmp").iterdir()) == [
        "compare.mcap", "comparison.csv", "comparison.json", "comparison.md"]
    assert {"run.mcap", "summary.json", "spec.yaml", "timing.json"} == {p.name for p in (work / "same").iterdir()}
    assert not partials(work)


# --- 4. every temporary folder is locked; success only for a complete folder ----------------


def test_clean_during_a_compare_of_runs_leaves_it_alone(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import trapctl.compare
    from trapctl.runs import clean

    make_run(work, "runs/a")
    make_run(work, "runs/b", "--controller", "c2")
    seen: list[Any] = []
    real = trapctl.compare._write_log

    def write_log(folder: Path, traces: Any) -> Path:
        seen.append(clean(work / "runs"))  # a `trapctl clean runs` while the compare writes
        return real(folder, traces)

    monkeypatch.setattr(trapctl.compare, "_write_log", write_log)
    code, out, err = invoke(["compare", "runs/a", "runs/b", "--no-plots", "-q"], work)
    assert code == 0, err
    assert seen[0].removed == [] and len(seen[0].in_use) == 1
    folder = work / out.strip()
    assert {"compare.mcap", "comparison.json", "comparison.md", "comparison.csv"} == {p.name for p in folder.iterdir()}


def test_a_compare_whose_folder_vanished_does_not_report_success(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    import trapctl.compare

    make_run(work, "runs/a")
    real = trapctl.compare._write_log

    def write_log(folder: Path, traces: Any) -> Path:
        path = real(folder, traces)
        shutil.rmtree(folder)  # removed behind its back (rm -rf, an old trapctl clean)
        return path

    monkeypatch.setattr(trapctl.compare, "_write_log", write_log)
    code, _o, err = invoke(["compare", "runs/a", "-q"], work)  # the figures would re-create the folder
    assert code == 1 and "removed while it was being written" in one_line(err)
    assert [p.name for p in (work / "runs").iterdir()] == ["a"]


# --- 5. two compares in one second get numbered folders --------------------------------------


def test_two_compares_in_one_second_are_numbered(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from trapctl.compare import run_comparison
    from trapctl.spec import load_spec

    exp = load_spec(work / "spec.yaml")
    inner: list[Any] = []

    def progress(variant: str, done: int, total: int) -> None:
        if not inner and done == total:  # the other compare starts and finishes meanwhile
            inner.append(run_comparison(exp, ["c2"], root=work / "runs", figures=False))

    outer = run_comparison(exp, ["c1"], root=work / "runs", figures=False, progress=progress)
    assert inner[0].path != outer.path
    names = sorted(p.name for p in (work / "runs").iterdir())
    assert len(names) == 2 and not partials(work)
    assert {tuple(json.loads((work / "runs" / n / "comparison.json").read_text())["controllers"]) for n in names} == {("c1",), ("c2",)}
    if inner[0].path.name[:15] == outer.path.name[:15]:  # the same second: -2
        assert outer.path.name == inner[0].path.name + "-2"


# --- 6. paths print literally ------------------------------------------------------------------


@pytest.mark.parametrize("out", ["m[b]c", "x[/]", "[bold red]y"])
def test_paths_print_literally(work: Path, out: str) -> None:
    code, stdout, err = invoke(["run", "spec.yaml", "--out", out], work)
    assert code == 0 and f"run folder: {out}" in stdout, err
    code, stdout, err = invoke(["inspect", out], work)
    assert code == 0 and f"log: {out}/run.mcap" in stdout, err


@pytest.mark.slow
def test_paths_print_literally_in_a_real_process(work: Path) -> None:
    out = "x[/]"
    r = trapctl(["run", "spec.yaml", "--out", out], work)
    assert r.returncode == 0, r.stderr
    assert f"run folder: {out}" in r.stdout and (work / out / "run.mcap").is_file()
    r = trapctl(["inspect", out], work)
    assert r.returncode == 0 and f"log: {out}/run.mcap" in r.stdout


# --- 7. output trouble after a complete folder ------------------------------------------------


def _closed_pipe() -> int:
    r, w = os.pipe()
    os.close(r)
    return w


@pytest.mark.parametrize("extras", [[[]], pytest.param([["-q"]], marks=pytest.mark.slow)])
def test_a_closed_stdout_after_a_complete_run_is_still_success(work: Path, extras: list[list[str]]) -> None:
    for extra in extras:
        w = _closed_pipe()
        try:
            r = trapctl(["run", "spec.yaml", "--out", f"o{len(extra)}", *extra], work, stdout=w, stderr=subprocess.PIPE)
        finally:
            os.close(w)
        assert r.returncode == 0 and r.stderr == "", r.stderr
        assert (work / f"o{len(extra)}" / "run.mcap").is_file()


def _closed(args: list[str], cwd: Path, redirect: str) -> subprocess.CompletedProcess[str]:
    """``python -m trapctl ARGS`` with a standard stream closed by the shell (``>&-``,
    ``2>&-``): not /dev/null, not a pipe, no descriptor at all. Its other stream is captured."""
    import shlex

    line = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "trapctl", *args])
    return subprocess.run(["bash", "-c", f"exec {line} {redirect}"], cwd=cwd, text=True, capture_output=True,
                          stdin=subprocess.DEVNULL, env={**os.environ, "COLUMNS": "200"}, timeout=600)


_CLOSED_COMMANDS = [  # (arguments, what must exist afterwards, in the default set)
    (["--version"], None, True),
    (["schema"], None, False),
    (["validate", "spec.yaml"], None, False),
    (["run", "spec.yaml", "--out", "r"], "r/summary.json", True),
    (["inspect", "given"], None, False),
    (["compare", "given", "--out", "c"], "c/comparison.json", False),
    (["sweep", "sw.yaml", "--out", "sw"], "sw/report.md", False),
    (["layout", "--from", "given", "--out", "l.json"], "l.json", False),
    (["bound", "spec.yaml"], None, False),
    (["reproduce", "--plant", "kinematic", "--out", "rep"], "rep/results.json", False),
]


@pytest.mark.parametrize("redirect", [">&-", "2>&-"])
@pytest.mark.parametrize("args, made", [pytest.param(a, m, marks=() if fast else pytest.mark.slow)
                                        for a, m, fast in _CLOSED_COMMANDS])
def test_every_command_with_a_closed_stream_does_its_work_and_exits_0(
    work: Path, args: list[str], made: str | None, redirect: str
) -> None:
    """A stream the caller closed is like /dev/null: the work is done, the exit code is the
    one of an open stream (the output was not wanted), nothing is said about it."""
    make_run(work, "given")
    (work / "sw.yaml").write_text("name: sw\nbase: spec.yaml\ngrid:\n  limits.v_max: [0.4, 0.5]\n")
    r = _closed(args, work, redirect)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert (r.stderr if redirect == ">&-" else "") == ""
    if made is not None:
        assert (work / made).is_file()
    if args[0] == "run":  # the run's files did not take the closed descriptor: its log reads back
        code, _o, err = invoke(["inspect", "r"], work)
        assert code == 0, err


@pytest.mark.parametrize("redirect", [">&-", "2>&-"])
def test_a_bad_spec_with_a_closed_stream_still_exits_2(work: Path, redirect: str) -> None:
    (work / "bad.yaml").write_text("name: s\nduration: -1\n")
    r = _closed(["validate", "bad.yaml"], work, redirect)
    assert r.returncode == 2
    if redirect == ">&-":
        assert "duration" in one_line(r.stderr)


def test_head_of_validate_is_quiet(work: Path) -> None:
    """9.8: `trapctl validate configs/*.yaml | head -1` behaves like other Unix tools."""
    configs = sorted(str(p) for p in (Path(__file__).parents[1] / "configs").glob("*.yaml"))
    w = _closed_pipe()
    try:
        r = trapctl(["validate", *configs], work, stdout=w, stderr=subprocess.PIPE)
    finally:
        os.close(w)
    assert r.returncode in (0, 141) and r.stderr == ""


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"]])
def test_head_of_help_is_quiet(work: Path, args: list[str]) -> None:
    """`trapctl --help | head -1`: Typer's help printer (rich) met the closed pipe and exited 1."""
    w = _closed_pipe()
    try:
        r = trapctl(args, work, stdout=w, stderr=subprocess.PIPE)
    finally:
        os.close(w)
    assert r.returncode == 141 and r.stderr == "", (r.returncode, r.stderr)
    assert trapctl(args, work, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE).returncode == 0


@pytest.mark.slow
def test_head_of_validate_in_a_shell(work: Path) -> None:
    configs = sorted(str(p) for p in (Path(__file__).parents[1] / "configs").glob("*.yaml"))
    p = subprocess.run(f"{sys.executable} -m trapctl validate {' '.join(configs)} | head -1", shell=True, cwd=work,
                       capture_output=True, text=True, env={**os.environ}, timeout=120)
    assert p.returncode == 0 and p.stderr == "" and p.stdout.startswith("# ")


def test_a_full_stdout_after_a_complete_run_is_a_warning(work: Path) -> None:
    with open("/dev/full", "w") as full:
        r = trapctl(["run", "spec.yaml", "--out", "o"], work, stdout=full, stderr=subprocess.PIPE)
    line = one_line(r.stderr)
    assert r.returncode == 0 and "warning" in line and "run folder o is complete" in line
    assert (work / "o" / "summary.json").is_file()
    with open("/dev/full", "w") as full:
        r = trapctl(["schema"], work, stdout=full, stderr=subprocess.PIPE)
    assert r.returncode == 1 and "cannot write to stdout" in one_line(r.stderr)


def test_an_ascii_terminal_does_not_fail_a_run(work: Path) -> None:
    r = trapctl(["run", "spec.yaml", "--out", "o"], work, env={"PYTHONIOENCODING": "ascii"})
    assert r.returncode == 0 and r.stderr == "" and "run folder: o" in r.stdout


@pytest.mark.slow
def test_an_ascii_terminal_does_not_fail_a_compare(work: Path) -> None:
    r = trapctl(["compare", "spec.yaml", "--controllers", "c1,c2", "--out", "cmp", "--no-plots"], work,
                env={"PYTHONIOENCODING": "ascii"})
    assert r.returncode == 0 and r.stderr == "" and "compare folder: cmp" in r.stdout


# --- 8. FIFOs are refused, never waited on ------------------------------------------------------


@pytest.mark.parametrize("commands", [
    [["validate", "fifo.yaml"], ["run", "fifo.yaml"]],
    pytest.param([["compare", "fifo.yaml"]], marks=pytest.mark.slow),
])
def test_a_fifo_spec_is_refused(work: Path, commands: list[list[str]]) -> None:
    os.mkfifo(work / "fifo.yaml")
    for command in commands:
        r = trapctl(command, work, timeout=30)
        assert r.returncode == 2 and "FIFO" in one_line(r.stderr)


@pytest.mark.parametrize("commands", [
    [["inspect", "o"]],
    pytest.param([["inspect", "o/run.mcap"], ["compare", "o"], ["plot", "o"]], marks=pytest.mark.slow),
])
def test_a_fifo_log_is_refused(work: Path, commands: list[list[str]]) -> None:
    run = make_run(work, "o")
    (run / "run.mcap").unlink()
    os.mkfifo(run / "run.mcap")
    for command in commands:
        r = trapctl(command, work, timeout=30)
        assert r.returncode == 2 and "o/run.mcap" in one_line(r.stderr), (command, r.stderr)


def test_a_fifo_summary_is_refused(work: Path) -> None:
    run = make_run(work, "o")
    (run / "summary.json").unlink()
    os.mkfifo(run / "summary.json")
    r = trapctl(["inspect", "o"], work, timeout=30)
    assert r.returncode == 2 and "summary.json" in one_line(r.stderr)
    r = trapctl(["run", "spec.yaml", "--out", "o", "--force"], work, timeout=30)  # judging it must not hang either
    assert r.returncode == 1 and "summary.json" in one_line(r.stderr)


# --- 9. the cost of a run is bounded before it starts ---------------------------------------------


@pytest.mark.parametrize("text, fields", [
    ("duration: 1.0e6\n", ["duration", "sample_time", "samples", "GB"]),  # 10^7 samples, ~19 GB of log
    pytest.param("duration: 900\nrobot: {model: pioneer3at, substeps: 10000}\n", ["robot.substeps", "integration steps"],
                 marks=pytest.mark.slow),
])
def test_a_run_above_the_limits_is_refused_before_it_starts(tmp_path: Path, text: str, fields: list[str]) -> None:
    (tmp_path / "big.yaml").write_text(text)
    for command in ("run", "validate", "compare"):
        # A real process with a time-out: the code before the fix would run for many minutes.
        r = trapctl([command, "big.yaml"], tmp_path, timeout=60)
        line = one_line(r.stderr)
        assert r.returncode == 2 and "--allow-large" in line and all(f in line for f in fields), line
    assert not (tmp_path / "runs").exists()
    code, _o, err = invoke(["validate", "big.yaml", "--allow-large"], tmp_path)
    assert code == 0, err


def test_the_estimate_counts_samples_substeps_and_log() -> None:
    from trapctl.spec import LOG_BYTES_PER_SAMPLE, parse_spec, run_cost

    exp = parse_spec({"duration": 10, "sample_time": 0.1, "robot": {"model": "pioneer3at", "substeps": 7}})
    assert run_cost(exp) == {"samples": 101, "substeps": 7, "steps": 707, "log_bytes": 101 * LOG_BYTES_PER_SAMPLE}
    exp = parse_spec({"duration": 10, "sample_time": 0.1, "robot": {"model": "kinematic"}})
    assert run_cost(exp)["steps"] == 101


@pytest.mark.slow
def test_the_log_estimate_is_close_to_a_real_log(tmp_path: Path) -> None:
    """LOG_BYTES_PER_SAMPLE against a real run.mcap of a long-ish run: an upper bound (the
    limits it sets also bound a worker's memory), about four times the ~0.5 kB a log takes."""
    from trapctl.runs import run_experiment
    from trapctl.spec import LOG_BYTES_PER_SAMPLE, parse_spec

    exp = parse_spec({"duration": 600, "robot": {"model": "kinematic"}, "controller": {"variant": "c2"}})
    size = (run_experiment(exp, out=tmp_path / "o").path / "run.mcap").stat().st_size
    assert 0.15 < size / (exp.n_samples + 1) / LOG_BYTES_PER_SAMPLE < 0.35


def test_spec_yaml_bytes_do_not_depend_on_libyaml() -> None:
    import yaml

    from trapctl.spec import spec_yaml
    from trapctl.spec import load_spec, parse_spec

    specs = [load_spec(p) for p in sorted((Path(__file__).parents[1] / "configs").glob("*.yaml"))]
    specs.append(parse_spec({"name": "w" * 64, "trajectory": {"type": "waypoints", "points": [
        [i * 1e-7, -1e6 + i] for i in range(300)], "loop": True}, "seed": 2**63 - 1, "duration": 9e8, "sample_time": 1e3, "robot": {"model": "kinematic"}}))
    for exp in specs:
        assert spec_yaml(exp) == yaml.dump(exp.model_dump(mode="json"), Dumper=yaml.SafeDumper, sort_keys=False)


def _waypoints_file(path: Path, n: int) -> Path:
    pts = ",".join(f"[{i % 1000},{(i * 7) % 13}]" for i in range(n))
    path.write_text(f"name: wp\nduration: 10\ntrajectory: {{type: waypoints, points: [{pts}]}}\n")
    return path


@pytest.mark.slow
def test_validating_70000_waypoints_is_light(tmp_path: Path) -> None:
    """Peak memory of `validate` on 70 000 waypoints (main: 360 MB): bounded, not timed."""
    _waypoints_file(tmp_path / "wp.yaml", 70_000)
    code = ("import resource, subprocess, sys;"
            "p = subprocess.run([sys.executable, '-m', 'trapctl', 'validate', 'wp.yaml'], capture_output=True);"
            "print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env={**os.environ}).stdout.split()
    assert out[0] == "0" and int(out[1]) < 200_000, out  # kB


def test_duplicate_keys_are_refused_naming_the_key_and_both_lines(tmp_path: Path) -> None:
    """11: YAML keeps the last of two equal keys silently; a spec must not."""
    (tmp_path / "spec.yaml").write_text("name: a\nduration: 5\nlimits:\n  v_max: 0.5\n  w_max: 1\n  v_max: 0.6\n")
    code, _o, err = invoke(["validate", "spec.yaml"], tmp_path)
    line = one_line(err)
    assert code == 2 and "spec.yaml:6" in line and "limits.v_max" in line and "line 4" in line
    (tmp_path / "spec.yaml").write_text("name: a\nname: b\n")
    code, _o, err = invoke(["run", "spec.yaml"], tmp_path)
    assert code == 2 and "spec.yaml:2: name: duplicate key (first on line 1)" in one_line(err)


# --- 10. bad input is a clear error, never "a bug in trapctl" -----------------------------------


def _flip_in_first_chunk(log: Path) -> None:
    """Flip one byte inside the compressed data of the first zstd chunk (found with the mcap
    library's own record reader, not ours)."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(log, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True)
        offset = 8
        for record in reader.records:
            if isinstance(record, Chunk):
                assert record.compression == "zstd"
                break
            offset = f.tell()
    data = bytearray(log.read_bytes())
    at = data.index(record.data[40:72], offset)
    data[at] ^= 0x5A
    log.write_bytes(bytes(data))


def test_a_flipped_byte_in_a_zstd_chunk(work: Path) -> None:
    run = make_run(work, "o")
    _flip_in_first_chunk(run / "run.mcap")
    for command in (["inspect", "o"], ["compare", "o", "--no-plots"], ["plot", "o"]):
        code, _o, err = invoke(command, work)
        line = one_line(err)
        assert code == 2 and "o/run.mcap" in line and "damaged" in line, (command, line)


def test_a_yaml_given_to_inspect_is_not_an_mcap_file(work: Path) -> None:
    code, _o, err = invoke(["inspect", "spec.yaml"], work)
    assert code == 2 and one_line(err) == ("trapctl: error: spec.yaml: not an MCAP file; give a run folder "
                                           "or a run.mcap log")
    (work / "empty.mcap").write_bytes(b"")
    code, _o, err = invoke(["inspect", "empty.mcap"], work)
    assert code == 2 and "empty" in one_line(err)


@pytest.mark.parametrize("text", ['{"ise": ' + "7" * 5000 + "}", "[" * 100_000 + "]" * 100_000])
def test_a_hostile_summary_json(work: Path, text: str) -> None:
    run = make_run(work, "o")
    (run / "summary.json").write_text(text)
    code, _o, err = invoke(["inspect", "o"], work)
    assert code == 2 and "o/summary.json: not a readable summary" in one_line(err)


def test_a_path_component_over_the_os_limit(work: Path) -> None:
    long = "n" * 300
    for command in (["run", "spec.yaml", "--out", long], ["compare", "spec.yaml", "--out", long],
                    ["inspect", long], ["validate", long], ["clean", long], ["plot", long]):
        code, _o, err = invoke(command, work)
        line = one_line(err)
        assert code == 2 and ("too long" in line.lower() or "longer than" in line), (command, line)
    assert sorted(p.name for p in work.iterdir()) == ["spec.yaml"]


def test_compare_force_onto_a_symlink(work: Path) -> None:
    make_run(work, "a")
    code, _o, err = invoke(["compare", "a", "--out", "target", "--no-plots", "-q"], work)
    assert code == 0, err
    before = tree(work / "target")
    (work / "link").symlink_to("target")  # a link to a real compare folder
    code, _o, err = invoke(["compare", "a", "--out", "link", "--force", "--no-plots"], work)
    assert code == 1 and "symbolic link" in one_line(err)
    assert (work / "link").is_symlink() and tree(work / "target") == before and not partials(work)


@pytest.mark.parametrize("text, field", [
    ("duration: 1.0e12\nsample_time: 1.0e11\n", "duration"),
    ("duration: 4.0e10\nsample_time: 2.0e10\n", "duration"),
    ("trajectory: {type: eight, period: 1.0e-300}\n", "trajectory.period"),
    ("robot: {model: pioneer3at, dynamics: [1.0e-300, 1.0e-300, 1.0e300, 1, 1, 1]}\n", "robot.dynamics"),
])
def test_the_specs_that_validated_and_then_crashed(tmp_path: Path, text: str, field: str) -> None:
    (tmp_path / "edge.yaml").write_text(text)
    for command in ("validate", "run"):
        code, _o, err = invoke([command, "edge.yaml"], tmp_path)
        assert code == 2 and field in one_line(err), err
    assert not (tmp_path / "runs").exists()


def test_the_longest_duration_the_log_can_time_runs(tmp_path: Path) -> None:
    """The edge of the duration bound runs: 4 samples of 10^9 s, log times near 2^32 s."""
    from trapctl.mcaplog import log_info
    from trapctl.runs import run_experiment
    from trapctl.spec import parse_spec

    exp = parse_spec({"duration": 4.2e9, "sample_time": 1e9, "robot": {"model": "kinematic"}})
    res = run_experiment(exp, out=tmp_path / "o")
    info = log_info(res.path / "run.mcap")
    assert info["end_ns"] == 4 * 10**18 and info["end_ns"] // 10**9 < 2**32


# --- the property: whatever validates, runs ------------------------------------------------------


def _unwrap(ann: Any, meta: tuple[Any, ...]) -> tuple[Any, tuple[Any, ...]]:
    while typing.get_origin(ann) is typing.Annotated:
        args = typing.get_args(ann)
        ann, meta = args[0], tuple(meta) + tuple(args[1:])
    return ann, tuple(meta)


def _bounds(meta: tuple[Any, ...]) -> tuple[Any, Any, bool, bool]:
    lo, hi, lo_open, hi_open = -math.inf, math.inf, False, False
    for m in meta:
        if isinstance(m, at.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, at.Ge):
            lo, lo_open = m.ge, False
        elif isinstance(m, at.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, at.Le):
            hi, hi_open = m.le, False
        elif hasattr(m, "metadata"):  # pydantic's FieldInfo inside Annotated
            a, b, c, d = _bounds(tuple(m.metadata))
            if a > lo:
                lo, lo_open = a, c
            if b < hi:
                hi, hi_open = b, d
    return lo, hi, lo_open, hi_open


def _edges(meta: tuple[Any, ...], is_int: bool) -> list[Any]:
    """Both edges of a bound, exactly: the bound itself, the next float inside an open bound,
    and the largest finite number where there is no bound."""
    lo, hi, lo_open, hi_open = _bounds(meta)
    if is_int:
        return [int(lo) if math.isfinite(lo) else -(2**63), int(hi) if math.isfinite(hi) else 2**63 - 1]
    a = math.nextafter(lo, math.inf) if lo_open else (lo if math.isfinite(lo) else -FMAX)
    b = math.nextafter(hi, -math.inf) if hi_open else (hi if math.isfinite(hi) else FMAX)
    return [float(a), float(b)]


def _numeric(ann: Any, meta: tuple[Any, ...], sub: tuple[int, ...] = ()) -> typing.Iterator[tuple[tuple[int, ...], tuple[Any, ...], bool]]:
    ann, meta = _unwrap(ann, meta)
    if ann in (int, float):
        yield sub, meta, ann is int
    elif typing.get_origin(ann) is tuple:
        for i, a in enumerate(typing.get_args(ann)):
            yield from _numeric(a, (), sub + (i,))


def _blocks() -> list[tuple[tuple[str, ...], type[BaseModel], dict[str, Any]]]:
    """(where in the spec, model, the block's tag) for the spec and every union variant."""
    from trapctl.spec import Experiment, OdometryNoise

    out: list[tuple[tuple[str, ...], type[BaseModel], dict[str, Any]]] = [((), Experiment, {})]
    for block, tag in (("trajectory", "type"), ("controller", "variant"), ("robot", "model")):
        ann, _ = _unwrap(Experiment.model_fields[block].annotation, ())
        for cls in typing.get_args(ann):
            out.append(((block,), cls, {tag: cls.model_fields[tag].default}))
    out.append((("robot", "noise"), OdometryNoise, {}))
    return out


def edge_settings() -> list[tuple[tuple[str, ...], dict[str, Any], str, Any]]:
    """Every (block, tag, field, edge value) of every numeric field of every spec model;
    a tuple field is given whole, its default with one item at an edge."""
    out = []
    for where, cls, tag in _blocks():
        for name, info in cls.model_fields.items():
            default = info.get_default(call_default_factory=True)
            for sub, meta, is_int in _numeric(info.annotation, tuple(info.metadata)):
                for value in _edges(meta, is_int):
                    if sub:
                        items = list(default)
                        items[sub[0]] = value
                        out.append((where, tag, name, items))
                    else:
                        out.append((where, tag, name, value))
    for value in _edges((), False):  # the waypoints' points (a list, no default)
        out.append((("trajectory",), {"type": "waypoints"}, "points", [[0.0, 0.0], [value, -value]]))
    return out


EDGES = edge_settings()


def spec_with(settings_: list[tuple[tuple[str, ...], dict[str, Any], str, Any]], base: dict[str, Any]) -> dict[str, Any]:
    """``base`` with each (block, tag, field, value) set; a block of another tag is replaced."""
    spec = json.loads(json.dumps(base))
    for where, tag, name, value in settings_:
        if not where:
            spec[name] = value
            continue
        want = tag if len(where) == 1 else {"model": "pioneer3at"}
        block = spec.get(where[0])
        if not isinstance(block, dict) or any(block.get(k) != v for k, v in want.items()):
            block = spec[where[0]] = dict(want)
        if len(where) == 2:
            block = block.setdefault(where[1], {})
        block[name] = value
    return spec


def runs_or_is_refused(spec: dict[str, Any], tmp: Path) -> str:
    """The rule of item 10: a spec that validates runs (no warning, no crash, finite summary);
    otherwise validation refuses it in one line naming the file."""
    import warnings

    import trapctl.spec
    from trapctl.runs import run_experiment

    try:
        exp = trapctl.spec.parse_spec(spec, "edge.yaml")
        if hasattr(trapctl.spec, "check_cost"):  # (absent before issue 15)
            trapctl.spec.check_cost(exp, "edge.yaml")
    except SpecError as exc:
        assert str(exc).startswith("edge.yaml") and "\n" not in str(exc)
        return "refused"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning of numpy is a breakdown too
        try:
            res = run_experiment(exp, root=tmp)
        except TrapctlError as exc:
            raise AssertionError(f"validated, then refused by the run: {exc}\n{spec}") from None
    assert json.loads((res.path / "summary.json").read_text())["samples"] == exp.n_samples + 1
    return "ran"


# Edges that run, but slowly (seconds per sample): checked in the slow set only.
SLOW_EDGES = {("ltv-mpc", "horizon", 1000), ("ltv-mpc", "eps", 5e-324)}


def _slow(setting: tuple[tuple[str, ...], dict[str, Any], str, Any]) -> bool:
    _where, tag, name, value = setting
    return isinstance(value, (int, float)) and (tag.get("variant"), name, value) in SLOW_EDGES


@pytest.mark.slow
def test_every_edge_of_every_bound_runs_or_is_refused(tmp_path: Path) -> None:
    """Fast form: each bound's two edges, one field at a time, on a 1 s run."""
    assert len(EDGES) > 100
    outcomes = {"ran": 0, "refused": 0}
    for setting in EDGES:
        if not _slow(setting):
            spec = spec_with([setting], {"name": "edge", "duration": 1.0, "sample_time": 0.1})
            outcomes[runs_or_is_refused(spec, tmp_path)] += 1
    assert outcomes["ran"] > 60 and outcomes["refused"] > 10, outcomes


@pytest.mark.slow
def test_the_slow_edges_run_or_are_refused(tmp_path: Path) -> None:
    slow = [s for s in EDGES if _slow(s)]
    assert len(slow) == len(SLOW_EDGES)
    for setting in slow:
        runs_or_is_refused(spec_with([setting], {"name": "edge", "duration": 0.3, "sample_time": 0.1}), tmp_path)


PROPERTY = settings(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))


@pytest.mark.slow
@settings(PROPERTY, max_examples=150)
@given(st.lists(st.sampled_from([e for e in EDGES if not _slow(e)]), min_size=2, max_size=6),
       st.sampled_from([1.0, 10.0, 30.0]), st.sampled_from([0.1, 1.0]))
def test_specs_with_many_fields_at_their_edges_run_or_are_refused(
    tmp_path_factory: pytest.TempPathFactory, settings_: list[Any], duration: float, sample_time: float
) -> None:
    """Slow form: several fields at their edges at once, on longer runs."""
    base = {"name": "edge", "duration": duration, "sample_time": sample_time}
    runs_or_is_refused(spec_with(settings_, base), tmp_path_factory.mktemp("edge"))


# --- 11. types in inspect; matplotlib's cache ------------------------------------------------------


def test_inspect_compares_types_not_only_values(work: Path) -> None:
    run = make_run(work, "o")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["clipped_samples"] == 0 and type(summary["clipped_samples"]) is int
    summary["clipped_samples"] = False  # == 0 in Python, a different JSON value
    (run / "summary.json").write_text(json.dumps(summary))
    code, _o, err = invoke(["inspect", "o"], work)
    assert code == 1 and "clipped_samples" in one_line(err)
    summary["clipped_samples"] = 0.0
    (run / "summary.json").write_text(json.dumps(summary))
    code, _o, err = invoke(["inspect", "o"], work)
    assert code == 1 and "clipped_samples" in one_line(err)


@pytest.mark.slow
def test_matplotlib_is_quiet_when_home_is_read_only(work: Path) -> None:
    make_run(work, "o")
    (work / "a-file").write_text("")  # HOME under a file: nothing can be created there, even by root
    env = {"HOME": str(work / "a-file" / "home"), "XDG_CONFIG_HOME": "", "XDG_CACHE_HOME": ""}
    env_clean = {k: v for k, v in os.environ.items() if k != "MPLCONFIGDIR"}
    r = subprocess.run([sys.executable, "-m", "trapctl", "plot", "o", "--out", "figs"], cwd=work, text=True,
                       capture_output=True, env={**env_clean, **env}, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (work / "figs" / "paths.png").is_file()


def test_a_run_waits_for_a_clean_probing_its_new_folder_instead_of_going_on_unlocked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`trapctl clean` takes each .partial-* folder's lock for a moment to see whether a run holds
    it. A run whose own flock landed in that moment went on without a lock (try_flock said
    "busy"), so the next clean could remove the folder it was writing. The run now waits."""
    import fcntl
    import threading

    import trapctl.folders as folders

    real = folders.try_flock

    def probed(folder: Path) -> tuple[int | None, bool]:
        fd = os.open(folder, os.O_RDONLY)  # a second open file: flock conflicts as between processes
        fcntl.flock(fd, fcntl.LOCK_EX)
        threading.Timer(0.2, os.close, args=(fd,)).start()
        monkeypatch.setattr(folders, "try_flock", real)
        return real(folder)

    monkeypatch.setattr(folders, "try_flock", probed)
    tmp, fd = folders.locked_temp(tmp_path, "run", "what")
    try:
        assert fd is not None and folders.in_use(tmp)
    finally:
        folders.unlock(fd)
