"""``preview-gn`` (ours, issue 14): its parts against independent truths, its properties like the
paper's law (limits on every sample, convergence on a line with a closed form, the angle wrap,
1 h), and its goals on the paper's scenarios (slow)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import PAPER_SCENARIOS, paper_experiment

from trapctl.closedloop import simulate
from trapctl.controllers.mpc import zoh_rollout
from trapctl.controllers.preview_gn import block_sensitivities, box_qp
from trapctl.metrics import ise
from trapctl.robot import KinematicPlant
from trapctl.spec import parse_spec

OURS = {"variant": "preview-gn"}


def exp(traj, pose, duration=20.0, controller=None, **robot):  # type: ignore[no-untyped-def]
    return parse_spec({
        "name": "t", "sample_time": 0.1, "duration": duration, "limits": {"v_max": 0.55, "w_max": 0.5},
        "trajectory": traj, "controller": controller or OURS,
        "robot": {"model": robot.pop("model", "kinematic"), "initial_pose": list(pose), **robot},
    })


# --- parts --------------------------------------------------------------------------------------


def test_rollout_is_the_plant():
    rng = np.random.default_rng(0)
    U = np.vstack([rng.uniform(-0.55, 0.55, 40), rng.uniform(-0.5, 0.5, 40)])
    U[1, 5] = 0.0
    S = zoh_rollout((0.3, -0.2, 2.9), U, 0.1)
    plant = KinematicPlant(0.1, (0.3, -0.2, 2.9))
    for j in range(40):
        plant.step(U[0, j], U[1, j])
        assert np.max(np.abs(np.asarray(plant.pose()) - S[:, j + 1])) < 1e-13


def test_block_sensitivities_match_finite_differences():
    rng = np.random.default_rng(1)
    T0 = 0.1
    sizes = np.array([1, 1, 2, 4, 8])
    ends = np.cumsum(sizes)
    starts = ends - sizes
    H = int(ends[-1])
    U = np.vstack([rng.uniform(0, 0.5, H), rng.uniform(-0.5, 0.5, H)])
    U[1, 3] = 0.0  # W = 0 exactly somewhere
    s0 = (0.1, 0.2, 0.3)
    S = zoh_rollout(s0, U, T0)
    GV, GW = block_sensitivities(S, U, T0, starts, ends)
    blk = np.repeat(np.arange(sizes.size), sizes)
    h = 1e-6
    for b in range(sizes.size):
        for i, G in ((0, GV), (1, GW)):
            up, um = U.copy(), U.copy()
            up[i, blk == b] += h
            um[i, blk == b] -= h
            fd = (zoh_rollout(s0, up, T0)[0:2, 1:] - zoh_rollout(s0, um, T0)[0:2, 1:]).T / (2 * h)
            assert np.max(np.abs(fd - G[:, b, :])) < 1e-8


def _brute_box_qp(Hm, g, lo, hi):  # type: ignore[no-untyped-def]
    """Enumerate every active pattern (free, at lo, at hi); keep the best feasible stationary one."""
    n = g.size
    best, best_f = None, np.inf
    for pattern in itertools.product((0, -1, 1), repeat=n):
        at = np.array(pattern)
        x = np.where(at < 0, lo, np.where(at > 0, hi, 0.0))
        free = at == 0
        if free.any():
            x[free] = np.linalg.solve(Hm[np.ix_(free, free)], -(g[free] + Hm[np.ix_(free, ~free)] @ x[~free]))
        if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
            f = 0.5 * x @ Hm @ x + g @ x
            if f < best_f:
                best, best_f = x, f
    return best, best_f


def test_box_qp_is_the_exact_minimiser():
    rng = np.random.default_rng(2)
    for _ in range(150):
        n = int(rng.integers(1, 6))
        A = rng.standard_normal((n, n))
        Hm = A @ A.T + 0.05 * np.eye(n)
        g = rng.standard_normal(n) * 3
        lo = -rng.uniform(0, 1, n)
        hi = rng.uniform(0, 1, n)
        lo[rng.random(n) < 0.2] = 0.0  # zero-width sides, as when a plan sample sits at a limit
        x, _ = box_qp(Hm, g, lo, hi)
        xb, fb = _brute_box_qp(Hm, g, lo, hi)
        assert np.all(x >= lo) and np.all(x <= hi)
        assert 0.5 * x @ Hm @ x + g @ x <= fb + 1e-10
        assert np.allclose(x, xb, atol=1e-8)


# --- properties like the paper's law -----------------------------------------------------------


@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
@pytest.mark.parametrize("model", ["kinematic", "pioneer3at"])
def test_raw_command_within_limits_on_every_sample(scenario, model):
    tr = simulate(paper_experiment(scenario, controller=OURS, model=model, duration=30.0))
    assert not tr.clipped.any()
    assert np.all(np.abs(tr.v_cmd) <= 0.55) and np.all(np.abs(tr.w_cmd) <= 0.5)
    assert tr.feasible.all() and not tr.solver_failure.any()
    assert np.all(np.isfinite(tr.v_cmd)) and np.all(np.isfinite(tr.w_cmd))


def test_line_catch_up_is_the_closed_form_minimum():
    """Robot on the line, aligned, d behind the reference. The reachable set after each sample
    is an interval, so the minimum ISE is the greedy pursuit at V_max: e_n = max(0, d − (V_max −
    V_ref) n T0), the last step closing exactly. Ours reaches it and stays on the line."""
    d, v_ref, v_max, T0 = 1.0, 0.3, 0.55, 0.1
    tr = simulate(exp({"type": "line", "start": [d, 0.0], "heading": 0.0, "speed": v_ref}, (0, 0, 0), duration=60.0))
    n = np.arange(len(tr))
    e = np.maximum(0.0, d - (v_max - v_ref) * n * T0)
    closed = T0 * np.sum(e * e)
    assert ise(tr) == pytest.approx(closed, rel=1e-6)
    assert np.max(np.abs(tr.y)) < 1e-12 and np.max(np.abs(tr.theta)) < 1e-12
    # Caught up after 4 s; one damped Gauss–Newton step per sample then settles the rest of the
    # catch-up within ~6 s, down to ~1e-9 m (the bias of the small r‖u‖² weight).
    assert np.max(np.abs(tr.e_x[100:550])) < 1e-7  # (the last 4 s see the end of the run)


def test_angle_wrap_no_spin():
    """A line heading π − 0.001 (just below the wrap), robot heading −π + 0.001 (just above it):
    0.002 rad apart, not 2π − 0.002. A law that wraps naively spins a full turn (2π/W_max ≈ 13 s
    at the limit); ours turns by the 0.002 rad and tracks."""
    head = np.pi - 1e-3
    tr = simulate(exp({"type": "line", "start": [0.0, 0.0], "heading": head, "speed": 0.3}, (0, 0, -np.pi + 1e-3)))
    assert np.max(np.abs(tr.theta - tr.theta[0])) < 0.01
    assert np.max(np.abs(tr.w)) < 0.05
    assert np.max(tr.e_norm) < 1e-3 and np.max(tr.e_norm[100:150]) < 1e-8


def test_many_laps_through_the_wrap():
    tr = simulate(exp({"type": "circle", "radius": 1.5}, (0, 0, 0), duration=200.0))
    assert tr.theta[-1] > 6 * 2 * np.pi  # the heading passed ±π many times, never wrapped
    assert np.max(tr.e_norm[100:]) < 1e-3
    assert np.max(np.abs(np.diff(tr.w[100:]))) < 0.05  # no spike at any wrap


def test_deterministic():
    e = paper_experiment("square", controller=OURS, duration=20.0)
    a, b = simulate(e), simulate(e)
    for k, arr in a.arrays().items():
        if k != "solve_time":
            assert np.array_equal(arr, getattr(b, k)), k


@pytest.mark.slow
def test_one_hour_run():
    tr = simulate(exp({"type": "circle", "radius": 2.0}, (0, 0, 0), duration=3600.0))
    assert not tr.clipped.any()
    assert np.max(tr.e_norm[200:]) < 1e-3
    assert np.all(np.isfinite(tr.v_cmd)) and np.all(np.isfinite(tr.w_cmd))


# --- the goals on the paper's scenarios (90 s) ------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_within_two_percent_of_the_optimum_and_beats_the_baselines(scenario):
    pytest.importorskip("casadi")
    from trapctl.optimum import whole_run_optimum

    for model in ("kinematic", "pioneer3at"):
        tr = simulate(paper_experiment(scenario, controller=OURS, model=model))
        ours = ise(tr)
        assert not tr.clipped.any() and tr.feasible.all() and not tr.solver_failure.any()
        if model == "kinematic":
            opt = whole_run_optimum(paper_experiment(scenario))
            assert ours <= 1.02 * opt.ise, (scenario, ours, opt.ise)
        for c in ("c1", "c2", "c3", "c4", "euler", "tanh"):
            other = ise(simulate(paper_experiment(scenario, controller={"variant": c}, model=model)))
            assert ours < other, (scenario, model, c, ours, other)


@pytest.mark.parametrize("variant,delay", [("preview-gn", 1), ("preview-gn", 3), ("ltv-mpc", 2),
                                           pytest.param("nmpc", 2, marks=pytest.mark.slow)])
def test_delay_prediction_is_the_pose_the_plant_reaches(variant: str, delay: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``delay_samples = d`` a model-based law plans from the pose the robot will have when
    its command arrives: predicted through the commands already sent (the trace's applied ones,
    n − d … n − 1) by the exact ZOH unicycle. On the pioneer3at plant with a d-sample delay
    the prediction misses the true pose at n + d only by the velocity loop's lag: a small part
    of the motion over those d samples (and exactly the ZOH rollout of the sent commands)."""
    import trapctl.controllers.base as base
    import trapctl.controllers.mpc as mpc
    import trapctl.controllers.preview_gn as pg

    if variant == "nmpc":
        pytest.importorskip("casadi")
    seen: list[tuple[int, tuple[float, float, float], tuple[float, float, float]]] = []
    real = base.predicted_pose

    def spy(s0, sent, n, d, T0):  # type: ignore[no-untyped-def]
        out = real(s0, sent, n, d, T0)
        seen.append((n, s0, out))
        return out

    monkeypatch.setattr(pg, "predicted_pose", spy)
    monkeypatch.setattr(mpc, "predicted_pose", spy)
    # the kinematic prediction (the loop model's is tested below)
    controller = {"variant": variant, "delay_samples": delay, "velocity_loop": "none"}
    exp = paper_experiment("eight", duration=20.0 if variant != "nmpc" else 8.0, controller=controller,
                           model="pioneer3at", delay_samples=delay)
    tr = simulate(exp)
    assert len(seen) == len(tr.t)
    miss, moved = [], []
    for n, s0, (x, y, th) in seen:
        # the same rollout, independently: the exact unicycle through the applied commands
        px, py, pth = s0
        for k in range(max(n - delay, 0), n):
            v, w = tr.v[k], tr.w[k]
            c = v * 0.1 * np.sinc(w * 0.1 / 2 / np.pi)
            px, py, pth = px + c * np.cos(pth + w * 0.05), py + c * np.sin(pth + w * 0.05), pth + w * 0.1
        assert abs(px - x) < 1e-12 and abs(py - y) < 1e-12 and abs(pth - th) < 1e-12
        if 10 < n and n + delay < len(tr.t):
            miss.append(np.hypot(x - tr.x[n + delay], y - tr.y[n + delay]))
            moved.append(np.hypot(tr.x[n + delay] - tr.x[n], tr.y[n + delay] - tr.y[n]))
    # measured: 10 % (d = 1) and less for d = 3 of the motion over the d samples, the lag of the
    # velocity loop the kinematic prediction leaves out (nmpc's run is too short for that:
    # its 8 s are mostly the start, where the loop's lag is largest)
    if variant != "nmpc":
        assert np.median(miss) < 0.15 * np.median(moved), (np.median(miss), np.median(moved))


