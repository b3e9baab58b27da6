"""The log's topic and frame names (docs/architecture.md#mcap-log), in one place.

Plain strings and no imports, so that what needs only the names (the Foxglove layout, which
`trapctl layout` builds without numpy) shares them with the writer in :mod:`trapctl.mcaplog`
instead of copying them. A comparison log puts a prefix before each (``/c1/control``).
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
    "WORLD_FRAME",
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
WORLD_FRAME = "world"
