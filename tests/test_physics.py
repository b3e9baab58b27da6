"""The physics plant (robot.model: mujoco): a Pioneer 3-AT on the MuJoCo engine.

The truths here are not the engine's: a wheel rolling without slip moves at ω·r; a four-wheel
robot turning in place on Coulomb friction (equal loads, wheels at x = ±a, y = ±b, its sides'
rims at ∓S) turns at ω = S·b/(a² + b²) whatever μ is, each tyre pushing with μN·a/√(a² + b²)
along its rim; a robot on flat ground keeps its height and does not tip.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import in_process, paper_experiment

import trapctl
from trapctl.spec import GROUND_PRESETS, P3AT_BODY, MujocoRobot

pytest.importorskip("mujoco")

from trapctl.physics import PHYSICS_FIELDS, MujocoPlant  # noqa: E402

T0 = 0.1
R = P3AT_BODY.wheel_radius
A = 0.5 * (P3AT_BODY.axles[0] - P3AT_BODY.axles[1])  # half the wheelbase, m
B = P3AT_BODY.wheel_y  # half the track, m
G = 9.81


def robot(**fields: object) -> MujocoRobot:
    r = trapctl.load_spec({"robot": {"model": "mujoco", **fields}}).robot
    assert isinstance(r, MujocoRobot)
    return r


def plant(**fields: object) -> MujocoPlant:
    return MujocoPlant(robot(**fields), T0, np.random.default_rng(0))


def hold(p: MujocoPlant, v: float, w: float, seconds: float) -> list[tuple[float, ...]]:
    """Apply (v, w) for ``seconds``; the physics state after each sample."""
    out = []
    for _ in range(round(seconds / T0)):
        p.step(v, w)
        out.append(p.physics_state())
    return out


def field(states: list[tuple[float, ...]], name: str) -> np.ndarray:
    i = [n for n, _d in PHYSICS_FIELDS].index(name)
    return np.array([s[i] for s in states])


# --- independent truths ---------------------------------------------------------------------


@pytest.mark.parametrize("ground", ["concrete", "carpet"])
def test_a_straight_line_reaches_the_wheel_speed_times_the_radius(ground: str) -> None:
    p = plant(ground={"preset": ground})
    states = hold(p, 0.4, 0.0, 4.0)
    v, w = p.velocity()
    omega = field(states, "omega_front_left")[-1]
    assert omega == pytest.approx(0.4 / R, rel=1e-4)  # the servo holds the wheels at the firmware's speed
    # rolling: V = ω·r_eff, the effective radius of a tyre pressed down to the axle height z lies
    # between z and the free radius r; the slip it makes is small (the tyres give a few mm)
    z = field(states, "z")[-1]
    assert omega * z <= v <= omega * R and v >= 0.985 * omega * R
    assert abs(w) < 1e-3
    x, y, th = p.pose()
    assert abs(y) < 1e-3 and abs(th) < 1e-3 and x > 1.0


@pytest.mark.parametrize("mu", [0.3, 0.8])
def test_turning_in_place_turns_at_the_coulomb_rate_on_any_friction(mu: float) -> None:
    p = plant(ground={"friction": mu})
    everything = hold(p, 0.0, 1.0, 6.0)
    states = everything[20:]  # after 2 s, steady
    w_body = np.array(p.velocity()[1])
    # the firmware's wheel speeds: v_l,r = V ∓ W·B/2 over r, B the wheels' centre distance
    assert field(states, "omega_cmd_left")[-1] == pytest.approx(-B / R, rel=1e-12)
    assert field(states, "omega_cmd_right")[-1] == pytest.approx(B / R, rel=1e-12)
    assert w_body > 0.0  # W > 0 turns counter-clockwise
    # θ is unwrapped: more than a half turn in 6 s, and it never jumps back
    assert p.pose()[2] > math.pi
    rims = 0.5 * (field(states, "omega_front_right") + field(states, "omega_rear_right")) * R
    # the Coulomb closed form from the rims' actual speed
    expected = rims.mean() * B / (A * A + B * B)
    assert w_body == pytest.approx(expected, rel=0.05)
    x, y, _th = p.pose()
    assert math.hypot(x, y) < 0.05  # it turns about its centre
    # each tyre pushes along its rim with μN·a/√(a²+b²): the motors' torque, N = the weight / 4
    mass = P3AT_BODY.base_mass + 4 * P3AT_BODY.wheel_mass
    torque = np.abs(field(states, "torque_front_right")).mean()
    assert torque == pytest.approx(mu * mass * G / 4 * A / math.hypot(A, B) * R, rel=0.15)


def test_turning_in_place_costs_torque_in_proportion_to_friction() -> None:
    torques = {}
    for mu in (0.3, 0.6):
        states = hold(plant(ground={"friction": mu}), 0.0, 1.0, 5.0)[20:]
        torques[mu] = np.mean([np.abs(field(states, f"torque_{w}")).mean() for w in ("front_left", "rear_right")])
    assert torques[0.6] / torques[0.3] == pytest.approx(2.0, rel=0.1)


def test_too_little_torque_stalls_a_turn_on_high_friction() -> None:
    # needed per wheel on μ = 0.8: μ·N·r·a/√(a²+b²) ≈ 3.2 N·m; with 1 N·m the wheels cannot skid
    p = plant(ground={"friction": 0.8}, wheel_torque=1.0)
    hold(p, 0.0, 1.0, 3.0)
    assert abs(p.velocity()[1]) < 0.05


def test_the_robot_stays_on_the_ground_over_the_circle() -> None:
    tr = trapctl.simulate(paper_experiment("circle-r1.5", model="mujoco", duration=30.0))
    assert tr.physics is not None
    z = tr.physics["z"]
    assert np.all(np.abs(z - R) < 0.01)  # the axles stay at the wheel radius, within the tyres' give
    assert np.all(np.abs(tr.physics["roll"]) < 0.02) and np.all(np.abs(tr.physics["pitch"]) < 0.02)
    weight = (P3AT_BODY.base_mass + 4 * P3AT_BODY.wheel_mass) * G
    normal = sum(tr.physics[f"normal_{w}"] for w in ("front_left", "rear_left", "front_right", "rear_right"))
    assert np.all(np.abs(normal[10:] - weight) < 0.05 * weight)  # the tyres carry the weight


# --- the spec, the run, the log -------------------------------------------------------------


def test_the_ground_presets_and_their_sources_are_in_the_schema() -> None:
    assert robot().ground.mu == GROUND_PRESETS["concrete"].friction
    assert robot(ground={"preset": "grass", "friction": 0.2}).ground.mu == 0.2
    text = json.dumps(trapctl.load_spec({}).model_json_schema(), ensure_ascii=False)
    for name, g in GROUND_PRESETS.items():
        assert f"{name}: μ = {g.friction:g}" in text


def test_spec_errors_name_the_field() -> None:
    with pytest.raises(trapctl.SpecError, match=r"robot\.timestep"):
        robot(timestep=0.003)
    with pytest.raises(trapctl.SpecError, match=r"robot\.ground\.friction"):
        robot(ground={"friction": -1})
    with pytest.raises(trapctl.SpecError, match=r"robot\.solver"):
        robot(solver="Jacobi")


def test_without_mujoco_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(trapctl.SpecError, match=r"pip install 'trapctl\[physics\]'") as err:
        plant()
    assert err.value.exit_code == 2 and "\n" not in str(err.value)


def _spec_file(tmp_path: Path, **robot_fields: object) -> Path:
    data = yaml.safe_load((Path(__file__).parents[1] / "configs" / "square.yaml").read_text())
    data.update(duration=10.0, robot={"model": "mujoco", **robot_fields})
    path = tmp_path / "mujoco.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_run_writes_a_valid_run_folder_and_reruns_byte_for_byte(tmp_path: Path) -> None:
    spec = _spec_file(tmp_path, noise={"position_std": 0.005}, delay_samples=1)
    for out in ("a", "b"):
        r = in_process(["run", str(spec), "--out", str(tmp_path / out)], tmp_path)
        assert r.exit_code == 0, r.stderr
    assert (tmp_path / "a" / "run.mcap").read_bytes() == (tmp_path / "b" / "run.mcap").read_bytes()
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["robot"] == "mujoco" and math.isfinite(summary["ise"])
    assert trapctl.verify_run(tmp_path / "a")["mismatches"] == []
    assert in_process(["inspect", str(tmp_path / "a")], tmp_path).exit_code == 0


def test_without_mujoco_run_fails_in_one_line_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)
    r = in_process(["run", str(_spec_file(tmp_path)), "--out", str(tmp_path / "run")], tmp_path)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "trapctl[physics]" in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_delay_and_noise_apply_as_on_the_other_robots() -> None:
    base = trapctl.simulate(paper_experiment("square", model="mujoco", duration=5.0))
    late = trapctl.simulate(paper_experiment("square", model="mujoco", duration=5.0, delay_samples=2))
    # a delay of two samples: the robot starts moving two samples later
    moving = lambda tr: int(np.argmax(np.abs(tr.v_robot) > 1e-3))  # noqa: E731
    assert moving(late) == moving(base) + 2
    noisy = trapctl.simulate(
        paper_experiment("square", model="mujoco", duration=5.0, noise={"position_std": 0.01, "heading_std": 0.0})
    )
    assert np.array_equal(noisy.theta_meas, noisy.theta) and not np.array_equal(noisy.x_meas, noisy.x)
    assert np.std(noisy.x_meas - noisy.x) == pytest.approx(0.01, rel=0.3)


# --- the engine's step: halving it changes the ISE by < 0.1 % -------------------------------


def _ise(scenario: str, duration: float, **robot_fields: object) -> float:
    exp = paper_experiment(scenario, model="mujoco", duration=duration, **robot_fields)
    return float(trapctl.compute_metrics(trapctl.simulate(exp))["ise"])


def test_halving_the_default_step_changes_the_ise_by_less_than_a_thousandth() -> None:
    default = robot().timestep
    coarse = _ise("eight", 20.0)
    fine = _ise("eight", 20.0, timestep=default / 2)
    assert abs(coarse - fine) / fine < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["circle-r1.5", "square", "eight"])
def test_the_step_size_study_on_the_paper_s_scenarios(scenario: str) -> None:
    default = robot().timestep
    ises = [_ise(scenario, 90.0, timestep=default / k) for k in (1, 2, 4)]
    assert abs(ises[0] - ises[1]) / ises[1] < 1e-3 and abs(ises[1] - ises[2]) / ises[2] < 1e-3


def test_rk4_refuses_a_step_too_long_for_the_servo() -> None:
    with pytest.raises(trapctl.SpecError, match=r"robot\.timestep: .*too long for RK4"):
        robot(servo_kp=2000.0)
    assert robot(servo_kp=2000.0, integrator="implicitfast").servo_kp == 2000.0


# --- the log: the physics topic, and the checks every log passes ----------------------------


@pytest.fixture(scope="module")
def physics_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[trapctl.Trace, Path]:
    from trapctl import mcaplog

    tr = trapctl.simulate(paper_experiment("eight", model="mujoco", duration=4.0))
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    mcaplog.write_trace(tr, path)
    return tr, path


def test_the_physics_topic_carries_every_sample_bit_for_bit(physics_log: tuple[trapctl.Trace, Path]) -> None:
    import jsonschema
    from mcap.reader import make_reader

    tr, path = physics_log
    assert tr.physics is not None
    with open(path, "rb") as f:
        seen = list(make_reader(f).iter_messages(topics=["/robot/physics"]))
    assert len(seen) == len(tr)
    schema, channel, _m = seen[0]
    assert (schema.name, schema.encoding, channel.message_encoding) == ("trapctl.RobotPhysics", "jsonschema", "json")
    validator = jsonschema.Draft202012Validator(json.loads(schema.data))
    t0_ns = round(tr.experiment.sample_time * 1e9)
    for n, (_s, _c, message) in enumerate(seen):
        body = json.loads(message.data)
        validator.validate(body)
        assert message.log_time == n * t0_ns
        for name, _desc in PHYSICS_FIELDS:
            assert body[name] == tr.physics[name][n], (n, name)  # JSON floats round-trip exactly


def test_a_physics_log_passes_the_checks_every_log_passes(physics_log: tuple[trapctl.Trace, Path]) -> None:
    import test_mcaplog as checks

    tr, path = physics_log
    checks.test_every_message_is_valid_against_its_embedded_schema(path)
    checks.test_foxglove_schemas_are_the_sdks_under_their_exact_names(path)
    checks.test_foxglove_messages_carry_the_fields_foxglove_checks(path)
    checks.test_times_are_integer_sample_nanoseconds_and_every_timestamp_matches(tr, path)
    checks.test_quaternions_have_unit_norm(path)
    checks.test_tf_carries_both_frames_on_every_sample_and_every_frame_id_is_in_the_tree(tr, path)
    back = trapctl.read_trace(path)
    assert np.array_equal(back.x, tr.x) and np.array_equal(back.theta, tr.theta)


def test_the_other_plants_logs_have_no_physics_topic(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from trapctl import mcaplog

    tr = trapctl.simulate(paper_experiment("eight", model="skid-steer", duration=2.0))
    assert tr.physics is None
    mcaplog.write_trace(tr, tmp_path / "run.mcap")
    with open(tmp_path / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and "/robot/physics" not in {c.topic for c in summary.channels.values()}


def test_bound_refuses_it_in_one_line_naming_the_field(tmp_path: Path) -> None:
    r = in_process(["bound", str(_spec_file(tmp_path))], tmp_path)
    assert r.exit_code == 2 and r.stdout == ""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "robot.model: mujoco" in lines[0], r.stderr


@pytest.mark.slow
def test_compare_runs_it_and_its_bound_is_refused(tmp_path: Path) -> None:
    spec = _spec_file(tmp_path)
    r = in_process(["compare", str(spec), "--controllers", "c1,c2", "--out", str(tmp_path / "cmp")], tmp_path)
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "cmp").is_dir()
    r = in_process(["compare", str(spec), "--controllers", "c1,c2", "--bound", "--out", str(tmp_path / "b")], tmp_path)
    assert r.exit_code == 2 and "robot.model: mujoco" in r.stderr and not (tmp_path / "b").exists()


@pytest.mark.slow
def test_a_sweep_runs_the_plants_and_grounds_side_by_side(tmp_path: Path) -> None:
    base = _spec_file(tmp_path)
    sweep = tmp_path / "plants.yaml"
    sweep.write_text(
        yaml.safe_dump(
            {
                "name": "plants",
                "base": str(base),
                "controllers": ["c1", "c2"],
                "grid": {"robot.model": ["pioneer3at", "mujoco"]},
                "seeds": 1,
            }
        )
    )
    r = in_process(["sweep", str(sweep), "--out", str(tmp_path / "sweep")], tmp_path)
    assert r.exit_code == 0, r.stderr
    rows = (tmp_path / "sweep" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and sum("mujoco" in row for row in rows[1:]) == 2


def test_reproduce_plans_the_paper_s_runs_on_it_and_names_the_choices() -> None:
    from trapctl.reproduce import plan_runs

    for plant in ("mujoco", "skid-steer"):
        paper = [rs for rs in plan_runs((plant,)) if not rs.key.startswith("appendix/")]
        assert len(paper) >= 10 and all(rs.experiment.robot.model == plant for rs in paper)
        assert all(rs.key.startswith(f"{plant}/") for rs in paper)
    with pytest.raises(trapctl.SpecError, match="both, skid-steer or mujoco"):
        plan_runs(("gazebo",))