@pytest.mark.parametrize("loop,ratio", [("none", 0.9), ("p3dx-aurora", 1.0)])
def test_delay_compensation_pays_on_a_delayed_robot(loop: str, ratio: float) -> None:
    """Planned for the delay the robot has, the law tracks it better than planned for none
    (the eight, 30 s, pioneer3at plant, 2 samples), within the limits on every sample. With
    the kinematic model the delay costs much (measured 4.204 against 3.189 compensated); through
    the velocity loop, whose lag already looks ahead, little (3.184 against 3.163). The
    observer that estimates the delay is left out (``ekf``): the predictor itself is tested."""
    def run(d: int) -> float:
        observer = "none" if loop == "none" else "ekf"
        exp = paper_experiment("eight", duration=30.0,
                               controller={"variant": "preview-gn", "delay_samples": d, "velocity_loop": loop,
                                           "observer": observer},
                               model="pioneer3at", delay_samples=2)
        tr = simulate(exp)
        assert not tr.clipped.any()
        return ise(tr)

    assert run(2) < ratio * run(0)


# --- through the velocity loop ---------------------------------------------------------------


def _lag(theta=(0.5338, 0.2168, 0.0, 0.9560, 0.0, 1.0590), H=24, sizes=(1, 1, 2, 4, 8, 8)):  # type: ignore[no-untyped-def]
    from trapctl.controllers.loop import VelocityLoop

    return VelocityLoop.of(theta, 0.1, H, np.asarray(sizes))


