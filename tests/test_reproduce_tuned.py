"""``trapctl reproduce --tuned``: claim 5 judged both ways, at the paper's defaults and with the
baselines tuned, and the tune folders it takes (or refuses).

Fast tests judge short runs of the eight (one lap of a 30 s eight) with hand-made tuned blocks
whose effect on the ranking is known by construction: C2 with k_v = k_w = 0.999 cuts its error
by 0.1 % a sample, C3 with gains of a few hundredths barely steers, C4 with its error scales at
their widest barely reacts, so none of them can catch the reference within a lap, and C1 is
first once they replace the defaults. The whole command on a real tune folder is in the slow set.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import in_process

from trapctl import reproduce as R
from trapctl.closedloop import simulate
from trapctl.errors import SpecError
from trapctl.metrics import ise

LAP = ["duration=31", "trajectory.period=30"]  # one lap of the eight and a sample more
HOPELESS = {
    "c2": {"variant": "c2", "k_v": 0.999, "k_w": 0.999},
    "c3": {"variant": "c3", "k_x": 0.02, "k_y": 0.02, "k_theta": 0.05},
    "c4": {"variant": "c4", "e_x_scale": 1.0, "e_y_scale": 1.0, "e_theta_scale": 1.5, "reserve": 0.6},
}


def eight_runs(tuned: list[R.Tuned]) -> dict[str, Any]:
    """The eight's runs of the plan (kinematic plant, one lap), simulated: key → Trace."""
    plan = R.plan_runs(("kinematic",), LAP, tuned)
    return {rs.key.removeprefix("kinematic/"): simulate(rs.experiment) for rs in plan if rs.scenario == "eight"}


@pytest.fixture(scope="module")
def runs() -> dict[str, Any]:
    tuned = [R.Tuned(b, f"tunes/{v}") for v, b in HOPELESS.items()]
    return eight_runs([*tuned, R.Tuned({"variant": "c1", "k_bounds": [0.9, 0.95]}, "tunes/c1")])


def test_each_tuned_block_runs_on_the_eight_as_given(runs: dict[str, Any]) -> None:
    for v, block in HOPELESS.items():
        got = runs[f"eight/{v}*"].experiment.controller.model_dump(mode="json")
        assert {k: got[k] for k in block} == block
        # the rest of the experiment is the defaults' run: only the controller differs
        same = runs[f"eight/{v}"].experiment.model_dump(mode="json")
        tuned_exp = runs[f"eight/{v}*"].experiment.model_dump(mode="json")
        assert {k: x for k, x in tuned_exp.items() if k != "controller"} == {
            k: x for k, x in same.items() if k != "controller"
        }


def test_claim_5_both_ways_with_known_orderings(runs: dict[str, Any]) -> None:
    """At the defaults C1 is not first of C1–C4 on this eight (C2 is below it); with C2, C3 and
    C4 hopelessly tuned it is, and the verdict follows; with every one of the four tuned, the
    labels say so."""
    default_m, default_v = R.judge(next(c for c in R.CLAIMS if c.id == "comparison"), runs)
    assert default_m["c1_rank_c1_c4"] > 1 and default_m["tuned"] == []
    assert default_v.verdict == "not reproduced"

    m, v = R.judge_comparison_tuned(runs, ["c2", "c3", "c4"])
    assert m["paper_controllers"] == ["c1", "c2*", "c3*", "c4*"] and m["tuned"] == ["c2*", "c3*", "c4*"]
    assert m["ranking_c1_c4"][0] == "c1" and m["c1_rank_c1_c4"] == 1
    for label in ("c2*", "c3*", "c4*"):  # hopeless: several times C1's cost
        assert m["controllers"][label]["ise"] > 3 * m["controllers"]["c1"]["ise"]
        assert m["controllers"][label]["ise"] == ise(runs[f"eight/{label}"])
    assert m["controllers"]["euler"] == default_m["controllers"]["euler"]  # untuned: the defaults' run
    assert v.verdict == "partly"  # (a) holds, (b) not: C4* is far from C1
    assert "C1 has the lowest ISE" in v.reason and "C4* is not within 10% of C1" in v.reason

    m, v = R.judge_comparison_tuned(runs, ["c1", "c2", "c3", "c4"])
    assert m["paper_controllers"] == ["c1*", "c2*", "c3*", "c4*"] and m["ranking_c1_c4"][0] == "c1*"
    assert v.verdict == "partly" and v.reason.startswith("Ranking by ISE: C1* < ")


