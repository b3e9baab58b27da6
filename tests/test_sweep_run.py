"""Sweeps run for real: local process pools (1 and 2 workers), a real local Ray instance,
failing runs, resume (after deleted records and after a real SIGINT), statistics against the
raw rows, the report and figures (issue 11).

One small sweep (pioneer3at, 3 s runs with odometry noise, 24 runs of which 8 fail) is run
once per executor; Ray starts once for the module. The 8 failures are real: the `ltv-mpc` runs
need OSQP, which this module hides from every worker process (a package on PYTHONPATH that
refuses to import), as on a cluster node where the `mpc` extra is missing. Validation in the
driver never imports the solver, so the sweep starts and those runs fail in their workers.
(Specs that validate but crash the closed loop no longer exist to build failures from: issue
15 made validation refuse them.)
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import stats as sps

from trapctl.sweep.expand import expand, load_sweep
from trapctl.sweep.runner import run_sweep
from trapctl.sweep.stats import METRICS

P3DX = [0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590]
SWEEP: dict[str, Any] = {
    "name": "tiny",
    "base": {
        "name": "tiny-base",
        "duration": 3.0,
        "trajectory": {"type": "circle", "radius": 1.5, "speed": 0.3},
        "robot": {"model": "pioneer3at", "substeps": 4, "noise": {"position_std": 0.01, "heading_std": 0.01}},
    },
    "controllers": ["c1", "c2", "ltv-mpc"],
    "grid": {"robot.dynamics": [P3DX, [0.6, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590]],
             "limits.w_max": [0.3, 0.5]},
    "seeds": 2,
    "seed": 5,
}
TOTAL = 2 * 2 * 3 * 2  # dynamics × w_max × controllers × seeds
FAILING = 2 * 2 * 1 * 2  # the ltv-mpc runs


def trapctl(*args: str, **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "trapctl", *args], capture_output=True, text=True, **kwargs)


@pytest.fixture(scope="module", autouse=True)
def workers_without_osqp(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Every process started from here on (CLI subprocesses, spawned pool workers, Ray's
    workers) finds an `osqp` that refuses to import. Spawned pool workers take this process's
    sys.path rather than PYTHONPATH, so the folder goes first on both while the module runs;
    nothing in this process imports osqp meanwhile (the ltv-mpc runs happen in workers)."""
    hide = tmp_path_factory.mktemp("no-osqp")
    (hide / "osqp").mkdir()
    (hide / "osqp" / "__init__.py").write_text('raise ImportError("osqp is not installed on this worker")\n')
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(hide), before) if p)
    sys.path.insert(0, str(hide))
    yield hide
    sys.path.remove(str(hide))
    if before is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = before


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sweepfile") / "tiny.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    return path


def expansion_of(path: Path) -> Any:
    sweep, base = load_sweep(path)
    return expand(sweep, base, str(path))


