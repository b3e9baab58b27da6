"""The log format's names and schemas (docs/architecture.md#mcap-log): what a writer writes and a
reader expects, in one place.

The schema of each topic (:data:`TOPIC_SCHEMAS`; the topic names themselves are
:mod:`trapctl.topics`), the JSON Schemas of trapctl's own types (:func:`schema_for`, from the
field tables), the metadata record names, the encodings, the format version, and the rule
that times a sample (:func:`ns_of`).
"""

from __future__ import annotations

from functools import cache
from typing import Any

from trapctl.errors import SpecError
from trapctl.topics import (
    CONTROL,
    LOG,
    PHYSICS_FIELDS,
    REFERENCE_PATH,
    REFERENCE_POSE,
    REFERENCE_STATE,
    ROBOT_BODY,
    ROBOT_PATH,
    ROBOT_PHYSICS,
    ROBOT_POSE,
    ROBOT_STATE,
    TF,
    TRACKING_ERROR,
)

__all__ = [
    "FRAME_TRANSFORMS",
    "POSE_IN_FRAME",
    "SCENE_UPDATE",
    "FOXGLOVE_LOG",
    "FOXGLOVE_SCHEMAS",
    "ROBOT_STATE_SCHEMA",
    "REFERENCE_STATE_SCHEMA",
    "CONTROL_SCHEMA",
    "TRACKING_ERROR_SCHEMA",
    "TOPIC_SCHEMAS",
    "ROBOT_PHYSICS_SCHEMA",
    "PHYSICS_TOPIC_SCHEMAS",
    "SPEC_METADATA",
    "SUMMARY_METADATA",
    "PREFIX_KEY",
    "LOG_FORMAT_METADATA",
    "LOG_FORMAT",
    "MESSAGE_ENCODING",
    "SCHEMA_ENCODING",
    "PROFILE",
    "ROBOT_STATE_FIELDS",
    "REFERENCE_STATE_FIELDS",
    "CONTROL_FIELDS",
    "TRACKING_ERROR_FIELDS",
    "JSON_TYPES",
    "schema_for",
    "ns_of",
]

# --- names: schemas, metadata, encodings (topic names: trapctl.topics) -------------------------

FRAME_TRANSFORMS = "foxglove.FrameTransforms"
POSE_IN_FRAME = "foxglove.PoseInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"
FOXGLOVE_LOG = "foxglove.Log"
FOXGLOVE_SCHEMAS = (FRAME_TRANSFORMS, POSE_IN_FRAME, SCENE_UPDATE, FOXGLOVE_LOG)

ROBOT_STATE_SCHEMA = "trapctl.RobotState"
REFERENCE_STATE_SCHEMA = "trapctl.ReferenceState"
CONTROL_SCHEMA = "trapctl.Control"
TRACKING_ERROR_SCHEMA = "trapctl.TrackingError"

TOPIC_SCHEMAS: dict[str, str] = {
    TF: FRAME_TRANSFORMS,
    ROBOT_POSE: POSE_IN_FRAME,
    REFERENCE_POSE: POSE_IN_FRAME,
    REFERENCE_PATH: SCENE_UPDATE,
    ROBOT_BODY: SCENE_UPDATE,
    ROBOT_PATH: SCENE_UPDATE,
    ROBOT_STATE: ROBOT_STATE_SCHEMA,
    REFERENCE_STATE: REFERENCE_STATE_SCHEMA,
    CONTROL: CONTROL_SCHEMA,
    TRACKING_ERROR: TRACKING_ERROR_SCHEMA,
    LOG: FOXGLOVE_LOG,
}
"""Every topic (before the prefix) and the name of its schema."""

ROBOT_PHYSICS_SCHEMA = "trapctl.RobotPhysics"
PHYSICS_TOPIC_SCHEMAS: dict[str, str] = {ROBOT_PHYSICS: ROBOT_PHYSICS_SCHEMA}
"""The topics a physics plant's log adds to :data:`TOPIC_SCHEMAS` (wheel speeds, slip, contact
forces: :data:`trapctl.physics.PHYSICS_FIELDS`)."""

SPEC_METADATA = "trapctl.spec"
SUMMARY_METADATA = "trapctl.summary"
PREFIX_KEY = "trapctl.topic_prefix"  # in every trapctl metadata record: which prefix it describes
LOG_FORMAT_METADATA = "trapctl.log_format"  # {"version": LOG_FORMAT, "writer": "trapctl/x.y.z"}
LOG_FORMAT = 2
"""The log format this version writes (see :mod:`trapctl.mcaplog`); 1 = no such record."""
MESSAGE_ENCODING = "json"  # our own topics; the Foxglove types are protobuf (the SDK's encoding)
SCHEMA_ENCODING = "jsonschema"
PROFILE = ""  # not a ROS log: no profile

# --- custom schemas: field -> (Trace attribute, JSON type, description with unit) -----------

_FieldTable = tuple[tuple[str, str, str, str], ...]

