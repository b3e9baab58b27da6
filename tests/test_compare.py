"""Comparisons: from the spec and from the logs give the same table; folders are complete."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from trapctl.compare import compare_runs, comparison_rows, run_comparison, with_controller
from trapctl.errors import SpecError
from trapctl.closedloop import simulate

from conftest import paper_experiment


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("cmp") / "eight"
    exp = paper_experiment("eight", duration=20.0)
    return run_comparison(exp, ["c1", "c2"], out=out, figures=False)


def test_compare_folder_contents(compared) -> None:  # type: ignore[no-untyped-def]
    root = compared.path
    for name in ("comparison.csv", "comparison.json", "comparison.md", "compare.mcap"):
        assert (root / name).is_file(), name
    for v in ("c1", "c2"):
        assert (root / v / "run.mcap").is_file() and (root / v / "summary.json").is_file()
    assert not any(p.name.startswith(".partial-") for p in root.parent.iterdir())
    # every controller under its own prefix in compare.mcap
    with open(root / "compare.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/c1/robot/pose", "/c2/robot/pose", "/c1/control", "/c2/tf"} <= topics
    # ranked by ISE, and each row is the run's own summary.json figure
    rows = json.loads((root / "comparison.json").read_text())["rows"]
    assert [r["rank"] for r in rows] == [1, 2]
    assert rows[0]["ise"] <= rows[1]["ise"]
    for r in rows:
        s = json.loads((root / r["controller"] / "summary.json").read_text())
        assert r["ise"] == s["ise"] and r["clipped_samples"] == s["clipped_samples"]


def test_compare_from_logs_equals_compare_from_spec(compared, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    again = compare_runs([compared.path / "c1", compared.path / "c2"], out=tmp_path / "logs", figures=False)
    assert [r["controller"] for r in again.rows] == [r["controller"] for r in compared.rows]
    for a, b in zip(again.rows, compared.rows):
        for key, va in a.items():
            vb = b[key]
            if isinstance(va, float):
                assert math.isclose(va, vb, rel_tol=1e-12, abs_tol=0.0), key
            else:
                assert va == vb, key


def test_compare_refuses_different_scenarios(compared, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from trapctl.runs import run_experiment

    other = run_experiment(paper_experiment("circle-r2", duration=5.0), out=tmp_path / "other")
    with pytest.raises(SpecError, match="different scenarios.*--mixed") as info:
        compare_runs([compared.path / "c1", other.path], out=tmp_path / "x", figures=False)
    # named by their folders (both are c1: the labels c1 and c1-2 would say nothing)
    assert f"{compared.path / 'c1'} and {other.path} are different" in str(info.value)
    assert not (tmp_path / "x").exists()
    with pytest.raises(SpecError, match="different scenarios"):  # --force replaces --out, nothing more
        compare_runs([compared.path / "c1", other.path], out=tmp_path / "x", force=True, figures=False)
    mixed = compare_runs([compared.path / "c1", other.path], out=tmp_path / "y", mixed=True, figures=False)
    assert len(mixed.rows) == 2


def test_rows_rank_by_ise() -> None:
    exp = paper_experiment("square", duration=30.0)
    traces = {v: simulate(with_controller(exp, v)) for v in ("c2", "c1")}
    rows = comparison_rows(traces)
    ises = [r["ise"] for r in rows]
    assert ises == sorted(ises)
    assert {r["controller"] for r in rows} == {"c1", "c2"}


def test_with_controller_keeps_the_scenario() -> None:
    exp = paper_experiment("circle-r1.5", controller={"variant": "c1", "k_bounds": [0.9, 0.99]})
    same = with_controller(exp, "c1")
    assert same.controller.k_bounds == (0.9, 0.99)  # the spec's own block is kept
    other = with_controller(exp, "c2")
    assert other.controller.variant == "c2" and other.trajectory == exp.trajectory


def test_cli_compare_and_plot(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from trapctl.cli import app

    spec = tmp_path / "eight.yaml"
    spec.write_text("name: eight\nduration: 8\ntrajectory: {type: eight}\nrobot: {model: kinematic}\n")
    runner = CliRunner()
    res = runner.invoke(app, ["compare", str(spec), "--controllers", "c1,c2,c3,c4,euler,tanh",
                              "--out", str(tmp_path / "cmp")])
    assert res.exit_code == 0, res.output
    rows = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["rows"]
    assert [r["controller"] for r in rows] == [line.split("|")[2].strip() for line in
                                               (tmp_path / "cmp" / "comparison.md").read_text().splitlines()
                                               if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == 6
    for png in ("paths.png", "error_x.png", "error_y.png", "ise.png", "velocities.png"):
        assert (tmp_path / "cmp" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # from the logs: the same table
    res = runner.invoke(app, ["compare", str(tmp_path / "cmp" / "c1"), str(tmp_path / "cmp" / "c4"),
                              "--out", str(tmp_path / "logs"), "--no-plots"])
    assert res.exit_code == 0, res.output
    again = {r["controller"]: r for r in json.loads((tmp_path / "logs" / "comparison.json").read_text())["rows"]}
    first = {r["controller"]: r for r in rows}
    assert again["c1"]["ise"] == first["c1"]["ise"] and again["c4"]["iae"] == first["c4"]["iae"]
    # single-run figures
    res = runner.invoke(app, ["plot", str(tmp_path / "cmp" / "c1")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "cmp" / "c1" / "gains.png").is_file()
    # bad input: exit 2, one line, nothing written
    res = runner.invoke(app, ["compare", str(spec), "--controllers", "c1,nope", "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2 and "nope" in res.output and not (tmp_path / "bad").exists()
    res = runner.invoke(app, ["compare", str(tmp_path / "missing-run")])
    assert res.exit_code == 2 and "no run.mcap" in res.output
