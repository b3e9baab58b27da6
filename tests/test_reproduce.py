"""`trapctl reproduce`: the paper's claims, each verdict computed by its rule (issue 12).

Fast tests judge synthetic and short-run numbers; one short reproduction (kinematic plant,
8 s runs) is shared by the file tests; the full reproduction is in the slow set.
"""

from __future__ import annotations

import base64
import json
import math
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from markdown_it import MarkdownIt
from typer.testing import CliRunner

from trapctl import reproduce as R
from trapctl.cli import app
from trapctl.errors import OutputError, SpecError
from trapctl.closedloop import simulate
from trapctl.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SHORT = 8.0  # s: the short reproduction's §V runs


# --- the experiments equal the shipped configs ---------------------------------------------


@pytest.mark.parametrize("scenario", list(R.PAPER_SPECS))
def test_paper_specs_equal_the_shipped_configs(scenario: str) -> None:
    path = ROOT / R.CONFIG_FILES[scenario]
    assert yaml.safe_load(path.read_text(encoding="utf-8")) == R.PAPER_SPECS[scenario]
    assert parse_spec(R.PAPER_SPECS[scenario]) == load_spec(path)


def test_every_shipped_config_is_an_experiment_of_the_paper() -> None:
    shipped = {f"configs/{p.name}" for p in (ROOT / "configs").glob("*.yaml")}
    assert shipped == set(R.CONFIG_FILES.values())


def test_plan_validates_overrides_before_running() -> None:
    plan = R.plan_runs(("kinematic",), ["duration=5", "c1.fallback=k_max", "c3.k_x=2.0"])
    by = {r.key: r.experiment for r in plan}
    assert by["kinematic/square/c1"].controller.fallback == "k_max"
    assert by["kinematic/eight/c3"].controller.k_x == 2.0
    assert by["kinematic/eight/c4"].controller == parse_spec({"controller": {"variant": "c4"}}).controller
    assert all(e.duration == 5 for k, e in by.items() if not k.startswith("appendix/"))
    assert all(e.duration != 5 for k, e in by.items() if k.startswith("appendix/"))
    for bad in (["controller.k_v=0.9"], ["robot.model=kinematic"], ["c1.k_bounds=[0.5]"], ["nope=1"],
                ["c9.k=1"], ["duration"]):
        with pytest.raises(SpecError):
            R.plan_runs(("kinematic",), bad)
    with pytest.raises(SpecError, match="--plant"):
        R.plan_runs(("kinematic",), ["robot.dynamics=[1,1,0,1,0,1]"])


@pytest.mark.parametrize("item, claims", [
    ("trajectory.type=line", "claims 1, 2, 3, 4, 5"),  # every §V experiment becomes a line
    ("trajectory.type=circle", "claims 2, 3, 4, 5"),  # the circles stay; the square and the eight do not
    ("trajectory.type=square", "claims 1, 2, 3, 5"),
    ("trajectory={type: circle, radius: 3, speed: 0.3}", "claims 1, 2, 3, 4, 5"),
    ("c1.variant=c2", "claims 1, 2, 3, 4, 5"),  # the runs labelled c1 would be c2
    ("c4.variant=c1", "claim 5"),  # only the eight runs c4
    ("tanh.variant=c1", "claim 5"),
])
def test_a_set_that_changes_what_a_claim_is_about_is_refused(item: str, claims: str, tmp_path: Path) -> None:
    with pytest.raises(SpecError) as exc:
        R.plan_runs(("kinematic",), ["duration=2", item])
    text = str(exc.value)
    assert text.startswith(f"--set {item}: would ") and f"{claims} {'are' if claims.startswith('claims') else 'is'} about" in text, text
    # through the CLI: one line, exit 2, before anything is written
    out = tmp_path / "r"
    r = CliRunner().invoke(app, ["reproduce", "--plant", "kinematic", "--set", "duration=1", "--set", item,
                                 "--out", str(out), "-q"])
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1 and f"--set {item}" in r.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_trajectory_field_applies_where_the_trajectory_has_it() -> None:
    """The report says the paper's open values can be set (speed 0.3 m/s, the eight's 60 s):
    --set trajectory.speed failed on the eight, which has no speed, so nothing could be set."""
    plan = R.plan_runs(("kinematic",), ["trajectory.speed=0.2", "trajectory.period=80", "trajectory.side=3"])
    for r in plan:
        if r.key.startswith("appendix/"):
            continue
        traj = r.experiment.trajectory
        paper = R.PAPER_SPECS[r.scenario]["trajectory"]
        assert traj.type == paper["type"]
        if traj.type == "eight":
            assert traj.period == 80 and traj.amplitude_x == paper["amplitude_x"]
        else:
            assert traj.speed == 0.2
            assert traj.side == 3 if traj.type == "square" else traj.radius == paper["radius"]
    with pytest.raises(SpecError, match=r"^--set trajectory.nope=1: none of the paper's trajectories has nope \(circle: "):
        R.plan_runs(("kinematic",), ["trajectory.nope=1"])
    with pytest.raises(SpecError, match="radius 3 m, not the paper's 1.5 m"):  # the circles only, still refused
        R.plan_runs(("kinematic",), ["trajectory.radius=3"])