def test_tuned_controllers_reproduce_does_not_run_or_twice_are_refused() -> None:
    with pytest.raises(SpecError, match=r"--tuned t/p: a tuned preview-gn, and reproduce runs c1, c2, c3, c4"):
        R.plan_runs(("kinematic",), (), [R.Tuned({"variant": "preview-gn"}, "t/p")])
    two = [R.Tuned(HOPELESS["c2"], "t/a"), R.Tuned({"variant": "c2"}, "t/b")]
    with pytest.raises(SpecError, match=r"--tuned t/b: tunes c2, as --tuned t/a does; give one tune folder per"):
        R.plan_runs(("kinematic",), (), two)
    with pytest.raises(SpecError, match=r"--tuned t/x: eight · c2\* · kinematic: controller.k_v"):
        R.plan_runs(("kinematic",), (), [R.Tuned({"variant": "c2", "k_v": 7}, "t/x")])


def tune_folder(path: Path, block: dict[str, Any], controller: str | None = None, **study: Any) -> Path:
    """A finished tune folder written by hand: study.yaml (the budget) and best.yaml."""
    path.mkdir(parents=True)
    doc = {"trapctl_tune": 1, "controller": controller or block["variant"], "objective": "ise",
           "sampler": "tpe", "seed": 0, "trials": 40, "batch": 8, "train": [{"name": "eight"}], **study}
    (path / "study.yaml").write_text(yaml.safe_dump(doc))
    (path / "best.yaml").write_text("# by hand\n" + yaml.safe_dump(block))
    return path


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "not a folder"),
        ("no-best", "no best.yaml here"),
        ("no-study", "not a tune folder (no study.yaml of a study)"),
        ("stray", "not a tune folder (notes.txt is not a file trapctl tune writes)"),
        ("mismatch", "a block of c3, but the study in"),
        ("preview-gn", "a tuned preview-gn, and reproduce runs c1, c2, c3, c4, euler, tanh on the eight"),
        ("twice", "tunes c2, as --tuned"),
        ("bad-block", "controller.k_v"),
    ],
)
def test_cli_bad_tuned_is_one_line_exit_2_and_writes_nothing(tmp_path: Path, case: str, message: str) -> None:
    good = tune_folder(tmp_path / "tunes" / "c2", HOPELESS["c2"])
    folder = tmp_path / "tunes" / case
    extra: list[str] = []
    if case == "no-best":
        folder.mkdir()
    elif case == "no-study":
        folder.mkdir()
        (folder / "best.yaml").write_text(yaml.safe_dump(HOPELESS["c2"]))
    elif case == "stray":
        tune_folder(folder, HOPELESS["c3"])
        (folder / "notes.txt").write_text("mine")
    elif case == "mismatch":
        tune_folder(folder, HOPELESS["c3"], controller="c2")
    elif case == "preview-gn":
        tune_folder(folder, {"variant": "preview-gn"})
    elif case == "twice":
        tune_folder(folder, {"variant": "c2", "k_v": 0.9, "k_w": 0.9})
        extra = ["--tuned", str(good)]
    elif case == "bad-block":
        tune_folder(folder, {"variant": "c2", "k_v": 1.5})
    before = sorted(os.listdir(tmp_path))
    r = in_process(["reproduce", "--plant", "kinematic", "--out", "rep", *extra, "--tuned", str(folder)], tmp_path)
    assert r.exit_code == 2, r
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert sorted(os.listdir(tmp_path)) == before  # no reproduce folder, nothing else


