"""The sweep folder as input: what `--resume` accepts from runs/ and sweep.yaml, the folder's
lock, and where a sweep refuses to write (issue 29).

One small kinematic sweep (2 points × 2 seeds, 2 s runs) is run once for the module; each test
works on a copy of its folder, so a refused `--resume` starts no worker at all.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from trapctl.cli import app

BASE = {
    "name": "base",
    "duration": 2.0,
    "trajectory": {"type": "circle", "radius": 1.5, "speed": 0.3},
    "controller": {"variant": "c1"},
    "robot": {"model": "kinematic"},
}
SWEEP = {"name": "store", "base": BASE, "grid": {"limits.v_max": [0.4, 0.5]}, "seeds": 2, "seed": 3}


def invoke(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def trapctl(*args: str, **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "trapctl", *args], capture_output=True, text=True, **kwargs)


def one_line(result: Any, code: int, needles: list[str]) -> str:
    cli = hasattr(result, "exit_code")
    out = result.output if cli else result.stderr
    assert (result.exit_code if cli else result.returncode) == code, out
    line = out.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line and "internal error" not in line, line
    for needle in needles:
        assert needle in line, (needle, line)
    return line


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sweepfile") / "store.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    out = tmp_path_factory.mktemp("ref") / "sweep"
    result = invoke("sweep", str(path), "--out", str(out), "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture()
def copy(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(folder, out)
    return out


def listing(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def records(path: Path) -> list[Path]:
    return sorted((path / "runs").glob("*.json"))


# --- what a record vouches for ------------------------------------------------------------


def test_each_record_carries_the_hash_of_the_spec_it_ran_and_a_digest(folder: Path) -> None:
    # Independently of trapctl's expansion: the resolved spec of limits.v_max=0.4 or 0.5 and
    # the run's seed, through pydantic and the standard json module.
    from trapctl.spec import parse_spec

    for p in records(folder):
        rec = json.loads(p.read_text())
        value = SWEEP["grid"]["limits.v_max"][rec["point"]]  # one axis: point i is its i-th value
        spec = parse_spec({**BASE, "limits": {"v_max": value}, "seed": rec["seed"]}).model_dump(mode="json")
        text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
        assert rec["spec_sha256"] == hashlib.sha256(text.encode()).hexdigest()
        assert p.stem == rec["run_id"] == rec["spec_sha256"][:16]
        body = {k: v for k, v in rec.items() if k != "digest"}
        assert rec["digest"] == hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# --- records that do not match the sweep ----------------------------------------------------


def test_resume_refuses_records_that_an_edited_sweep_yaml_would_relabel(copy: Path) -> None:
    # 0.4 → 0.45 in the folder's own sweep.yaml: the runs simulated at 0.4 must not become rows
    # labelled 0.45 (before: exit 0, and results.csv said 0.45 for them).
    text = (copy / "sweep.yaml").read_text()
    assert text.count("- 0.4\n") == 1
    (copy / "sweep.yaml").write_text(text.replace("- 0.4\n", "- 0.45\n"))
    before = listing(copy)
    line = one_line(invoke("sweep", "--resume", str(copy)), 2, [str(copy / "runs"), "2 run records",
                                                               str(copy / "sweep.yaml"), "changed"])
    assert "point 0" in line
    assert listing(copy) == before  # nothing ran, nothing was rewritten


def test_an_alias_bomb_in_the_folders_sweep_yaml_is_refused_before_it_is_built(copy: Path) -> None:
    # 9 levels of 10 aliases (10**10 values) for a grid value of sweep.yaml. Before: the
    # comparison with the sweep file printed the stored value, and ran out of memory.
    parts = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    parts += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    text = (copy / "sweep.yaml").read_text()
    (copy / "sweep.yaml").write_text(text.replace("- 0.4\n", "- {" + ", ".join(parts) + "}\n", 1))
    before = listing(copy)

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    try:
        r = trapctl("sweep", "--resume", str(copy), timeout=60, preexec_fn=limit)
    except subprocess.TimeoutExpired:
        pytest.fail("an alias bomb in sweep.yaml was still being expanded after 60 s")
    one_line(r, 2, [str(copy / "sweep.yaml"), "aliases expand to more than"])
    assert listing(copy) == before


def test_an_unknown_key_in_the_folders_sweep_yaml_lists_the_sweep_files_keys(copy: Path) -> None:
    text = (copy / "sweep.yaml").read_text()
    assert text.count("  grid:\n") == 1
    (copy / "sweep.yaml").write_text(text.replace("  grid:\n", "  grdi:\n"))
    line = one_line(invoke("sweep", "--resume", str(copy)), 2, [str(copy / "sweep.yaml"),
                                                               "grdi: unknown key; did you mean 'grid'?"])
    assert "sample_time" not in line  # not the spec's keys


def test_a_record_copied_under_another_name_is_refused(copy: Path) -> None:
    first = records(copy)[0]
    shutil.copy(first, copy / "runs" / "0123456789abcdef.json")
    before = listing(copy)
    one_line(invoke("sweep", "--resume", str(copy)), 2,
             [str(copy / "runs" / "0123456789abcdef.json"), f"holds run {first.stem}", "file name"])
    assert listing(copy) == before


def _edit_ise(rec: dict[str, Any]) -> dict[str, Any]:
    return {**rec, "summary": {**rec["summary"], "ise": rec["summary"]["ise"] / 2}}


@pytest.mark.parametrize(
    "content, needle",
    [
        ("{}", "missing run_id"),
        ("[]", "a JSON list"),
        ("null", "a JSON NoneType"),
        ('"text"', "a JSON str"),
        ('{"run_id": 3', "not JSON"),
        ("\xff\xfe", "not JSON"),
        (_edit_ise, "digest does not match"),  # a figure edited by hand
        (lambda r: {k: v for k, v in r.items() if k != "digest"}, "missing digest"),
        (lambda r: {**r, "point": "0"}, "point is not a int"),
        (lambda r: {**r, "status": "fine"}, "status"),
    ],
)
def test_a_damaged_record_is_one_clear_line(copy: Path, content: Any, needle: str) -> None:
    # Before: `{}` was "internal error: KeyError: 'run_id'", `[]` a TypeError, and an edited
    # ISE went into results.csv and the statistics unchecked.
    target = records(copy)[1]
    if callable(content):
        target.write_text(json.dumps(content(json.loads(target.read_text()))))
    else:
        target.write_bytes(content.encode("utf-8", "surrogateescape") if content != "\xff\xfe" else b"\xff\xfe")
    before = listing(copy)
    one_line(invoke("sweep", "--resume", str(copy)), 2, [str(target), needle, "delete it and --resume"])
    assert listing(copy) == before


def test_deleting_the_refused_record_lets_resume_redo_it(folder: Path, copy: Path) -> None:
    target = records(copy)[0]
    target.write_text("{}")
    assert invoke("sweep", "--resume", str(copy)).exit_code == 2
    target.unlink()
    result = invoke("sweep", "--resume", str(copy), "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    assert (copy / "results.csv").read_bytes() == (folder / "results.csv").read_bytes()
    assert target.read_bytes() == (folder / "runs" / target.name).read_bytes()


# --- what is not a record ---------------------------------------------------------------------


def test_a_fifo_in_runs_is_refused_without_waiting_on_it(copy: Path) -> None:
    fifo = copy / "runs" / "feedfacefeedface.json"
    os.mkfifo(fifo)
    try:
        r = trapctl("sweep", "--resume", str(copy), timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("--resume waited on a FIFO in runs/")
    one_line(r, 2, [str(fifo), "a FIFO"])


def test_runs_that_is_a_file_is_a_clear_error(copy: Path) -> None:
    shutil.rmtree(copy / "runs")
    (copy / "runs").write_text("not a folder\n")
    line = one_line(invoke("sweep", "--resume", str(copy)), 2, [str(copy / "runs"), "is a file"])
    assert "File exists" not in line


def test_a_symbolic_link_in_runs_is_refused(copy: Path, tmp_path: Path) -> None:
    target = records(copy)[0]
    shutil.move(target, tmp_path / "elsewhere.json")
    target.symlink_to(tmp_path / "elsewhere.json")
    one_line(invoke("sweep", "--resume", str(copy)), 2, [str(target), "symbolic link"])


# --- one driver per folder ----------------------------------------------------------------------


def test_a_second_resume_of_a_folder_in_use_is_refused(copy: Path) -> None:
    # The first driver holds the folder (as for the whole of a sweep); before, the second went
    # ahead and redid every run still to do.
    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.store import SweepStore

    path = copy.parent / "s.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    records(copy)[0].unlink()  # one run left to do
    exp = expand(*load_sweep(path), str(path))
    with SweepStore.resume(copy, exp.document()):
        before = listing(copy)
        one_line(invoke("sweep", "--resume", str(copy)), 1, [str(copy), "another trapctl sweep is running"])
        assert listing(copy) == before
    # and once it is released, the folder can be continued
    assert invoke("sweep", "--resume", str(copy), "--workers", "1", "-q").exit_code == 0


@pytest.mark.slow  # a real second process beside a real running sweep (~10 s)
def test_two_processes_resuming_one_folder(tmp_path: Path) -> None:
    doc = {**SWEEP, "base": {**BASE, "duration": 400.0}, "seeds": 6}
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "trapctl", "sweep", str(path), "--out", str(out), "-w", "1", "-q"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        import time

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list((out / "runs").glob("*.json")):
            time.sleep(0.05)
        assert list((out / "runs").glob("*.json")), "the first sweep wrote no record"
        second = trapctl("sweep", "--resume", str(out), timeout=60)
        one_line(second, 1, [str(out), "another trapctl sweep is running"])
    finally:
        os.killpg(first.pid, signal.SIGINT)
        first.communicate(timeout=60)
    assert first.returncode == 130


# --- where a sweep writes ------------------------------------------------------------------------


def test_out_onto_a_symbolic_link_is_refused_as_run_refuses_it(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    one_line(invoke("sweep", str(path), "--out", str(link)), 1, [str(link), "symbolic link"])
    assert list(target.iterdir()) == []  # before: the whole sweep was written through the link
    spec = tmp_path / "one.yaml"
    spec.write_text(yaml.safe_dump(BASE))
    assert invoke("run", str(spec), "--out", str(link)).exit_code == 1  # as `run` does


@pytest.mark.slow
def test_a_full_disk_while_drawing_names_the_figure(tmp_path: Path) -> None:
    # RLIMIT_FSIZE: every write past 30 kB fails (EFBIG) as on a full disk; the records, tables
    # and stats are smaller, the first figure (~50 kB) is not. Before: "cannot write to stdout".
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    out = tmp_path / "out"

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (30_000, 30_000))

    r = trapctl("sweep", str(path), "--out", str(out), "-q", "-w", "1", preexec_fn=limit, timeout=120)
    line = one_line(r, 1, [str(out / "figures" / "vs_limits.v_max.png"), "cannot write", "File too large"])
    assert "stdout" not in line
    assert list((out / "figures").iterdir()) == []  # no half-written figure