def test_a_set_of_a_value_or_parameter_is_still_judged() -> None:
    """Limits, sample time, gains, the k box, the fallback, the plant's parameters, the values
    the paper leaves open and a no-op tag keep the paper's experiments: planned, not refused."""
    cases = {
        "limits.w_max=0.3": lambda e: e.limits.w_max == 0.3,
        "sample_time=0.05": lambda e: e.sample_time == 0.05,
        "c1.k_bounds=[0.95,0.99]": lambda e: e.controller.variant != "c1" or tuple(e.controller.k_bounds) == (0.95, 0.99),
        "c2.k_v=0.9": lambda e: e.controller.variant != "c2" or e.controller.k_v == 0.9,
        "robot.initial_pose=[0.5,0,0]": lambda e: tuple(e.robot.initial_pose) == (0.5, 0, 0),
        "robot.hold=foh": lambda e: e.robot.hold == "foh",
        "trajectory.start=[0,0]": lambda e: tuple(e.trajectory.start) == (0, 0),
        "c1.variant=c1": lambda e: True,  # the tag each c1 run has already
    }
    for item, holds in cases.items():
        plan = R.plan_runs(("kinematic",), [item])
        section_v = [r for r in plan if not r.key.startswith("appendix/")]
        assert len(section_v) == 14, item
        for r in section_v:
            assert r.experiment.controller.variant == r.variant, (item, r.key)
            assert r.experiment.trajectory.type == R.PAPER_SPECS[r.scenario]["trajectory"]["type"], (item, r.key)
            assert holds(r.experiment), (item, r.key)
    plan = R.plan_runs(("pioneer3at",), ["robot.dynamics=[0.3,0.2,0,1,0,1]", "robot.preset=custom"])
    assert all(r.experiment.robot.theta == (0.3, 0.2, 0, 1, 0, 1) for r in plan if r.plant == "pioneer3at"
               and not r.key.startswith("appendix/"))


# --- rules on synthetic numbers: each verdict follows the numbers --------------------------


#: One lap of each paper trajectory, s, from its geometry: 2πr/V, 4·side/V, the eight's period.
LAPS = {"circle-r1.5": 2 * math.pi * 1.5 / 0.3, "circle-r2": 2 * math.pi * 2.0 / 0.3,
        "circle-r2.5": 2 * math.pi * 2.5 / 0.3, "square": 4 * 2.0 / 0.3, "eight": 60.0}


def covered(keys: list[str], duration: float = 90.0) -> dict[str, Any]:
    return {k: {"duration_s": duration, "lap_s": LAPS[k.split("/")[0]]} for k in keys}


def circles(steady: float, settle: float | None = 5.0, duration: float = 90.0) -> dict[str, Any]:
    return {sc: {"settle_50mm_s": settle, "max_error_after_settle_m": 0.04,
                 "steady_state_max_error_m": steady, "steady_window_s": 30.0, "duration_s": duration,
                 "lap_s": LAPS[sc], "followed_s": None if settle is None else duration - settle} for sc in R.CIRCLES}


def test_rule_circles() -> None:
    assert R.rule_circles(circles(0.005)).verdict == "reproduced"
    assert R.rule_circles(circles(0.0101)).verdict == "partly"
    m = circles(0.005)
    m["circle-r2"]["settle_50mm_s"] = None
    v = R.rule_circles(m)
    assert v.verdict == "not reproduced" and "circle-r2" in v.reason
    # too short to test: the r = 2.5 m circle (a 52.4 s lap) followed for 50 s only
    v = R.rule_circles(circles(0.005, settle=5.0, duration=55.0))
    assert v.verdict == "not reproduced" and "too short" in v.reason and "circle-r2.5" in v.reason
    assert R.rule_circles(circles(0.005, settle=5.0, duration=57.5)).verdict == "reproduced"
    v = R.rule_circles(circles(0.005, settle=None, duration=20.0))
    assert v.verdict == "not reproduced" and "too short" in v.reason


def limits(cmd: int, applied: int, achieved: int, duration: float = 90.0) -> dict[str, Any]:
    def src(n: int) -> dict[str, Any]:
        return {"runs": {}, "max_abs_v": 0.55 + 0.01 * bool(n), "max_abs_w": 0.5, "samples_over": n}
    return {"v_max": 0.55, "w_max": 0.5, "commanded": src(cmd), "applied": src(applied), "achieved": src(achieved),
            "coverage": covered(list(R.LIMIT_RUNS), duration)}


