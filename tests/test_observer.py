"""preview-gn's filter (trapctl/controllers/observer.py): its Jacobian against finite
differences, its estimate against the plant's true pose under noise, its estimated loop
parameters against a plant whose loop is a known pair of lags, and the spec's rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import paper_experiment

from trapctl.closedloop import simulate
from trapctl.controllers.observer import EKF
from trapctl.metrics import ise
from trapctl.robot import make_plant
from trapctl.spec import ROBOT_PRESETS, SpecError, parse_spec

T0 = 0.1
AURORA = ROBOT_PRESETS["p3dx-aurora"].theta


def _nominal(theta: tuple[float, ...]) -> tuple[tuple[float, float], tuple[float, float]]:
    th1, th2, _, th4, _, th6 = theta
    return (th4 / th1, th6 / th2), (1.0 / th4, 1.0 / th6)


@pytest.mark.parametrize("adapt", [False, True])
def test_transition_jacobian_matches_finite_differences(adapt: bool) -> None:
    rates, gains = _nominal(AURORA)
    ekf = EKF(T0, rates, gains, (0.01, 0.02), adapt, (0.3, -0.2, 0.7))
    rng = np.random.default_rng(4)
    for _ in range(5):
        s = ekf.s.copy()
        s[3:5] = rng.uniform(-0.5, 0.5, 2)
        if adapt:
            s[5:] *= rng.uniform(0.7, 1.4, 4)
        cu, cw = rng.uniform(-0.55, 0.55), rng.uniform(-0.5, 0.5)
        _, F = ekf.transition(s, cu, cw)
        fd = np.empty_like(F)
        for i in range(s.size):
            h = 1e-6 * max(1.0, abs(s[i]))
            sp, sm = s.copy(), s.copy()
            sp[i] += h
            sm[i] -= h
            fd[:, i] = (ekf.transition(sp, cu, cw)[0] - ekf.transition(sm, cu, cw)[0]) / (2 * h)
        assert np.allclose(F, fd, atol=1e-7, rtol=1e-6), np.abs(F - fd).max()


def _lag_plant_run(theta: list[float], noise: dict[str, float], adapt: bool, seconds: float = 60.0):  # type: ignore[no-untyped-def]
    """The pioneer3at plant driven by a varied, known command sequence; the filter (with the
    nominal p3dx-aurora loop) fed the plant's measured poses. Returns the true poses, the
    measured ones, the filter's poses and its last parameters."""
    e = paper_experiment("eight", duration=seconds, model="pioneer3at", preset="custom", dynamics=theta, noise=noise)
    plant = make_plant(e.robot, T0, np.random.default_rng(7))
    rates, gains = _nominal(AURORA)
    ekf: EKF | None = None
    true, meas, est = [], [], []
    n_samples = int(seconds / T0)
    for n in range(n_samples):
        t = n * T0
        cu = 0.3 + 0.2 * math.sin(0.7 * t) + 0.05 * np.sign(math.sin(2.3 * t))
        cw = 0.4 * math.sin(0.5 * t) + 0.1 * np.sign(math.sin(1.7 * t))
        m = plant.measured_pose()
        if ekf is None:
            ekf = EKF(T0, rates, gains, (0.01, 0.02), adapt, m)
        else:
            ekf.update(*m)
        true.append(plant.pose())
        meas.append(m)
        est.append(tuple(ekf.s[:3]))
        plant.step(cu, cw)
        ekf.predict(cu, cw)
    assert ekf is not None
    return np.array(true), np.array(meas), np.array(est), ekf.parameters()


def test_the_filtered_pose_is_closer_to_the_truth_than_the_measured_one() -> None:
    """On the pioneer3at plant (p3dx-aurora, its cross terms included) with odometry noise of
    1 cm and 0.02 rad, the filter's position and heading errors are below the raw noise's."""
    true, meas, est, _ = _lag_plant_run(list(AURORA), {"position_std": 0.01, "heading_std": 0.02}, adapt=True)
    k = slice(20, None)  # after the first two seconds

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a**2)))

    raw_p = rms(np.hypot(*(meas[k, :2] - true[k, :2]).T))
    est_p = rms(np.hypot(*(est[k, :2] - true[k, :2]).T))
    raw_h = rms(meas[k, 2] - true[k, 2])
    est_h = rms(est[k, 2] - true[k, 2])
    assert est_p < 0.6 * raw_p, (est_p, raw_p)  # measured: 0.39 (5.5 mm against 13.9 mm)
    assert est_h < 0.6 * raw_h, (est_h, raw_h)


