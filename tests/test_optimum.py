"""The whole-run optimum (issue 14): independent checks of the NLP's figure.

Truths used: the closed-form unicycle of our own plant (the NLP's model must match it to
rounding, and the optimum's commands re-simulated through it give the NLP's ISE); a reference
the robot can follow exactly (optimum 0); every controller's ISE (an upper bound); random
feasible perturbations of the optimal commands (local optimality); another solver setting
and another warm start (the same optimum); the issue's own measured table.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from conftest import PAPER_SCENARIOS, paper_experiment  # noqa: E402

from trapctl.metrics import ise  # noqa: E402
from trapctl.optimum import (  # noqa: E402
    foh_step,
    resimulate,
    whole_run_optimum,
    zoh_step,
)
from trapctl.robot import KinematicPlant  # noqa: E402
from trapctl.closedloop import simulate  # noqa: E402
from trapctl.spec import parse_spec  # noqa: E402

ALL = ("c1", "c2", "c3", "c4", "euler", "tanh")


def _step_fn(hold: str, T0: float):
    s = ca.SX.sym("s", 3)
    u0 = ca.SX.sym("u0", 2)
    u1 = ca.SX.sym("u1", 2)
    out = zoh_step(ca, s, u1, T0) if hold == "zoh" else foh_step(ca, s, u0, u1, T0, 1)
    f = ca.Function("f", [s, u0, u1], [out])
    jac = ca.Function("j", [s, u0, u1], [ca.jacobian(out, ca.vertcat(s, u1))])
    return f, jac


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_nlp_step_is_the_plant_step(hold):
    """The NLP's discrete model equals our plant's step to rounding, W = 0 included."""
    rng = np.random.default_rng(3)
    T0 = 0.1
    f, jac = _step_fn(hold, T0)
    cases = [(0.3, 0.0, 0.2, 0.0), (0.5, 0.0, 0.5, 1e-12), (0.4, 1e-5, 0.4, 0.0)]
    cases += [tuple(rng.uniform(-1, 1, 4)) for _ in range(50)]
    for v0, w0, v1, w1 in cases:
        pose = tuple(rng.uniform(-3, 3, 3))
        plant = KinematicPlant(T0, pose, hold)
        plant._v, plant._w = v0, w0  # the previous command (FOH ramps from it)
        plant.step(v1, w1)
        got = np.asarray(f(pose, [v0, w0], [v1, w1])).ravel()
        assert np.max(np.abs(got - np.asarray(plant.pose()))) < 1e-13
        J = np.asarray(jac(pose, [v0, w0], [v1, w1]))
        assert np.all(np.isfinite(J))  # no 0/0 in the derivatives at W = 0


def test_zoh_jacobian_at_zero_turn_matches_finite_differences():
    T0 = 0.1
    f, jac = _step_fn("zoh", T0)
    pose, u = [0.2, -0.1, 0.7], [0.4, 0.0]
    J = np.asarray(jac(pose, [0, 0], u))[:, 4]  # d/dW at W = 0
    h = 1e-6
    fd = (np.asarray(f(pose, [0, 0], [0.4, h])) - np.asarray(f(pose, [0, 0], [0.4, -h]))).ravel() / (2 * h)
    assert np.allclose(J, fd, atol=1e-8)


def _short(scenario: str, duration: float = 12.0, **robot) -> object:
    return paper_experiment(scenario, duration=duration, **robot)


def test_followable_reference_has_optimum_zero():
    """A line that starts at the robot, along its heading, within V_max: ISE 0 is reachable."""
    exp = parse_spec({
        "duration": 10.0, "trajectory": {"type": "line", "start": [0.0, 0.0], "heading": 0.0, "speed": 0.3},
        "robot": {"model": "kinematic"}, "controller": {"variant": "c3"},
    })
    opt = whole_run_optimum(exp, warm_controllers=("c3",))
    assert opt.converged
    assert opt.ise < 1e-12


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_optimum_resimulates_exactly_within_limits(hold):
    exp = _short("square", 15.0, hold=hold)
    opt = whole_run_optimum(exp)
    assert opt.converged and opt.source.startswith("nlp from ")
    assert opt.model == f"kinematic-{hold}"
    assert abs(opt.ise - opt.ise_nlp) < 1e-9
    again, *_ = resimulate(exp, opt.v, opt.w)  # an independent re-run: the same figure
    assert again == opt.ise
    assert np.all(np.abs(opt.v) <= exp.limits.v_max) and np.all(np.abs(opt.w) <= exp.limits.w_max)
    assert len(opt.v) == exp.n_samples


def test_optimum_is_below_every_controller_short_runs():
    for scen in ("circle-r1.5", "eight"):
        exp = _short(scen)
        opt = whole_run_optimum(exp)
        for c in ALL:
            tr = simulate(paper_experiment(scen, duration=12.0, controller={"variant": c}))
            assert opt.ise <= ise(tr) + 1e-12, (scen, c)


def test_random_feasible_perturbations_never_improve():
    """Local optimality by brute force: the NLP's answer beats every nearby feasible sequence."""
    exp = _short("circle-r1.5", 8.0)
    opt = whole_run_optimum(exp)
    rng = np.random.default_rng(0)
    for _ in range(40):
        scale = rng.choice([1e-4, 1e-3, 1e-2])
        v = np.clip(opt.v + scale * rng.standard_normal(opt.v.size), -0.55, 0.55)
        w = np.clip(opt.w + scale * rng.standard_normal(opt.w.size), -0.5, 0.5)
        j, *_ = resimulate(exp, v, w)
        assert j >= opt.ise - 1e-10