def _lag_ode(theta, c, x0, T0=0.1, steps=2000):  # type: ignore[no-untyped-def]
    """u̇ = (c − θ4 u)/θ1, ω̇ = (c_w − θ6 ω)/θ2 by RK4: the velocities' sample averages and the
    state after each sample (an independent integration of the model the law assumes)."""
    th1, th2, _, th4, _, th6 = theta
    a = np.array([th4 / th1, th6 / th2])
    b = np.array([1 / th1, 1 / th2])
    x = np.array(x0, float)
    h = T0 / steps
    avg = np.zeros_like(c)
    for j in range(c.shape[1]):
        acc = np.zeros(2)
        bc = b * c[:, j]
        for _ in range(steps):
            k1 = -a * x + bc
            k2 = -a * (x + h / 2 * k1) + bc
            k3 = -a * (x + h / 2 * k2) + bc
            k4 = -a * (x + h * k3) + bc
            xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            acc += 0.5 * h * (x + xn)  # the trapezoid rule for ∫u
            x = xn
        avg[:, j] = acc / T0
    return avg, x


def test_velocity_loop_averages_are_the_lag_integrated():
    theta = (0.5338, 0.2168, 0.0, 0.9560, 0.0, 1.0590)
    lag = _lag(theta)
    rng = np.random.default_rng(3)
    U = np.vstack([rng.uniform(-0.55, 0.55, 24), rng.uniform(-0.5, 0.5, 24)])
    x0 = np.array([0.2, -0.1])
    avg, x_end = _lag_ode(theta, U, x0, steps=100)
    assert np.max(np.abs(lag.averages(U, x0) - avg)) < 1e-6
    x1 = x0.copy()
    for k in range(U.shape[1]):  # the state's recursion u_{j+1} = α u_j + β c_j
        x1 = lag.alpha * x1 + lag.beta * U[:, k]
    assert np.max(np.abs(x1 - x_end)) < 1e-9