def test_rule_limits() -> None:
    assert R.rule_limits(limits(0, 0, 0)).verdict == "reproduced"
    assert R.rule_limits(limits(3, 0, 0)).verdict == "partly"
    v = R.rule_limits(limits(0, 0, 7))
    assert v.verdict == "partly" and "overshoots" in v.reason
    assert R.rule_limits(limits(0, 1, 0)).verdict == "not reproduced"
    v = R.rule_limits(limits(0, 0, 0, duration=30.0))  # shorter than the r = 1.5 m circle's 31.4 s lap
    assert v.verdict == "not reproduced" and "too short" in v.reason and "circle-r1.5" in v.reason
    v = R.rule_limits(limits(0, 1, 0, duration=30.0))  # a limit exceeded is seen on any run
    assert v.verdict == "not reproduced" and "exceeds" in v.reason


def gains(**kw: Any) -> dict[str, Any]:
    m = {"paper_k_bounds": [0.94, 1.0], "runs": {}, "k_min": 0.94, "k_max": 0.99, "raised_samples": 100,
         "raised_without_active_limit": 0, "feasible_command_over_limit": 0, "infeasible_samples": 0,
         "coverage": covered(list(R.GAIN_RUNS))}
    return {**m, **kw}


def test_rule_gains() -> None:
    assert R.rule_gains(gains()).verdict == "reproduced"
    assert R.rule_gains(gains(infeasible_samples=18)).verdict == "partly"
    assert R.rule_gains(gains(raised_samples=0)).verdict == "partly"
    assert R.rule_gains(gains(raised_without_active_limit=2)).verdict == "partly"
    assert R.rule_gains(gains(k_min=0.9)).verdict == "not reproduced"
    assert R.rule_gains(gains(k_max=1.0)).verdict == "not reproduced"  # the paper's k < 1 is strict
    v = R.rule_gains(gains(coverage=covered(list(R.GAIN_RUNS), 50.0)))
    assert v.verdict == "not reproduced" and "too short" in v.reason and "circle-r2.5" in v.reason


def test_rule_square() -> None:
    base = {"enter_10mm_s": 6.5, "steady_state_max_error_m": 0.6, "infeasible_samples": 18, "ise_c1": 17.0,
            "ise_c2": 26.0, "duration_s": 90.0, "lap_s": LAPS["square"], "after_enter_s": 83.5}
    assert R.rule_square({**base, "max_error_after_enter_m": 0.009,
                          "fraction_below_10mm_after_enter": 1.0}).verdict == "reproduced"
    assert R.rule_square({**base, "max_error_after_enter_m": 0.3,
                          "fraction_below_10mm_after_enter": 0.7}).verdict == "partly"
    assert R.rule_square({**base, "max_error_after_enter_m": 0.6,
                          "fraction_below_10mm_after_enter": 0.01}).verdict == "not reproduced"
    assert R.rule_square({**base, "enter_10mm_s": None, "max_error_after_enter_m": None,
                          "fraction_below_10mm_after_enter": None, "after_enter_s": None}).verdict == "not reproduced"
    # below 1 cm ever after, but the run ends 20 s later: not one lap (26.7 s), not every corner
    v = R.rule_square({**base, "max_error_after_enter_m": 0.009, "fraction_below_10mm_after_enter": 1.0,
                       "duration_s": 26.5, "after_enter_s": 20.0})
    assert v.verdict == "not reproduced" and "too short" in v.reason


def comparison(ise: dict[str, float], duration: float = 90.0) -> dict[str, Any]:
    """measure_comparison's derived numbers, computed here independently from the ISEs."""
    paper = sorted(("c1", "c2", "c3", "c4"), key=lambda v: ise[v])
    return {"controllers": {v: {"ise": x} for v, x in ise.items()}, "ranking_c1_c4": paper,
            "ranking_all": sorted(ise, key=ise.get), "c1_rank_c1_c4": paper.index("c1") + 1,
            "c4_over_c1": ise["c4"] / ise["c1"], "c1_over_lowest": ise["c1"] / ise[paper[0]],
            "coverage": covered([f"eight/{v}" for v in ise], duration)}


def test_rule_comparison() -> None:
    assert R.rule_comparison(comparison({"c1": 1.0, "c2": 1.5, "c3": 2.0, "c4": 1.05})).verdict == "reproduced"
    assert R.rule_comparison(comparison({"c1": 1.0, "c2": 1.5, "c3": 2.0, "c4": 1.5})).verdict == "partly"
    v = R.rule_comparison(comparison({"c1": 2.05, "c2": 2.0, "c3": 2.7, "c4": 3.1}))
    assert v.verdict == "not reproduced" and "2nd" in v.reason and "C2 < C1" in v.reason
    v = R.rule_comparison(comparison({"c1": 1.0, "c2": 1.5, "c3": 2.0, "c4": 1.05}, duration=59.9))
    assert v.verdict == "not reproduced" and "too short" in v.reason


