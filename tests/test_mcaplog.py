"""Trace -> MCAP -> read back through independent readers (docs/architecture.md#mcap-log, issue 16).

The file is read with the ``mcap`` reader library; the JSON topics with ``json`` and checked
with ``jsonschema``; the protobuf topics decoded with ``google.protobuf`` from the
FileDescriptorSet embedded in the file, with no trapctl code in between.
"""

from __future__ import annotations

import io
import json
import math
import re
from pathlib import Path
from typing import Any, Iterator

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import StreamReader

from trapctl import mcaplog
from trapctl.errors import LogError, OutputError, RunError, SpecError
from trapctl.spec import parse_spec
from trapctl.trace import TRACE_ARRAYS, Trace

DATA = Path(__file__).resolve().parent / "data"
# A log written by trapctl before the Foxglove SDK (log format 1: every topic JSON), by the
# landed writer of main at e5f9c2f: `trapctl run configs/square.yaml --set duration=3 --set
# robot.model=kinematic` (its run.mcap).
FORMAT_1_LOG = DATA / "log-format-1.mcap"

# --- a synthetic trace: random but awkward numbers, so the JSON round trip is really tested --


def make_trace(seed: int = 0, *, duration: float = 3.0, name: str = "synthetic", **spec: Any) -> Trace:
    """A Trace of random arrays whose length matches the experiment (N + 1 samples)."""
    exp = parse_spec({"name": name, "duration": duration, **spec})
    n = exp.n_samples + 1
    rng = np.random.default_rng(seed)
    arrays: dict[str, np.ndarray] = {}
    for name_ in TRACE_ARRAYS:
        arrays[name_] = rng.normal(size=n) * 10.0 ** rng.integers(-12, 4, size=n)
    arrays["t"] = np.arange(n) * exp.sample_time
    arrays["theta"] = np.cumsum(rng.normal(size=n)) * 5.0  # unwrapped, far beyond ±pi
    arrays["x"][0] = -0.0
    arrays["x_ref"][1] = 5e-324  # the smallest subnormal survives the round trip too
    arrays["k_v"][2] = 1.0 - 2.0**-52
    arrays["feasible"] = rng.random(n) > 0.3
    arrays["clipped"] = ~arrays["feasible"] | (rng.random(n) > 0.7)
    arrays["iterations"] = rng.integers(0, 50, size=n).astype(np.int64)
    arrays["solver_failure"] = arrays["feasible"] & (rng.random(n) > 0.8)
    return Trace(experiment=exp, **arrays)


@pytest.fixture(scope="module")
def trace() -> Trace:
    return make_trace()