def test_stable_across_solver_options_and_warm_starts():
    exp = _short("square", 20.0)
    a = whole_run_optimum(exp)
    b = whole_run_optimum(exp, ipopt={"mu_strategy": "monotone", "tol": 1e-9}, warm_controllers=("c1",))
    c = whole_run_optimum(exp, ipopt={"nlp_scaling_method": "none"}, warm_controllers=("c4",), cold=False)
    assert a.converged and b.converged and c.converged
    assert abs(a.ise - b.ise) < 1e-6 and abs(a.ise - c.ise) < 1e-6


def test_not_converged_is_labelled_and_never_worse_than_warm():
    exp = _short("square", 15.0)
    opt = whole_run_optimum(exp, ipopt={"max_iter": 2})
    assert not opt.converged and not any(s.converged for s in opt.starts)
    assert "NO START CONVERGED" in opt.label
    assert opt.ise <= min(s.start_ise for s in opt.starts) + 1e-12  # never worse than any start


@pytest.mark.slow
def test_pioneer3at_dynamic_and_kinematic_reference():
    exp = _short("circle-r1.5", 10.0, model="pioneer3at")
    dyn = whole_run_optimum(exp)
    kin = whole_run_optimum(exp, model="kinematic")
    assert dyn.model == "pioneer3at-dynamic" and dyn.same_plant and dyn.converged
    assert kin.model == "pioneer3at-kinematic" and not kin.same_plant and kin.lower_bound is None
    assert "reference value" in kin.label
    assert abs(dyn.ise - dyn.ise_nlp) < 1e-9
    assert dyn.max_clip == 0.0  # the robot's own velocity clip never acted
    for c in ("c1", "c2", "c3"):
        tr = simulate(paper_experiment("circle-r1.5", duration=10.0, model="pioneer3at", controller={"variant": c}))
        assert dyn.ise <= ise(tr) + 1e-12


def test_pioneer3at_delay_shifts_the_commands():
    exp = _short("circle-r1.5", 6.0, model="pioneer3at", delay_samples=3)
    opt = whole_run_optimum(exp)
    assert opt.converged and abs(opt.ise - opt.ise_nlp) < 1e-9
    assert np.all(opt.v[-3:] == 0.0) and np.all(opt.w[-3:] == 0.0)