def test_lap_of_each_paper_trajectory() -> None:
    for sc, lap in LAPS.items():
        assert R.lap_s(R.paper_experiment(sc, "c1", "kinematic")) == pytest.approx(lap, rel=1e-12)


def test_rule_appendix_and_one_step() -> None:
    part = {"heading": {"0.9": {}}, "position": {"0.9": {}}, "min_samples": 20,
            "foh": {"k": 0.94, "expected_zoh": 0.88, "dominant_root": 0.8711, "measured_rate": 0.8711}}
    assert R.rule_appendix({**part, "max_abs_deviation": 1e-10}).verdict == "reproduced"
    assert R.rule_appendix({**part, "max_abs_deviation": 0.01}).verdict == "partly"
    assert R.rule_appendix({**part, "max_abs_deviation": 0.2}).verdict == "not reproduced"
    step = {"k": 1e-9, "heading_e0": 0.1, "heading_e1": -0.1, "position_e0": 0.02, "position_e1": -0.02}
    v = R.rule_one_step({**step, "heading_ratio_first": -1.0, "position_ratio_first": -1.0})
    assert v.verdict == "not reproduced" and "flips sign" in v.reason
    assert R.rule_one_step({**step, "heading_ratio_first": 1e-5, "position_ratio_first": 0.0}).verdict == "reproduced"


def test_overall_and_verdict_values() -> None:
    assert R.overall(["reproduced", "reproduced"]) == "reproduced"
    assert R.overall(["not reproduced"]) == "not reproduced"
    assert R.overall(["reproduced", "not reproduced"]) == "partly"
    with pytest.raises(ValueError):
        R.Verdict("maybe", "")


# --- rules on real runs: perturb the runs, the verdict changes ----------------------------


def c1_runs(*overrides: str, duration: float = 60.0) -> dict[str, Any]:
    """C1 on the circles and the square (kinematic), short, keyed like reproduce's runs."""
    out = {}
    for sc in (*R.CIRCLES, "square"):
        exp = R.paper_experiment(sc, "c1", "kinematic", [f"duration={duration}"], list(overrides))
        out[f"{sc}/c1"] = simulate(exp)
    return out


@pytest.fixture(scope="module")
def paper_c1() -> dict[str, Any]:
    return c1_runs()


def test_a_looser_limit_breaks_the_limit_claim(paper_c1: dict[str, Any]) -> None:
    paper = R.rule_limits(R.measure_limits(paper_c1))
    assert paper.verdict == "partly"  # the square's corners: the command leaves the limits, clipped
    loose = {}
    for sc in (*R.CIRCLES, "square"):
        exp = R.paper_experiment(sc, "c1", "kinematic", ["duration=60", "limits.v_max=0.7"])
        loose[f"{sc}/c1"] = simulate(exp)
    m = R.measure_limits(loose)
    # independent truth: with V_max = 0.7 the robot starting 1.1 m behind runs faster than 0.55
    assert 0.55 < m["applied"]["max_abs_v"] <= 0.7
    assert R.rule_limits(m).verdict == "not reproduced"


def test_a_tighter_limit_is_the_one_the_runs_are_held_to() -> None:
    """At V_max = 0.4 m/s the pioneer3at's velocity loop overshoots to ~0.42 m/s: judged against
    the paper's 0.55 alone, that went unseen (0 samples over)."""
    runs = {f"{sc}/c1": simulate(R.paper_experiment(sc, "c1", "pioneer3at", ["duration=60", "limits.v_max=0.4"]))
            for sc in (*R.CIRCLES, "square")}
    m = R.measure_limits(runs)
    over = sum(int(np.count_nonzero(np.abs(tr.v_robot) > 0.4 * (1 + 1e-9)))
               + int(np.count_nonzero(np.abs(tr.w_robot) > 0.5 * (1 + 1e-9))) for tr in runs.values())
    assert over > 0 and m["achieved"]["samples_over"] == over
    assert m["applied"]["samples_over"] == 0 and m["applied"]["max_abs_v"] <= 0.4 * (1 + 1e-9)
    assert all(lim == {"v_max": 0.4, "w_max": 0.5} for lim in m["limits"].values())
    v = R.rule_limits(m)
    assert v.verdict == "partly" and "achieved" in v.reason and "overshoots" in v.reason


def test_another_k_box_breaks_the_gain_claim(paper_c1: dict[str, Any]) -> None:
    paper = R.measure_gains(paper_c1)
    assert paper["k_min"] == 0.94 and paper["k_max"] <= 0.999
    assert paper["raised_without_active_limit"] == 0  # the NLP raises a gain only to keep a limit
    assert R.rule_gains(paper).verdict in ("reproduced", "partly")
    wide = R.measure_gains(c1_runs("controller.k_bounds=[0.5,0.999]"))
    assert wide["k_min"] == pytest.approx(0.5)
    assert R.rule_gains(wide).verdict == "not reproduced"


