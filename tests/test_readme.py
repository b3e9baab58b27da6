"""The README's shell examples run as written (issue 9, item 2), in a temporary folder.

Every ``trapctl …`` line of every ```sh block is run by bash, in order, exactly as written (with
its comments, redirections and globs), from a folder holding a copy of ``configs/``, with the
test environment's ``trapctl`` first on PATH. The install lines (``python3 -m venv …``) are the
business of ``.ci/run`` and tests/test_package.py. Two exceptions: ``run --live``, which waits for a viewer
(tests/test_live.py serves it to a real WebSocket client), and the Ray cluster recipe, which needs a
Ray head on another machine. The whole list simulates several 90 s runs
and comparisons, so it is in the slow set; a fast subset runs by default.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The fast subset: cheap lines that still cover run and inspect as written.
# `run --live` waits for a Foxglove client to connect: tests/test_live.py runs it with a real
# WebSocket client instead.
NEEDS_A_VIEWER = ("trapctl run configs/square.yaml --live",)
# The cluster recipe joins a Ray head started on another machine (`ray start --head` first, and
# HEAD_IP is that machine): tests/test_sweep_run.py runs the Ray executor against a real local
# Ray instance instead, and the `--address` handling was tried by hand against `ray start --head`.
NEEDS_A_CLUSTER = ("trapctl sweep configs/sweeps/noise.yaml --executor ray --address",)
FAST = ("trapctl run configs/circle.yaml --out results/circle", "trapctl inspect results/circle")
# Installing an example plugin (`.venv/bin/pip install ./examples/…`) is run too, into a folder
# of the temporary copy that the later lines see on PYTHONPATH: the same pip, the same package,
# without touching the test environment or the network.
INSTALL = ".venv/bin/pip install ./examples/"


def readme_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    lines = []
    for block in re.findall(r"^[ \t]*```sh\n(.*?)^[ \t]*```", text, re.S | re.M):
        lines += [ln.strip() for ln in block.splitlines() if ln.strip().startswith(("trapctl ", INSTALL))]
    return [ln for ln in lines if not ln.startswith(NEEDS_A_VIEWER + NEEDS_A_CLUSTER)]


def run_as_written(lines: list[str], cwd: Path) -> None:
    shutil.copytree(ROOT / "configs", cwd / "configs")
    shutil.copytree(ROOT / "examples", cwd / "examples")
    site = cwd / ".site"
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": str(site),
    }
    for line in lines:
        if line.startswith(INSTALL):
            line = line.replace(
                ".venv/bin/pip install",
                f"{sys.executable} -m pip install -q --no-deps --no-build-isolation --no-index --target {site}",
            )
        p = subprocess.run(["bash", "-c", line], cwd=cwd, capture_output=True, text=True, env=env,
                           stdin=subprocess.DEVNULL, timeout=600)
        assert p.returncode == 0, f"README example failed: {line}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
        assert "Traceback" not in p.stderr, line


def test_the_readme_has_shell_examples_and_no_placeholders() -> None:
    lines = readme_commands()
    assert len(lines) >= 8
    assert any(ln.startswith(INSTALL) for ln in lines) and any("pure-pursuit" in ln for ln in lines)
    assert any(ln.startswith("trapctl compare ") for ln in lines)
    assert any(ln.startswith("trapctl plot ") for ln in lines)
    for ln in lines:  # runnable as written: no RUN_DIR, <folder>, runs/2025… stand-ins
        assert not re.search(r"RUN_DIR|SPEC\b|<[a-z]|runs/20\d{6}", ln.split("#")[0]), ln
    assert all(any(ln.startswith(f) for ln in lines) for f in FAST)
    text = README.read_text(encoding="utf-8")
    assert all(v in text for v in NEEDS_A_VIEWER + NEEDS_A_CLUSTER)  # the exceptions still exist


def test_readme_examples_fast_subset(tmp_path: Path) -> None:
    run_as_written([ln for ln in readme_commands() if ln.startswith(FAST)], tmp_path)
    assert (tmp_path / "results" / "circle" / "run.mcap").is_file()


@pytest.mark.slow
def test_every_readme_example_runs_as_written(tmp_path: Path) -> None:
    run_as_written(readme_commands(), tmp_path)
    assert (tmp_path / "results" / "circle" / "velocities.pdf").is_file()
