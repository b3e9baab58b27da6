"""Rerun reads the log (issue 16): a real run log converted by the ``rerun`` CLI (rerun-sdk,
in the test extra) with only its ``protobuf`` and ``foxglove`` decoders and no raw fallback,
then read back with the rerun SDK's own RRD reader (``rerun.chunk.RrdReader``).

Before the log was written through the Foxglove SDK (log format 1, all JSON) this
conversion yielded no entities at all.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trapctl.runs import run_experiment
from trapctl.spec import parse_spec



# rerun-sdk is in the test extra: these tests run for real, never skip (a missing install fails).


def rerun_cli() -> str:
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    assert found, "the rerun CLI (rerun-sdk) is not installed"
    return found


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, list[Any]]]:
    """(the run's Trace, {entity path: [record batches]}) of a 3 s square run."""
    tmp = tmp_path_factory.mktemp("rerun")
    exp = parse_spec({"name": "rerun", "duration": 3.0, "trajectory": {"type": "square"},
                      "robot": {"model": "kinematic"}})
    result = run_experiment(exp, out=tmp / "run")
    env = {**os.environ, "HOME": str(tmp), "XDG_CONFIG_HOME": str(tmp / ".config"), "XDG_DATA_HOME": str(tmp / ".data")}
    subprocess.run([rerun_cli(), "analytics", "disable"], env=env, capture_output=True, timeout=60, check=True)
    out = tmp / "run.rrd"
    p = subprocess.run(
        [rerun_cli(), "mcap", "convert", str(result.path / "run.mcap"), "-d", "protobuf", "-d", "foxglove",
         "--disable-raw-fallback", "-o", str(out)],
        env=env, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
    )
    assert p.returncode == 0, p.stderr
    from rerun.chunk import RrdReader

    entities: dict[str, list[Any]] = defaultdict(list)
    for chunk in RrdReader(out).stream():
        entities[chunk.entity_path].append(chunk.to_record_batch())
    return result.trace, dict(entities)


def column(batches: list[Any], name: str) -> list[Any]:
    return [v for rb in batches for v in rb.column(rb.schema.names.index(name)).to_pylist()]


def test_the_well_known_topics_become_rerun_entities(converted: tuple[Any, dict[str, list[Any]]]) -> None:
    _trace, entities = converted
    assert {"/tf", "/robot/pose", "/reference/pose", "/reference/path"} <= set(entities)
    names = {path: {n for rb in batches for n in rb.schema.names} for path, batches in entities.items()}
    assert {"Transform3D:parent_frame", "Transform3D:child_frame", "Transform3D:translation",
            "Transform3D:quaternion"} <= names["/tf"]
    for pose in ("/robot/pose", "/reference/pose"):
        assert {"InstancePoses3D:translations", "InstancePoses3D:quaternions"} <= names[pose], pose


def test_tf_in_rerun_holds_both_frames_at_every_sample(converted: tuple[Any, dict[str, list[Any]]]) -> None:
    """Rerun's Transform3D rows: world -> base_link at the robot's pose and world -> reference
    at the reference's, one each per sample, at the sample's log time."""
    trace, entities = converted
    tf = entities["/tf"]
    child = [c[0] for c in column(tf, "Transform3D:child_frame")]
    parent = [c[0] for c in column(tf, "Transform3D:parent_frame")]
    xyz = np.array([t[0] for t in column(tf, "Transform3D:translation")])
    times = column(tf, "message_log_time")
    t_ns = [round(t.timestamp() * 1e9) if hasattr(t, "timestamp") else int(t) for t in times]
    n = len(trace)
    assert len(child) == 2 * n and set(parent) == {"world"}
    robot = [i for i, c in enumerate(child) if c == "base_link"]
    ref = [i for i, c in enumerate(child) if c == "reference"]
    assert [t_ns[i] for i in robot] == [t_ns[i] for i in ref] == [k * 100_000_000 for k in range(n)]
    # Rerun keeps translations in float32.
    np.testing.assert_allclose(xyz[robot, :2], np.column_stack([trace.x, trace.y]), atol=1e-6)
    np.testing.assert_allclose(xyz[ref, :2], np.column_stack([trace.x_ref, trace.y_ref]), atol=1e-6)