def _lag_rollout(lag, s0, U, x0, T0=0.1):  # type: ignore[no-untyped-def]
    """Positions p_1..p_H (complex) of the exact unicycle driven by the lag's sample averages."""
    Ub = lag.averages(U, x0)
    P = complex(s0[0], s0[1])
    th = s0[2]
    out = []
    for V, W in Ub.T:
        c = V * T0 * np.sinc(W * T0 / 2 / np.pi)
        P += c * np.exp(1j * (th + W * T0 / 2))
        th += W * T0
        out.append(P)
    return np.array(out)


def test_velocity_loop_sensitivities_match_finite_differences():
    """The block Jacobian the lag step builds (V part exact; W part without the c′ term, as
    the kinematic step: the docstring's 1e-4 relative) against central differences of the
    lag rollout."""
    from trapctl.controllers.preview_gn import PreviewGN

    exp_ = exp({"type": "circle", "radius": 1.5, "speed": 0.3}, (0, 0, 0), duration=10.0,
               controller={"variant": "preview-gn", "blocks": [1, 1, 2, 4, 8, 8], "velocity_loop": "p3dx-aurora"})
    from trapctl.controllers import make_controller
    from trapctl.reference import sample_reference

    ctrl, _ = make_controller(exp_, sample_reference(exp_.trajectory, 0.1, exp_.n_samples + 1))
    assert isinstance(ctrl, PreviewGN) and ctrl._loop is not None
    rng = np.random.default_rng(4)
    H, M = ctrl._H, ctrl._M
    U = np.vstack([rng.uniform(0.0, 0.5, H), rng.uniform(-0.5, 0.5, H)])
    x0 = np.array([0.25, 0.1])
    s0 = (0.1, -0.2, 0.4)
    captured = {}
    def capture(n, U_, Gc):  # type: ignore[no-untyped-def]
        captured["G"] = Gc.copy()
        return U_, 0

    ctrl._qp_step = capture  # type: ignore[method-assign]
    ctrl._gn_step_lag(0, s0, U, x0)
    G = captured["G"]
    blk = np.repeat(np.arange(M), ctrl._ends - ctrl._starts)
    h = 1e-6
    P0 = _lag_rollout(ctrl._loop.lag, s0, U, x0)
    assert np.max(np.abs(G[:, 2 * M] - (ctrl._Pref[1 : 1 + H] - P0))) < 1e-12
    for b in range(M):
        for i in range(2):
            up, um = U.copy(), U.copy()
            up[i, blk == b] += h
            um[i, blk == b] -= h
            fd = (_lag_rollout(ctrl._loop.lag, s0, up, x0) - _lag_rollout(ctrl._loop.lag, s0, um, x0)) / (2 * h)
            col = G[:, i * M + b]
            tol = 1e-7 if i == 0 else 2e-4 * np.max(np.abs(fd)) + 1e-9
            assert np.max(np.abs(fd - col)) < tol, (i, b, np.max(np.abs(fd - col)))


