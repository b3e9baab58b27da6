"""The paper's experiments as data (docs/architecture.md#reproduce): the five experiments of §V
and the appendix's runs, built in code from the same values as the shipped ``configs/*.yaml``
(a test checks they are equal), so an installed package needs no checkout; the plants and the
controllers run on each experiment; the paper's names of the controllers.
"""

from __future__ import annotations

from typing import Any

from trapctl.compare import TUNED_MARK

__all__ = [
    "PLANTS",
    "PLANT_CHOICES",
    "PAPER_SPECS",
    "CONFIG_FILES",
    "CIRCLES",
    "SCENARIO_VARIANTS",
    "PAPER_COMPARISON",
    "APPENDIX_KS",
    "K_ZERO",
    "APPENDIX_LIMITS",
    "APPENDIX_DURATION",
    "FOH_K",
    "APPENDIX_SPECS",
    "variant_label",
    "tuned_key",
]

PLANTS = ("kinematic", "pioneer3at")
#: Every plant ``--plant`` takes: ``both`` is :data:`PLANTS`; the skid-steer and physics plants
#: one at a time.
PLANT_CHOICES = (*PLANTS, "skid-steer", "mujoco")


# --- the paper's experiments (equal to configs/*.yaml; tests/test_reproduce.py checks) -----


def _spec(name: str, trajectory: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": name,
        "sample_time": 0.1,
        "duration": 90.0,
        "limits": {"v_max": 0.55, "w_max": 0.5},
        "trajectory": trajectory,
        "controller": {"variant": "c1"},
        "robot": {"model": "pioneer3at", "initial_pose": [0.0, 0.0, 0.0]},
        "seed": 0,
    }


def _circle(r: float) -> dict[str, Any]:
    return {"type": "circle", "radius": r, "speed": 0.3, "start": [1.0, 0.5], "heading": 0.0, "direction": "ccw"}


#: The paper's five experiments as spec mappings, exactly the shipped ``configs/*.yaml``.
PAPER_SPECS: dict[str, dict[str, Any]] = {
    "circle-r1.5": _spec("circle-r1.5", _circle(1.5)),
    "circle-r2": _spec("circle-r2", _circle(2.0)),
    "circle-r2.5": _spec("circle-r2.5", _circle(2.5)),
    "square": _spec(
        "square", {"type": "square", "side": 2.0, "speed": 0.3, "start": [1.0, 1.0], "heading": 0.0, "direction": "ccw"}
    ),
    "eight": _spec(
        "eight", {"type": "eight", "start": [1.0, -1.0], "amplitude_x": 1.5, "amplitude_y": 1.0, "period": 60.0}
    ),
}
#: The shipped config file of each experiment.
CONFIG_FILES = {
    "circle-r1.5": "configs/circle.yaml",
    "circle-r2": "configs/circle-r2.yaml",
    "circle-r2.5": "configs/circle-r2.5.yaml",
    "square": "configs/square.yaml",
    "eight": "configs/eight.yaml",
}
CIRCLES = ("circle-r1.5", "circle-r2", "circle-r2.5")
#: The controllers run on each experiment: C1 and C2 everywhere, the comparison's eight on
#: the eight (plus our extra baselines euler and tanh).
SCENARIO_VARIANTS: dict[str, tuple[str, ...]] = {
    "circle-r1.5": ("c1", "c2"),
    "circle-r2": ("c1", "c2"),
    "circle-r2.5": ("c1", "c2"),
    "square": ("c1", "c2"),
    "eight": ("c1", "c2", "c3", "c4", "euler", "tanh"),
}
PAPER_COMPARISON = ("c1", "c2", "c3", "c4")

# The appendix's check: the trapezoidal law with fixed gains (C2) on the kinematic plant with
# the command held over the sample (ZOH), where the theorem's Euler substitution (A.3, A.16)
# is exact. The limits are lifted (the appendix has none) so no sample is clipped.
APPENDIX_KS = (0.6, 0.9, 0.94, 0.98)
#: k = 0 itself is outside the spec's open interval 0 < k < 1 (the theorem's condition): the
#: "k = 0" runs use this gain, whose 2k − 1 differs from −1 by 2e-9.
K_ZERO = 1e-9
APPENDIX_LIMITS = {"v_max": 100.0, "w_max": 100.0}
APPENDIX_DURATION = 20.0
FOH_K = 0.94


def _appendix_spec(
    name: str,
    trajectory: dict[str, Any],
    pose: list[float],
    k_v: float,
    k_w: float,
    hold: str = "zoh",
    duration: float = APPENDIX_DURATION,
) -> dict[str, Any]:
    return {
        "name": name,
        "sample_time": 0.1,
        "duration": duration,
        "limits": dict(APPENDIX_LIMITS),
        "trajectory": trajectory,
        "controller": {"variant": "c2", "k_v": k_v, "k_w": k_w},
        "robot": {"model": "kinematic", "initial_pose": pose, "hold": hold},
        "seed": 0,
    }


def _appendix_specs() -> dict[str, dict[str, Any]]:
    """Heading runs: circle r = 2 m, robot near it with a heading error (k_v = 0.97, k_w = k).
    Position runs: a straight line, robot on it, aligned, 2 cm behind (k_v = k): e_θ = 0."""
    heading = {"type": "circle", "radius": 2.0, "speed": 0.3, "start": [1.0, 0.5]}
    line = {"type": "line", "start": [0.02, 0.0], "heading": 0.0, "speed": 0.3}
    out: dict[str, dict[str, Any]] = {}
    for k in (*APPENDIX_KS, K_ZERO):
        tag = f"k{k:g}"
        out[f"heading-zoh-{tag}"] = _appendix_spec(f"appendix-heading-{tag}", heading, [1.0, 0.45, 0.15], 0.97, k)
        out[f"position-zoh-{tag}"] = _appendix_spec(f"appendix-position-{tag}", line, [0.0, 0.0, 0.0], k, 0.94)
    out[f"position-foh-k{FOH_K:g}"] = _appendix_spec(
        f"appendix-position-foh-k{FOH_K:g}",
        {**line, "start": [0.05, 0.0]},
        [0.0, 0.0, 0.0],
        FOH_K,
        FOH_K,
        hold="foh",
        duration=30.0,
    )
    return out


APPENDIX_SPECS = _appendix_specs()


def variant_label(v: str) -> str:
    """The paper's name of a controller variant: c1, c2 … as C1, C2 …; the others (euler, tanh)
    as they are; a tuned one keeps its mark (``c2*`` as C2*)."""
    base = v.removesuffix(TUNED_MARK)
    name = base.upper() if base[:1] == "c" and base[1:].isdigit() else base
    return name + v[len(base) :]


def tuned_key(v: str) -> str:
    """The label of the tuned ``v`` (``c2*``): its run key on a scenario (``eight/c2*``)."""
    return v + TUNED_MARK