def test_runs_shorter_than_a_lap_do_not_reproduce_a_claim(paper_c1: dict[str, Any]) -> None:
    """At 5 s (before the square's first corner at 6.7 s, far from a lap of any circle) the
    limits and gains were rated "reproduced", while the 60 s runs are "partly": the corners
    leave the limits. A claim about a trajectory is tested on at least one lap of it."""
    for rule, measure in ((R.rule_limits, R.measure_limits), (R.rule_gains, R.measure_gains)):
        assert rule(measure(paper_c1)).verdict == "partly"
        v = rule(measure(c1_runs(duration=5.0)))
        assert v.verdict == "not reproduced" and "too short" in v.reason, v
    assert R.rule_circles(R.measure_circles(paper_c1)).verdict == "reproduced"
    v = R.rule_circles(R.measure_circles(c1_runs(duration=30.0)))
    assert v.verdict == "not reproduced" and "too short" in v.reason
    square = {**paper_c1, "square/c2": simulate(R.paper_experiment("square", "c2", "kinematic", ["duration=60"]))}
    assert "too short" not in R.rule_square(R.measure_square(square)).reason
    short = c1_runs(duration=20.0)
    short["square/c2"] = simulate(R.paper_experiment("square", "c2", "kinematic", ["duration=20"]))
    m = R.measure_square(short)
    assert m["enter_10mm_s"] is not None and m["after_enter_s"] < 4 * 2.0 / 0.3
    v = R.rule_square(m)
    assert v.verdict == "not reproduced" and "too short" in v.reason


def test_appendix_measure_against_2k_minus_1_and_a_foh_plant() -> None:
    zoh = {name: simulate(parse_spec(d)) for name, d in R.APPENDIX_SPECS.items()}
    m = R.measure_appendix(zoh)
    for part in ("heading", "position"):
        for d in m[part].values():
            assert d["expected"] == 2 * d["k"] - 1 and d["samples"] >= 4
    assert m["max_abs_deviation"] < 1e-9
    roots = np.roots([1.0, -0.94, 0.06])
    assert m["foh"]["dominant_root"] == pytest.approx(float(max(abs(roots))), abs=1e-12)
    assert m["foh"]["measured_rate"] == pytest.approx(0.8711, abs=1e-3)
    assert R.rule_appendix(m).verdict == "reproduced"
    one = R.measure_one_step(zoh)
    assert one["heading_ratio_first"] == pytest.approx(2 * R.K_ZERO - 1, abs=1e-9)
    assert one["position_ratio_first"] == pytest.approx(2 * R.K_ZERO - 1, abs=1e-9)
    assert R.rule_one_step(one).verdict == "not reproduced"
    # the same runs with the velocities ramping (FOH): the ratio is no longer 2k − 1
    foh = {}
    for name, d in R.APPENDIX_SPECS.items():
        d = json.loads(json.dumps(d))
        d["robot"]["hold"] = "foh"
        foh[name] = simulate(parse_spec(d))
    assert R.rule_appendix(R.measure_appendix(foh)).verdict != "reproduced"


