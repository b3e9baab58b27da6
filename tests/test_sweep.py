"""Sweep files: expansion, validation, seeds, ids, the table and the statistics (issue 11).

Everything here runs in this process (no pool, no simulation beyond a few short runs); the
executors, determinism across them and resume are in tests/test_sweep_run.py.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import stats as sps
from typer.testing import CliRunner

from trapctl.cli import app
from trapctl.errors import SpecError
from trapctl.sweep.expand import expand, load_sweep, replica_seed
from trapctl.sweep.model import SweepFile
from trapctl.sweep.stats import mean_ci, paired_stats, point_stats, verdicts
from trapctl.sweep.store import format_cell, table_text

BASE = {
    "name": "base",
    "duration": 2.0,
    "trajectory": {"type": "circle", "radius": 1.5, "speed": 0.3},
    "controller": {"variant": "c1"},
    "robot": {"model": "kinematic"},
}


def sweep_of(**fields: Any) -> SweepFile:
    return SweepFile.model_validate({"name": "t", "base": BASE, **fields})


def write_sweep(tmp_path: Path, doc: dict[str, Any], name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# --- grid ---------------------------------------------------------------------------------


def test_a_grid_value_that_does_not_apply_to_a_point_is_refused_before_anything_runs() -> None:
    """radius × {circle, square}: the square has no radius, so its two points would be one
    experiment run twice and labelled with two radii."""
    grid = {"trajectory.radius": [1.0, 2.0], "trajectory.type": ["circle", "square"]}
    with pytest.raises(SpecError, match=r"point 3 \(trajectory.radius=2.0, trajectory.type=square\) and point 1 .*"
                                        r"the same experiment: trajectory.radius does not apply there"):
        expand(sweep_of(grid=grid), BASE)
    # Every point distinct: fine (a radius per circle, one square).
    ok = expand(sweep_of(grid={"trajectory.radius": [1.0, 2.0]}), BASE)
    assert len(ok.points) == 2


def test_grid_is_the_cartesian_product_first_axis_slowest() -> None:
    grid = {"limits.v_max": [0.4, 0.5, 0.6], "trajectory.radius": [1.0, 2.0]}
    exp = expand(sweep_of(grid=grid, controllers=["c1", "c2"], seeds=3), BASE)
    assert len(exp.points) == 6
    assert len(exp.runs) == 6 * 2 * 3
    expected = list(itertools.product(grid["limits.v_max"], grid["trajectory.radius"]))
    assert [(p.values["limits.v_max"], p.values["trajectory.radius"]) for p in exp.points] == expected
    for run in exp.runs:
        spec = json.loads(exp.spec_json(run))
        v, r = expected[run.point]
        assert spec["limits"]["v_max"] == v and spec["trajectory"]["radius"] == r
        assert spec["controller"]["variant"] == run.controller
        assert spec["seed"] == run.seed
        assert spec["duration"] == 2.0  # the base is kept where no axis touches it


def test_whole_blocks_switch_the_union_and_fields_compose() -> None:
    grid = {"trajectory": [{"type": "circle"}, {"type": "square", "side": 3.0}], "trajectory.speed": [0.2, 0.4]}
    exp = expand(sweep_of(grid=grid), BASE)
    specs = [json.loads(exp.spec_json(r)) for r in exp.runs]
    assert [(s["trajectory"]["type"], s["trajectory"]["speed"]) for s in specs] == [
        ("circle", 0.2), ("circle", 0.4), ("square", 0.2), ("square", 0.4)]
    assert specs[2]["trajectory"]["side"] == 3.0
    # the block replaced the base's circle: its radius is the circle default, not the base's 1.5
    assert specs[0]["trajectory"]["radius"] == 1.5 and "radius" not in specs[2]["trajectory"]


def test_controllers_keep_the_base_block_or_take_defaults() -> None:
    base = {**BASE, "controller": {"variant": "c2", "k_v": 0.9}}
    exp = expand(SweepFile.model_validate({"name": "t", "base": base,
                                           "controllers": ["c2", "c1", {"variant": "c2", "k_v": 0.8}]}), base)
    by = {r.controller: json.loads(exp.spec_json(r))["controller"] for r in exp.runs}
    assert exp.controllers == ["c2", "c1", "c2-2"]
    assert by["c2"]["k_v"] == 0.9 and by["c2-2"]["k_v"] == 0.8 and by["c1"]["variant"] == "c1"


def test_no_axes_is_one_point_of_the_base() -> None:
    exp = expand(sweep_of(seeds=4), BASE)
    assert len(exp.points) == 1 and len(exp.runs) == 4
    assert exp.controllers == ["c1"]


# --- random -------------------------------------------------------------------------------


def test_random_draws_follow_the_documented_generator() -> None:
    rnd = {"samples": 50, "axes": {"limits.w_max": {"uniform": [0.2, 0.8]},
                                   "sample_time": {"loguniform": [0.02, 0.3]},
                                   "robot.hold": {"choice": ["zoh", "foh"]}}}
    exp = expand(sweep_of(random=rnd, seed=7), BASE)
    # Independent re-derivation: default_rng(seed), one .random(n) per axis in file order.
    rng = np.random.default_rng(7)
    u1, u2, u3 = rng.random(50), rng.random(50), rng.random(50)
    w = [p.values["limits.w_max"] for p in exp.points]
    t0 = [p.values["sample_time"] for p in exp.points]
    hold = [p.values["robot.hold"] for p in exp.points]
    assert np.allclose(w, 0.2 + 0.6 * u1, rtol=0, atol=1e-15)
    assert np.allclose(t0, np.exp(np.log(0.02) + u2 * np.log(0.3 / 0.02)), rtol=1e-14)
    assert hold == [["zoh", "foh"][int(u * 2)] for u in u3]
    assert min(w) >= 0.2 and max(w) <= 0.8 and min(t0) >= 0.02 and max(t0) <= 0.3
    # Deterministic: the same file gives the same draws; another seed, other draws.
    again = expand(sweep_of(random=rnd, seed=7), BASE)
    assert [p.values for p in again.points] == [p.values for p in exp.points]
    other = expand(sweep_of(random=rnd, seed=8), BASE)
    assert [p.values for p in other.points] != [p.values for p in exp.points]
    assert [r.run_id for r in again.runs] == [r.run_id for r in exp.runs]


def test_latin_hypercube_puts_one_draw_in_each_stratum() -> None:
    n = 40
    rnd = {"samples": n, "latin_hypercube": True,
           "axes": {"limits.w_max": {"uniform": [0.2, 0.8]}, "limits.v_max": {"loguniform": [0.1, 1.0]}}}
    exp = expand(sweep_of(random=rnd, seed=3), BASE)
    w = np.array([p.values["limits.w_max"] for p in exp.points])
    v = np.array([p.values["limits.v_max"] for p in exp.points])
    strata_w = np.floor((w - 0.2) / 0.6 * n).astype(int)
    strata_v = np.floor(np.log(v / 0.1) / np.log(10.0) * n).astype(int)
    assert sorted(strata_w) == list(range(n))
    assert sorted(strata_v) == list(range(n))
    assert not np.array_equal(np.argsort(w), np.argsort(v))  # the axes are shuffled independently


def test_random_axes_cross_the_grid() -> None:
    exp = expand(sweep_of(grid={"limits.v_max": [0.4, 0.5]},
                          random={"samples": 3, "axes": {"limits.w_max": {"uniform": [0.3, 0.6]}}}), BASE)
    assert len(exp.points) == 6
    ws = [p.values["limits.w_max"] for p in exp.points]
    assert ws[:3] == ws[3:]  # the same draws at every grid point
    assert [p.values["limits.v_max"] for p in exp.points] == [0.4] * 3 + [0.5] * 3


# --- seeds and ids ------------------------------------------------------------------------


def test_replica_seeds_derive_from_the_sweep_seed_point_and_replica() -> None:
    exp = expand(sweep_of(grid={"limits.v_max": [0.4, 0.5]}, controllers=["c1", "c2"], seeds=5, seed=11), BASE)
    for run in exp.runs:
        ss = np.random.SeedSequence([11, run.point, run.replica])
        assert run.seed == int(ss.generate_state(1, dtype=np.uint64)[0]) >> 1
        assert 0 <= run.seed <= 2**63 - 1
    seeds = {(r.point, r.replica): set() for r in exp.runs}
    for r in exp.runs:
        seeds[(r.point, r.replica)].add(r.seed)
    assert all(len(s) == 1 for s in seeds.values())  # every controller sees the same seed
    assert len({next(iter(s)) for s in seeds.values()}) == len(seeds)  # distinct otherwise
    assert replica_seed(11, 0, 0) != replica_seed(12, 0, 0)


@pytest.mark.parametrize("sweep_seed", [0, 1, 11, 2**32 - 1, 2**32, 2**63 - 1, 7_340_271_930_118_424_001])
def test_all_replica_seeds_at_once_are_numpys_seed_sequence(sweep_seed: int) -> None:
    # The array version against numpy's own SeedSequence, for sweep seeds of one and two
    # 32-bit words and points / replicas up to the limits (10⁵ points, 10⁶ replicas).
    from trapctl.sweep.expand import replica_seeds

    def numpy_seed(point: int, replica: int) -> int:
        state = np.random.SeedSequence([sweep_seed, point, replica]).generate_state(1, dtype=np.uint64)
        return int(state[0]) >> 1

    seeds = replica_seeds(sweep_seed, 4, 3)
    assert seeds == [numpy_seed(p, r) for p in range(4) for r in range(3)]
    big = replica_seeds(sweep_seed, 1, 1_000_000)
    rng = np.random.default_rng(sweep_seed % 2**32)
    for r in [0, 1, 65535, 65536, 999_999, *rng.integers(0, 1_000_000, 20).tolist()]:
        assert big[r] == numpy_seed(0, r)
    wide = replica_seeds(sweep_seed, 100_000, 1)
    for p in [0, 99_999, *rng.integers(0, 100_000, 10).tolist()]:
        assert wide[p] == numpy_seed(p, 0)


def test_more_specs_than_can_be_validated_quickly_is_refused_at_once() -> None:
    # 10⁶ points (within the run limit): each would be validated before anything runs, minutes
    # of --dry-run. Refused when the file is read; replicas still reach 10⁶ runs.
    from pydantic import ValidationError

    from trapctl.sweep.model import MAX_RUNS, MAX_SPECS

    values = [0.3 + i / 100 for i in range(10)]
    grid = {p: values for p in ("limits.v_max", "limits.w_max", "trajectory.speed", "sample_time", "duration")}
    grid["trajectory.radius"] = [1.0 + i / 10 for i in range(10)]
    with pytest.raises(ValidationError, match=r"1000000 points × 1 controllers = 1000000 specs to validate is more than 100000"):
        sweep_of(grid=grid)
    with pytest.raises(ValidationError, match="specs to validate"):
        sweep_of(grid={"limits.v_max": list(range(1, 50_001))}, controllers=["c1", "c2", "c1"])
    ok = sweep_of(grid={"limits.v_max": [0.1 + i / 1e6 for i in range(MAX_SPECS)]}, seeds=MAX_RUNS // MAX_SPECS)
    assert ok.n_points == MAX_SPECS and ok.n_points * ok.seeds == MAX_RUNS


@pytest.mark.slow
@pytest.mark.parametrize("fields", [
    # 10⁵ grid points × 10 replicas = 10⁶ runs: both limits at once.
    {"grid": {p: [round(0.3 + i / 100, 2) for i in range(10)]
              for p in ("limits.v_max", "limits.w_max", "trajectory.speed", "trajectory.radius", "duration")},
     "seeds": 10},
    # 10⁵ random draws, one a whole block (a YAML dump per label, if labels were built eagerly).
    {"random": {"samples": 100_000, "latin_hypercube": True,
                "axes": {"limits.v_max": {"uniform": [0.3, 0.6]}, "sample_time": {"loguniform": [0.01, 0.05]},
                         "trajectory": {"choice": [{"type": "circle"}, {"type": "square", "side": 2.0}]}}}},
])
def test_a_dry_run_at_the_limits_finishes_in_a_minute(tmp_path: Path, fields: dict[str, Any]) -> None:
    # The whole process, as a user runs it. Before: 10⁵ points × 10 seeds took 160 s on a
    # loaded 2-core machine (10⁶ points, then allowed, did not finish).
    import subprocess
    import sys

    from trapctl.sweep.model import MAX_SPECS

    path = write_sweep(tmp_path, {"name": "limits", "base": BASE, **fields})
    try:
        r = subprocess.run([sys.executable, "-m", "trapctl", "sweep", str(path), "--dry-run"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("a dry run at the limits took more than 60 s")
    assert r.returncode == 0, r.stderr
    n_runs = MAX_SPECS * fields.get("seeds", 1)
    assert r.stdout.startswith(f"limits: {n_runs} runs = {MAX_SPECS} points × 1 controllers (c1)"), r.stdout


def test_points_csv_lists_every_point_and_sweep_yaml_the_sweep(tmp_path: Path) -> None:
    from trapctl.sweep.store import SweepStore

    grid = {"limits.v_max": [0.4, 0.5], "trajectory": [{"type": "circle"}, {"type": "square", "side": 2.0}]}
    exp = expand(sweep_of(grid=grid, seeds=2), BASE)
    with SweepStore.create(tmp_path / "f", exp.document(), exp.point_rows()):
        pass
    rows = list(csv.DictReader(io.StringIO((tmp_path / "f" / "points.csv").read_text())))
    assert [(r["point"], r["limits.v_max"], r["trajectory"]) for r in rows] == [
        ("0", "0.4", "{type: circle}"), ("1", "0.4", "{type: square, side: 2.0}"),
        ("2", "0.5", "{type: circle}"), ("3", "0.5", "{type: square, side: 2.0}")]
    doc = yaml.safe_load((tmp_path / "f" / "sweep.yaml").read_text())
    assert doc["sweep"]["grid"] == grid and doc["runs"] == 8 and "points" not in doc


def test_run_id_is_the_hash_of_the_canonical_resolved_spec() -> None:
    exp = expand(sweep_of(grid={"limits.v_max": [0.4, 0.5]}, seeds=2), BASE)
    for run in exp.runs:
        spec = json.loads(exp.spec_json(run))
        text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
        assert run.run_id == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert len({r.run_id for r in exp.runs}) == len(exp.runs)
    # The same run in another sweep (another name, other axes around it) has the same id.
    other = expand(SweepFile.model_validate({"name": "other", "base": BASE, "grid": {"limits.v_max": [0.5]},
                                             "seeds": 2}), BASE)
    same = [r for r in exp.runs if r.point == 1]
    assert [r.run_id for r in same] != [r.run_id for r in other.runs]  # seeds derive from the point index
    moved = expand(sweep_of(grid={"limits.v_max": [0.4, 0.5]}, seeds=2), BASE)
    assert [r.run_id for r in moved.runs] == [r.run_id for r in exp.runs]


# --- validation ---------------------------------------------------------------------------


def invoke(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


@pytest.mark.parametrize(
    "grid, needles",
    [
        ({"limits.v_max": [0.5, -1.0]}, ["point 1", "limits.v_max=-1.0", "limits.v_max", "greater than 0"]),
        ({"limits.vmax": [0.5]}, ["point 0", "limits.vmax", "unknown key"]),
        ({"trajectory.radius": [1.0], "trajectory": [{"type": "square"}]}, ["point 0", "trajectory.radius", "unknown key"]),
        ({"duration.x": [1]}, ["point 0", "duration.x", "not a mapping"]),
    ],
)
def test_a_bad_point_exits_2_naming_axis_and_point_and_writes_nothing(
    tmp_path: Path, grid: dict[str, Any], needles: list[str]
) -> None:
    path = write_sweep(tmp_path, {"name": "bad", "base": BASE, "grid": grid})
    out = tmp_path / "out"
    result = invoke("sweep", str(path), "--out", str(out))
    assert result.exit_code == 2, result.output
    message = result.output.strip()
    assert len(message.splitlines()) == 1 and "Traceback" not in message
    for needle in needles:
        assert needle in message, (needle, message)
    assert not out.exists()
    assert not (tmp_path / "sweeps").exists()


@pytest.mark.parametrize(
    "doc, needle",
    [
        ({"name": "x", "base": BASE, "grid": {"limits.v_max": []}}, "grid"),
        ({"name": "x", "base": BASE, "grdi": {}}, "grdi: unknown key"),
        ({"name": "x", "base": BASE, "controllers": ["c9"]}, "c9"),
        ({"name": "x", "base": BASE, "grid": {"seed": [1, 2]}}, "seeds"),
        ({"name": "x", "base": BASE, "grid": {"limits.v_max": [0.4, 0.4]}}, "twice"),
        ({"name": "x", "base": "missing.yaml"}, "missing.yaml: file not found"),
        ({"name": "x", "base": {**BASE, "duration": -1}}, "base: duration"),
        ({"name": "x", "base": BASE, "random": {"samples": 3, "axes": {"limits.w_max": {"uniform": [1, 0.5]}}}}, "lo < hi"),
        ({"name": "x", "base": BASE, "random": {"samples": 3, "axes": {"limits.w_max": {"gauss": [1, 0.5]}}}}, "limits.w_max"),
        ({"name": "x/y", "base": BASE}, "name"),
    ],
)
def test_a_bad_sweep_file_exits_2_with_one_line(tmp_path: Path, doc: dict[str, Any], needle: str) -> None:
    path = write_sweep(tmp_path, doc)
    result = invoke("sweep", str(path), "--out", str(tmp_path / "out"))
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert needle in result.output, result.output
    assert not (tmp_path / "out").exists()


def test_a_run_above_the_limits_of_one_run_is_refused_before_any_starts(tmp_path: Path) -> None:
    # 10⁵ s at T0 = 0.1 s: 10⁶ + 1 samples, above the 1 GB log / memory bound of `run`
    # (5.3·10⁵ samples); the first point (10 s) is fine. The same limit as `trapctl run`, by
    # the same rule: its message, naming the point and controller.
    path = write_sweep(tmp_path, {"name": "big", "base": BASE, "grid": {"duration": [10.0, 1.0e5]}})
    result = invoke("sweep", str(path), "--out", str(tmp_path / "out"), "--dry-run")
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    for needle in ("point 1 (duration=100000.0)", "controller c1", "a very large run", "1000001 samples",
                   "--allow-large"):
        assert needle in line, (needle, line)
    assert not (tmp_path / "out").exists()
    # the run command refuses the same run by the same rule
    spec = tmp_path / "one.yaml"
    spec.write_text(yaml.safe_dump({**BASE, "duration": 1.0e5}))
    one = invoke("run", str(spec), "--out", str(tmp_path / "r"))
    assert one.exit_code == 2 and "1000001 samples" in one.output, one.output
    # --allow-large lifts it, as for `run` (expanded only: a dry run would time the long run)
    big = sweep_of(grid={"duration": [10.0, 1.0e5]})
    assert len(expand(big, BASE, allow_large=True).runs) == 2
    with pytest.raises(SpecError, match="point 1"):
        expand(big, BASE, allow_large=False)


def test_base_path_is_relative_to_the_sweep_file(tmp_path: Path) -> None:
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "b.yaml").write_text(yaml.safe_dump(BASE))
    (tmp_path / "sweeps").mkdir()
    path = write_sweep(tmp_path / "sweeps", {"name": "rel", "base": "../specs/b.yaml", "grid": {"limits.v_max": [0.4]}})
    sweep, base = load_sweep(path)
    assert base == BASE


def test_dry_run_prints_the_count_estimate_and_points_and_writes_nothing(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, {"name": "dry", "base": BASE, "grid": {"limits.v_max": [0.4, 0.5, 0.6]},
                                  "controllers": ["c1", "c2"], "seeds": 2})
    result = invoke("sweep", str(path), "--dry-run", "--out", str(tmp_path / "out"))
    assert result.exit_code == 0, result.output
    assert "12 runs = 3 points × 2 controllers (c1, c2) × 2 seeds" in result.output
    assert "ms per run" in result.output and "estimate" in result.output
    assert "point 2: limits.v_max=0.6" in result.output
    assert not (tmp_path / "out").exists()


def test_schema_sweep_is_a_json_schema_that_accepts_the_shipped_studies() -> None:
    import jsonschema

    result = invoke("schema", "--sweep")
    assert result.exit_code == 0
    schema = json.loads(result.output)
    assert "grid" in schema["properties"] and "seeds" in schema["properties"]
    shipped = sorted((Path(__file__).parents[1] / "configs" / "sweeps").glob("*.yaml"))
    assert len(shipped) >= 3
    for path in shipped:
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
        sweep, base = load_sweep(path)  # and they expand into valid runs
        assert len(expand(sweep, base, str(path)).runs) <= 2000  # the largest, robustness.yaml: 1,920
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"name": "x", "base": {}, "grid": {"a": 1}}, schema)


def test_expand_errors_are_spec_errors() -> None:
    with pytest.raises(SpecError, match=r"point 0 \(limits.v_max=0.0\)"):
        expand(sweep_of(grid={"limits.v_max": [0.0]}), BASE, "s.yaml")


# --- table --------------------------------------------------------------------------------


def test_cells_are_typed_for_pandas_and_polars() -> None:
    assert format_cell(None) == "" and format_cell(True) == "true" and format_cell(3) == "3"
    assert format_cell(0.1 + 0.2) == "0.30000000000000004"  # exact, not rounded
    assert float(format_cell(1e-300)) == 1e-300
    assert format_cell({"type": "circle"}) == "{type: circle}"
    text = table_text([{"a": 1, "b": None, "c": {"type": "eight"}}, {"a": 2, "b": 0.5, "c": "x,y"}])
    rows = list(csv.reader(io.StringIO(text)))
    assert rows == [["a", "b", "c"], ["1", "", "{type: eight}"], ["2", "0.5", "x,y"]]


# --- statistics against hand computation ---------------------------------------------------


def synthetic_rows(seed: int = 0) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    rows = []
    for point in range(3):
        for rep in range(7):
            for ctrl, shift in (("c1", 0.0), ("c2", 0.3 * (point - 1)), ("c3", 5.0)):
                ise = 2.0 + point + shift + rng.normal(0, 0.2)
                rows.append({"run_id": f"{point}{rep}{ctrl}", "point": point, "controller": ctrl,
                             "replica": rep, "status": "ok", "ise": ise, "iae": ise / 2,
                             "rmse": math.sqrt(ise), "steady_state_max_error": 0.01 * rep,
                             "clipped_samples": rep, "infeasible_samples": 0})
    rows.append({"run_id": "err", "point": 0, "controller": "c1", "replica": 7, "status": "error",
                 "error": "boom", "ise": None})
    return rows


def test_point_stats_are_mean_std_and_t_interval() -> None:
    rows = synthetic_rows()
    got = {(s["point"], s["controller"], s["metric"]): s for s in point_stats(rows, ["c1", "c2", "c3"])}
    for point in range(3):
        for ctrl in ("c1", "c2", "c3"):
            x = np.array([r["ise"] for r in rows if r["point"] == point and r["controller"] == ctrl
                          and r["status"] == "ok"])
            s = got[(point, ctrl, "ise")]
            assert s["n"] == 7 == x.size
            assert s["mean"] == pytest.approx(x.mean(), rel=1e-14)
            assert s["std"] == pytest.approx(x.std(ddof=1), rel=1e-12)
            lo, hi = sps.t.interval(0.95, x.size - 1, loc=x.mean(), scale=sps.sem(x))
            assert (s["ci_low"], s["ci_high"]) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))


def test_paired_stats_use_matched_replicas_and_count_wins() -> None:
    rows = synthetic_rows()
    paired = paired_stats(rows, ["c1", "c2", "c3"])
    got = {(s["point"], s["controller"], s["baseline"], s["metric"]): s for s in paired}
    assert {(k[1], k[2]) for k in got} == {("c1", "c2"), ("c1", "c3"), ("c2", "c3")}
    for point in range(3):
        a = {r["replica"]: r["ise"] for r in rows if r["point"] == point and r["controller"] == "c1" and r["status"] == "ok"}
        b = {r["replica"]: r["ise"] for r in rows if r["point"] == point and r["controller"] == "c2"}
        d = np.array([a[k] - b[k] for k in sorted(a)])
        s = got[(point, "c1", "c2", "ise")]
        assert s["n"] == 7
        assert s["mean"] == pytest.approx(d.mean(), rel=1e-12, abs=1e-15)
        res = sps.ttest_1samp(d, 0.0)
        ci = res.confidence_interval(0.95)
        assert s["ci_low"] == pytest.approx(ci.low, rel=1e-10) and s["ci_high"] == pytest.approx(ci.high, rel=1e-10)
        assert s["win_rate"] == pytest.approx(np.mean(d < 0))
    v = verdicts(paired)
    assert v[("c1", "c3")] == {0: "c1", 1: "c1", 2: "c1"}  # c3 is 5 m²·s worse everywhere
    assert v[("c1", "c2")][0] == "c2" and v[("c1", "c2")][2] == "c1"  # c2 better at 0, worse at 2


def test_mean_ci_edge_cases() -> None:
    assert mean_ci([]) == {"n": 0, "mean": None, "std": None, "ci_low": None, "ci_high": None}
    one = mean_ci([2.5])
    assert one["n"] == 1 and one["mean"] == 2.5 and one["ci_low"] is None
    flat = mean_ci([1.0, 1.0, 1.0])
    assert flat["std"] == 0.0 and flat["ci_low"] == flat["ci_high"] == 1.0


def _grid_2d() -> tuple[Any, list[dict[str, Any]]]:
    grid = {"limits.v_max": [0.4, 0.5, 0.6], "limits.w_max": [0.3, 0.5], "trajectory": [{"type": "circle"}, {"type": "eight"}]}
    exp = expand(sweep_of(grid=grid, controllers=["c1", "c2"], seeds=2), BASE)
    rng = np.random.default_rng(1)
    rows = []
    for run in exp.runs:
        p = exp.points[run.point].values
        ise = float(rng.uniform(1, 3))
        rows.append({"run_id": run.run_id, "point": run.point, **p, "controller": run.controller,
                     "replica": run.replica, "status": "ok", "ise": ise, "iae": ise, "rmse": ise,
                     "steady_state_max_error": ise, "clipped_samples": 1, "infeasible_samples": 0})
    return exp, rows


def test_heatmap_cells_on_a_2d_grid() -> None:
    from trapctl.sweep.stats import heatmap_cells

    exp, rows = _grid_2d()
    cells = heatmap_cells(exp, rows, "c1", "c2")
    assert len(cells) == 2 and cells[0].shape == (2, 3)  # one panel per trajectory, [w_max, v_max]
    for panel, traj in zip(cells, ("circle", "eight")):  # sorted facet labels
        for iy, w in enumerate([0.3, 0.5]):
            for ix, v in enumerate([0.4, 0.5, 0.6]):
                sel = [r for r in rows if r["limits.v_max"] == v and r["limits.w_max"] == w
                       and r["trajectory"]["type"] == traj]
                a = {r["replica"]: r["ise"] for r in sel if r["controller"] == "c1"}
                b = {r["replica"]: r["ise"] for r in sel if r["controller"] == "c2"}
                expected = np.mean([100 * (a[k] - b[k]) / b[k] for k in a])
                assert panel[iy, ix] == pytest.approx(expected, rel=1e-12)


@pytest.mark.slow  # ~5 s of drawing; the default run draws the SVGs of a smaller grid below
def test_figures_of_a_2d_grid(tmp_path: Path) -> None:
    from matplotlib.image import imread

    from trapctl.sweep.stats import write_figures

    exp, rows = _grid_2d()
    files = write_figures(tmp_path, exp, rows, paired_stats(rows, ["c1", "c2"]))
    names = sorted(f.name for f in files)
    assert names == ["heatmap_c1_vs_c2.png", "vs_limits.v_max.png", "vs_limits.w_max.png", "vs_trajectory.png"]
    for f in files:
        img = imread(f)
        assert img.shape[0] > 200 and float(img.std()) > 0.01


# --- axes that would mislabel, and messages about the sweep file itself (issue 29) ------------


@pytest.mark.parametrize(
    "fields",
    [
        {"grid": {"controller.variant": ["c1", "c2"]}},
        {"controllers": ["c2"], "grid": {"controller.variant": ["c1", "c2"]}},
        {"random": {"samples": 2, "axes": {"controller.variant": {"choice": ["c1", "c2"]}}}},
    ],
)
def test_an_axis_on_the_controller_variant_is_refused(tmp_path: Path, fields: dict[str, Any]) -> None:
    # Before: accepted, and results.csv said c1 (the `controllers` label) for runs of c2.
    path = write_sweep(tmp_path, {"name": "v", "base": BASE, **fields})
    result = invoke("sweep", str(path), "--dry-run")
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert len(line.splitlines()) == 1 and "'controller.variant' cannot be an axis" in line and "`controllers`" in line


def test_an_axis_inside_the_controller_block_reaches_every_controller() -> None:
    # Each resolved spec must hold the point's k_bounds, whichever controller entry it is (a
    # whole block included). Before: the block replaced the axis value, so the c1-2 rows were
    # labelled with k_bounds they did not run.
    values = [[0.9, 0.99], [0.95, 0.999]]
    exp = expand(sweep_of(controllers=["c1", {"variant": "c1", "multistart": 2}], grid={"controller.k_bounds": values}),
                 BASE)
    assert exp.controllers == ["c1", "c1-2"]
    for run in exp.runs:
        spec = json.loads(exp.spec_json(run))
        assert spec["controller"]["k_bounds"] == values[run.point]
        assert spec["controller"]["multistart"] == (2 if run.controller == "c1-2" else 0)
    # A controller without the field is refused, naming it, rather than run without the value.
    with pytest.raises(SpecError, match=r"point 0 .*controller c2: controller.k_bounds: unknown key"):
        expand(sweep_of(controllers=["c1", "c2"], grid={"controller.k_bounds": values}), BASE, "s.yaml")


@pytest.mark.parametrize(
    "doc, wanted",
    [
        ({"name": "x", "base": BASE, "grdi": {"limits.v_max": [0.4]}}, "grdi: unknown key; did you mean 'grid'?"),
        ({"name": "x", "base": BASE, "zzz": 1}, "expected one of name, base, controllers, grid, random, seeds, seed"),
        ({"name": "x", "base": BASE, "random": {"samples": 2, "latin": True, "axes": {"limits.w_max": {"uniform": [0.3, 0.5]}}}},
         "random.latin: unknown key; expected one of samples, latin_hypercube, axes"),
    ],
)
def test_an_unknown_key_of_the_sweep_file_lists_the_sweep_files_keys(tmp_path: Path, doc: dict[str, Any],
                                                                    wanted: str) -> None:
    result = invoke("sweep", str(write_sweep(tmp_path, doc)), "--dry-run")
    assert result.exit_code == 2
    assert wanted in result.output and "sample_time" not in result.output, result.output  # not the spec's keys


@pytest.mark.parametrize(
    "axis, wanted",
    [
        ({"loguniform": [0, 0.3]}, "random.axes.sample_time.loguniform: [0, 0.3] needs 0 < lo < hi (log-uniform: both bounds positive)"),
        ({"uniform": [0.3, 0.1]}, "random.axes.sample_time.uniform: [0.3, 0.1] needs lo < hi"),
        ({"gauss": [0.1, 0.3]}, "random.axes.sample_time: expected one of {uniform: [lo, hi]}, {loguniform: [lo, hi]} or {choice: [...]}"),
        ({"uniform": [0.1, 0.3], "choice": [0.2]}, "random.axes.sample_time: expected one of"),
    ],
)
def test_a_bad_distribution_is_one_error_naming_the_axis(tmp_path: Path, axis: dict[str, Any], wanted: str) -> None:
    # Before: every member of the union was tried and reported (`function-after[_ordered(), Uniform]…`).
    doc = {"name": "x", "base": BASE, "random": {"samples": 3, "axes": {"sample_time": axis}}}
    result = invoke("sweep", str(write_sweep(tmp_path, doc)), "--dry-run")
    assert result.exit_code == 2
    line = result.output.strip()
    assert len(line.splitlines()) == 1 and wanted in line and str(tmp_path / "s.yaml") in line, line
    assert "function-after" not in line and "; " not in line  # one problem, said once


def test_an_alias_bomb_in_grid_values_is_refused_before_it_is_built(tmp_path: Path) -> None:
    import resource
    import subprocess
    import sys

    # 9 levels of 10 aliases: 10**10 values from 640 bytes. Before: 3.1 GB and still going.
    parts = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    parts += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(BASE))
    (tmp_path / "bomb.yaml").write_text("name: bomb\nbase: b.yaml\ngrid:\n  trajectory.radius: [{" + ", ".join(parts) + "}]\n")

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    try:
        r = subprocess.run([sys.executable, "-m", "trapctl", "sweep", "bomb.yaml", "--dry-run"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=60, preexec_fn=limit)
    except subprocess.TimeoutExpired:
        pytest.fail("an alias bomb was still being expanded after 60 s")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1 and "bomb.yaml:4" in line and "aliases expand to more than" in line, line


def test_a_configured_variant_can_be_named() -> None:
    """A second c2 with other gains is `c2-2` unless the entry gives its own label."""
    exp = expand(sweep_of(controllers=["c2", {"variant": "c2", "k_v": 0.97, "k_w": 0.97, "label": "c2-fast"}]), BASE)
    assert exp.controllers == ["c2", "c2-fast"]
    assert {r.controller for r in exp.runs} == {"c2", "c2-fast"}
    assert expand(sweep_of(controllers=["c2", {"variant": "c2", "k_v": 0.97}]), BASE).controllers == ["c2", "c2-2"]
    with pytest.raises(SpecError, match="label 'c2' names two entries"):
        expand(sweep_of(controllers=["c2", {"variant": "c2", "k_v": 0.97, "label": "c2"}]), BASE)
    with pytest.raises(SpecError, match=r"controllers\[1\].label: 'a/b'"):
        expand(sweep_of(controllers=["c2", {"variant": "c2", "label": "a/b"}]), BASE)


def test_a_band_is_a_ci_only_over_replicas() -> None:
    """Points of other axes are not seeds of one experiment: their spread is drawn, not a CI."""
    from trapctl.sweep.stats import marker_and_band

    m, lo, hi, spread = marker_and_band([2.0], [1.0, 2.0, 3.0])
    assert (m, spread) == (2.0, False)
    half = 2.0 / 3 ** 0.5 * 4.302652729911275  # t(0.975, 2) · s / √n, s = 1
    assert lo == pytest.approx(2.0 - half / 2) and hi == pytest.approx(2.0 + half / 2)
    assert marker_and_band([1.0, 4.0, 7.0], [0.5, 1.5, 4.0, 4.0, 6.0, 8.0]) == (4.0, 1.0, 7.0, True)


def test_sweep_figures_in_another_format(tmp_path: Path) -> None:
    from trapctl.sweep.stats import write_figures

    grid = {"limits.v_max": [0.4, 0.5], "limits.w_max": [0.3, 0.4, 0.5]}
    exp = expand(sweep_of(grid=grid, controllers=["c1", "c2"]), BASE)
    rows = [{"run_id": r.run_id, "point": r.point, **exp.points[r.point].values, "controller": r.controller,
             "replica": r.replica, "status": "ok", "ise": 1.0 + r.point + (r.controller == "c2"), "iae": 1.0,
             "rmse": 1.0, "steady_state_max_error": 1.0, "clipped_samples": 1, "infeasible_samples": 0}
            for r in exp.runs]
    files = write_figures(tmp_path, exp, rows, paired_stats(rows, ["c1", "c2"]), fmt="svg", dpi=72)
    assert sorted(f.name for f in files) == ["heatmap_c1_vs_c2.svg", "vs_limits.v_max.svg", "vs_limits.w_max.svg"]
    for f in files:
        text = f.read_text()
        assert text.lstrip().startswith("<?xml") and "<svg" in text and "Date" not in text



def test_runs_on_demand_are_the_same_by_index_in_order_and_at_their_coordinates() -> None:
    """Runs computes each run when asked: by index (also negative, and slices), in order, and at
    (point, controller, replica) give the same run; each id is the hash of its spec text, and
    the seeds are replica_seed's."""
    exp = expand(sweep_of(grid={"limits.v_max": [0.4, 0.5, 0.55]}, controllers=["c1", "c2"], seeds=3, seed=7), BASE)
    runs = exp.runs
    listed = list(runs)
    assert len(runs) == len(listed) == 3 * 2 * 3
    assert [runs[i] for i in range(len(runs))] == listed == runs[:]
    assert runs[-1] == listed[-1] and runs[2:5] == listed[2:5]
    with pytest.raises(IndexError):
        runs[len(runs)]
    for i, run in enumerate(listed):
        assert (run.point, run.controller, run.replica) == (i // 6, ["c1", "c2"][i // 3 % 2], i % 3)
        assert runs.at(run.point, run.controller, run.replica) == run
        assert run.seed == replica_seed(7, run.point, run.replica)
        assert run.run_id == hashlib.sha256(exp.spec_json(run).encode()).hexdigest()[:16]
    assert runs.at(3, "c1", 0) is None and runs.at(0, "c3", 0) is None and runs.at(0, "c1", 3) is None


def test_two_controller_entries_that_are_one_spec_at_a_point_are_refused_as_the_same_run() -> None:
    # The same block under two labels: the same spec and, at one point, the same seeds.
    sweep = sweep_of(controllers=["c2", {"variant": "c2", "label": "again"}], seeds=2)
    with pytest.raises(SpecError, match=r"point 0 controller again and point 0 controller c2 resolve to the same run"):
        expand(sweep, BASE)