def test_velocity_loop_prediction_is_the_pose_a_lag_robot_reaches():
    """On a plant whose velocity loop is the law's own model (θ3 = θ5 = 0: two pure lags) with
    a 2-sample delay, the pose predicted for n + d through the loop misses the true one by
    well under a millimetre, while the kinematic prediction misses it by centimetres."""
    from trapctl.controllers.loop import LoopPredictor

    theta = [0.5338, 0.2168, 0.0, 0.9560, 0.0, 1.0590]
    seen: list[tuple[int, tuple[float, float, float]]] = []
    real = LoopPredictor.predicted

    def spy(self, n, s0):  # type: ignore[no-untyped-def]
        out = real(self, n, s0)
        seen.append((n, out[0]))
        return out

    import unittest.mock

    with unittest.mock.patch.object(LoopPredictor, "predicted", spy):
        tr = simulate(paper_experiment(
            "eight", duration=20.0, model="pioneer3at", delay_samples=2, preset="custom", dynamics=theta,
            controller={"variant": "preview-gn", "delay_samples": 2, "velocity_loop": "p3dx-aurora"}))
    # the law's lag model is p3dx-aurora without its cross terms = this plant
    lag_miss = [np.hypot(x - tr.x[n + 2], y - tr.y[n + 2]) for n, (x, y, _) in seen if 5 < n and n + 2 < len(tr.t)]
    assert max(lag_miss) < 5e-4, max(lag_miss)
    kin = [np.hypot(tr.x[n] - tr.x[n + 2], tr.y[n] - tr.y[n + 2]) for n, _ in seen if 5 < n and n + 2 < len(tr.t)]
    assert np.median(lag_miss) < 0.02 * np.median(kin)


