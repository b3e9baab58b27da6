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
    opt = whole_run_optimum(exp, warm_controller="c3")
    assert opt.converged
    assert opt.ise < 1e-12


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_optimum_resimulates_exactly_within_limits(hold):
    exp = _short("square", 15.0, hold=hold)
    opt = whole_run_optimum(exp)
    assert opt.converged and opt.source == "nlp"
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
    b = whole_run_optimum(exp, ipopt={"mu_strategy": "monotone", "tol": 1e-9}, warm_controller="c1")
    c = whole_run_optimum(exp, ipopt={"nlp_scaling_method": "none"}, warm_controller="c4")
    assert a.converged and b.converged and c.converged
    assert abs(a.ise - b.ise) < 1e-6 and abs(a.ise - c.ise) < 1e-6


def test_not_converged_is_labelled_and_never_worse_than_warm():
    exp = _short("square", 15.0)
    opt = whole_run_optimum(exp, ipopt={"max_iter": 2})
    assert not opt.converged
    assert "NOT CONVERGED" in opt.label
    assert opt.ise <= opt.warm_ise + 1e-12


def test_pioneer3at_dynamic_and_kinematic_reference():
    exp = _short("circle-r1.5", 10.0, model="pioneer3at")
    dyn = whole_run_optimum(exp)
    kin = whole_run_optimum(exp, model="kinematic")
    assert dyn.model == "pioneer3at-dynamic" and dyn.is_bound and dyn.converged
    assert kin.model == "pioneer3at-kinematic" and not kin.is_bound
    assert "reference figure" in kin.label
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
    assert data["converged"] and data["model"] == "kinematic-zoh" and data["ise"] <= data["warm_ise"]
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
    for row in rows:  # each controller's line carries its gap, whole (4 significant digits)
        line = next(ln for ln in lines if f" {row['controller']} " in ln)
        assert f"{row['gap_to_optimum']:.4g}" in line.split(), line
    q = subprocess.run([sys.executable, "-m", "trapctl", "compare", str(spec), "--controllers", "c1",
                        "--bound", "--no-plots", "--columns", "ise,gap", "-o", str(tmp_path / "cmp2")],
                       capture_output=True, text=True, env=env)
    assert q.returncode == 0, q.stderr
    assert "gap to" in q.stdout and "IAE" not in q.stdout


def test_optimum_path_figure_shows_the_resimulated_path(tmp_path):
    pytest.importorskip("matplotlib")
    from trapctl.optimum import figure_optimum_path, plot_optimum_path

    exp = _short("square", 8.0)
    opt = whole_run_optimum(exp)
    traces = {"c2": simulate(paper_experiment("square", duration=8.0, controller={"variant": "c2"}))}
    fig = figure_optimum_path(traces, opt)
    (line,) = [ln for ln in fig.axes[0].lines if ln.get_gid() == "optimum"]
    x, y = line.get_data()
    assert np.array_equal(x, opt.x) and np.array_equal(y, opt.y)
    png = plot_optimum_path(traces, opt, tmp_path / "o.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
