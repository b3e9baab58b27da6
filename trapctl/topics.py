"""The log's topic and frame names (docs/architecture.md#mcap-log), in one place.

Plain strings and no imports (the physics topic's field table too), so that what needs only
the names (the Foxglove layout, which `trapctl layout` builds without numpy) shares them with
the writer in :mod:`trapctl.mcaplog` instead of copying them. A comparison log puts a prefix
before each (``/c1/control``).
"""

from __future__ import annotations

__all__ = [
    "TF",
    "ROBOT_POSE",
    "REFERENCE_POSE",
    "REFERENCE_PATH",
    "ROBOT_BODY",
    "ROBOT_PATH",
    "ROBOT_STATE",
    "REFERENCE_STATE",
    "CONTROL",
    "TRACKING_ERROR",
    "LOG",
    "ROBOT_PHYSICS",
    "WORLD_FRAME",
    "WHEELS",
    "PHYSICS_FIELDS",
]

TF = "/tf"
ROBOT_POSE = "/robot/pose"
REFERENCE_POSE = "/reference/pose"
REFERENCE_PATH = "/reference/path"
ROBOT_BODY = "/robot/body"
ROBOT_PATH = "/robot/path"
ROBOT_STATE = "/robot/state"
REFERENCE_STATE = "/reference/state"
CONTROL = "/control"
TRACKING_ERROR = "/tracking/error"
LOG = "/log"
ROBOT_PHYSICS = "/robot/physics"  # a physics plant's logs only (robot.model: mujoco)
WORLD_FRAME = "world"

#: A physics plant's wheels, in the order of its actuators and of every per-wheel field.
WHEELS = ("front_left", "rear_left", "front_right", "rear_right")

#: What the plant adds per sample, in the log's order: (name, description with unit).
PHYSICS_FIELDS: tuple[tuple[str, str], ...] = (
    *((f"omega_{w}", f"{w.replace('_', ' ')} wheel speed, rad/s") for w in WHEELS),
    ("omega_cmd_left", "left wheels' speed set over the last sample (v_l / r), rad/s"),
    ("omega_cmd_right", "right wheels' speed set over the last sample (v_r / r), rad/s"),
    ("slip_left", "left wheels' mean rim speed minus the ground speed of the base at the left wheels, m/s"),
    ("slip_right", "right wheels' mean rim speed minus the ground speed of the base at the right wheels, m/s"),
    ("v_lateral", "sideways speed of the base (body frame, + to the left), m/s"),
    *((f"normal_{w}", f"{w.replace('_', ' ')} tyre's normal contact force, N") for w in WHEELS),
    *((f"friction_{w}", f"{w.replace('_', ' ')} tyre's friction force in the ground plane, N") for w in WHEELS),
    *((f"torque_{w}", f"{w.replace('_', ' ')} wheel's motor torque, N m") for w in WHEELS),
    ("z", "height of the wheels' axis line above the ground, m (the wheel radius on undeformed tyres)"),
    ("roll", "roll of the base, rad"),
    ("pitch", "pitch of the base, rad"),
)