ROBOT_STATE_FIELDS: _FieldTable = (
    ("t", "t", "number", "simulated time n*T0, s"),
    ("x", "x", "number", "true robot position x, m"),
    ("y", "y", "number", "true robot position y, m"),
    ("theta", "theta", "number", "true robot heading, integrated (not wrapped), rad"),
    ("v", "v_robot", "number", "achieved linear velocity V, m/s"),
    ("w", "w_robot", "number", "achieved angular velocity W, rad/s"),
    ("x_meas", "x_meas", "number", "measured x the controller saw (odometry), m"),
    ("y_meas", "y_meas", "number", "measured y the controller saw (odometry), m"),
    ("theta_meas", "theta_meas", "number", "measured heading the controller saw, rad"),
)
REFERENCE_STATE_FIELDS: _FieldTable = (
    ("x", "x_ref", "number", "reference position x_ref, m"),
    ("y", "y_ref", "number", "reference position y_ref, m"),
    ("theta", "theta_ref", "number", "reference heading theta_ref, unwrapped, rad"),
    ("v", "v_ref", "number", "reference speed V_ref, m/s"),
    ("w", "w_ref", "number", "reference angular velocity W_ref, rad/s"),
)
CONTROL_FIELDS: _FieldTable = (
    ("v_cmd", "v_cmd", "number", "V computed by the controller before clipping (eq. 12), m/s"),
    ("w_cmd", "w_cmd", "number", "W computed by the controller before clipping (eq. 12), rad/s"),
    ("v", "v", "number", "V applied to the robot after clipping to |V| <= v_max, m/s"),
    ("w", "w", "number", "W applied to the robot after clipping to |W| <= w_max, rad/s"),
    ("k_v", "k_v", "number", "position gain k_v used at this sample"),
    ("k_w", "k_w", "number", "heading gain k_w used at this sample"),
    ("theta_ez", "theta_ez", "number", "theta_ez,n+1 computed at this sample (eq. 7/24), rad"),
    ("feasible", "feasible", "boolean", "the gain NLP had a feasible point"),
    ("clipped", "clipped", "boolean", "the command was clipped to the limits"),
    ("iterations", "iterations", "integer", "solver iterations at this sample"),
    (
        "solver_failure",
        "solver_failure",
        "boolean",
        "the solver found no feasible point although the exact solver exhibits one (not infeasible)",
    ),
)
TRACKING_ERROR_FIELDS: _FieldTable = (
    ("e_x", "e_x", "number", "x_ref - x, m"),
    ("e_y", "e_y", "number", "y_ref - y, m"),
    ("e_theta", "e_theta", "number", "theta_ref - theta wrapped to (-pi, pi], rad"),
    ("e_norm", "e_norm", "number", "|e| = (e_x^2 + e_y^2)^(1/2), m"),
)
# trapctl's own (JSON) types: schema name -> (topic, description, fields), in log order.
JSON_TYPES: dict[str, tuple[str, str, _FieldTable]] = {
    ROBOT_STATE_SCHEMA: (ROBOT_STATE, "Robot state at a sample", ROBOT_STATE_FIELDS),
    REFERENCE_STATE_SCHEMA: (REFERENCE_STATE, "Reference state at a sample", REFERENCE_STATE_FIELDS),
    CONTROL_SCHEMA: (CONTROL, "Controller output at a sample", CONTROL_FIELDS),
    TRACKING_ERROR_SCHEMA: (TRACKING_ERROR, "Tracking error at a sample (Remark 1)", TRACKING_ERROR_FIELDS),
}

_TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
    "description": "simulated time of the sample (equals the message log time)",
}


def _custom_schema(name: str, description: str, table: _FieldTable) -> dict[str, Any]:
    props: dict[str, Any] = {"timestamp": _TIME_SCHEMA}
    for fname, _attr, jtype, desc in table:
        props[fname] = {"type": jtype, "description": desc}
    return {
        "title": name,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


@cache
def schema_for(name: str) -> dict[str, Any]:
    """The JSON Schema embedded in the log under ``name`` (a trapctl type; the Foxglove types
    are protobuf, their schemas come from the SDK)."""
    if name in JSON_TYPES:
        _topic, desc, table = JSON_TYPES[name]
        return _custom_schema(name, desc, table)
    if name == ROBOT_PHYSICS_SCHEMA:
        table = tuple((field, field, "number", desc) for field, desc in PHYSICS_FIELDS)
        return _custom_schema(name, "What the physics plant adds at a sample: wheels, slip, contact forces", table)
    raise KeyError(name)


def ns_of(sample_time: float) -> int:
    """T0 in integer nanoseconds, ``round(T0 * 1e9)``; sample n is logged at ``n * T0_ns``."""
    t0_ns = round(sample_time * 1e9)
    if t0_ns <= 0:
        raise SpecError(f"sample_time {sample_time!r} s is below 1 ns; the log cannot time it")
    return t0_ns