@pytest.mark.slow
def test_velocity_loop_pays_on_the_pioneer3at():
    """Planned through the nominal velocity loop, the law tracks the pioneer3at plant better
    than planned with the kinematic model (the square, 90 s, a 2-sample delay), never clipped."""
    def run(loop: str) -> float:
        tr = simulate(paper_experiment("square", duration=90.0, model="pioneer3at", delay_samples=2,
                                       controller={"variant": "preview-gn", "delay_samples": 2, "velocity_loop": loop}))
        assert not tr.clipped.any()
        return ise(tr)

    assert run("p3dx-aurora") < 0.95 * run("none")  # measured: 6.038 against 6.455


def test_a_model_based_law_never_reads_the_plant():
    """The rules of a fair comparison: a model-based law's delay and velocity loop come from
    its own block (default: the nominal robot, no delay), never from the plant's robot block.
    A plant with p3dx-laser, perturbed θ or a 3-sample delay leaves the laws' models nominal;
    told in the controller block, they use what it says."""
    from dataclasses import fields

    from trapctl.controllers import make_controller
    from trapctl.controllers.base import Setup
    from trapctl.controllers.loop import VelocityLoop
    from trapctl.controllers.preview_gn import PreviewGN
    from trapctl.reference import sample_reference
    from trapctl.spec import ROBOT_PRESETS

    assert "robot" not in {f.name for f in fields(Setup)}  # the plant's block is not handed over
    nominal = VelocityLoop.of(ROBOT_PRESETS["p3dx-aurora"].theta, 0.1, 40, np.array([1, 1, 2, 4, 8, 12, 12]))
    for robot in ({"preset": "p3dx-laser", "delay_samples": 3},
                  {"preset": "custom", "dynamics": [0.6, 0.3, 0.0, 0.8, 0.0, 0.9], "delay_samples": 1}):
        for variant in ("preview-gn", "ltv-mpc", "nmpc"):
            e = paper_experiment("eight", duration=5.0, model="pioneer3at", controller={"variant": variant}, **robot)
            ctrl, _ = make_controller(e, sample_reference(e.trajectory, 0.1, e.n_samples + 1))
            assert ctrl._delay == 0
            assert ctrl._loop is not None and np.array_equal(ctrl._loop.lag.L, nominal.L)  # the same model
        told = paper_experiment("eight", duration=5.0, model="pioneer3at", preset="p3dx-laser", delay_samples=3,
                                controller={"variant": "preview-gn", "delay_samples": 3, "velocity_loop": "p3dx-laser"})
        ctrl, _ = make_controller(told, sample_reference(told.trajectory, 0.1, told.n_samples + 1))
        laser = VelocityLoop.of(ROBOT_PRESETS["p3dx-laser"].theta, 0.1, 40, np.array([1, 1, 2, 4, 8, 12, 12]))
        assert ctrl._delay == 3 and np.array_equal(ctrl._loop.lag.L, laser.L)
    kin = paper_experiment("eight", duration=5.0, controller={"variant": "preview-gn"})
    ctrl, _ = make_controller(kin, sample_reference(kin.trajectory, 0.1, kin.n_samples + 1))
    assert ctrl._loop is None  # auto on the kinematic plant: no velocity loop
    assert isinstance(ctrl, PreviewGN)


@pytest.mark.slow
def test_ltv_mpc_plans_through_the_same_loop_model():
    """ltv-mpc's default on the pioneer3at plant is preview-gn's loop model and observer: on the
    square (90 s) it tracks better than with the kinematic model (measured 5.166 against
    5.659), never clipped, no solver failure."""
    def run(loop: str) -> float:
        tr = simulate(paper_experiment("square", duration=90.0, model="pioneer3at",
                                       controller={"variant": "ltv-mpc", "velocity_loop": loop}))
        assert not tr.clipped.any() and not tr.solver_failure.any()
        return ise(tr)

    assert run("auto") < 0.95 * run("none")
