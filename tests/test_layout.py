"""The Foxglove layout (issue 13, part 1): every name it uses resolves in a real log.

A typo in a layout is silent in Foxglove (the plot stays empty), so each message path is
resolved here against the topics, schemas and messages of a log written by trapctl itself,
with a small reader of Foxglove's message-path syntax (``/topic.field``, ``/topic.field.sub``)
written for this test, not taken from the layout module.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from google.protobuf.descriptor import FieldDescriptor
from mcap.reader import make_reader

from trapctl import mcaplog
from trapctl.runs import run_experiment
from trapctl.closedloop import simulate
from trapctl.spec import parse_spec
from trapctl.viewers import layout as lay

from conftest import paper_experiment

ROOT = Path(__file__).resolve().parents[1]
PANEL_TYPES = {"3D", "Plot", "RosOut", "Tab"}  # the app's panel type names used here
# The topics each panel kind may show, by schema (the 3D panel renders these Foxglove types).
RENDERABLE = {"foxglove.SceneUpdate", "foxglove.PosesInFrame", "foxglove.PoseInFrame", "foxglove.FrameTransforms"}


def read_log(path: Path) -> dict[str, Any]:
    """{topic: {"schema": name, "schema_doc": JSON-Schema-like fields, "messages": [decoded]}}
    and the frames on /tf, read with the mcap reader alone: JSON topics with json and their
    JSON Schema, protobuf topics with google.protobuf and the descriptors embedded in the file
    (their fields described in the same JSON-Schema shape)."""
    topics: dict[str, Any] = {}
    frames: set[str] = set()
    classes: dict[int, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.encoding == "protobuf":
                if schema.id not in classes:
                    classes[schema.id] = proto_class(schema.name, schema.data)
                cls = classes[schema.id]
                doc, body = descriptor_doc(cls.DESCRIPTOR), json_format.MessageToDict(
                    cls.FromString(message.data), preserving_proto_field_name=True,
                    always_print_fields_with_no_presence=True)
            else:
                doc, body = json.loads(schema.data), json.loads(message.data)
            entry = topics.setdefault(channel.topic, {"schema": schema.name, "schema_doc": doc, "messages": []})
            entry["messages"].append(body)
            if schema.name == "foxglove.FrameTransforms":
                for tf in body["transforms"]:
                    frames.update((tf["parent_frame_id"], tf["child_frame_id"]))
    return {"topics": topics, "frames": frames}


def proto_class(name: str, data: bytes) -> Any:
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for proto in fds.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


_NUMBER = {FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT}
_INTEGER = {FieldDescriptor.TYPE_INT32, FieldDescriptor.TYPE_INT64, FieldDescriptor.TYPE_UINT32,
            FieldDescriptor.TYPE_UINT64, FieldDescriptor.TYPE_FIXED32, FieldDescriptor.TYPE_FIXED64}


def descriptor_doc(desc: Any) -> dict[str, Any]:
    props: dict[str, Any] = {}
    for fd in desc.fields:
        if fd.message_type is not None:
            node = descriptor_doc(fd.message_type)
        elif fd.type in _NUMBER:
            node = {"type": "number"}
        elif fd.type in _INTEGER:
            node = {"type": "integer"}
        else:
            node = {"type": "other"}
        props[fd.name] = {"type": "array", "items": node} if fd.is_repeated else node
    return {"type": "object", "properties": props}


_PATH_RE = re.compile(r"^(?P<topic>/[A-Za-z0-9_/-]+)(?P<fields>(\.[A-Za-z_][A-Za-z0-9_]*)+)$")


def resolve(path: str, log: dict[str, Any]) -> list[str]:
    """The problems with one message path in ``log`` (empty when it resolves to a number on
    every message of its topic and to a property of the topic's schema)."""
    m = _PATH_RE.match(path)
    if m is None:
        return [f"{path}: not of the form /topic.field[.sub…]"]
    topic, fields = m["topic"], m["fields"].split(".")[1:]
    if topic not in log["topics"]:
        return [f"{path}: no topic {topic} in the log"]
    entry = log["topics"][topic]
    node = entry["schema_doc"]
    for name in fields:
        props = node.get("properties", {})
        if name not in props:
            return [f"{path}: {name!r} is not a field of {entry['schema']} (fields: {sorted(props)})"]
        node = props[name]
    if node.get("type") not in ("number", "integer"):
        return [f"{path}: {fields[-1]} is {node.get('type')}, not a number a plot can draw"]
    problems = []
    for i, body in enumerate(entry["messages"]):
        value: Any = body
        for name in fields:
            value = value[name] if isinstance(value, dict) and name in value else None
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            problems.append(f"{path}: message {i} holds {value!r}")
            break
    return problems


def check_layout(doc: dict[str, Any], log: dict[str, Any], v_max: float, w_max: float) -> list[str]:
    problems: list[str] = []
    ids = set(doc["configById"])
    for pid in ids:
        kind, _, suffix = pid.partition("!")
        if kind not in PANEL_TYPES or not suffix:
            problems.append(f"panel id {pid!r}: expected <type>!<suffix> with a known type")
    placed = lay.panel_ids_in_tree(doc)
    if sorted(placed) != sorted(ids):
        problems.append(f"the mosaic places {sorted(placed)}, configById holds {sorted(ids)}")
    for key in ("globalVariables", "userNodes", "playbackConfig", "layout"):
        if key not in doc:
            problems.append(f"no {key!r}")
    paths = lay.message_paths(doc)
    if not paths:
        problems.append("no message paths at all")
    for path in paths:
        problems += resolve(path, log)
    for topic in lay.layout_topics(doc):
        if topic not in log["topics"]:
            problems.append(f"panel topic {topic}: not in the log")
    for pid, cfg in doc["configById"].items():
        if pid.startswith("3D!"):
            for topic in cfg["topics"]:
                schema = log["topics"].get(topic, {}).get("schema")
                if schema not in RENDERABLE:
                    problems.append(f"3D topic {topic}: schema {schema} is not one the 3D panel draws")
        if pid.startswith("RosOut!"):
            schema = log["topics"].get(cfg["topicToRender"], {}).get("schema")
            if schema != "foxglove.Log":
                problems.append(f"Log panel topic {cfg['topicToRender']}: schema {schema}, not foxglove.Log")
    for frame in lay.follow_frames(doc):
        if frame not in log["frames"]:
            problems.append(f"3D display frame {frame!r} is not on /tf (frames: {sorted(log['frames'])})")
    lines = sorted(lay.reference_lines(doc))
    if lines != sorted([v_max, -v_max, w_max, -w_max]):
        problems.append(f"reference lines {lines}, expected ±{v_max} and ±{w_max}")
    return problems


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    spec = paper_experiment("square", duration=6.0).model_dump(mode="json")
    exp = parse_spec({**spec, "limits": {"v_max": 0.5, "w_max": 0.45}})  # not the layout's defaults
    result = run_experiment(exp, out=tmp_path_factory.mktemp("layout") / "run")
    return result.path


@pytest.fixture(scope="module")
def compare_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("layout") / "compare.mcap"
    traces = [(simulate(paper_experiment("eight", controller={"variant": v}, duration=3.0)), f"/{v}")
              for v in ("c1", "c2")]
    with mcaplog.TraceLogWriter(path) as log:
        log.add_many(traces)
    return path


def test_run_layout_resolves_in_a_real_run_log(run_log: Path) -> None:
    log = read_log(run_log / "run.mcap")
    doc = lay.build_layout(v_max=0.5, w_max=0.45)
    assert check_layout(doc, log, 0.5, 0.45) == []
    # The view the issue asks for: V commanded, applied, achieved; W; gains; |e|; e_theta; log.
    paths = set(lay.message_paths(doc))
    assert {"/control.v_cmd", "/control.v", "/robot/state.v", "/control.w_cmd", "/control.w",
            "/robot/state.w", "/control.k_v", "/control.k_w", "/tracking/error.e_norm",
            "/tracking/error.e_theta"} <= paths
    assert {"/reference/path", "/robot/body", "/robot/path", "/log"} <= set(lay.layout_topics(doc))


def test_the_checker_fails_on_a_typo(run_log: Path) -> None:
    log = read_log(run_log / "run.mcap")
    doc = lay.build_layout(v_max=0.5, w_max=0.45)
    doc["configById"]["Plot!trapctl-v"]["paths"][0]["value"] = "/control.v_comanded"
    doc["configById"]["RosOut!trapctl-log"]["topicToRender"] = "/logs"
    doc["configById"]["3D!trapctl-scene"]["followTf"] = "map"
    problems = check_layout(doc, log, 0.5, 0.45)
    assert any("v_comanded" in p for p in problems)
    assert any("/logs" in p for p in problems)
    assert any("'map'" in p for p in problems)
    assert resolve("/control.feasible", log)  # a boolean is no plot series
    assert resolve("/control.timestamp.sec", log) == []  # nested fields resolve
    assert resolve("/robot/pose.pose.position.x", log) == []  # in protobuf topics too


def test_compare_layout_resolves_one_series_per_prefix(compare_log: Path) -> None:
    log = read_log(compare_log)
    prefixes, v_limits, w_limits = lay.log_layout_inputs(compare_log)
    assert prefixes == ["/c1", "/c2"] and v_limits == [0.55, 0.55] and w_limits == [0.5, 0.5]
    doc = lay.build_layout(prefixes, v_max=v_limits, w_max=w_limits)
    assert check_layout(doc, log, 0.55, 0.5) == []
    paths = lay.message_paths(doc)
    for prefix in prefixes:
        assert f"{prefix}/control.v" in paths and f"{prefix}/control.k_v" in paths
        assert f"{prefix}/tracking/error.e_norm" in paths
    # A run layout on a compare log names topics it does not have: the checker says so.
    assert check_layout(lay.build_layout(), log, 0.55, 0.5)


def test_shipped_layout_is_the_default_layout() -> None:
    shipped = lay.shipped_layout_text()
    assert shipped == lay.layout_text(lay.build_layout())
    assert json.loads(shipped)["configById"]["RosOut!trapctl-log"]["topicToRender"] == "/log"


def cli(*args: str) -> Any:
    from typer.testing import CliRunner

    from trapctl.cli import app

    return CliRunner().invoke(app, ["layout", *args])


def test_cli_layout_from_a_log_and_bad_input(run_log: Path, compare_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "view.json"
    r = cli("--from", str(run_log), "--out", str(out))
    assert r.exit_code == 0, r.stderr
    assert check_layout(json.loads(out.read_text()), read_log(run_log / "run.mcap"), 0.5, 0.45) == []
    r = cli("--from", str(compare_log))
    assert r.exit_code == 0, r.stderr
    assert check_layout(json.loads(r.stdout), read_log(compare_log), 0.55, 0.5) == []
    r = cli()
    assert r.exit_code == 0 and r.stdout == lay.shipped_layout_text()
    for args, code, word in ((["--prefixes", "c1,c 2"], 2, "--prefixes"), (["--from", str(tmp_path / "missing.mcap")], 2, "missing.mcap"),
                             (["--v-max", "-1"], 2, "--v-max"), (["--out", str(tmp_path / "no" / "dir.json")], 1, "dir.json")):
        r = cli(*args)
        assert r.exit_code == code and r.stderr.count("\n") == 1 and word in r.stderr, (args, r.stderr)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["view.json"]  # nothing half-written


def test_layout_out_is_a_file_like_any_other_the_user_writes(tmp_path: Path) -> None:
    """--out gets the permissions the umask gives a new file (as `trapctl layout > f` does), and
    replacing a file leaves no temporary sibling. The layout's own writer made it 0600."""
    import os
    import stat

    (tmp_path / "plain").write_text("")
    expected = stat.S_IMODE((tmp_path / "plain").stat().st_mode)  # this process's umask at work
    out = tmp_path / "view.json"
    for _ in range(2):
        r = cli("--out", str(out))
        assert r.exit_code == 0 and r.stdout == f"{out}\n", r.stderr
    assert stat.S_IMODE(out.stat().st_mode) == expected
    assert out.read_text() == lay.shipped_layout_text()
    assert sorted(os.listdir(tmp_path)) == ["plain", "view.json"]


def test_python_m_trapctl_layout_prints_the_shipped_layout(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "trapctl", "layout"], cwd=tmp_path, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, timeout=120)
    assert p.returncode == 0 and p.stdout == lay.shipped_layout_text(), p.stderr


def trapctl_process(args: list[str], cwd: Path, **kw: Any) -> subprocess.CompletedProcess[str]:
    """``python -m trapctl ARGS`` in a real process with a time-out (a FIFO must never be waited on)."""
    kw.setdefault("stdin", subprocess.DEVNULL)
    return subprocess.run([sys.executable, "-m", "trapctl", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60, **kw)


@pytest.mark.slow  # ~4 s of processes; the default run checks FIFOs through inspect and run (test_safety)
def test_layout_refuses_a_fifo_as_inspect_does(run_log: Path, tmp_path: Path) -> None:
    import os
    import shutil

    os.mkfifo(tmp_path / "fifo.mcap")
    folder = tmp_path / "run"
    shutil.copytree(run_log, folder)
    (folder / "run.mcap").unlink()
    os.mkfifo(folder / "run.mcap")
    for target, named in (("fifo.mcap", "fifo.mcap"), ("run", "run/run.mcap")):
        r = trapctl_process(["layout", "--from", target], tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and f"{named}: a FIFO" in lines[0], (target, r.stderr)
        assert lines == trapctl_process(["inspect", target], tmp_path).stderr.strip().splitlines()
        assert r.stdout == ""
    # /dev/stdin on a pipe whose writer stays open: reading it would wait for ever.
    p = subprocess.Popen([sys.executable, "-m", "trapctl", "layout", "--from", "/dev/stdin"], cwd=tmp_path,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.wait(timeout=60) == 2
    finally:
        if p.poll() is None:
            p.kill()
        assert p.stdin is not None and p.stderr is not None
        p.stdin.close()
        err = p.stderr.read()
        p.wait()
    assert err.strip().splitlines() == ["trapctl: error: /dev/stdin: a FIFO, not a log file; give a run folder or a run.mcap log"]


@pytest.mark.parametrize("name, what", [
    ("empty", "an empty file"),
    ("text", "not an MCAP file"),
    ("magic", "truncated"),
    ("magic-and-garbage", "truncated or damaged"),
    ("cut-in-half", "truncated"),
    ("cut-by-one", "truncated"),
    ("flipped", "damaged"),
])
def test_layout_names_the_file_and_what_is_wrong(run_log: Path, tmp_path: Path, name: str, what: str) -> None:
    raw = (run_log / "run.mcap").read_bytes()
    magic = raw[:8]
    body = {
        "empty": b"", "text": b"name: not a log\n", "magic": magic, "magic-and-garbage": magic + bytes(range(256)) * 4,
        "cut-in-half": raw[: len(raw) // 2], "cut-by-one": raw[:-1],
        "flipped": raw[: len(raw) // 3] + bytes([raw[len(raw) // 3] ^ 0x40]) + raw[len(raw) // 3 + 1:],
    }[name]
    path = tmp_path / f"{name}.mcap"
    path.write_bytes(body)
    r = cli("--from", str(path))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and r.stdout == "", r.stderr
    assert lines[0].startswith(f"trapctl: error: {path}: ") and what in lines[0], lines
    for leak in ("unpack", "buffer", "Invalid argument", "Error", "EndOfFile", "opcode", "exceeds limit"):
        assert leak not in lines[0], lines
