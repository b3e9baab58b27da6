"""Robot parameter presets (issue 9, item 12): named published sets, provenance, the model used."""

from __future__ import annotations

import json

import numpy as np
import pytest

import trapctl
from trapctl.robot import Pioneer3ATPlant
from trapctl.spec import ROBOT_PRESETS, Experiment, Pioneer3ATRobot

# The published sets, typed here from the issue (not from the code under test).
AURORA = (0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590)
LASER = (0.2604, 0.2509, -0.0005, 0.9965, 0.0026, 1.0768)


def test_presets_hold_the_published_sets_and_the_default_is_unchanged() -> None:
    assert ROBOT_PRESETS["p3dx-aurora"].theta == AURORA
    assert ROBOT_PRESETS["p3dx-laser"].theta == LASER
    robot = Pioneer3ATRobot()
    assert robot.preset == "p3dx-aurora" and robot.theta == AURORA
    assert Pioneer3ATRobot(preset="p3dx-laser").theta == LASER


@pytest.mark.parametrize("preset, theta", [("p3dx-aurora", AURORA), ("p3dx-laser", LASER)])
def test_the_plant_runs_the_selected_set(preset: str, theta: tuple[float, ...]) -> None:
    # A constant command (u_ref, 0) from rest: with ω = 0 the velocity loop is
    # u̇ = −(θ4/θ1) u + u_ref/θ1, so u(t) = (u_ref/θ4)(1 − exp(−θ4 t/θ1)) in closed form.
    exp = trapctl.load_spec({"robot": {"model": "pioneer3at"}}, [f"robot.preset={preset}"])
    plant = Pioneer3ATPlant(exp.robot, 0.1, np.random.default_rng(0))
    u_ref = 0.3
    for n in range(1, 31):
        plant.step(u_ref, 0.0)
        th1, th4 = theta[0], theta[3]
        expected = u_ref / th4 * (1.0 - np.exp(-th4 * 0.1 * n / th1))
        assert plant.velocity()[0] == pytest.approx(expected, abs=1e-9)
    assert plant.velocity()[1] == 0.0


def test_specs_with_dynamics_alone_still_load() -> None:
    # Resolved specs written before presets carry `dynamics` only.
    old = trapctl.load_spec({"robot": {"model": "pioneer3at", "dynamics": list(AURORA)}})
    assert old.robot.preset == "p3dx-aurora" and old.robot.theta == AURORA
    assert old == trapctl.load_spec({"robot": {"model": "pioneer3at"}})
    own = [0.3, 0.2, 0.0, 1.0, 0.0, 1.0]
    custom = trapctl.load_spec({"robot": {"model": "pioneer3at", "dynamics": own}})
    assert custom.robot.preset == "custom" and custom.robot.theta == tuple(own)
    # and the resolved spec round-trips
    again = trapctl.load_spec(custom.model_dump(mode="json"))
    assert again == custom


def test_conflicting_or_missing_dynamics_are_spec_errors() -> None:
    with pytest.raises(trapctl.SpecError, match="preset custom needs dynamics"):
        trapctl.load_spec({"robot": {"model": "pioneer3at", "preset": "custom"}})
    with pytest.raises(trapctl.SpecError, match="dynamics is given with preset p3dx-laser"):
        trapctl.load_spec({"robot": {"model": "pioneer3at", "preset": "p3dx-laser",
                                     "dynamics": [0.3, 0.2, 0.0, 1.0, 0.0, 1.0]}})
    with pytest.raises(trapctl.SpecError, match="robot.preset"):
        trapctl.load_spec({"robot": {"model": "pioneer3at", "preset": "p3at"}})


def test_schema_describes_each_preset_with_its_provenance() -> None:
    text = json.dumps(Experiment.model_json_schema(), ensure_ascii=False)
    for values in (AURORA, LASER):
        assert "[" + ", ".join(f"{v:g}" for v in values) + "]" in text
    assert "Martins" in text and "2008" in text and "Pioneer 3-DX" in text and "UFES" in text


def test_applied_v_respects_v_max_while_the_robot_overshoots() -> None:
    # The README says it: the applied command respects V_max, the achieved V overshoots (0.575).
    exp = trapctl.load_spec(trapctl.parse_spec({}).model_dump(mode="json") | {"name": "c"},
                            ["duration=10", "trajectory.radius=1.5"])
    m = trapctl.compute_metrics(trapctl.simulate(exp))
    assert m["max_abs_v"] <= exp.limits.v_max < m["max_abs_v_robot"]
    assert m["max_abs_v_robot"] == pytest.approx(0.575, abs=0.001)
