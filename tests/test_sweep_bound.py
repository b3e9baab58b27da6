"""``trapctl sweep --bound`` for real (issue 14): one whole-run optimum per scenario, solved in
the workers, and ``gap_to_optimum`` = ISE / optimum − 1 in results.csv, stats.csv and report.md.

Two small sweeps (10 s runs): a kinematic one (circle and square × two W_max, three
controllers, two seeds) run on 1 and 2 local workers, and a pioneer3at one with odometry noise
on/off and a command delay of 0 or 2 samples (four points, but only two optima: noise and
seed do not change the optimum of the true pose, the delay does).
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("casadi")

from trapctl.sweep.expand import expand  # noqa: E402
from trapctl.sweep.model import SweepFile  # noqa: E402
from trapctl.sweep.runner import run_sweep  # noqa: E402

CIRCLE = {"type": "circle", "radius": 1.5, "speed": 0.3}
SQUARE = {"type": "square", "side": 2.0, "speed": 0.3, "start": [1.0, 1.0]}
KIN: dict[str, Any] = {
    "name": "kin-bound",
    "base": {"name": "kb", "duration": 10.0, "trajectory": CIRCLE, "robot": {"model": "kinematic"}},
    "controllers": ["c1", "c2", "c3"],
    "grid": {"trajectory": [CIRCLE, SQUARE], "limits.w_max": [0.3, 0.5]},
    "seeds": 2,
    "seed": 3,
}
NOISE = {"position_std": 0.01, "heading_std": 0.02}
P3: dict[str, Any] = {
    "name": "p3-bound",
    "base": {"name": "pb", "duration": 10.0, "trajectory": CIRCLE,
             "robot": {"model": "pioneer3at", "substeps": 4}},
    "controllers": ["c1", "c2"],
    "grid": {"robot.noise": [{"position_std": 0.0, "heading_std": 0.0}, NOISE], "robot.delay_samples": [0, 2]},
    "seeds": 3,
    "seed": 11,
}


def expansion(doc: dict[str, Any]) -> Any:
    sweep = SweepFile.model_validate(doc)
    return expand(sweep, dict(doc["base"]), "<test>")


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def optimum_lines(folder: Path) -> list[dict[str, Any]]:
    lines = [json.loads(x) for x in (folder / "timing.jsonl").read_text().splitlines()]
    return [t for t in lines if t.get("kind") == "optimum"]


@pytest.fixture(scope="module")
def kin(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("kin")
    one = run_sweep(expansion(KIN), root / "one", workers=1, bound=True)
    two = run_sweep(expansion(KIN), root / "two", workers=2, bound=True, analyse=False)
    assert one.complete and two.complete and one.failed == two.failed == 0
    return one.path, two.path


@pytest.fixture(scope="module")
def p3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    calls: list[tuple[int, int, int]] = []
    res = run_sweep(expansion(P3), tmp_path_factory.mktemp("p3") / "s", workers=2, bound=True,
                    progress=lambda *a: calls.append(a))
    assert res.complete and res.failed == 0 and res.optima == 2 and res.optima_failed == 0
    # progress counts the 2 optima as work beside the 24 runs, and reaches its total
    assert calls[0] == (0, 0, 26) and calls[-1] == (26, 0, 26)
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    return res.path


@pytest.mark.slow
def test_gap_is_ise_over_optimum_minus_one(kin: tuple[Path, Path], p3: Path) -> None:
    for folder in (kin[0], p3):
        rows = read_csv(folder / "results.csv")
        records = {p.stem: json.loads(p.read_text()) for p in (folder / "optima").glob("*.json")}
        by_ise = {r["optimum"]["ise"] for r in records.values()}
        for r in rows:
            ise, opt, gap = float(r["ise"]), float(r["optimum_ise"]), float(r["gap_to_optimum"])
            # the column is a record's figure or, when a run of the scenario beat every start, that run's
            assert opt in by_ise or r["optimum_source"].startswith("run ")
            assert gap == pytest.approx(ise / opt - 1.0, rel=0, abs=1e-15)
            assert r["optimum_status"] == "Solve_Succeeded" and r["optimum_converged"] == "true"
            lb = float(r["optimum_lower_bound"])
            assert 0.0 < lb <= opt and float(r["gap_bound"]) == pytest.approx(ise / lb - 1.0, rel=0, abs=1e-12)
            assert float(r["gap_bound"]) >= gap


@pytest.mark.slow
def test_the_optimum_is_below_every_run_of_its_scenario(kin: tuple[Path, Path], p3: Path) -> None:
    rows = read_csv(kin[0] / "results.csv")
    by_point: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    assert len(by_point) == 4
    for point_rows in by_point.values():
        assert len({r["optimum_ise"] for r in point_rows}) == 1  # one optimum per scenario
        o = float(point_rows[0]["optimum_ise"])
        assert all(float(r["ise"]) >= o * (1 - 1e-9) for r in point_rows)
    # The square's corners: every controller is well above the optimum (issue 14: +390 % for C1
    # at 90 s); the circle's C2 within a few per cent.
    sq = [r for r in rows if "square" in r["trajectory"]]
    assert min(float(r["gap_to_optimum"]) for r in sq) > 0.05
    # Noise: the optimum of the true pose bounds every noisy seed too.
    for r in read_csv(p3 / "results.csv"):
        assert float(r["ise"]) >= float(r["optimum_ise"]) * (1 - 1e-9), r


@pytest.mark.slow
def test_one_optimum_per_scenario(kin: tuple[Path, Path], p3: Path) -> None:
    one, two = kin
    # kinematic: 4 points (trajectory × W_max), each shared by 3 controllers × 2 seeds
    for folder in (one, two):
        assert len(list((folder / "optima").glob("*.json"))) == 4
        assert len(optimum_lines(folder)) == 4  # four solves, no more
    # pioneer3at: 4 points, but noise on/off share their optimum: 2 solves (delay 0 and 2)
    assert len(list((p3 / "optima").glob("*.json"))) == 2
    assert len(optimum_lines(p3)) == 2
    rows = read_csv(p3 / "results.csv")
    by_delay: dict[str, set[str]] = {}
    for r in rows:
        by_delay.setdefault(r["robot.delay_samples"], set()).add(r["optimum_ise"])
    assert sorted(by_delay) == ["0", "2"] and all(len(v) == 1 for v in by_delay.values())
    assert by_delay["0"] != by_delay["2"]


@pytest.mark.slow
def test_the_shared_optimum_equals_each_runs_own(p3: Path) -> None:
    """Leaving seed and noise out of the key changes nothing: the optimum solved from one noisy
    run's own resolved spec (its seed, its noise) is the shared record's, to 1e-9."""
    from trapctl.optimum import whole_run_optimum
    from trapctl.spec import Experiment

    rows = read_csv(p3 / "results.csv")
    r = next(r for r in rows if r["robot.noise"] != "{heading_std: 0.0, position_std: 0.0}"
             and "0.01" in r["robot.noise"] and r["robot.delay_samples"] == "2")
    ex = expansion(P3)
    run = next(x for x in ex.runs if x.run_id == r["run_id"])
    experiment = Experiment.model_validate(json.loads(ex.spec_json(run)))
    assert experiment.robot.noise.position_std == 0.01 and experiment.seed == int(r["seed"])
    own = whole_run_optimum(experiment)
    assert own.ise == pytest.approx(float(r["optimum_ise"]), rel=1e-9)


@pytest.mark.slow  # the kin fixture: two sweeps with optima (~6 s)
def test_one_and_two_workers_give_the_same_bytes(kin: tuple[Path, Path]) -> None:
    one, two = kin
    assert (one / "results.csv").read_bytes() == (two / "results.csv").read_bytes()
    assert sorted(p.name for p in (one / "optima").glob("*.json")) == sorted(p.name for p in (two / "optima").glob("*.json"))


@pytest.mark.slow  # the kin fixture: two sweeps with optima (~6 s)
def test_stats_and_report_carry_the_gap(kin: tuple[Path, Path]) -> None:
    one, _ = kin
    rows = read_csv(one / "results.csv")
    stats = [s for s in read_csv(one / "stats.csv") if s["metric"] == "gap_to_optimum"]
    assert len(stats) == 4 * 3  # per point and controller
    for s in stats:
        gaps = [float(r["gap_to_optimum"]) for r in rows if r["point"] == s["point"] and r["controller"] == s["controller"]]
        assert int(s["n"]) == len(gaps) == 2
        assert float(s["mean"]) == pytest.approx(sum(gaps) / len(gaps), abs=1e-15)
    report = (one / "report.md").read_text()
    assert "## Gap to the whole-run optimum" in report and "4 distinct optima" in report
    assert "gap_to_optimum (ISE / best known optimum − 1)" in report  # the ranking's column


@pytest.mark.slow
def test_resume_solves_only_the_missing_optimum(p3: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(p3, copy)
    victim = sorted((copy / "optima").glob("*.json"))[0]
    victim.unlink()
    run_rec = sorted((copy / "runs").glob("*.json"))[0]
    run_rec.unlink()
    (copy / "timing.jsonl").write_text("")
    # Without --bound: a folder that holds optima keeps its columns and fills the missing one.
    res = run_sweep(expansion(P3), copy, workers=1, resume=True, analyse=False)
    assert res.complete and res.ran == 1
    assert len(optimum_lines(copy)) == 1 and victim.is_file()
    assert (copy / "results.csv").read_bytes() == (p3 / "results.csv").read_bytes()


def test_missing_extra_is_one_line_exit_2(tmp_path: Path) -> None:
    import yaml

    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(KIN, sort_keys=False))
    code = ("import sys; sys.modules['casadi'] = None\n"  # as if trapctl[mpc] were not installed
            "from trapctl.cli import main; sys.argv = ['trapctl', *sys.argv[1:]]; main()")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", code, "sweep", str(f), "--bound", "--out", str(out), "-q"],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'trapctl[mpc]'" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_failed_solve_is_a_record_and_empty_gaps() -> None:
    """In this process (no pool): a solve that raises (here: a spec the worker cannot read)
    is an error record with one line, and the rows get optimum_status error, no gap."""
    from trapctl.sweep.bound import add_optimum_columns, optimum_id
    from trapctl.sweep.executors import run_batch

    ex = expansion(P3)
    data = json.loads(ex.spec_json(ex.runs[0]))
    data["limits"]["v_max"] = -1.0
    [res] = run_batch([(optimum_id("x"), json.dumps(data))])
    assert res["status"] == "error" and res["optimum"] is None and "\n" not in res["error"]
    rows = [{"run_id": "r", "status": "ok", "ise": 1.0}]
    add_optimum_columns(rows, {"r": "o"}, {"o": {"status": "error", "optimum": None}})
    assert rows[0]["optimum_status"] == "error" and rows[0]["gap_to_optimum"] is None
    assert rows[0]["optimum_ise"] is None


@pytest.mark.slow  # Ray's start-up costs ~9 s on the shared machine
def test_ray_gives_the_same_bytes_with_bound(kin: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("ray")
    res = run_sweep(expansion(KIN), tmp_path / "ray", executor="ray", workers=2, bound=True, analyse=False)
    assert res.complete
    assert (tmp_path / "ray" / "results.csv").read_bytes() == (kin[0] / "results.csv").read_bytes()
    assert len(optimum_lines(tmp_path / "ray")) == 4


def test_a_run_below_the_records_optimum_becomes_the_best_known() -> None:
    """A table never holds a run below its optimum: the best known optimum of a scenario is the
    least of its record and of its finished runs, and the source names that run."""
    from trapctl.sweep.bound import add_optimum_columns

    rec = {"status": "ok", "optimum": {"ise": 2.0, "lower_bound": 1.0, "source": "nlp from c2", "status": "Solve_Succeeded",
                                       "converged": True, "starts_agreed": 3, "n_starts": 4, "model": "kinematic-zoh"}}
    rows = [{"run_id": "a", "status": "ok", "ise": 3.0}, {"run_id": "b", "status": "ok", "ise": 1.5},
            {"run_id": "c", "status": "error", "ise": 0.1}, {"run_id": "d", "status": "ok", "ise": 2.5}]
    add_optimum_columns(rows, {"a": "o", "b": "o", "c": "o", "d": "p"}, {"o": rec, "p": rec})
    a, b, c, d = rows
    assert a["optimum_ise"] == b["optimum_ise"] == 1.5 and a["optimum_source"] == "run b"
    assert a["gap_to_optimum"] == pytest.approx(1.0) and b["gap_to_optimum"] == 0.0
    assert c["gap_to_optimum"] is None  # a failed run is neither a point nor a gap
    assert d["optimum_ise"] == 2.0 and d["optimum_source"] == "nlp from c2" and d["optimum_starts_agreed"] == "3 of 4"
    assert a["gap_bound"] == pytest.approx(2.0) and min(r["gap_to_optimum"] for r in (a, b, d)) >= 0.0
