"""The spec schema and its loader: bounds, unknown keys, line numbers, overrides."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from trapctl.errors import RunError, SpecError
from trapctl.closedloop import clip
from trapctl.spec import Experiment, apply_overrides, load_spec, parse_spec, set_fields


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "spec.yaml"
    p.write_text(text)
    return p


def test_defaults_are_the_paper_setting() -> None:
    e = Experiment()
    assert (e.sample_time, e.limits.v_max, e.limits.w_max) == (0.1, 0.55, 0.5)
    assert e.controller.variant == "c1" and e.controller.k_bounds == (0.94, 0.999)
    assert e.n_samples == 900


@pytest.mark.parametrize(
    "text, field",
    [
        ("sample_time: -0.1\n", "sample_time"),
        ("sample_time: .nan\n", "sample_time"),
        ("duration: .inf\n", "duration"),
        ("limits: {v_max: 0}\n", "limits.v_max"),
        ("controller: {variant: c1, k_bounds: [0.99, 0.95]}\n", "controller"),
        ("controller: {variant: c1, k_bounds: [0.94, 1.0]}\n", "controller.k_bounds[1]"),
        ("controller: {variant: c2, k_v: 1.5}\n", "controller.k_v"),
        ("trajectory: {type: circle, radius: 1, colour: red}\n", "trajectory.colour"),
        ("robot: {model: kinematic, hold: cubic}\n", "robot.hold"),
        ("name: ../escape\n", "name"),
        ("duration: 0.01\n", "(top level)"),
    ],
)
def test_bad_values_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    with pytest.raises(SpecError) as err:
        load_spec(write(tmp_path, text))
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(tmp_path / "spec.yaml"))
    assert f": {field}:" in msg


def test_line_number_of_the_offending_key(tmp_path: Path) -> None:
    p = write(tmp_path, "name: a\nsample_time: 0.1\nlimits:\n  v_max: 0.55\n  w_max: -1\n")
    with pytest.raises(SpecError, match=r"spec\.yaml:5: limits\.w_max"):
        load_spec(p)


def test_unknown_variant_lists_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"controller: unknown variant 'c9'; expected one of c1, c2, c3"):
        load_spec(write(tmp_path, "controller: {variant: c9}\n"))


def test_python_tags_are_refused(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    p = write(tmp_path, f"name: !!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(p)
    assert not marker.exists()


def test_overrides_validate_like_the_file(tmp_path: Path) -> None:
    p = write(tmp_path, "name: x\n")
    e = load_spec(p, ["trajectory.radius=2", "robot.noise.position_std=0.01", "seed=3"])
    assert e.trajectory.type == "circle" and e.trajectory.radius == 2.0
    assert e.robot.model == "pioneer3at" and e.robot.noise.position_std == 0.01 and e.seed == 3
    with pytest.raises(SpecError, match="trajectory.radius"):
        load_spec(p, ["trajectory.radius=-2"])
    with pytest.raises(SpecError, match="expected path.to.field=value"):
        load_spec(p, ["radius"])
    assert apply_overrides({"a": 1}, []) == {"a": 1}


def test_set_fields_is_apply_overrides_on_parsed_values_and_changes_neither_input() -> None:
    import copy

    data = {"trajectory": {"type": "circle", "radius": 2.0}, "controller": {"variant": "c1", "k_bounds": [0.9, 0.99]}}
    block = {"type": "square", "side": 3.0}
    fields = [("", "trajectory", block), ("", "trajectory.speed", 0.2), ("", "controller.variant", "c2"),
              ("", "limits.v_max", 0.4)]
    before, block_before = copy.deepcopy(data), copy.deepcopy(block)
    out = set_fields(data, fields)
    assert out == apply_overrides(data, ["trajectory={type: square, side: 3.0}", "trajectory.speed=0.2",
                                         "controller.variant=c2", "limits.v_max=0.4"])
    assert out["trajectory"] == {"type": "square", "side": 3.0, "speed": 0.2}
    assert out["controller"] == {"variant": "c2"}  # another variant keeps only the fields it has
    assert data == before and block == block_before  # neither the spec nor the value was modified


def test_schema_has_units_and_bounds() -> None:
    schema = Experiment.model_json_schema()
    assert schema["additionalProperties"] is False
    st = schema["properties"]["sample_time"]
    assert "s" in st["description"] and st["minimum"] == 1e-6


def test_clip_is_exact_and_refuses_nan() -> None:
    assert clip(0.7, 0.55) == 0.55 and clip(-0.7, 0.55) == -0.55 and clip(0.3, 0.55) == 0.3
    with pytest.raises(RunError):
        clip(math.nan, 0.55)
    e = parse_spec({"robot": {"model": "kinematic"}})
    assert e.robot.hold == "zoh"