@pytest.fixture(scope="module")
def reference(sweep_file: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """The sweep through the CLI on one local worker, with --log."""
    out = tmp_path_factory.mktemp("one") / "sweep"
    proc = trapctl("sweep", str(sweep_file), "--out", str(out), "--workers", "1", "--log", "--quiet")
    return out, proc


@pytest.fixture(scope="module")
def ray_instance(workers_without_osqp: Path) -> Any:
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_every_run_is_recorded_and_failures_are_rows(reference: tuple[Path, Any]) -> None:
    out, proc = reference
    # A failing run is a row; the sweep goes on; exit code 1 with the count.
    assert proc.returncode == 1, proc.stderr
    assert f"{FAILING} of {TOTAL} runs failed" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert proc.stdout.strip() == str(out)
    rows = read_csv(out / "results.csv")
    assert len(rows) == TOTAL
    assert [r["run_id"] for r in rows] == sorted(r["run_id"] for r in rows)
    bad = [r for r in rows if r["status"] == "error"]
    assert len(bad) == FAILING
    assert all(r["controller"] == "ltv-mpc" and "OSQP" in r["error"] for r in bad)
    assert all(r["error"] and "\n" not in r["error"] and r["ise"] == "" for r in bad)
    good = [r for r in rows if r["status"] == "ok"]
    assert all(float(r["ise"]) > 0 and r["error"] == "" for r in good)
    assert len(list((out / "runs").glob("*.json"))) == TOTAL
    # The wall clock stays out of the table and goes to timing.jsonl, one line per run.
    header = (out / "results.csv").read_text().splitlines()[0]
    assert "wall" not in header and "solve_time" not in header
    timing = [json.loads(line) for line in (out / "timing.jsonl").read_text().splitlines()]
    assert sorted(t["run_id"] for t in timing) == sorted(r["run_id"] for r in rows)
    assert all(t["wall_s"] > 0 for t in timing)


def test_log_writes_a_readable_mcap_per_ok_run(reference: tuple[Path, Any]) -> None:
    from mcap.reader import make_reader

    out, _ = reference
    rows = read_csv(out / "results.csv")
    logs = sorted(p.stem for p in (out / "logs").glob("*.mcap"))
    assert logs == sorted(r["run_id"] for r in rows if r["status"] == "ok")
    with open(out / "logs" / f"{logs[0]}.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0


def test_two_workers_give_the_same_bytes(reference: tuple[Path, Any], sweep_file: Path, tmp_path: Path) -> None:
    out, _ = reference
    result = run_sweep(expansion_of(sweep_file), tmp_path / "two", executor="local", workers=2, analyse=False)
    assert result.failed == FAILING
    assert (tmp_path / "two" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


@pytest.mark.slow  # Ray's start-up and shutdown alone cost ~9 s on the shared 2-core machine
def test_ray_gives_the_same_bytes(reference: tuple[Path, Any], sweep_file: Path, tmp_path: Path,
                                  ray_instance: Any) -> None:
    out, _ = reference
    result = run_sweep(expansion_of(sweep_file), tmp_path / "ray", executor="ray", workers=2)
    assert result.complete and result.failed == FAILING
    assert ray_instance.is_initialized()  # an instance it did not start is left running
    assert (tmp_path / "ray" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()
    assert (tmp_path / "ray" / "stats.csv").read_bytes() == (out / "stats.csv").read_bytes()
    workers = {json.loads(line)["worker"] for line in (tmp_path / "ray" / "timing.jsonl").read_text().splitlines()}
    assert os.getpid() not in {int(w.rsplit(":", 1)[1]) for w in workers}  # ran in Ray's workers


def test_stats_match_a_hand_computation_on_the_raw_rows(reference: tuple[Path, Any]) -> None:
    out, _ = reference
    rows = [r for r in read_csv(out / "results.csv") if r["status"] == "ok"]
    st = read_csv(out / "stats.csv")
    point = {(s["point"], s["controller"], s["metric"]): s for s in st if s["kind"] == "point"}
    paired = {(s["point"], s["controller"], s["baseline"], s["metric"]): s for s in st if s["kind"] == "paired"}
    points = sorted({r["point"] for r in rows})
    assert len(point) == len(points) * 2 * len(METRICS)
    for p in points:
        for metric in METRICS:
            vals = {c: {r["replica"]: float(r[metric]) for r in rows if r["point"] == p and r["controller"] == c}
                    for c in ("c1", "c2")}
            for c in ("c1", "c2"):
                x = np.array(list(vals[c].values()))
                s = point[(p, c, metric)]
                assert int(s["n"]) == 2
                assert float(s["mean"]) == pytest.approx(x.mean(), rel=1e-12, abs=1e-300)
                assert float(s["std"]) == pytest.approx(x.std(ddof=1), rel=1e-9, abs=1e-300)
                if x.std() > 0:
                    lo, hi = sps.t.interval(0.95, 1, loc=x.mean(), scale=sps.sem(x))
                    assert float(s["ci_low"]) == pytest.approx(lo, rel=1e-9)
                    assert float(s["ci_high"]) == pytest.approx(hi, rel=1e-9)
            d = np.array([vals["c1"][k] - vals["c2"][k] for k in sorted(vals["c1"])])
            s = paired[(p, "c1", "c2", metric)]
            assert float(s["mean"]) == pytest.approx(d.mean(), rel=1e-9, abs=1e-12)
            assert float(s["win_rate"]) == pytest.approx(np.mean(d < 0))
    # The noise matters: the two replicas of a point differ (distinct derived seeds).
    assert any(float(s["std"]) > 0 for s in point.values() if s["metric"] == "ise")


def test_report_is_markdown_and_every_figure_exists(reference: tuple[Path, Any]) -> None:
    from markdown_it import MarkdownIt
    from matplotlib.image import imread

    out, _ = reference
    text = (out / "report.md").read_text()
    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    assert sum(t.type == "table_open" for t in tokens) >= 3  # axes, ranking, pair c1 vs c2
    images = [c.attrs["src"] for t in tokens if t.type == "inline" for c in (t.children or []) if c.type == "image"]
    assert images and all((out / src).is_file() for src in images)
    assert "### c1 vs c2" in text and "failed" in text.lower()
    figures = sorted((out / "figures").glob("*.png"))
    assert {f.name for f in figures} >= {"vs_robot.dynamics.png", "vs_limits.w_max.png"}
    for f in figures:
        img = imread(f)
        assert img.shape[0] > 200 and img.shape[1] > 300 and float(img.std()) > 0.01


def test_resume_skips_what_is_done(reference: tuple[Path, Any], sweep_file: Path, tmp_path: Path) -> None:
    out, _ = reference
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "logs")
    records = sorted((copy / "runs").glob("*.json"))
    for p in records[::3]:
        p.unlink()
    (copy / "results.csv").unlink()
    (copy / "stats.csv").unlink()
    result = run_sweep(expansion_of(sweep_file), copy, workers=1, resume=True)
    assert result.skipped == TOTAL - len(records[::3]) and result.ran == len(records[::3])
    assert (copy / "results.csv").read_bytes() == (out / "results.csv").read_bytes()
    assert (copy / "stats.csv").read_bytes() == (out / "stats.csv").read_bytes()


def test_resume_refuses_a_changed_sweep_and_says_what_changed(reference: tuple[Path, Any], tmp_path: Path) -> None:
    out, _ = reference
    changed = {**SWEEP, "grid": {**SWEEP["grid"], "limits.w_max": [0.3, 0.6]}}
    path = tmp_path / "changed.yaml"
    path.write_text(yaml.safe_dump(changed, sort_keys=False))
    before = sorted(p.name for p in out.rglob("*"))
    proc = trapctl("sweep", str(path), "--resume", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "grid.limits.w_max" in proc.stderr and "0.5" in proc.stderr and "0.6" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in out.rglob("*")) == before


@pytest.mark.slow
def test_resume_alone_reads_the_folders_own_sweep(reference: tuple[Path, Any], tmp_path: Path) -> None:
    out, _ = reference
    copy = tmp_path / "again"
    shutil.copytree(out, copy)
    # --resume DIR without a sweep file: the folder's sweep.yaml; nothing is left to run.
    again = trapctl("sweep", "--resume", str(copy))
    assert again.returncode == 1, again.stderr
    assert f"{TOTAL} runs ({TOTAL} already done), 0 run now" in again.stdout
    assert (copy / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


@pytest.mark.slow
def test_sigint_mid_sweep_keeps_finished_runs_and_resume_completes_the_same_table(tmp_path: Path) -> None:
    # 60 runs of 30 s: long enough to interrupt in the middle on 2 workers.
    doc = {"name": "int", "base": {**SWEEP["base"], "duration": 30.0, "robot": {"model": "pioneer3at"}},
           "controllers": ["c1", "c2"], "grid": {"limits.w_max": [0.3, 0.35, 0.4, 0.45, 0.5]}, "seeds": 6}
    path = tmp_path / "int.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    whole = tmp_path / "whole"
    assert trapctl("sweep", str(path), "--out", str(whole), "--quiet").returncode == 0
    out = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "trapctl", "sweep", str(path), "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (out / "runs").is_dir() and len(list((out / "runs").glob("*.json"))) >= 5:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the driver and its workers
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err and len(err.strip().splitlines()) == 1, err
    done = list((out / "runs").glob("*.json"))
    table = read_csv(out / "results.csv")
    assert 5 <= len(table) == len(done) < 60
    assert not list((out / "runs").glob(".*"))  # no half-written record
    resumed = trapctl("sweep", str(path), "--resume", str(out), "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "results.csv").read_bytes() == (whole / "results.csv").read_bytes()
    assert (out / "stats.csv").read_bytes() == (whole / "stats.csv").read_bytes()


def test_results_are_typed_for_pandas_polars_and_parquet(reference: tuple[Path, Any]) -> None:
    # Optional readers (not in the test extra): skipped where they are not installed.
    out, _ = reference
    pd = pytest.importorskip("pandas")
    frame = pd.read_csv(out / "results.csv")
    assert frame["ise"].dtype == "float64" and frame["seed"].dtype == "int64"
    assert frame["reference_admissible"].dropna().map(type).eq(bool).all()
    assert frame["limits.w_max"].dtype == "float64" and len(frame) == TOTAL
    pl = pytest.importorskip("polars")
    assert pl.read_csv(out / "results.csv").schema["clipped_samples"] == pl.Int64
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == TOTAL and str(table.schema.field("ise").type) == "double"
