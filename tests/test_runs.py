"""Run-folder names (issue 9, item 7): the name says what the command line overrode."""

from __future__ import annotations

import json
import os
from pathlib import Path

from typer.testing import CliRunner

from trapctl.cli import app
from trapctl.runs import override_tag

ROOT = Path(__file__).resolve().parents[1]


def test_override_tag_rule() -> None:
    assert override_tag([]) == ""
    assert override_tag(["trajectory.radius=2.0"]) == "-radius=2.0"
    assert override_tag(["duration=30", "trajectory.radius=2.0", "seed=3"]) == "-duration=30-radius=2.0-seed=3"
    # the folder already shows the name and the controller variant
    assert override_tag(['controller={"variant": "c2"}', "controller.variant=c3", "name=x"]) == ""
    assert override_tag(["controller.k_v=0.9"]) == "-k_v=0.9"
    # the command line's labelled overrides give the same tag as the bare texts
    assert override_tag([("--seed 3", "seed=3"), ("--set duration=5", "duration=5")]) == "-seed=3-duration=5"
    assert override_tag([("--controller c2", 'controller.variant="c2"')]) == ""
    # values reduced to safe path characters
    assert override_tag(["trajectory.start=[0, 0.5]"]) == "-start=0_0.5"
    assert override_tag(["robot.preset=p3dx-laser"]) == "-preset=p3dx-laser"
    assert override_tag(["trajectory.type=square", "x.y= "]) == "-type=square-y=null"
    long = override_tag([f"trajectory.points=[{', '.join(['[1, 2]'] * 30)}]"])
    assert long.startswith("-set-") and len(long) == len("-set-") + 8
    assert long == override_tag([f"trajectory.points=[{', '.join(['[1, 2]'] * 30)}]"])  # stable
    for tag in (long, override_tag(["a.b=ü/../x y"])):
        assert "/" not in tag and " " not in tag


def test_run_folder_names_the_overrides_and_inspect_still_matches(tmp_path: Path) -> None:
    old = Path.cwd()
    os.chdir(tmp_path)
    try:
        runner = CliRunner()
        r = runner.invoke(app, ["run", str(ROOT / "configs" / "circle.yaml"), "--set", "duration=20",
                                "--set", "trajectory.radius=2.0", "--seed", "3", "-q"])
        assert r.exit_code == 0, r.stderr
        (folder,) = (tmp_path / "runs").iterdir()
        # the spec's name is kept (spec.yaml holds the resolved fields); the folder says what changed
        assert folder.name.endswith("-circle-r1.5-c1-seed=3-duration=20-radius=2.0"), folder.name
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["scenario"] == "circle-r1.5" and summary["steady_window_s"] == 6.6
        r = runner.invoke(app, ["inspect", str(folder), "--json"])
        assert r.exit_code == 0, r.stderr
        assert json.loads(r.stdout)["mismatches"] == []
        # compare folders follow the same rule
        r = runner.invoke(app, ["compare", str(ROOT / "configs" / "circle.yaml"), "--controllers", "c2",
                                "--set", "duration=2", "--no-plots", "-q"])
        assert r.exit_code == 0, r.stderr
        names = sorted(p.name for p in (tmp_path / "runs").iterdir())
        assert any(n.endswith("-circle-r1.5-compare-duration=2") for n in names), names
    finally:
        os.chdir(old)