# --- the five paper scenarios, 90 s -----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_optimum_below_every_controller_paper_scenarios(scenario):
    exp = paper_experiment(scenario)
    opt = whole_run_optimum(exp)
    assert opt.converged and abs(opt.ise - opt.ise_nlp) < 1e-9
    assert np.all(np.abs(opt.v) <= 0.55) and np.all(np.abs(opt.w) <= 0.5)
    for c in ALL:
        tr = simulate(paper_experiment(scenario, controller={"variant": c}))
        assert opt.ise <= ise(tr), (scenario, c)


@pytest.mark.slow
def test_issue_table_cross_check():
    """The issue's measured optima (kinematic ZOH, 90 s): circle 1.913, square 3.560, and its
    eight variant A 1.5, B 0.75, period 45 s: 2.117."""
    for scenario, traj, want in (
        ("circle-r1.5", None, 1.913),
        ("square", None, 3.560),
        ("eight", {"type": "eight", "start": [1.0, -1.0], "amplitude_x": 1.5, "amplitude_y": 0.75, "period": 45.0}, 2.117),
    ):
        exp = paper_experiment(scenario)
        if traj is not None:
            data = exp.model_dump(mode="json")
            data["trajectory"] = traj
            exp = parse_spec(data)
        opt = whole_run_optimum(exp)
        assert round(opt.ise, 3) == want, (scenario, opt.ise)


# --- CLI ---------------------------------------------------------------------------------------


