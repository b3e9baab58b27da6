"""The Foxglove layout that opens a trapctl log in the paper's view.

The layout is the JSON document that Foxglove's **Layouts → Import from file…** reads (the
format the app exports): ``configById`` maps each panel id, ``"<panel type>!<suffix>"``, to
its configuration; ``layout`` is the mosaic tree that places the panels (a panel id, or
``{"first", "second", "direction", "splitPercentage"}``); ``globalVariables``, ``userNodes``
(user scripts) and ``playbackConfig`` complete it. Panel types as the app names them: ``3D``,
``Plot``, ``RosOut`` (the Log panel's legacy name) and ``Tab``. Panel config fields follow the
Foxglove SDK's own layout definitions (``foxglove.layouts``: ``followTf``, ``cameraState``,
``topics`` for the 3D panel; ``paths`` of ``{value, label, enabled, timestampMethod}`` for the
Plot panel, where a path that is a plain number draws a horizontal reference line;
``topicToRender``, ``minLogLevel`` for the Log panel). The SDK's own ``Layout`` class writes a
different, newer document (``{"version": 1, "content": …}``) meant for its notebook viewer,
which the app's import does not read, so this module writes plain dicts and needs no SDK.

Content: a 3D panel in frame ``world`` (reference path, robot body, trail, poses, frames);
plots of V (commanded, applied, achieved, reference) and W with ±v_max and ±w_max as reference
lines; the gains k_v and k_w; the error norm and e_θ; a Log panel. For a comparison log, one
series per controller prefix and one Log tab per prefix.

Every message path names a topic and a field the log really holds; tests/test_layout.py checks
this against a real log, because a typo in a layout is silent in the app.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from trapctl.errors import LogError, SpecError
from trapctl.topics import (  # noqa: F401 - topic names before the prefix (trapctl.topics imports nothing)
    CONTROL,
    LOG,
    REFERENCE_PATH,
    REFERENCE_POSE,
    REFERENCE_STATE,
    ROBOT_BODY,
    ROBOT_PATH,
    ROBOT_POSE,
    ROBOT_STATE,
    TF,
    TRACKING_ERROR,
    WORLD_FRAME,
)

__all__ = [
    "SHIPPED_LAYOUT",
    "DEFAULT_V_MAX",
    "DEFAULT_W_MAX",
    "build_layout",
    "layout_text",
    "shipped_layout_text",
    "parse_prefixes",
    "log_layout_inputs",
    "message_paths",
    "layout_topics",
    "follow_frames",
]

SHIPPED_LAYOUT = "foxglove-layout.json"  # package data beside this module
# The paper's limits (spec defaults, trapctl.spec.Limits): the shipped layout draws these.
DEFAULT_V_MAX = 0.55
DEFAULT_W_MAX = 0.5


_PREFIX_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")  # no '.': a dot would end the topic in a path

# Panel ids: "<type>!<suffix>"; the app only needs them unique within the layout.
_3D = "3D!trapctl-scene"
_PLOT_V = "Plot!trapctl-v"
_PLOT_W = "Plot!trapctl-w"
_PLOT_GAINS = "Plot!trapctl-gains"
_PLOT_ERROR = "Plot!trapctl-error"
_PLOT_THETA = "Plot!trapctl-e-theta"
_LOG = "RosOut!trapctl-log"
_LOG_TABS = "Tab!trapctl-logs"


def _series(value: str, label: str, *, enabled: bool = True) -> dict[str, Any]:
    # receiveTime is the message's log time in a recorded file: the simulated time n*T0.
    return {"value": value, "label": label, "enabled": enabled, "timestampMethod": "receiveTime"}


def _reference_line(value: float, label: str) -> dict[str, Any]:
    # A path that is a plain number is drawn as a horizontal line at that value.
    return {"value": repr(float(value)), "label": label, "enabled": True}


def _plot(
    paths: list[dict[str, Any]], y_label: str, *, min_y: float | None = None, max_y: float | None = None
) -> dict[str, Any]:
    config: dict[str, Any] = {
        "paths": paths,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "yAxisLabel": y_label,
    }
    if min_y is not None:
        config["minYValue"] = min_y
    if max_y is not None:
        config["maxYValue"] = max_y
    return config


def _name(prefix: str) -> str:
    return prefix.strip("/")


def _tag(prefix: str, multi: bool) -> str:
    return f" ({_name(prefix)})" if multi and prefix else ""


def _limits(values: Iterable[float], symbol: str, unit: str) -> list[dict[str, Any]]:
    lines = []
    for value in sorted(set(values)):
        lines.append(_reference_line(value, f"+{symbol} = {value:g} {unit}"))
        lines.append(_reference_line(-value, f"-{symbol}"))
    return lines


# One colour per controller in a comparison (body and trail), so the robots tell apart.
_COLORS = ("#e6550d", "#31a354", "#756bb1", "#de2d26", "#3182bd", "#636363", "#e7ba52", "#ce6dbd")


def _three_d(prefixes: Sequence[str]) -> dict[str, Any]:
    topics: dict[str, Any] = {}
    multi = len(prefixes) > 1
    for i, prefix in enumerate(prefixes):
        color = _COLORS[i % len(_COLORS)]
        topics[prefix + REFERENCE_PATH] = {"visible": True}
        topics[prefix + ROBOT_BODY] = {"visible": True, **({"color": color + "cc"} if multi else {})}
        # The trail is a SceneUpdate of one entity per simulated second, which the panel keeps
        # (lifetime 0) until the last message replaces them all by the whole trail.
        topics[prefix + ROBOT_PATH] = {"visible": True, **({"color": color + "ff"} if multi else {})}
        topics[prefix + ROBOT_POSE] = {"visible": True, "type": "arrow"}
        topics[prefix + REFERENCE_POSE] = {"visible": True, "type": "axis", "axisScale": 0.3}
    return {
        "followTf": WORLD_FRAME,
        "followMode": "follow-none",  # the display frame is world itself: a fixed camera
        "cameraState": {
            "perspective": False,  # top-down, like the paper's path figures
            "distance": 14.0,
            "phi": 0.0,
            "thetaOffset": 0.0,
            "target": [0.0, 0.0, 0.0],
            "targetOffset": [0.0, 0.0, 0.0],
            "targetOrientation": [0.0, 0.0, 0.0, 1.0],
            "fovy": 45.0,
            "near": 0.5,
            "far": 5000.0,
        },
        "scene": {"transforms": {"showLabel": True, "axisScale": 0.4}},
        "transforms": {},
        "topics": topics,
        "layers": {
            "trapctl-grid": {
                "visible": True,
                "frameLocked": True,
                "label": "Grid (1 m)",
                "instanceId": "trapctl-grid",
                "layerId": "foxglove.Grid",
                "frameId": WORLD_FRAME,
                "size": 20,
                "divisions": 20,
                "lineWidth": 1,
                "color": "#248eff40",
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },
    }


def _column(nodes: list[Any]) -> Any:
    """A mosaic column of ``nodes`` with equal heights."""
    if len(nodes) == 1:
        return nodes[0]
    return {
        "first": nodes[0],
        "second": _column(nodes[1:]),
        "direction": "column",
        "splitPercentage": round(100.0 / len(nodes), 3),
    }


def build_layout(
    prefixes: Sequence[str] = ("",),
    *,
    v_max: float | Iterable[float] = DEFAULT_V_MAX,
    w_max: float | Iterable[float] = DEFAULT_W_MAX,
) -> dict[str, Any]:
    """The Foxglove layout for a log whose traces sit under ``prefixes``.

    Parameters
    ----------
    prefixes : topic prefixes, ``("",)`` for a run log, e.g. ``("/c1", "/c2")`` for a
        comparison log.
    v_max, w_max : the limits drawn as reference lines at ±v_max (m/s) and ±w_max (rad/s);
        several values (a comparison of different limits) draw one pair each.

    Returns
    -------
    dict
        The layout document (``configById``, ``layout``, ``globalVariables``, ``userNodes``,
        ``playbackConfig``).
    """
    prefixes = list(prefixes) or [""]
    if len(set(prefixes)) != len(prefixes):
        raise SpecError(f"prefixes {prefixes}: each controller prefix may appear once")
    v_limits = [v_max] if isinstance(v_max, (int, float)) else list(v_max)
    w_limits = [w_max] if isinstance(w_max, (int, float)) else list(w_max)
    multi = len(prefixes) > 1
    v_paths: list[dict[str, Any]] = []
    w_paths: list[dict[str, Any]] = []
    gains: list[dict[str, Any]] = []
    error: list[dict[str, Any]] = []
    theta: list[dict[str, Any]] = []
    for p in prefixes:
        tag = _tag(p, multi)
        # With several controllers, commanded and reference series start hidden (one click in
        # the legend shows them): applied and achieved per controller are what is compared.
        v_paths += [
            _series(f"{p}{CONTROL}.v_cmd", f"V commanded{tag}", enabled=not multi),
            _series(f"{p}{CONTROL}.v", f"V applied{tag}"),
            _series(f"{p}{ROBOT_STATE}.v", f"V achieved{tag}"),
            _series(f"{p}{REFERENCE_STATE}.v", f"V_ref{tag}", enabled=not multi),
        ]
        w_paths += [
            _series(f"{p}{CONTROL}.w_cmd", f"W commanded{tag}", enabled=not multi),
            _series(f"{p}{CONTROL}.w", f"W applied{tag}"),
            _series(f"{p}{ROBOT_STATE}.w", f"W achieved{tag}"),
            _series(f"{p}{REFERENCE_STATE}.w", f"W_ref{tag}", enabled=not multi),
        ]
        gains += [_series(f"{p}{CONTROL}.k_v", f"k_v{tag}"), _series(f"{p}{CONTROL}.k_w", f"k_w{tag}")]
        error.append(_series(f"{p}{TRACKING_ERROR}.e_norm", f"|e|{tag}"))
        theta.append(_series(f"{p}{TRACKING_ERROR}.e_theta", f"e_theta{tag}"))
    config: dict[str, Any] = {
        _3D: _three_d(prefixes),
        _PLOT_V: _plot(v_paths + _limits(v_limits, "v_max", "m/s"), "V, m/s"),
        _PLOT_W: _plot(w_paths + _limits(w_limits, "w_max", "rad/s"), "W, rad/s"),
        _PLOT_GAINS: _plot(gains, "gain", max_y=1.0),
        _PLOT_ERROR: _plot(error, "|e|, m", min_y=0.0),
        _PLOT_THETA: _plot(theta, "e_theta, rad"),
    }
    if multi:
        tabs = []
        for p in prefixes:
            panel = f"RosOut!trapctl-log-{_name(p)}"
            config[panel] = {"topicToRender": p + LOG, "minLogLevel": 1, "searchTerms": []}
            tabs.append({"title": f"log {_name(p)}", "layout": panel})
        config[_LOG_TABS] = {"activeTabIdx": 0, "tabs": tabs}
        log_node = _LOG_TABS
    else:
        config[_LOG] = {"topicToRender": prefixes[0] + LOG, "minLogLevel": 1, "searchTerms": []}
        log_node = _LOG
    plots = _column(
        [
            _PLOT_V,
            _PLOT_W,
            {"first": _PLOT_GAINS, "second": _PLOT_THETA, "direction": "row", "splitPercentage": 50},
            {"first": _PLOT_ERROR, "second": log_node, "direction": "row", "splitPercentage": 50},
        ]
    )
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {"first": _3D, "second": plots, "direction": "row", "splitPercentage": 45},
    }


def layout_text(layout: dict[str, Any]) -> str:
    """The layout as the file holds it: indented JSON, keys in build order, a final newline."""
    return json.dumps(layout, indent=2, allow_nan=False) + "\n"


def shipped_layout_text() -> str:
    """The layout shipped with the package (the default run log, the paper's limits)."""
    return (resources.files("trapctl.viewers") / SHIPPED_LAYOUT).read_text("utf-8")


def parse_prefixes(text: str | None) -> list[str]:
    """``"c1,c2"`` (or ``"/c1,/c2"``) -> ``["/c1", "/c2"]``; empty -> ``[""]`` (a run log)."""
    if text is None or not text.strip():
        return [""]
    out = []
    for item in text.split(","):
        name = item.strip().strip("/")
        if not _PREFIX_NAME_RE.match(name):
            raise SpecError(
                f"--prefixes {text!r}: {item.strip()!r} is not a controller prefix; give names of "
                f"letters, digits, '_' or '-' separated by commas, e.g. c1,c2"
            )
        out.append("/" + name)
    if len(set(out)) != len(out):
        raise SpecError(f"--prefixes {text!r}: each prefix may appear once")
    return out


def log_layout_inputs(path: str | Path) -> tuple[list[str], list[float], list[float]]:
    """(prefixes, v_max values, w_max values) of a log, from its ``trapctl.spec`` metadata."""
    from trapctl.mcaplog import PREFIX_KEY, SPEC_METADATA, log_reader, open_log

    path = Path(path)
    found: list[tuple[str, float, float]] = []
    with open_log(path) as f:
        for record in log_reader(f).iter_metadata():
            if record.name != SPEC_METADATA:
                continue
            data = dict(record.metadata)
            found.append(
                (
                    data.get(PREFIX_KEY, ""),
                    float(json.loads(data["limits.v_max"])),
                    float(json.loads(data["limits.w_max"])),
                )
            )
    if not found:
        raise LogError(f"{path}: no {SPEC_METADATA} metadata; not a trapctl log")
    for prefix, _v, _w in found:
        if prefix and not _PREFIX_NAME_RE.match(prefix.strip("/")):
            raise LogError(f"{path}: topic prefix {prefix!r} cannot be named in a Foxglove message path")
    return [p for p, _v, _w in found], [v for _p, v, _w in found], [w for _p, _v, w in found]


# --- what a layout refers to (for checks) -------------------------------------------------


def _plot_configs(layout: dict[str, Any]) -> list[dict[str, Any]]:
    return [cfg for pid, cfg in layout["configById"].items() if pid.split("!", 1)[0] == "Plot"]


def message_paths(layout: dict[str, Any]) -> list[str]:
    """Every Plot series that is a message path (``/topic.field…``), not a number."""
    out = []
    for cfg in _plot_configs(layout):
        for series in cfg["paths"]:
            value = series["value"]
            try:
                float(value)
            except ValueError:
                out.append(value)
    return out


def reference_lines(layout: dict[str, Any]) -> list[float]:
    """Every Plot series that is a plain number (a horizontal reference line)."""
    out = []
    for cfg in _plot_configs(layout):
        for series in cfg["paths"]:
            try:
                out.append(float(series["value"]))
            except ValueError:
                pass
    return out


def layout_topics(layout: dict[str, Any]) -> list[str]:
    """Every topic the 3D and Log panels name."""
    out = []
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!", 1)[0]
        if kind == "3D":
            out.extend(cfg["topics"])
        elif kind == "RosOut":
            out.append(cfg["topicToRender"])
    return out


def follow_frames(layout: dict[str, Any]) -> list[str]:
    """The display frame of every 3D panel."""
    return [cfg["followTf"] for pid, cfg in layout["configById"].items() if pid.split("!", 1)[0] == "3D"]


def panel_ids_in_tree(layout: dict[str, Any]) -> list[str]:
    """The panel ids the mosaic tree places, and those inside Tab panels."""
    out: list[str] = []

    def walk(node: Any) -> None:
        if isinstance(node, str):
            out.append(node)
            cfg = layout["configById"].get(node, {})
            if node.split("!", 1)[0] == "Tab":
                for tab in cfg.get("tabs", []):
                    walk(tab.get("layout"))
        elif isinstance(node, dict):
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    return out