# --- one short reproduction: files, numbers, report ---------------------------------------


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> R.ReproduceResult:
    out = tmp_path_factory.mktemp("reproduce") / "out"
    steps: list[tuple[str, int, int]] = []
    # With --bound (issue 14): the optimum costs ~0.1 s per scenario, so one reproduction
    # serves both the report's tests and the gap's.
    res = R.reproduce(out, plants=("kinematic",), fmt="html", overrides=[f"duration={SHORT}"],
                      progress=lambda what, d, t: steps.append((what, d, t)), bound=True)
    assert steps and steps[-1][1] == steps[-1][2]  # progress reaches its total
    return res


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_folder_layout_and_no_partial_left(short: R.ReproduceResult) -> None:
    p = short.path
    for f in (R.RESULTS_FILE, R.REPORT_MD, R.REPORT_HTML, R.TIMING_FILE):
        assert (p / f).is_file()
    assert not [e for e in p.parent.iterdir() if e.name.startswith(".partial-")]
    for key, run in short.results["runs"].items():
        assert (p / run["folder"] / "run.mcap").is_file(), key
    timing = (p / R.TIMING_FILE).read_text()
    assert "wall" not in (p / R.RESULTS_FILE).read_text() and "wall" in timing


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_results_ise_equal_trapctl_run(short: R.ReproduceResult, tmp_path: Path) -> None:
    runs = json.loads((short.path / R.RESULTS_FILE).read_text())["runs"]
    cli = CliRunner()
    for scenario, variant in (("circle-r1.5", "c1"), ("circle-r2.5", "c2"), ("square", "c1"),
                              ("eight", "c3"), ("eight", "c4"), ("eight", "tanh")):
        out = tmp_path / f"{scenario}-{variant}"
        r = cli.invoke(app, ["run", str(ROOT / R.CONFIG_FILES[scenario]), "--controller", variant,
                             "--set", "robot.model=kinematic", "--set", f"duration={SHORT}", "--out", str(out), "-q"])
        assert r.exit_code == 0, r.output
        ise = json.loads((out / "summary.json").read_text())["ise"]
        assert runs[f"kinematic/{scenario}/{variant}"]["summary"]["ise"] == ise
    # and each ISE is eq. (28) of the logged trace (read back by the MCAP reader)
    from trapctl.mcaplog import read_trace

    tr = read_trace(short.path / runs["kinematic/square/c2"]["folder"] / "run.mcap")
    assert runs["kinematic/square/c2"]["summary"]["ise"] == pytest.approx(
        0.1 * float(np.sum((tr.x_ref - tr.x) ** 2 + (tr.y_ref - tr.y) ** 2)), rel=1e-12)


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_report_is_rendered_from_results_json_alone(short: R.ReproduceResult) -> None:
    results = json.loads((short.path / R.RESULTS_FILE).read_text())
    assert R.render_markdown(results) == (short.path / R.REPORT_MD).read_text(encoding="utf-8")
    # every verdict in results.json is one of the three, per claim and scope
    assert {c["id"] for c in results["claims"]} == {c.id for c in R.CLAIMS}
    for c in results["claims"]:
        for r in c["results"].values():
            assert r["verdict"] in R.VERDICTS and r["reason"]


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_report_md_is_valid_markdown_and_its_figures_exist(short: R.ReproduceResult) -> None:
    text = (short.path / R.REPORT_MD).read_text(encoding="utf-8")
    md = MarkdownIt("commonmark").enable("table")
    tokens = md.parse(text)
    # every pipe block is a table (a broken row would fall back to a paragraph)
    blocks = sum(1 for i, line in enumerate(text.splitlines())
                 if line.startswith("|---") and text.splitlines()[i - 1].startswith("|"))
    assert sum(t.type == "table_open" for t in tokens) == blocks >= 8
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    html = md.render(text)
    assert html.count("<tr>") == len(rows)
    images = [c.attrGet("src") for t in tokens for c in (t.children or ()) if c.type == "image"]
    assert len(images) == len(short.results["figures"]) == 15
    for src in images:
        data = (short.path / str(src)).read_bytes()
        assert data[:8] == PNG_MAGIC, src
    names = {Path(str(s)).name for s in images}
    for fig in ("fig02", "fig03", "fig04", "fig05", "fig06", "fig07", "fig08", "fig09", "fig10", "fig11",
                "fig14", "fig15", "fig16", "fig17", "figA"):
        assert any(n.startswith(fig + "-") for n in names), fig
    ids = {t.attrGet("id") for t in tokens if t.type == "heading_open"}  # (markdown ids: HTML test)
    assert ids == {None}
    # no raw HTML (it would pass into report.html unescaped) and no link leaving the report
    kinds = {t.type for t in tokens} | {c.type for t in tokens for c in (t.children or ())}
    assert not {"html_block", "html_inline"} & kinds
    links = [c.attrGet("href") for t in tokens for c in (t.children or ()) if c.type == "link_open"]
    assert links and all(str(h).startswith("#") for h in links)


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.ids: list[str] = []
        self.styles: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        self._in_style = tag == "style"
        for name, value in attrs:
            if name in ("src", "href", "srcset", "data", "action", "poster", "background"):
                self.refs.append((tag, name, value or ""))
            if name == "id":
                self.ids.append(value or "")
            if name == "style":
                self.styles.append(value or "")

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.styles.append(data)

    def handle_endtag(self, tag: str) -> None:
        self._in_style = False


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_html_is_one_self_contained_file(short: R.ReproduceResult) -> None:
    text = (short.path / R.REPORT_HTML).read_text(encoding="utf-8")
    p = _Refs()
    p.feed(text)
    assert not {"link", "script", "iframe", "object", "embed", "base"} & set(p.tags)
    assert all("url(" not in s and "@import" not in s for s in p.styles)
    imgs = [(t, v) for t, n, v in p.refs if t == "img"]
    assert len(imgs) == len(short.results["figures"])
    for tag, name, value in p.refs:
        assert value.startswith("data:image/png;base64,") or value.startswith("#"), (tag, name, value[:60])
        if value.startswith("#"):
            assert value[1:] in p.ids, value
    assert len(p.ids) == len(set(p.ids))
    # each embedded image is the PNG file itself
    files = {(short.path / f["file"]).read_bytes() for f in short.results["figures"]}
    for _, v in imgs:
        assert base64.b64decode(v.split(",", 1)[1]) in files


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_numbers_in_results_json_are_plain_and_finite(short: R.ReproduceResult) -> None:
    def walk(x: Any) -> None:
        if isinstance(x, float):
            assert math.isfinite(x)
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
    walk(json.loads((short.path / R.RESULTS_FILE).read_text()))


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_existing_out_and_bad_input_write_nothing(short: R.ReproduceResult, tmp_path: Path) -> None:
    before = sorted(p.name for p in short.path.iterdir())
    with pytest.raises(OutputError, match="already exists"):
        R.reproduce(short.path, plants=("kinematic",), overrides=["duration=1"])
    assert sorted(p.name for p in short.path.iterdir()) == before
    with pytest.raises(SpecError):
        R.reproduce(tmp_path / "x" / "y", plants=("kinematic",), overrides=["limits.v_max=-1"])
    with pytest.raises(SpecError):
        R.reproduce(tmp_path / "x" / "y", fmt="pdf")
    assert not (tmp_path / "x").exists()
    (tmp_path / "afile").write_text("")
    with pytest.raises(SpecError, match="afile is a file, not a folder"):
        R.reproduce(tmp_path / "afile" / "out", plants=("kinematic",), overrides=["duration=1"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_out_under_a_file_or_other_non_folder_is_one_line_exit_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--out file/sub said "cannot create the folder (File exists)", exit 1 (issue 29, item 19)."""
    import os

    monkeypatch.chdir(tmp_path)
    Path("afile").write_text("x")
    os.mkfifo("fifo")
    os.symlink("nowhere", "dangling")
    os.symlink("afile", "to-a-file")
    os.symlink("loop-b", "loop-a")
    os.symlink("loop-a", "loop-b")
    before = sorted(os.listdir("."))
    cli = CliRunner()
    for out, parent, what in (("afile/sub", "afile", "a file"), ("afile/sub/deeper", "afile", "a file"),
                              ("fifo/sub", "fifo", "a FIFO"), ("dangling/sub", "dangling", "a symbolic link to nothing"),
                              ("to-a-file/sub", "to-a-file", "a file"), ("loop-a/sub", "loop-a", "a loop of symbolic links")):
        r = cli.invoke(app, ["reproduce", "--plant", "kinematic", "--set", "duration=1", "--out", out, "-q"])
        assert r.exit_code == 2, (out, r.output)
        lines = r.output.strip().splitlines()
        assert lines == [f"trapctl: error: --out {out}: {parent} is {what}, not a folder; choose another --out"], lines
        assert sorted(os.listdir(".")) == before and Path("afile").read_text() == "x"
    # the default folder reproduce/<UTC time>, when ./reproduce is a file
    Path("reproduce").write_text("")
    r = cli.invoke(app, ["reproduce", "--plant", "kinematic", "--set", "duration=1", "-q"])
    assert r.exit_code == 2 and "reproduce is a file, not a folder; give --out" in r.output, r.output
    assert sorted(os.listdir(".")) == sorted([*before, "reproduce"])


def test_cli_bad_input_is_one_line_exit_2(tmp_path: Path) -> None:
    cli = CliRunner()
    for args in (["--plant", "wheelchair"], ["--format", "pdf"], ["--set", "controller.k_v=0.9"]):
        r = cli.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), *args])
        assert r.exit_code == 2, (args, r.output)
        assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert not (tmp_path / "r").exists()
    (tmp_path / "r").mkdir()
    r = cli.invoke(app, ["reproduce", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1 and "already exists" in r.output


# --- --bound: the gap to the whole-run optimum (issue 14) ------------------------------------


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_bound_gives_every_section_v_run_its_gap(short: R.ReproduceResult) -> None:
    results = json.loads((short.path / R.RESULTS_FILE).read_text())
    optima = results["optima"]
    assert sorted(optima) == sorted(f"kinematic/{sc}" for sc in R.SCENARIO_VARIANTS)  # one per scenario
    section_v = {k: r for k, r in results["runs"].items() if not k.startswith("appendix/")}
    assert len(section_v) == 14
    for key, r in section_v.items():
        s, o = r["summary"], optima[f"{r['plant']}/{r['scenario']}"]
        assert o["converged"] and o["same_plant"] and o["model"] == "kinematic-zoh"
        assert 0.0 < o["lower_bound"] <= o["ise"]
        assert s["optimum_ise"] == o["ise"]
        assert s["gap_to_optimum"] == pytest.approx(s["ise"] / o["ise"] - 1.0, rel=0, abs=1e-15)
        assert s["ise"] >= o["ise"] * (1 - 1e-9), key  # every run was a start: none is below
    for key, r in results["runs"].items():
        if key.startswith("appendix/"):
            assert "gap_to_optimum" not in r["summary"]
    # the report's table of every run carries the column, with these numbers
    text = (short.path / R.REPORT_MD).read_text(encoding="utf-8")
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("| run | ISE (m²·s) | gap to best known | gap at most |"))
    cells = {}
    for line in lines[head + 2:]:
        if not line.startswith("| "):
            break
        row = [c.strip() for c in line.strip("|").split("|")]
        cells[row[0]] = row[2]
    for key, r in section_v.items():
        assert cells[key] == f"{r['summary']['gap_to_optimum']:+.2%}", key
    assert "## The whole-run optimum of each scenario" in text and "--bound" in results["command"]
    # the paths figures draw the optimum (Figs. 2, 7, 14) and say so
    paths = [f for f in results["figures"] if f["id"] in ("fig02", "fig07", "fig14")]
    assert len(paths) == 3
    for f in paths:
        assert "whole-run optimum" in f["caption"]
        assert (short.path / f["file"]).read_bytes()[:8] == PNG_MAGIC


@pytest.mark.slow  # the short reproduction fixture (~8 s)
def test_bound_figure_draws_each_scenarios_optimum_path(short: R.ReproduceResult) -> None:
    """Fig. 2's optimum lines are the optima's own re-simulated paths, one per circle."""
    import matplotlib

    matplotlib.use("Agg")
    from trapctl.optimum import cached_optimum
    from trapctl.plots import figure_optimum_path

    exps = {sc: R.paper_experiment(sc, "c1", "kinematic", [f"duration={SHORT}"]) for sc in R.CIRCLES}
    opts = {sc: cached_optimum(e) for sc, e in exps.items()}
    results = json.loads((short.path / R.RESULTS_FILE).read_text())
    for sc, o in opts.items():
        assert o.ise == results["optima"][f"kinematic/{sc}"]["ise"]  # the cache's key: the same scenario
    traces = {sc: simulate(e) for sc, e in exps.items()}
    fig = figure_optimum_path(traces, {sc: opts[sc] for sc in R.CIRCLES})
    lines = {ln.get_gid(): ln for ln in fig.axes[0].get_lines() if str(ln.get_gid()).startswith("optimum/")}
    assert sorted(lines) == sorted(f"optimum/{sc}" for sc in R.CIRCLES)
    for sc, ln in lines.items():
        o = opts[sc.split("/", 1)[1]]
        assert np.array_equal(ln.get_xdata(), o.x) and np.array_equal(ln.get_ydata(), o.y)
        assert len(o.x) == exps[sc.split("/", 1)[1]].n_samples + 1


def test_bound_without_the_extra_is_one_line_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

    code = ("import sys; sys.modules['casadi'] = None\n"  # as if trapctl[mpc] were not installed
            "from trapctl.cli import main; sys.argv = ['trapctl', *sys.argv[1:]]; main()")
    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-c", code, "reproduce", "--bound", "--plant", "kinematic",
                           "--out", str(out), "-q"], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'trapctl[mpc]'" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


# --- the whole thing -----------------------------------------------------------------------


@pytest.mark.slow
def test_full_reproduction_both_plants(tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path / "full"), "--format", "html"])
    assert r.exit_code == 0, r.output
    results = json.loads((tmp_path / "full" / R.RESULTS_FILE).read_text())
    assert len(results["figures"]) == 29
    assert len(results["runs"]) == 2 * 14 + len(R.APPENDIX_SPECS)
    for f in results["figures"]:
        assert (tmp_path / "full" / f["file"]).read_bytes()[:8] == PNG_MAGIC
    # the same configs through `trapctl run`: the paper's Fig. 17 setting (eight, pioneer3at)
    out = tmp_path / "run"
    rr = CliRunner().invoke(app, ["run", str(ROOT / "configs/eight.yaml"), "--out", str(out), "-q"])
    assert rr.exit_code == 0
    assert results["runs"]["pioneer3at/eight/c1"]["summary"]["ise"] == json.loads(
        (out / "summary.json").read_text())["ise"]
    # independent facts: the applied command never exceeds the limits; the kinematic plant
    # achieves exactly the applied command
    lim = {c["id"]: c for c in results["claims"]}["limits"]["results"]
    for plant in ("kinematic", "pioneer3at"):
        assert lim[plant]["measured"]["applied"]["samples_over"] == 0
    assert lim["kinematic"]["measured"]["achieved"]["samples_over"] == 0


@pytest.mark.slow
def test_same_inputs_same_bytes(short: R.ReproduceResult, tmp_path: Path) -> None:
    again = R.reproduce(tmp_path / "again", plants=("kinematic",), fmt="html", overrides=[f"duration={SHORT}"],
                        bound=True)
    for name in (R.RESULTS_FILE, R.REPORT_MD, R.REPORT_HTML):
        assert (again.path / name).read_bytes() == (short.path / name).read_bytes(), name
    for f in short.results["figures"]:
        assert (again.path / f["file"]).read_bytes() == (short.path / f["file"]).read_bytes(), f["file"]


def test_an_interrupted_reproduction_leaves_nothing(tmp_path: Path) -> None:
    def stop(what: str, done: int, total: int) -> None:
        if done == 3:  # after the third run folder was written inside the temporary folder
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        R.reproduce(tmp_path / "new" / "out", plants=("kinematic",), overrides=["duration=1"], progress=stop)
    assert not (tmp_path / "new").exists()