def test_cli_bound_json_and_bad_input(tmp_path):
    from typer.testing import CliRunner

    from trapctl.cli import app

    spec = tmp_path / "s.yaml"
    spec.write_text("duration: 5\nrobot: {model: kinematic}\ntrajectory: {type: circle}\n")
    r = CliRunner().invoke(app, ["bound", str(spec), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["converged"] and data["model"] == "kinematic-zoh"
    assert data["ise"] <= min(s["start_ise"] for s in data["starts"]) and data["n_starts"] == 4
    assert [s["label"] for s in data["starts"]] == ["c2", "c1", "preview-gn", "cold"]
    assert 0.0 < data["lower_bound"] <= data["ise"]
    assert math.isfinite(data["ise"])
    r = CliRunner().invoke(app, ["bound", str(spec), "--set", "limits.v_max=-1"])
    assert r.exit_code == 2 and "limits.v_max" in r.stderr and "Traceback" not in r.output


def test_compare_bound_adds_gap(tmp_path):
    from typer.testing import CliRunner

    from trapctl.cli import app

    spec = tmp_path / "s.yaml"
    spec.write_text("name: s\nduration: 6\nrobot: {model: kinematic}\ntrajectory: {type: square}\n")
    out = tmp_path / "cmp"
    r = CliRunner().invoke(app, ["compare", str(spec), "--controllers", "c1,c2", "--bound", "--no-plots", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    data = json.loads((out / "comparison.json").read_text())
    opt = data["optimum"]["ise"]
    for row in data["rows"]:
        assert row["gap_to_optimum"] == pytest.approx(row["ise"] / opt - 1.0, rel=1e-12)
        assert row["gap_to_optimum"] >= 0.0
        assert row["gap_bound"] == pytest.approx(row["ise"] / data["optimum"]["lower_bound"] - 1.0, rel=1e-12)
        assert row["gap_bound"] >= row["gap_to_optimum"]
    # every run of the table was one more start (c1 and c2 at their defaults equal two of the
    # default starts, so they are not solved twice)
    assert [s["label"] for s in data["optimum"]["starts"]] == ["c2", "c1", "preview-gn", "cold"]
    assert "gap_to_optimum" in (out / "comparison.csv").read_text().splitlines()[0]


def test_compare_bound_prints_the_gap_at_80_columns(tmp_path):
    """The printed table shows the gap beside the ISE by default (a narrow terminal drops other
    columns first), and `--columns gap` is accepted before anything runs."""
    import os
    import subprocess
    import sys

    spec = tmp_path / "s.yaml"
    spec.write_text("name: s\nduration: 6\nrobot: {model: kinematic}\ntrajectory: {type: square}\n")
    env = {**os.environ, "COLUMNS": "80"}
    p = subprocess.run([sys.executable, "-m", "trapctl", "compare", str(spec), "--controllers", "c1,c2",
                        "--bound", "--no-plots", "-o", str(tmp_path / "cmp")],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    rows = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["rows"]
    lines = [ln for ln in p.stdout.splitlines() if not ln.startswith("compare folder:")]  # a path may be long
    assert max(map(len, lines)) <= 80 and any("gap to" in ln for ln in lines), p.stdout
    for row in rows:  # each controller's line carries its gap, as a signed percentage
        line = next(ln for ln in lines if f" {row['controller']} " in ln)
        pct = 100 * row["gap_to_optimum"]
        assert (f"{pct:+.2f}" if abs(pct) < 10 else f"{pct:+.1f}") in line.split(), line
    q = subprocess.run([sys.executable, "-m", "trapctl", "compare", str(spec), "--controllers", "c1",
                        "--bound", "--no-plots", "--columns", "ise,gap", "-o", str(tmp_path / "cmp2")],
                       capture_output=True, text=True, env=env)
    assert q.returncode == 0, q.stderr
    assert "gap to" in q.stdout and "IAE" not in q.stdout


def test_optimum_path_figure_shows_the_resimulated_path(tmp_path):
    pytest.importorskip("matplotlib")
    from trapctl.plots import figure_optimum_path, plot_optimum_path

    exp = _short("square", 8.0)
    opt = whole_run_optimum(exp)
    traces = {"c2": simulate(paper_experiment("square", duration=8.0, controller={"variant": "c2"}))}
    fig = figure_optimum_path(traces, opt)
    (line,) = [ln for ln in fig.axes[0].lines if ln.get_gid() == "optimum"]
    x, y = line.get_data()
    assert np.array_equal(x, opt.x) and np.array_equal(y, opt.y)
    png = plot_optimum_path(traces, opt, tmp_path / "o.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- a best known optimum and a certified lower bound ------------------------------------------


def test_line_behind_the_robot_closed_form():
    """A line ahead of the robot along its heading, slower than V_max: the optimum drives at
    V_max until it catches up, so ISE = T0·Σ max(0, r_n − n·V_max·T0)². Turning is never
    needed, so the relaxation is exact too: best known and lower bound both equal it."""
    D, s, T0, vmax = 1.2, 0.2, 0.1, 0.5
    exp = parse_spec({
        "duration": 8.0, "sample_time": T0, "limits": {"v_max": vmax, "w_max": 0.5},
        "trajectory": {"type": "line", "start": [D, 0.0], "heading": 0.0, "speed": s},
        "robot": {"model": "kinematic", "initial_pose": [0.0, 0.0, 0.0]},
    })
    n = np.arange(exp.n_samples + 1)
    closed = T0 * float(np.sum(np.maximum(0.0, D + s * n * T0 - n * vmax * T0) ** 2))
    opt = whole_run_optimum(exp)
    assert opt.ise == pytest.approx(closed, rel=1e-7)
    assert opt.lower_bound == pytest.approx(closed, rel=1e-7)
    assert opt.lower_bound <= opt.ise + 1e-12


@pytest.mark.parametrize("model,robot", [
    ("kinematic-zoh", {"model": "kinematic"}),
    ("kinematic-foh", {"model": "kinematic", "hold": "foh"}),
    ("pioneer3at-dynamic", {"model": "pioneer3at"}),
    ("pioneer3at-dynamic", {"model": "pioneer3at", "delay_samples": 3, "preset": "p3dx-laser"}),
])
def test_step_bound_holds_for_random_commands_through_the_plant(model, robot):
    """The relaxation's premise, checked on our own plant: for command sequences within the box
    (random, bang-bang, and constant at the corners), every step moves the robot by at most d_n."""
    from trapctl.optimum import step_bounds

    exp = parse_spec({"duration": 6.0, "limits": {"v_max": 0.55, "w_max": 0.5}, "trajectory": {"type": "circle"},
                      "robot": {"initial_pose": [0.0, 0.0, 0.0], **robot}})
    d = step_bounds(exp, model)
    N = exp.n_samples
    rng = np.random.default_rng(7)
    seqs = [(rng.uniform(-0.55, 0.55, N), rng.uniform(-0.5, 0.5, N)),
            (0.55 * rng.choice([-1.0, 1.0], N), 0.5 * rng.choice([-1.0, 1.0], N)),
            (np.full(N, 0.55), np.full(N, 0.5)), (np.full(N, 0.55), np.zeros(N))]
    tightest = 0.0
    for v, w in seqs:
        _, x, y, _, _ = resimulate(exp, v, w)
        step = np.hypot(np.diff(x), np.diff(y))
        assert np.all(step <= d + 1e-15), (model, float(np.max(step - d)))
        tightest = max(tightest, float(np.max(step / np.where(d > 0, d, np.inf))))
    assert tightest > 0.8  # the bound is not vacuous: full speed comes close to it


@pytest.mark.slow
def test_lower_bound_is_below_random_feasible_runs():
    """Weak duality in practice: no command sequence in the box, and no controller, is below it."""
    from trapctl.optimum import lower_bound, step_bounds  # noqa: F401

    for robot in ({"model": "kinematic"}, {"model": "pioneer3at", "delay_samples": 2}):
        exp = paper_experiment("eight", duration=15.0, **robot)
        opt = whole_run_optimum(exp)
        assert opt.lower_bound is not None and 0.0 < opt.lower_bound <= opt.ise
        rng = np.random.default_rng(11)
        for _ in range(30):
            v = np.clip(opt.v + rng.choice([0.0, 0.05, 0.3]) * rng.standard_normal(opt.v.size), -0.55, 0.55)
            w = np.clip(opt.w + rng.choice([0.0, 0.05, 0.3]) * rng.standard_normal(opt.w.size), -0.5, 0.5)
            assert resimulate(exp, v, w)[0] >= opt.lower_bound
        for c in ALL:
            tr = simulate(paper_experiment("eight", duration=15.0, controller={"variant": c}, **robot))
            assert ise(tr) >= opt.lower_bound, c


def test_runs_handed_in_are_starts_and_the_best_is_never_above_them():
    """A run that beats what the default starts found becomes a start: the best known optimum
    is never above it, and it is solved from (one more start)."""
    from trapctl.optimum import cached_optimum

    exp = _short("square", 15.0)
    base = whole_run_optimum(exp, warm_controllers=("c4",), cold=False)
    good = simulate(paper_experiment("square", duration=15.0, controller={"variant": "preview-gn"}))
    better = whole_run_optimum(exp, warm_controllers=("c4",), cold=False, runs={"pg": good})
    assert [s.label for s in better.starts] == ["c4", "run pg"]
    assert better.ise <= min(base.ise, ise(good)) + 1e-12
    a = cached_optimum(exp)
    b = cached_optimum(exp, runs={"pg": good, "c4": simulate(paper_experiment("square", duration=15.0,
                                                                            controller={"variant": "c4"}))})
    # pg's commands are those of the default preview-gn start: solved once, not twice
    assert b.ise <= a.ise and [s.label for s in b.starts] == [s.label for s in a.starts] + ["run c4"]
    assert cached_optimum(exp, runs={"pg": good}) is b  # a start tried once is not solved again


def test_time_limit_is_a_clear_status_and_keeps_the_best_start():
    exp = _short("eight", 20.0, model="pioneer3at")
    opt = whole_run_optimum(exp, time_limit=0.05, warm_controllers=("c2",), certify=False)
    assert {s.status for s in opt.starts} == {"Maximum_WallTime_Exceeded"}
    assert "NO START CONVERGED (Maximum_WallTime_Exceeded)" in opt.label
    assert opt.ise <= min(s.start_ise for s in opt.starts)


def _limit_family(n: int, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(0.35, 0.7)), float(rng.uniform(0.26, 0.6))) for _ in range(n)]


def _no_run_below(scenario: str, v_max: float, w_max: float, duration: float, model: str,
                  controllers: tuple[str, ...], gains: tuple[float, ...]) -> None:
    def exp_of(controller: dict) -> object:
        e = paper_experiment(scenario, duration=duration, controller=controller, model=model)
        data = e.model_dump(mode="json")
        data["limits"] = {"v_max": v_max, "w_max": w_max}
        return parse_spec(data)

    opt = whole_run_optimum(exp_of({"variant": "c1"}))
    assert opt.lower_bound is not None and opt.lower_bound <= opt.ise
    runs = [{"variant": c} for c in controllers]
    runs += [{"variant": "c2", "k_v": kv, "k_w": kw} for kv in gains for kw in gains]
    for ctrl in runs:
        j = ise(simulate(exp_of(ctrl)))
        assert j >= opt.lower_bound, (scenario, v_max, w_max, ctrl)
        assert j >= opt.ise * (1.0 - 1e-9), (scenario, v_max, w_max, ctrl, j, opt.ise, opt.label)


@pytest.mark.parametrize("scenario", ["eight", pytest.param("square", marks=pytest.mark.slow)])
def test_no_shipped_controller_beats_the_optimum_random_limits(scenario):
    """The bound alone (no run handed in): over a random family of limit pairs, no run of a
    shipped controller nor of C2 over a gain grid is below the best known optimum, and none is
    below the certified lower bound."""
    # one pair in the default run (the slow set adds the square and the 90 s families)
    for v_max, w_max in _limit_family(1 if scenario == "eight" else 3, 1 if scenario == "eight" else 2):
        _no_run_below(scenario, v_max, w_max, 30.0, "kinematic", ALL + ("preview-gn",), (0.9, 0.97))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["eight", "square"])
@pytest.mark.parametrize("model", ["kinematic", "pioneer3at"])
def test_no_shipped_controller_beats_the_optimum_random_limits_90s(scenario, model):
    # One pair on the pioneer3at plant (its multi-start optimum costs ~1.5 minutes a pair on this
    # machine, ~6x the kinematic one's), four on the kinematic plant.
    for v_max, w_max in _limit_family(4 if model == "kinematic" else 1, 3 if scenario == "eight" else 4):
        _no_run_below(scenario, v_max, w_max, 90.0 if model == "kinematic" else 45.0, model,
                      ALL + ("preview-gn",), (0.9, 0.94, 0.97, 0.99))


@pytest.mark.slow
def test_tight_w_max_eight_optimum_is_below_c2_at_097(tmp_path):
    """configs/eight.yaml at W_max = 0.3108 rad/s: IPOPT from C2 alone stops at a local optimum
    of ISE 6.06 while C2 with k_v = k_w = 0.97 reaches 3.24. The best known optimum must be at or
    below 3.24, and compare --bound must never print a negative gap."""
    from pathlib import Path

    from conftest import in_process

    root = Path(__file__).resolve().parents[1]
    r = in_process(["compare", str(root / "configs" / "eight.yaml"), "--set", "limits.w_max=0.3108119709539725",
                    "--set", "controller={variant: c2, k_v: 0.97, k_w: 0.97}", "--controllers", "c1,c2,preview-gn",
                    "--bound", "--no-plots", "-q", "-o", str(tmp_path / "cmp")], tmp_path)
    assert r.exit_code == 0, r.stderr
    data = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    c2 = next(row for row in data["rows"] if row["controller"] == "c2")
    assert c2["ise"] == pytest.approx(3.2375, abs=1e-3)
    assert data["optimum"]["ise"] <= c2["ise"]
    assert all(row["gap_to_optimum"] >= 0.0 for row in data["rows"])
    assert 0.0 < data["optimum"]["lower_bound"] <= data["optimum"]["ise"]
