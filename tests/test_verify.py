"""trapctl.verify_run: a run's summary recomputed from its log alone, compared with the stored one.

The truth each check leans on is the folder itself: a summary.json left as trapctl wrote it
agrees with its log, and one edited by hand (a figure, a figure's JSON type) does not.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import trapctl
from trapctl.verify import same

SPEC = {"name": "v", "duration": 1.0, "sample_time": 0.1, "robot": {"model": "kinematic"},
        "trajectory": {"type": "circle", "radius": 1.5, "speed": 0.3}}


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return trapctl.run(trapctl.load_spec(SPEC), out=tmp_path_factory.mktemp("verify") / "run").path


def copy_with_summary(folder: Path, dest: Path, edit: dict[str, object]) -> Path:
    dest.mkdir()
    for name in ("run.mcap", "summary.json"):
        (dest / name).write_bytes((folder / name).read_bytes())
    summary = json.loads((dest / "summary.json").read_text())
    (dest / "summary.json").write_text(json.dumps({**summary, **edit}))
    return dest


def test_a_folder_as_written_agrees_with_its_log(run_folder: Path) -> None:
    report = trapctl.verify_run(run_folder)
    assert report["mismatches"] == []
    (trace,) = report["traces"].values()
    assert trace["stored_source"] == str(run_folder / "summary.json")
    assert trace["recomputed"] == json.loads((run_folder / "summary.json").read_text())
    assert report["log"]["messages"] > 0
    assert trapctl.verify_run(run_folder / "run.mcap")["mismatches"] == []


def test_an_edited_summary_is_a_mismatch(run_folder: Path, tmp_path: Path) -> None:
    stored = json.loads((run_folder / "summary.json").read_text())
    edited = copy_with_summary(run_folder, tmp_path / "ise", {"ise": stored["ise"] * (1 + 1e-9)})
    assert trapctl.verify_run(edited)["mismatches"] == ["ise"]
    # The same number of another JSON type is another value: 10 samples are not 10.0.
    retyped = copy_with_summary(run_folder, tmp_path / "samples", {"samples": float(stored["samples"])})
    assert trapctl.verify_run(retyped)["mismatches"] == ["samples"]
    # A figure the log does not give is reported too.
    extra = copy_with_summary(run_folder, tmp_path / "extra", {"made_up": 1})
    assert trapctl.verify_run(extra)["mismatches"] == ["made_up"]


def test_the_version_that_wrote_a_folder_is_not_compared(run_folder: Path, tmp_path: Path) -> None:
    older = copy_with_summary(run_folder, tmp_path / "older", {"trapctl_version": "0.0.1"})
    assert trapctl.verify_run(older)["mismatches"] == []


def test_a_folder_without_a_log_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(trapctl.LogError, match="no run.mcap"):
        trapctl.verify_run(tmp_path)
    partial = tmp_path / ".partial-x-1234"
    partial.mkdir()
    with pytest.raises(trapctl.LogError, match="unfinished run folder"):
        trapctl.verify_run(partial)


def test_a_prefix_the_log_does_not_hold_is_an_error(run_folder: Path) -> None:
    with pytest.raises(trapctl.LogError, match="holds no trace under it"):
        trapctl.verify_run(run_folder, prefix="c9")


@pytest.mark.parametrize(("a", "b", "equal"), [
    (1.0, 1.0 + 1e-13, True),  # relative 1e-12
    (1.0, 1.0 + 1e-11, False),
    (0, 0.0, False),
    (False, 0, False),
    (None, None, True),
    ([1, 2.0], [1, 2.0], True),
    ([1, 2.0], [1, 2], False),
    ({"a": 1}, {"a": 1, "b": 2}, False),
])
def test_same_is_json_equality_with_a_float_tolerance(a: object, b: object, equal: bool) -> None:
    assert same(a, b) is equal