def test_report_states_both_verdicts_and_the_budgets() -> None:
    """report.md from a results.json whose claim 5 has a tuned entry: the verdicts table has a
    row for each way, the claim's section the tuned table and verdict, and a budget that
    differs is said."""
    tuned = {
        "controllers": [
            {"label": "c2*", "variant": "c2", "source": "tunes/c2", "block": HOPELESS["c2"],
             "budget": {"trials": 40, "batch": 8, "sampler": "tpe", "seed": 0, "objective": "ise", "train": ["eight"]}},
            {"label": "c3*", "variant": "c3", "source": "tunes/c3", "block": HOPELESS["c3"],
             "budget": {"trials": 16, "batch": 8, "sampler": "tpe", "seed": 0, "objective": "ise", "train": ["eight"]}},
        ],
        "at_defaults": ["c1", "c4", "euler", "tanh"],
        "same_budget": False,
        "budget_differs_in": ["trials"],
        "results": {},
        "verdict": "partly",
    }
    claim = {"id": "comparison", "number": "5", "text": "C1 lowest.", "where": "§V.C", "rule": "r.",
             "figures": [], "results": {}, "verdict": "not reproduced", "tuned": tuned}
    results = {"trapctl_version": "x", "command": "trapctl reproduce --tuned tunes/c2", "plants": ["kinematic"],
               "overrides": [], "claims": [claim], "figures": [], "choices": [], "runs": {}}
    md = R.render_markdown(results)
    rows = [line for line in md.splitlines() if line.startswith("| 5")]
    assert rows[0].endswith("| **not reproduced** |") and rows[1].endswith("| **partly** |")
    assert "C2*, C3* tuned (C1, C4 at their defaults)" in rows[1]
    assert "| C3* | `tunes/c3` | 16 trials of TPE in batches of 8" in md
    assert "**The budgets are not the same** (they differ in trials)" in md
    assert "k_v 0.999, k_w 0.999" in md


@pytest.mark.slow
def test_reproduce_with_a_real_tune_folder(tmp_path: Path) -> None:
    """`trapctl tune` (2 trials) then `trapctl reproduce --tuned`: claim 5 judged both ways in
    results.json and the report, the tuned run's ISE the one `trapctl run` gives with best.yaml."""
    pytest.importorskip("optuna")
    (tmp_path / "circ.yaml").write_text(
        "name: circ\nduration: 4\nrobot: {model: kinematic}\ntrajectory: {type: circle, radius: 1.5, speed: 0.3}\n"
    )
    r = in_process(["tune", "circ.yaml", "--controller", "c2", "--trials", "2", "--batch", "2", "--workers", "1",
                    "--out", "t2", "-q"], tmp_path)
    assert r.exit_code == 0, r
    r = in_process(["reproduce", "--plant", "kinematic", "--set", "duration=12", "--set", "trajectory.period=10",
                    "--out", "rep", "--tuned", "t2"], tmp_path)
    assert r.exit_code == 0, r
    assert "5. comparison, tuned (c2*)" in r.stdout
    rep = tmp_path / "rep"
    results = json.loads((rep / "results.json").read_text())
    claim = next(c for c in results["claims"] if c["id"] == "comparison")
    t = claim["tuned"]
    assert [c["label"] for c in t["controllers"]] == ["c2*"] and t["at_defaults"] == ["c1", "c3", "c4", "euler", "tanh"]
    assert t["controllers"][0]["budget"]["trials"] == 2 and t["controllers"][0]["budget"]["train"] == ["circ"]
    measured = t["results"]["kinematic"]["measured"]
    assert set(measured["controllers"]) == {"c1", "c2*", "c3", "c4", "euler", "tanh"}
    assert claim["results"]["kinematic"]["measured"]["controllers"]["c2"]["ise"] != measured["controllers"]["c2*"]["ise"]
    assert results["command"].endswith("--tuned t2")
    # the tuned run is the eight with best.yaml's block, and `trapctl run` of its spec agrees
    run = results["runs"]["kinematic/eight/c2*"]
    assert run["folder"] == "runs/kinematic/eight-c2-tuned" and run["controller"] == "c2*"
    best = yaml.safe_load((tmp_path / "t2" / "best.yaml").read_text())
    spec = yaml.safe_load((rep / run["folder"] / "spec.yaml").read_text())
    assert {k: spec["controller"][k] for k in best} == best
    r = in_process(["run", str(rep / run["folder"] / "spec.yaml"), "--out", "again", "-q"], tmp_path)
    assert r.exit_code == 0, r
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["ise"] == measured["controllers"]["c2*"]["ise"]
    md = (rep / "report.md").read_text()
    assert "### With the controllers tuned: C2* tuned (C1, C3, C4 at their defaults)" in md
    assert "**Verdict (kinematic plant, tuned):" in md
    fig = next(f for f in results["figures"] if f["id"] == "fig17t")
    assert (rep / fig["file"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({fig['file']})" in md
    from trapctl.mcaplog import log_prefixes

    assert "/c2-tuned" in [p.rstrip("/") for p in log_prefixes(rep / "runs" / "kinematic" / "eight-compare.mcap")]