def test_adaptive_filter_finds_a_slower_loop() -> None:
    """A plant whose loop is two pure lags (θ3 = θ5 = 0), each 1.5× slower than p3dx-aurora's
    and with another DC gain: the adaptive filter, started from p3dx-aurora, ends within 5 %
    of the true rates and gains a = θ4/θ1, g = 1/θ4 (V) and a = θ6/θ2, g = 1/θ6 (W); the
    non-adaptive filter keeps the nominal ones."""
    th = [AURORA[0] * 1.2, AURORA[1] * 1.2, 0.0, AURORA[3] * 0.8, 0.0, AURORA[5] * 0.8]
    (au, aw), (gu, gw) = _nominal(tuple(th))
    _, _, _, found = _lag_plant_run(th, {"position_std": 0.005, "heading_std": 0.01}, adapt=True, seconds=90.0)
    truth = np.array([au, gu, aw, gw])
    nominal = np.array([*_nominal(AURORA)[0], *_nominal(AURORA)[1]])[[0, 2, 1, 3]]
    assert np.all(np.abs(np.array(found) / truth - 1) < 0.05), (found, truth)  # measured: within 1.6 %
    assert np.all(np.abs(nominal / truth - 1) > 0.15)  # the nominal set is far: the test can fail
    _, _, _, fixed = _lag_plant_run(th, {"position_std": 0.005, "heading_std": 0.01}, adapt=False, seconds=5.0)
    assert np.allclose(fixed, nominal)


@pytest.mark.slow
def test_the_adaptive_observer_pays_on_a_slow_robot() -> None:
    """preview-gn with the adaptive filter (its default) against the same law with the loop
    state rolled from the commands (observer: none), on the square with the velocity loop
    1.5× slower than the law's nominal model (90 s): measured 4.561 against 4.689."""
    def run(observer: str) -> float:
        th = [AURORA[0] * 1.2, AURORA[1] * 1.2, AURORA[2], AURORA[3] * 0.8, AURORA[4], AURORA[5] * 0.8]
        tr = simulate(paper_experiment("square", duration=90.0, model="pioneer3at", preset="custom", dynamics=th,
                                       controller={"variant": "preview-gn", "observer": observer}))
        assert not tr.clipped.any()
        return ise(tr)

    assert run("auto") < 0.98 * run("none")


def test_an_observer_needs_a_loop_model() -> None:
    base = {"name": "t", "sample_time": 0.1, "duration": 5.0, "limits": {"v_max": 0.55, "w_max": 0.5},
            "trajectory": {"type": "circle", "radius": 1.5}, "robot": {"model": "pioneer3at"}}
    with pytest.raises(SpecError, match="controller: observer: ekf .*velocity_loop"):
        parse_spec({**base, "controller": {"variant": "preview-gn", "velocity_loop": "none", "observer": "ekf"}})
    e = parse_spec({**base, "controller": {"variant": "preview-gn", "observer": "ekf"}})
    assert e.controller.observer == "ekf" and e.controller.observer_noise.position_std == 0.01


def _bank_run(plant_delay: int, told: int, seconds: float = 30.0, noise: bool = True) -> list[int]:
    """The DelayBank's estimate at every sample on the pioneer3at plant (a plant_delay-sample
    command delay, odometry noise) under a varied, known command sequence."""
    from trapctl.controllers.base import Sent
    from trapctl.controllers.loop import DelayBank, VelocityLoop

    e = paper_experiment("eight", duration=seconds, model="pioneer3at", delay_samples=plant_delay,
                         noise={"position_std": 0.01, "heading_std": 0.02} if noise else {})
    plant = make_plant(e.robot, T0, np.random.default_rng(3))
    n_samples = int(seconds / T0)
    sent = Sent(np.zeros(n_samples + 1), np.zeros(n_samples + 1))
    bank = DelayBank(T0, VelocityLoop.of(AURORA, T0, 4, np.array([4])), told, sent)
    out = []
    for n in range(n_samples):
        t = n * T0
        out.append(bank.update(n, plant.measured_pose()[2]))
        sent.v[n] = 0.3
        sent.w[n] = 0.4 * math.sin(0.5 * t) + 0.15 * np.sign(math.sin(1.7 * t))
        plant.step(float(sent.v[n]), float(sent.w[n]))
    return out


@pytest.mark.parametrize("plant_delay, told", [(3, 0), (2, 0), (0, 0), (3, 3), (4, 1), (5, 0)])
def test_the_delay_bank_finds_the_plants_delay(plant_delay: int, told: int) -> None:
    """On the pioneer3at plant (its loop's cross terms included) without odometry noise, the
    adaptive observer's delay estimate is the plant's true command delay after ten seconds of
    varied commands, whatever it was told below it, and never below what it was told."""
    est = _bank_run(plant_delay, told, noise=False)
    assert min(est) >= told
    assert set(est[100:]) == {plant_delay}, est[100:]


def test_an_untold_delay_costs_little_with_the_delay_bank() -> None:
    """preview-gn on the pioneer3at plant with a 3-sample delay it is not told (the eight, 90 s,
    noise): with its default observer (which estimates the delay) the ISE is within 10 % of the
    same law told the delay; measured 3.373 against 3.163 told, 5.160 before the estimate."""
    noise = {"position_std": 0.01, "heading_std": 0.02}
    untold = ise(simulate(paper_experiment("eight", model="pioneer3at", delay_samples=3, noise=noise,
                                           controller={"variant": "preview-gn"}).model_copy(update={"seed": 1})))
    told = ise(simulate(paper_experiment("eight", model="pioneer3at", delay_samples=3, noise=noise,
                                         controller={"variant": "preview-gn", "delay_samples": 3}).model_copy(update={"seed": 1})))
    assert untold < 1.10 * told, (untold, told)