@pytest.fixture(scope="module")
def log_path(trace: Trace, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    mcaplog.write_trace(trace, path, summary={"ise": 1.25, "infeasible_samples": 3, "settle_s": None})
    return path


def messages(path: Path, **kwargs: Any) -> Iterator[tuple[Any, Any, Any]]:
    with open(path, "rb") as f:
        yield from make_reader(f).iter_messages(**kwargs)


_CLASSES: dict[bytes, Any] = {}


def proto_class(schema: Any) -> Any:
    """The message class of a protobuf schema, from its embedded FileDescriptorSet alone."""
    key = schema.name.encode() + b"\0" + bytes(schema.data)
    if key not in _CLASSES:
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for proto in fds.file:
            pool.Add(proto)
        _CLASSES[key] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return _CLASSES[key]


def decode(schema: Any, channel: Any, message: Any) -> Any:
    """A JSON message as a dict, a protobuf one as a dict of its fields (ListFields: the fields
    set; a Timestamp/Duration as {"sec", "nsec"} like the JSON types)."""
    if channel.message_encoding == "json":
        return json.loads(message.data, parse_constant=lambda c: pytest.fail(f"non-JSON number {c}"))
    assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf", channel.topic
    msg = proto_class(schema).FromString(message.data)
    return proto_dict(msg)


def proto_dict(msg: Any) -> Any:
    if msg.DESCRIPTOR.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
        return {"sec": msg.seconds, "nsec": msg.nanos}
    out: dict[str, Any] = {}
    for fd in msg.DESCRIPTOR.fields:
        value = getattr(msg, fd.name)
        if fd.message_type is not None:
            if fd.is_repeated:
                out[fd.name] = [proto_dict(v) for v in value]
            elif msg.HasField(fd.name):
                out[fd.name] = proto_dict(value)
            else:
                out[fd.name] = None
        else:
            out[fd.name] = list(value) if fd.is_repeated else value
    return out


def bodies(path: Path, **kwargs: Any) -> Iterator[tuple[Any, Any, Any, Any]]:
    """(schema, channel, message, decoded body) of every message."""
    for schema, channel, message in messages(path, **kwargs):
        yield schema, channel, message, decode(schema, channel, message)


def walk(node: Any, key: str | None = None) -> Iterator[tuple[str | None, Any]]:
    """Every (key, value) pair in a decoded JSON document, depth first."""
    yield key, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from walk(v, k)
    elif isinstance(node, list):
        for v in node:
            yield from walk(v, key)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype == np.float64:
        return bool(np.array_equal(a.view(np.int64), b.view(np.int64)))  # -0.0 != 0.0 here
    return bool(np.array_equal(a, b))


# --- round trip -----------------------------------------------------------------------------


def test_read_trace_rebuilds_every_array_bit_for_bit(trace: Trace, log_path: Path) -> None:
    back = mcaplog.read_trace(log_path)
    assert back.experiment == trace.experiment
    for name in TRACE_ARRAYS:
        if name == "solve_time":  # wall clock: never logged
            assert same_bits(back.solve_time, np.zeros(len(trace)))
        else:
            assert same_bits(getattr(back, name), getattr(trace, name)), name


def test_per_sample_values_equal_the_trace_through_the_mcap_reader(trace: Trace, log_path: Path) -> None:
    """Read with the mcap library alone (no trapctl code): each field equals its array."""
    expect = {
        "/robot/state": {"t": trace.t, "x": trace.x, "y": trace.y, "theta": trace.theta,
                         "v": trace.v_robot, "w": trace.w_robot, "x_meas": trace.x_meas,
                         "y_meas": trace.y_meas, "theta_meas": trace.theta_meas},
        "/reference/state": {"x": trace.x_ref, "y": trace.y_ref, "theta": trace.theta_ref,
                             "v": trace.v_ref, "w": trace.w_ref},
        "/control": {k: getattr(trace, k) for k in ("v_cmd", "w_cmd", "v", "w", "k_v", "k_w",
                                                    "theta_ez", "feasible", "clipped", "iterations",
                                                    "solver_failure")},
        "/tracking/error": {"e_x": trace.e_x, "e_y": trace.e_y, "e_theta": trace.e_theta,
                            "e_norm": trace.e_norm},
    }
    got: dict[str, dict[str, list[Any]]] = {t: {k: [] for k in f} for t, f in expect.items()}
    poses: dict[str, list[tuple[float, float, float]]] = {"/robot/pose": [], "/reference/pose": []}
    for _schema, channel, _message, body in bodies(log_path):
        if channel.topic in got:
            for k in got[channel.topic]:
                got[channel.topic][k].append(body[k])
        if channel.topic in poses:
            p, q = body["pose"]["position"], body["pose"]["orientation"]
            poses[channel.topic].append((p["x"], p["y"], 2.0 * math.atan2(q["z"], q["w"])))
    for topic, fields in expect.items():
        for k, arr in fields.items():
            back = np.asarray(got[topic][k], dtype=arr.dtype)
            assert same_bits(back, arr), f"{topic}.{k}"
            if arr.dtype == np.float64:
                assert all(type(v) is float for v in got[topic][k]), f"{topic}.{k} not JSON floats"
    for topic, (xs, ys, ths) in (("/robot/pose", (trace.x, trace.y, trace.theta)),
                                 ("/reference/pose", (trace.x_ref, trace.y_ref, trace.theta_ref))):
        arr = np.array(poses[topic])
        # Exact doubles; only the sign of a zero is lost (proto3 omits a field equal to 0.0 and
        # -0.0 == 0.0): the Trace's own values are in /robot/state, exact to the bit.
        assert np.array_equal(arr[:, 0], xs) and np.array_equal(arr[:, 1], ys)
        d = np.angle(np.exp(1j * (arr[:, 2] - ths)))  # the quaternion carries the yaw mod 2 pi
        assert np.max(np.abs(d)) < 1e-9


def test_trace_from_simulate_round_trips(tmp_path: Path) -> None:
    from trapctl.closedloop import simulate

    exp = parse_spec({"name": "sim", "duration": 3.0, "trajectory": {"type": "square"}})
    trace = simulate(exp)
    path = mcaplog.write_trace(trace, tmp_path / "sim.mcap")
    back = mcaplog.read_trace(path)
    for name in TRACE_ARRAYS:
        if name != "solve_time":
            assert same_bits(getattr(back, name), getattr(trace, name)), name


# --- schemas --------------------------------------------------------------------------------


def test_every_message_is_valid_against_its_embedded_schema(log_path: Path) -> None:
    """JSON against its JSON Schema; protobuf parses with its embedded descriptors and
    re-encodes to the same bytes (no unknown or mis-typed field)."""
    validators: dict[int, Any] = {}
    count = {"json": 0, "protobuf": 0}
    for schema, channel, message in messages(log_path):
        assert schema is not None
        if schema.name.startswith("foxglove."):
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf"), channel.topic
            msg = proto_class(schema).FromString(message.data)
            assert msg.SerializeToString() == message.data, channel.topic
        else:
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json"), channel.topic
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            body = json.loads(message.data, parse_constant=lambda c: pytest.fail(f"non-JSON number {c}"))
            validators[schema.id].validate(body)
        count[channel.message_encoding] += 1
    assert count["json"] > 0 and count["protobuf"] > 0


def test_foxglove_schemas_are_the_sdks_under_their_exact_names(log_path: Path) -> None:
    """The well-known types carry the SDK's own protobuf descriptors, under the names Foxglove
    and Rerun recognise; no hand-copied JSON schema is left in the package."""
    import foxglove.messages as fm
    from importlib import resources

    with open(log_path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    embedded = {s.name: s for s in summary.schemas.values()}
    assert set(mcaplog.FOXGLOVE_SCHEMAS) == {
        "foxglove.FrameTransforms", "foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log"}
    for name in mcaplog.FOXGLOVE_SCHEMAS:
        sdk = getattr(fm, name.split(".")[1]).get_schema()
        assert (embedded[name].encoding, bytes(embedded[name].data)) == (sdk.encoding, sdk.data), name
        files = descriptor_pb2.FileDescriptorSet.FromString(embedded[name].data).file
        assert any(f.package == "foxglove" and name.split(".")[1] in [m.name for m in f.message_type] for f in files)
    for topic, name in mcaplog.TOPIC_SCHEMAS.items():
        assert name in embedded, topic
    assert not (resources.files("trapctl") / "schemas").is_dir()


def test_foxglove_messages_carry_the_fields_foxglove_checks(log_path: Path) -> None:
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for _s, channel, _m, body in bodies(log_path):
        by_topic.setdefault(channel.topic, []).append(body)
    (path_update,) = by_topic["/reference/path"]
    (entity,) = path_update["entities"]
    (line,) = entity["lines"]
    assert line["type"] == 0  # LINE_STRIP
    assert line["thickness"] > 0 and line["color"]["a"] == 1.0
    assert len(line["points"]) >= 2 and entity["frame_id"] == "world"
    assert all(m["frame_id"] == "world" for m in by_topic["/robot/pose"] + by_topic["/reference/pose"])
    *segments, whole = by_topic["/robot/path"]  # a segment per simulated second, the whole trail at the end
    assert len(segments) >= 2
    for update in by_topic["/robot/path"]:
        (entity,) = update["entities"]
        (line,) = entity["lines"]
        assert line["type"] == 0 and line["thickness"] > 0 and line["color"]["a"] == 1.0
        assert len(line["points"]) >= 2 and entity["frame_id"] == "world"
    assert [u["entities"][0]["id"] for u in segments] == [f"robot_path/{k}" for k in range(1, len(segments) + 1)]
    assert whole["deletions"][0]["type"] == 1 and whole["entities"][0]["id"] == "robot_path"  # ALL, then the trail


def test_custom_schemas_are_plain_objects_without_ref() -> None:
    for name in ("trapctl.RobotState", "trapctl.ReferenceState", "trapctl.Control", "trapctl.TrackingError"):
        doc = mcaplog.schema_for(name)
        assert doc["type"] == "object" and doc["title"] == name
        assert "$ref" not in json.dumps(doc)
        for key, prop in doc["properties"].items():
            assert key == "timestamp" or prop["type"] in {"number", "integer", "boolean"}


# --- timing, geometry, frames -----------------------------------------------------------------


def test_times_are_integer_sample_nanoseconds_and_every_timestamp_matches(trace: Trace, log_path: Path) -> None:
    t0_ns = round(trace.experiment.sample_time * 1e9)
    last = -1
    per_sample: dict[str, list[int]] = {}
    for _s, channel, message, body in bodies(log_path, log_time_order=False):
        assert message.publish_time == message.log_time
        assert message.log_time % t0_ns == 0  # on a sample
        assert message.log_time >= last  # the file itself is in time order
        last = message.log_time
        per_sample.setdefault(channel.topic, []).append(message.log_time // t0_ns)
        stamps = [v for k, v in walk(body) if k == "timestamp"]
        assert stamps, channel.topic
        for st in stamps:
            assert st["sec"] * 1_000_000_000 + st["nsec"] == message.log_time, channel.topic
    assert last == (len(trace) - 1) * t0_ns
    every = list(range(len(trace)))
    for topic in ("/tf", "/robot/pose", "/reference/pose", "/robot/state", "/reference/state", "/control", "/tracking/error"):
        assert per_sample[topic] == every, topic  # one message per sample, each at its own time


def test_quaternions_have_unit_norm(log_path: Path) -> None:
    n = 0
    for _s, _c, _m, body in bodies(log_path):
        for key, value in walk(body):
            if key in {"rotation", "orientation"}:
                norm = math.sqrt(sum(value[c] ** 2 for c in "xyzw"))
                assert abs(norm - 1.0) < 1e-12
                n += 1
    assert n > 0


def test_tf_carries_both_frames_on_every_sample_and_every_frame_id_is_in_the_tree(trace: Trace, log_path: Path) -> None:
    """One foxglove.FrameTransforms per sample with world -> base_link (the robot's pose) and
    world -> reference (the reference's), at the sample's time."""
    used: set[str] = set()
    n = 0
    for _s, channel, message, body in bodies(log_path):
        if channel.topic == "/tf":
            pairs = [(tf["parent_frame_id"], tf["child_frame_id"]) for tf in body["transforms"]]
            assert pairs == [("world", "base_link"), ("world", "reference")], message.log_time
            robot, reference = body["transforms"]
            assert (robot["translation"]["x"], robot["translation"]["y"]) == (trace.x[n], trace.y[n])
            assert (reference["translation"]["x"], reference["translation"]["y"]) == (trace.x_ref[n], trace.y_ref[n])
            yaw = 2.0 * math.atan2(robot["rotation"]["z"], robot["rotation"]["w"])
            assert abs(math.remainder(yaw - trace.theta[n], 2 * math.pi)) < 1e-9
            n += 1
        used.update(v for k, v in walk(body) if k == "frame_id")
    assert n == len(trace)
    assert used <= {"world", "base_link", "reference"}
    assert {"world", "base_link"} <= used  # the path and poses in world, the robot body at base_link


def test_log_events_for_infeasible_samples(trace: Trace, log_path: Path) -> None:
    logs = [body for _s, c, _m, body in bodies(log_path) if c.topic == "/log"]
    warnings = [m for m in logs if m["level"] == 3 and m["message"].startswith("infeasible")]
    assert len(warnings) == int(np.count_nonzero(~trace.feasible))
    assert len(logs) <= len(trace) + 2  # modest: never more than one per sample plus start/end


# --- file-level contract ------------------------------------------------------------------------


def test_same_trace_gives_identical_bytes(trace: Trace, log_path: Path, tmp_path: Path) -> None:
    again = mcaplog.write_trace(trace, tmp_path / "again.mcap", summary={"ise": 1.25, "infeasible_samples": 3, "settle_s": None})
    assert again.read_bytes() == log_path.read_bytes()
    buf = io.BytesIO()
    with mcaplog.TraceLogWriter(buf) as log:
        log.add(trace, summary={"ise": 1.25, "infeasible_samples": 3, "settle_s": None})
    assert buf.getvalue() == log_path.read_bytes()


def test_metadata_attachment_crc_and_compression(trace: Trace, log_path: Path) -> None:
    import yaml

    with open(log_path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
        summary = reader.get_summary()
    assert meta["trapctl.log_format"] == {"version": "2", "writer": '"trapctl/0.1.0"', "trapctl.topic_prefix": ""}
    assert json.loads(meta["trapctl.spec"]["trajectory.radius"]) == trace.experiment.trajectory.radius
    assert meta["trapctl.summary"]["ise"] == "1.25" and meta["trapctl.summary"]["settle_s"] == "null"
    assert meta["trapctl.spec"]["trapctl.topic_prefix"] == ""
    (att,) = attachments
    assert (att.name, att.media_type, att.create_time, att.log_time) == ("spec.yaml", "application/yaml", 0, 0)
    assert parse_spec(yaml.safe_load(att.data)) == trace.experiment
    assert summary is not None and summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) >= 3  # about one chunk per simulated second (3 s here)
    with open(log_path, "rb") as f:
        ends = [r for r in StreamReader(f).records if isinstance(r, DataEnd)]
    assert len(ends) == 1 and ends[0].data_section_crc != 0


def test_log_info(trace: Trace, log_path: Path) -> None:
    info = mcaplog.log_info(log_path)
    n = len(trace)
    assert info["topics"]["/control"] == {"schema": "trapctl.Control", "messages": n}
    assert info["topics"]["/tf"] == {"schema": "foxglove.FrameTransforms", "messages": n}
    assert info["log_format"] == 2
    assert info["start_ns"] == 0 and info["end_ns"] == (n - 1) * 100_000_000
    assert info["messages"] == sum(t["messages"] for t in info["topics"].values())
    assert set(info["metadata"]) == {"trapctl.log_format", "trapctl.spec", "trapctl.summary"}
    assert info["attachments"] == ["spec.yaml"]


def test_several_traces_under_prefixes_in_one_file(tmp_path: Path) -> None:
    a = make_trace(1, name="a")
    b = make_trace(2, name="b", duration=2.0, controller={"variant": "c2"})
    path = tmp_path / "compare.mcap"
    with mcaplog.TraceLogWriter(path) as log:
        log.add_many([(a, "/c1"), (b, "/c2")], summaries=[{"ise": 1.0}, None])
    info = mcaplog.log_info(path)
    assert all(t.startswith(("/c1/", "/c2/")) for t in info["topics"])
    assert info["topics"]["/c2/control"]["messages"] == len(b)
    for trace, prefix in ((a, "/c1"), (b, "/c2")):
        back = mcaplog.read_trace(path, prefix)
        assert back.experiment == trace.experiment
        assert same_bits(back.x, trace.x) and same_bits(back.k_w, trace.k_w)
    frames: set[str] = set()
    last = -1
    for _s, channel, message, body in bodies(path, log_time_order=False):
        assert message.log_time >= last  # merged in time order
        last = message.log_time
        if channel.topic.endswith("/tf"):
            frames.update(tf["child_frame_id"] for tf in body["transforms"])
    assert frames == {"c1/base_link", "c1/reference", "c2/base_link", "c2/reference"}
    assert mcaplog.read_metadata(path, "trapctl.summary", "/c1") == {"ise": 1.0}
    assert mcaplog.read_metadata(path, "trapctl.summary", "/c2") is None
    with pytest.raises(LogError, match="no trapctl.spec metadata"):
        mcaplog.read_trace(path)  # no trace without a prefix in this file


@pytest.mark.parametrize("prefixes", [["/c1", "/c1"], ["c1"], ["/c1/"], ["/a b"]])
def test_bad_prefixes_are_refused(prefixes: list[str], tmp_path: Path) -> None:
    with pytest.raises(SpecError), mcaplog.TraceLogWriter(tmp_path / "x.mcap") as log:
        log.add_many([(make_trace(), p) for p in prefixes])


def test_non_finite_value_is_refused_and_file_still_finished(tmp_path: Path) -> None:
    good = make_trace()
    arrays = good.arrays()
    arrays["k_v"] = arrays["k_v"].copy()
    arrays["k_v"][5] = np.nan
    bad = Trace(experiment=good.experiment, **arrays)
    path = tmp_path / "nan.mcap"
    with pytest.raises(RunError, match=r"sample 5 .*non-finite.*/control"):
        mcaplog.write_trace(bad, path)
    with open(path, "rb") as f:  # finish() ran: the file is a valid, indexed MCAP
        assert make_reader(f).get_summary() is not None


@pytest.mark.parametrize(
    ("bad", "topic", "field"),
    [
        ({"x": [(7, np.nan)]}, "/robot/state", "x"),
        ({"v_ref": [(3, np.inf)]}, "/reference/state", "v"),
        ({"w_robot": [(0, -np.inf)]}, "/robot/state", "w"),
        # the earliest sample wins, whatever the order of the topics
        ({"x_ref": [(4, np.nan)], "k_w": [(2, np.nan)]}, "/control", "k_w"),
        ({"k_w": [(9, np.nan)], "y": [(6, np.inf)]}, "/robot/state", "y"),
    ],
)
def test_non_finite_value_names_sample_time_topic_and_field(
    bad: dict[str, list[tuple[int, float]]], topic: str, field: str, tmp_path: Path
) -> None:
    good = make_trace()
    arrays = good.arrays()
    for attr, cells in bad.items():
        arrays[attr] = arrays[attr].copy()
        for n, value in cells:
            arrays[attr][n] = value
    trace = Trace(experiment=good.experiment, **arrays)
    n = min(n for cells in bad.values() for n, _v in cells)
    path = tmp_path / "bad.mcap"
    with pytest.raises(RunError) as info, mcaplog.TraceLogWriter(path) as log:
        log.add(trace, "/c1")
    t = float(trace.t[n])
    assert f"synthetic: sample {n} (t = {t!r} s) has a non-finite value on /c1{topic} ({field} = " in str(info.value)
    with open(path, "rb") as f:  # finish() ran
        assert make_reader(f).get_summary() is not None


def robot_path_lines(path: Path) -> list[tuple[int, str, list[tuple[float, float]]]]:
    """(log time, entity id, points) of each /robot/path message, decoded from protobuf."""
    out = []
    for schema, _c, message in messages(path, topics=["/robot/path"]):
        (entity,) = proto_class(schema).FromString(message.data).entities
        (line,) = entity.lines
        out.append((message.log_time, entity.id, [(p.x, p.y) for p in line.points]))
    return out


def test_robot_path_costs_the_same_each_second_and_ends_whole(tmp_path: Path) -> None:
    """The trail is O(1) per sample: each second's segment carries the points since the last
    one (every 0.5 s and the robot's pose at its end), the segments chain from the start to the
    robot, and the last message is the whole trail, thinned evenly to a bounded size."""
    from trapctl.closedloop import simulate

    exp = parse_spec({"name": "long", "duration": 400.0, "trajectory": {"type": "circle"},
                      "robot": {"model": "kinematic"}})
    trace = simulate(exp)
    path = mcaplog.write_trace(trace, tmp_path / "long.mcap")
    xy = list(zip(trace.x.tolist(), trace.y.tolist()))
    *segments, (t_end, whole_id, whole) = robot_path_lines(path)
    assert len(segments) == 399 and whole_id == "robot_path" and t_end == 4000 * 100_000_000
    chained = [xy[0]]
    for k, (t_ns, entity_id, points) in enumerate(segments, start=1):
        assert entity_id == f"robot_path/{k}" and t_ns == k * 1_000_000_000
        assert points == [xy[n] for n in range(10 * (k - 1), 10 * k + 1, 5)]  # 0.5 s apart, joined
        assert points[0] == chained[-1]
        chained += points[1:]
    assert chained == xy[:3991:5]  # every 0.5 s from the start to the robot at t = 399 s
    cap = mcaplog.writer._TRAIL_MAX_POSES
    # 4001 samples: a point every 0.5 s is 801 > cap, every 1 s 401: the last sample is one of them.
    assert whole == xy[::10] and len(whole) <= cap


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all", b"\x89MCAP0\r\n garbage"])
def test_unreadable_files_raise_log_error(content: bytes, tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError, match="bad.mcap"):
        mcaplog.read_trace(path)
    with pytest.raises(LogError, match="bad.mcap"):
        mcaplog.log_info(path)


def test_missing_file_raises_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="file not found"):
        mcaplog.read_trace(tmp_path / "nope.mcap")


def test_mcap_without_trapctl_records_raises_log_error(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    with pytest.raises(LogError, match="not a trapctl log"):
        mcaplog.read_trace(path)


def test_truncated_log_is_reported(trace: Trace, log_path: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_path.read_bytes()[: log_path.stat().st_size // 2])
    with pytest.raises(LogError):
        mcaplog.read_trace(cut)


def test_log_info_scans_a_log_without_summary_section(tmp_path: Path) -> None:
    from mcap.writer import IndexType, Writer

    path = tmp_path / "nosummary.mcap"
    with open(path, "wb") as f:
        w = Writer(f, index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                   use_statistics=False, use_summary_offsets=False)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/a", "json", sid)
        for n in range(3):
            w.add_message(cid, log_time=n * 10, data=b"{}", publish_time=n * 10)
        w.finish()
    info = mcaplog.log_info(path)
    assert info["topics"] == {"/a": {"schema": "s", "messages": 3}}
    assert (info["messages"], info["start_ns"], info["end_ns"]) == (3, 0, 20)


# --- log formats: the logs of the previous writer stay readable (issue 16) ----------------------


def format_1_trace() -> Trace:
    """The format-1 log's Trace read with the mcap library and json alone: each JSON field of
    /robot/state, /reference/state and /control at its message's ``sequence`` (format 1's
    sample index), the experiment from the trapctl.spec metadata."""
    from trapctl.trace import TRACE_ARRAYS as names

    fields = {
        "/robot/state": {"t": "t", "x": "x", "y": "y", "theta": "theta", "v": "v_robot", "w": "w_robot",
                         "x_meas": "x_meas", "y_meas": "y_meas", "theta_meas": "theta_meas"},
        "/reference/state": {"x": "x_ref", "y": "y_ref", "theta": "theta_ref", "v": "v_ref", "w": "w_ref"},
        "/control": {k: k for k in ("v_cmd", "w_cmd", "v", "w", "k_v", "k_w", "theta_ez", "feasible",
                                    "clipped", "iterations")},
    }
    with open(FORMAT_1_LOG, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        spec: dict[str, Any] = {}
        for key, text in meta["trapctl.spec"].items():
            if key != "trapctl.topic_prefix":
                node = spec
                *parents, last = key.split(".")
                for k in parents:
                    node = node.setdefault(k, {})
                node[last] = json.loads(text)
        exp = parse_spec(spec)
        n = exp.n_samples + 1
        cols: dict[str, list[Any]] = {attr: [None] * n for f in fields.values() for attr in f.values()}
        for _s, channel, message in reader.iter_messages(topics=list(fields)):
            body = json.loads(message.data)
            for key, attr in fields[channel.topic].items():
                cols[attr][message.sequence] = body[key]
    arrays = {attr: np.array(v) for attr, v in cols.items()}
    arrays["solve_time"] = np.zeros(n)
    arrays["solver_failure"] = np.zeros(n, dtype=bool)  # not in format 1: no failure
    return Trace(experiment=exp, **{k: arrays[k] for k in names})


def test_a_format_1_log_reads_back_as_an_independent_reader_reads_it() -> None:
    """The JSON-only log of the previous writer: read_trace equals, bit for bit, what the mcap
    library and json read from it (by format 1's rules: sample = sequence)."""
    assert mcaplog.log_format(FORMAT_1_LOG) == 1
    info = mcaplog.log_info(FORMAT_1_LOG)
    assert info["log_format"] == 1 and info["topics"]["/tf"]["schema"] == "foxglove.FrameTransform"
    back, truth = mcaplog.read_trace(FORMAT_1_LOG), format_1_trace()
    assert back.experiment == truth.experiment and len(back) == 31
    for name in TRACE_ARRAYS:
        assert same_bits(getattr(back, name), getattr(truth, name)), name


def test_read_messages_gives_the_same_shapes_in_both_formats(tmp_path: Path) -> None:
    """trapctl's own decoder (read_messages): a format-2 pose decodes to the same fields as the
    format-1 JSON, and to the values an independent decode of the same file gives."""
    from trapctl.closedloop import simulate

    old = {t: body for t, _lt, body in mcaplog.read_messages(FORMAT_1_LOG, topics=["/robot/pose"])}
    path = mcaplog.write_trace(simulate(mcaplog.read_trace(FORMAT_1_LOG).experiment), tmp_path / "new.mcap")
    new = list(mcaplog.read_messages(path))
    by_topic = {t: body for t, _lt, body in new}
    assert set(by_topic["/robot/pose"]) == set(old["/robot/pose"]) == {"timestamp", "frame_id", "pose"}
    assert set(by_topic["/robot/pose"]["pose"]["orientation"]) == {"x", "y", "z", "w"}
    independent = [decode(s, c, m) for s, c, m in messages(path)]
    assert [body for _t, _lt, body in new] == independent
    assert [lt for _t, lt, _b in new] == [m.log_time for _s, _c, m in messages(path)]


def test_a_log_from_a_newer_trapctl_is_refused_with_the_fix(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "future.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("trapctl.log_format", {"version": "99", "trapctl.topic_prefix": ""})
        w.finish()
    with pytest.raises(LogError, match=r"future.mcap: log format 99, newer than this trapctl reads \(up to 2\); upgrade"):
        mcaplog.read_trace(path)
    with pytest.raises(LogError, match="log format 99"):
        mcaplog.log_info(path)


class FailingStream(io.BytesIO):
    """A stream whose writes fail past ``limit`` bytes, like a full disk."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit = limit

    def write(self, data: Any) -> int:
        if self.tell() + len(data) > self.limit:
            raise OSError(28, "No space left on device")
        return super().write(data)


@pytest.mark.parametrize("limit", [10, 5_000, 40_000])
def test_a_failing_write_is_an_output_error_in_the_os_words(trace: Trace, limit: int) -> None:
    with pytest.raises(OutputError, match=r"log stream: cannot write the log \(No space left on device\)"):
        with mcaplog.TraceLogWriter(FailingStream(limit)) as log:
            log.add(trace)


def test_inspect_and_compare_read_both_formats(tmp_path: Path) -> None:
    """`trapctl inspect` recomputes the summary from a format-1 run folder and from a new one
    of the same spec, equal to summary.json; `compare RUN…` takes both and writes compare.mcap
    (format 2, one prefix each) holding the two runs. (The format-1 folder's summary.json is
    this trapctl's summary of the trace an independent reader reads from its log, so that a
    change of the metrics or the solver since the log was written is no reading error.)"""
    import shutil

    from typer.testing import CliRunner

    from trapctl.cli import app
    from trapctl.compare import compare_runs
    from trapctl.runs import build_summary, run_experiment

    old = tmp_path / "old"
    old.mkdir()
    shutil.copy(FORMAT_1_LOG, old / "run.mcap")
    truth = format_1_trace()  # read without trapctl's reader
    (old / "summary.json").write_text(json.dumps(build_summary(truth)))
    new = run_experiment(truth.experiment, out=tmp_path / "new").path
    for folder, version in ((old, 1), (new, 2)):
        r = CliRunner().invoke(app, ["inspect", str(folder), "--json"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        assert doc["log"]["log_format"] == version and doc["mismatches"] == []
        assert doc["stored_source"] == str(folder / "summary.json")
        assert doc["recomputed"]["ise"] == json.loads((folder / "summary.json").read_text())["ise"]
        r = CliRunner().invoke(app, ["inspect", str(folder)])
        assert r.exit_code == 0 and f"log format {version}" in r.stdout, r.output
    cmp = compare_runs([old, new], out=tmp_path / "cmp", figures=False)
    log = cmp.path / "compare.mcap"
    assert mcaplog.log_format(log) == 2
    for prefix, folder in (("/c1", old), ("/c1-2", new)):
        a, b = mcaplog.read_trace(log, prefix), mcaplog.read_trace(folder / "run.mcap")
        for name in TRACE_ARRAYS:
            assert same_bits(getattr(a, name), getattr(b, name)), (prefix, name)
    assert sorted(row["ise"] for row in cmp.rows) == sorted(json.loads((f / "summary.json").read_text())["ise"] for f in (old, new))


class InterruptedStream(io.BytesIO):
    """A stream whose writes past ``limit`` bytes meet a Ctrl-C (as a signal landing while the
    SDK's writer is inside its Python callback)."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit = limit

    def write(self, data: Any) -> int:
        if self.tell() + len(data) > self.limit:
            raise KeyboardInterrupt
        return super().write(data)


@pytest.mark.parametrize("limit", [10, 5_000, 40_000])
def test_ctrl_c_inside_the_writer_stays_an_interrupt(trace: Trace, limit: int) -> None:
    with pytest.raises(KeyboardInterrupt):
        with mcaplog.TraceLogWriter(InterruptedStream(limit)) as log:
            log.add(trace)


def test_writers_leave_nothing_behind_in_the_sdk(trace: Trace, tmp_path: Path) -> None:
    """The SDK keeps every generic channel in a module-level registry; a writer releases its
    own, so a process that writes thousands of logs does not grow (about 7 kB per log)."""
    import foxglove.channel

    registry = foxglove.channel._channels_by_id
    before = dict(registry)
    for k in range(3):
        mcaplog.write_trace(trace, tmp_path / f"{k}.mcap")
    with pytest.raises(OutputError), mcaplog.TraceLogWriter(FailingStream(5_000)) as log:
        log.add(trace)
    assert registry == before


# --- solver failures (issue 10): logged, read back, and absent from older logs -----------------


def _solver_failure_trace() -> Trace:
    """A real C1 run with a few samples marked as solver failures."""
    import dataclasses

    from trapctl.closedloop import simulate

    exp = parse_spec({"name": "sf", "duration": 2.0, "controller": {"variant": "c1"}})
    tr = simulate(exp)
    flags = np.zeros(len(tr), dtype=bool)
    flags[[3, 4, 11]] = True
    return dataclasses.replace(tr, solver_failure=flags)


def test_solver_failures_recomputed_from_the_log_equal_summary_json(tmp_path: Path) -> None:
    from trapctl.runs import LOG_FILE, SUMMARY_FILE, build_summary, write_run

    tr = _solver_failure_trace()
    summary = write_run(tmp_path, tr)
    assert summary["solver_failures"] == 3
    stored = json.loads((tmp_path / SUMMARY_FILE).read_text("utf-8"))
    back = mcaplog.read_trace(tmp_path / LOG_FILE)
    assert same_bits(back.solver_failure, tr.solver_failure)
    assert build_summary(back) == stored  # what `trapctl inspect` compares
    events = [body["message"] for _s, _c, _m, body in bodies(tmp_path / LOG_FILE, topics=["/log"])]
    assert sum(e.startswith("solver failure at t = ") for e in events) == 3
    assert events[-1].endswith(", 3 solver failures")


def test_a_log_without_the_solver_failure_field_reads_as_no_failure(tmp_path: Path) -> None:
    """Logs written before the field existed: rebuilt here with the mcap library alone, the
    /control schema and messages without ``solver_failure``."""
    from mcap.writer import CompressionType, Writer

    tr = _solver_failure_trace()
    new = tmp_path / "new.mcap"
    mcaplog.write_trace(tr, new)
    old = tmp_path / "old.mcap"
    with open(new, "rb") as f_in, open(old, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out, compression=CompressionType.ZSTD)
        w.start()
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                data = bytes(schema.data)
                if schema.name == "trapctl.Control":
                    doc = json.loads(data)
                    del doc["properties"]["solver_failure"]
                    doc["required"].remove("solver_failure")
                    data = json.dumps(doc).encode()
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                             schema_ids[schema.id], dict(channel.metadata))
            body = message.data
            if channel.topic == "/control":
                obj = json.loads(body)
                del obj["solver_failure"]
                body = json.dumps(obj).encode()
            w.add_message(channel_ids[channel.id], message.log_time, body, message.publish_time, message.sequence)
        for record in reader.iter_metadata():
            w.add_metadata(record.name, dict(record.metadata))
        w.finish()
    with open(old, "rb") as f:
        assert all("solver_failure" not in json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=["/control"]))
    back = mcaplog.read_trace(old)
    assert not back.solver_failure.any()
    for name in TRACE_ARRAYS:
        if name not in ("solver_failure", "solve_time"):
            assert same_bits(getattr(back, name), getattr(tr, name)), name


# --- damaged logs: every reader checks the CRCs (issue 29) ----------------------------------------
#
# A real run's log, damaged one bit at a time. Where the chunks and the summary are comes from
# the mcap library alone (the summary's chunk indexes, the footer), and a flip that still
# decompresses is found with zstandard alone: each is what a reader that skips the CRCs reads
# silently, as a slightly different run.


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import paper_experiment

    from trapctl.runs import run_experiment

    folder = run_experiment(paper_experiment("square", duration=20.0), out=tmp_path_factory.mktemp("real") / "o").path
    return folder / "run.mcap"


def chunk_spans(log: Path) -> list[tuple[int, int]]:
    """(first byte, end) of every chunk record, in file order, from the summary's chunk indexes."""
    with open(log, "rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in indexes)


def summary_span(log: Path) -> tuple[int, int]:
    """(first byte of the summary section, first byte of the footer record), from the footer."""
    from mcap.records import Footer

    with open(log, "rb") as f:
        footer = next(r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Footer))
    return footer.summary_start, log.stat().st_size - 8 - 29  # footer: opcode, length, 8 + 8 + 4 bytes


def chunk_fields(raw: bytes, start: int) -> tuple[int, int]:
    """(offset of the stored uncompressed CRC, offset of the compressed data) of the chunk record at
    ``start`` (MCAP spec: opcode, length, start time, end time, uncompressed size, CRC,
    compression string, data length, data)."""
    import struct

    crc_at = start + 1 + 8 + 8 + 8 + 8
    (name_length,) = struct.unpack_from("<I", raw, crc_at + 4)
    return crc_at, crc_at + 4 + 4 + name_length + 8


def silent_flip(raw: bytes, start: int, end: int) -> int:
    """A byte inside the zstd data of the chunk at ``start`` whose flip still decompresses, to as
    many bytes, differing only where a digit became another digit: a number read wrong."""
    import zstandard

    _crc_at, data_at = chunk_fields(raw, start)
    data = raw[data_at:end]
    clean = zstandard.ZstdDecompressor().decompressobj().decompress(data)
    for i in range(len(data) - 1, 0, -1):
        for bit in (0x01, 0x02, 0x04):
            bad = bytearray(data)
            bad[i] ^= bit
            try:
                out = zstandard.ZstdDecompressor().decompressobj().decompress(bytes(bad))
            except zstandard.ZstdError:
                continue
            diff = [k for k in range(min(len(out), len(clean))) if out[k] != clean[k]]
            if len(out) == len(clean) and diff and all(chr(out[k]).isdigit() and chr(clean[k]).isdigit() for k in diff):
                return data_at + i
    raise AssertionError("no silent flip in this chunk")


def flipped(raw: bytes, at: int, folder: Path, bit: int = 0x01) -> Path:
    path = folder / "run.mcap"
    data = bytearray(raw)
    data[at] ^= bit
    path.write_bytes(bytes(data))
    return path


def _readers() -> dict[str, Any]:
    from trapctl.viewers import channels, layout

    return {
        "read_trace": mcaplog.read_trace,
        "log_info": mcaplog.log_info,
        "log_prefixes": mcaplog.log_prefixes,
        "read_metadata": lambda p: mcaplog.read_metadata(p, mcaplog.SPEC_METADATA),
        "read_messages": lambda p: list(mcaplog.read_messages(p)),
        "log_channels": channels.log_channels,
        "log_messages": lambda p: list(channels.log_messages(p)),
        "log_layout_inputs": layout.log_layout_inputs,
    }


def test_a_flip_in_any_chunk_is_refused_by_every_reader_naming_the_chunk(run_log: Path, tmp_path: Path) -> None:
    raw = run_log.read_bytes()
    spans = chunk_spans(run_log)
    assert len(spans) >= 20
    readers = _readers()
    for k, (start, end) in enumerate(spans, 1):
        crc_at, data_at = chunk_fields(raw, start)
        named = f"chunk {k} of {len(spans)} (at byte {start})"
        for at in (crc_at, start + 9, (data_at + end) // 2, end - 1):  # the stored CRC, a time, the data
            path = flipped(raw, at, tmp_path)
            every = k in (1, len(spans) // 2, len(spans))
            for name, read in readers.items() if every else [("log_info", mcaplog.log_info)]:
                with pytest.raises(LogError) as err:
                    read(path)
                assert str(err.value).startswith(f"{path}: ") and named in str(err.value), (name, at, err.value)


def test_a_flip_in_the_summary_section_or_outside_the_chunks_is_refused(run_log: Path, tmp_path: Path) -> None:
    raw = run_log.read_bytes()
    first, footer = summary_span(run_log)
    spans = chunk_spans(run_log)
    for at in [*range(first, footer, max(1, (footer - first) // 40)), footer - 1, footer + 25]:  # ..., the stored CRC
        path = flipped(raw, at, tmp_path)
        for name, read in _readers().items():
            with pytest.raises(LogError, match="its summary section .* fails its checksum") as err:
                read(path)
            assert str(err.value).startswith(f"{path}: "), (name, at)
    # The header, and the metadata before the first chunk: no chunk is to blame.
    for at in (9, 20, spans[0][0] - 1):
        path = flipped(raw, at, tmp_path)
        with pytest.raises(LogError, match="its data section fails its checksum outside its chunks"):
            mcaplog.read_trace(path)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_a_flipped_bit_anywhere_is_refused(run_log: Path, tmp_path: Path, where: float, bit: int) -> None:
    raw = run_log.read_bytes()
    path = flipped(raw, int(where * len(raw)), tmp_path, 1 << bit)
    for read in (mcaplog.log_info, mcaplog.read_trace):
        with pytest.raises(LogError, match=f"^{re.escape(str(path))}: "):
            read(path)


def test_a_clean_run_log_reads_the_bits_an_independent_reader_reads(run_log: Path) -> None:
    """The checks change nothing for an intact log: read_trace equals what the mcap library
    (checking the chunk CRCs itself) and json read from it, at sample log_time // T0_ns."""
    back = mcaplog.read_trace(run_log)
    t0_ns = round(back.experiment.sample_time * 1e9)
    fields = {"/robot/state": mcaplog.ROBOT_STATE_FIELDS, "/reference/state": mcaplog.REFERENCE_STATE_FIELDS,
              "/control": mcaplog.CONTROL_FIELDS}
    with open(run_log, "rb") as f:
        for _s, channel, message in make_reader(f, validate_crcs=True).iter_messages(topics=list(fields)):
            body = json.loads(message.data)
            n = message.log_time // t0_ns
            for key, attr, _t, _d in fields[channel.topic]:
                value = getattr(back, attr)[n]
                assert value == body[key] and math.copysign(1, value) == math.copysign(1, body[key]), (channel.topic, key, n)
    assert mcaplog.log_info(run_log)["messages"] > 0


@pytest.mark.slow
def test_inspect_compare_and_plot_refuse_the_flips_a_crc_catches(run_log: Path, tmp_path: Path) -> None:
    """The flips that read silently without the CRCs (the stored CRC itself, a digit of the
    compressed data): each command exits 2 with one line naming the file and the chunk, and
    writes nothing."""
    import shutil

    from conftest import in_process

    raw = run_log.read_bytes()
    spans = chunk_spans(run_log)
    for k in (1, len(spans) // 2, len(spans)):
        start, end = spans[k - 1]
        for at in (chunk_fields(raw, start)[0], silent_flip(raw, start, end)):
            work = tmp_path / f"{k}-{at}"
            shutil.copytree(run_log.parent, work / "o")
            flipped(raw, at, work / "o")
            before = sorted(p.name for p in (work / "o").iterdir())
            for command in (["inspect", "o"], ["compare", "o", "--no-plots", "--out", "cmp"], ["plot", "o"]):
                code, _out, err = in_process(command, work)
                lines = err.strip().splitlines()
                assert code == 2 and len(lines) == 1, (command, at, err)
                assert "o/run.mcap: the MCAP log is damaged" in lines[0], (command, lines)
                assert f"chunk {k} of {len(spans)} (at byte {start})" in lines[0], (command, lines)
            assert sorted(p.name for p in work.iterdir()) == ["o"]
            assert sorted(p.name for p in (work / "o").iterdir()) == before


@pytest.mark.slow
def test_every_byte_of_a_short_run_log_is_covered_by_a_check(tmp_path: Path) -> None:
    """Exhaustive (~2 min): a flip of any one byte of a real 2 s run's log (the bit turning
    with the position) is refused, none reads as a run."""
    from conftest import paper_experiment

    from trapctl.runs import run_experiment

    log = run_experiment(paper_experiment("square", duration=2.0), out=tmp_path / "o").path / "run.mcap"
    raw = log.read_bytes()
    read = []
    for at in range(len(raw)):
        path = flipped(raw, at, tmp_path, 1 << (at % 8))
        try:
            mcaplog.log_info(path)
        except LogError as exc:
            assert str(exc).startswith(f"{path}: "), exc
        else:
            read.append(at)
    assert read == []
