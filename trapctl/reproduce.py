"""The paper's experiments in one call, each claim with a verdict (``trapctl reproduce``).

The paper's claims are data (:data:`CLAIMS`): the claim in one line with its section or
figure, the runs it needs, a function that measures numbers from those runs' Traces, and a rule
(a plain function of the measured numbers only) that returns a verdict — reproduced, partly or
not reproduced — with a one- or two-sentence reason built from the numbers. Nothing in a
verdict is typed in: change the runs (a looser limit, another k box) or the numbers and the
verdict follows.

:func:`reproduce` runs every experiment of §V through :func:`trapctl.runs.run_experiment`
(one run folder each) on the chosen plants, the appendix's check on the kinematic plant with
the command held over the sample (ZOH), measures, judges, draws the figures named after the
paper's (Figs. 2–11 and 14–17) and writes ``results.json`` (every number of the report),
``report.md`` (rendered from ``results.json`` alone) and, on request, a self-contained
``report.html``. The folder is written atomically like a run folder: a temporary sibling
renamed when complete.

The experiments are built in code (:data:`PAPER_SPECS`) from the same values as the shipped
``configs/*.yaml`` (a test checks they are equal), so an installed package needs no
checkout.
"""

from __future__ import annotations

import base64
import copy
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.errors import OutputError, SpecError
from trapctl.folders import FolderKind, placed_folder
from trapctl.version import __version__

if TYPE_CHECKING:
    from trapctl.spec import Experiment
    from trapctl.trace import Trace

__all__ = [
    "PLANTS",
    "VERDICTS",
    "PAPER_LIMITS",
    "PAPER_K_BOUNDS",
    "PAPER_SPECS",
    "CONFIG_FILES",
    "SCENARIO_VARIANTS",
    "Verdict",
    "Claim",
    "lap_s",
    "CLAIMS",
    "APPENDIX_SPECS",
    "APPENDIX_KS",
    "K_ZERO",
    "CIRCLES",
    "measure_circles",
    "rule_circles",
    "measure_limits",
    "rule_limits",
    "measure_gains",
    "rule_gains",
    "measure_square",
    "rule_square",
    "measure_comparison",
    "rule_comparison",
    "measure_appendix",
    "rule_appendix",
    "measure_one_step",
    "rule_one_step",
    "RunSpec",
    "ReproduceResult",
    "plan_runs",
    "paper_experiment",
    "split_overrides",
    "judge",
    "overall",
    "render_markdown",
    "render_html",
    "reproduce",
    "RESULTS_FILE",
    "REPORT_MD",
    "REPORT_HTML",
    "TIMING_FILE",
    "FIGURES_DIR",
    "DEFAULT_ROOT",
]

PLANTS = ("kinematic", "pioneer3at")
VERDICTS = ("reproduced", "partly", "not reproduced")
RESULTS_FILE = "results.json"
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
TIMING_FILE = "timing.json"
FIGURES_DIR = "figures"
RUNS_DIR = "runs"
DEFAULT_ROOT = Path("reproduce")

#: The paper's limits (§V): claims about the limits are judged against these, or a run's own
#: where tighter: a run with a looser limit is *seen* to break the claim, and one with a
#: tighter limit is held to it (the paper's would let a robot overshoot its own unseen).
PAPER_LIMITS = {"v_max": 0.55, "w_max": 0.5}
#: The paper's gain box, eqs. (25)-(26): 0.94 < k < 1 (our spec's default box [0.94, 0.999]
#: lies inside, with k_min attained).
PAPER_K_BOUNDS = (0.94, 1.0)

# Thresholds of the rules (stated in the report with each rule).
CLOSE_TO_ZERO_M = 0.01  # "close to zero": the paper's own 1 cm of §V.B
FOLLOW_BAND_M = 0.05  # "reaches and follows": ‖e‖ enters and stays within 5 cm
SQUARE_PARTLY_FRACTION = 0.5  # square: below 1 cm at least half the time after first reaching it
C4_CLOSE_REL = 0.10  # "C4 close to C1": ISE within 10 %
EXCEED_RTOL = 1e-9  # a velocity "exceeds" a limit when > limit·(1 + 1e-9) (float rounding)
ACTIVE_RTOL = 1e-6  # a raised gain "keeps a limit" when the command is within 1e-6 of it
GAIN_EPS = 1e-9  # a gain is "raised" when above the box's k_min by more than this
APPENDIX_TOL = 1e-6  # the measured ratio equals 2k − 1 within this
APPENDIX_PARTLY_TOL = 0.05
ONE_STEP_REL = 1e-3  # "reaches the reference in one step": |e_1| <= 1e-3 |e_0|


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


@dataclass(frozen=True)
class RunSpec:
    """One run of the plan: its key (``<plant>/<scenario>/<variant>`` or ``appendix/<name>``),
    the validated experiment, and its run folder relative to the reproduce folder."""

    key: str
    experiment: Experiment
    folder: str
    plant: str
    scenario: str
    variant: str


def _variants() -> tuple[str, ...]:
    from trapctl.spec import controller_variants

    return controller_variants()


def split_overrides(overrides: Sequence[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Split ``--set`` overrides into those for every spec and those for one controller.

    ``<variant>.<field>=value`` (e.g. ``c1.fallback=k_max``, ``c3.k_x=2``) sets a field of that
    controller's block in every experiment it runs on; anything else (``limits.v_max=0.7``,
    ``robot.dynamics=[…]``, ``duration=30``) applies to every experiment of §V (a trajectory
    field, ``trajectory.speed=0.2``, to those whose trajectory has it). The controller
    block as a whole, the name and the plant (``--plant``) cannot be set, and
    :func:`plan_runs` refuses what would make a run another experiment than the paper's
    (another trajectory type or circle radius, another controller under a controller's name).
    """
    variants = _variants()
    general: list[str] = []
    per: dict[str, list[str]] = {}
    for item in overrides:
        path, eq, value = item.partition("=")
        keys = [k for k in path.strip().split(".") if k]
        if not eq or not keys:
            raise SpecError(f"--set {item!r}: expected path.to.field=value")
        head = keys[0]
        if head in variants:
            if len(keys) < 2:
                raise SpecError(f"--set {item!r}: name a field of {head}'s block, e.g. {head}.k_v=0.9")
            per.setdefault(head, []).append("controller." + ".".join(keys[1:]) + "=" + value)
        elif head == "controller":
            raise SpecError(
                f"--set {item!r}: each experiment runs several controllers; set one "
                f"controller's field as <variant>.<field>, e.g. c1.fallback=k_max or c3.k_x=2.0"
            )
        elif head == "name":
            raise SpecError(f"--set {item!r}: the experiments keep the paper's names")
        elif keys[:2] == ["robot", "model"] or (head == "robot" and len(keys) == 1):
            raise SpecError(f"--set {item!r}: choose the plant with --plant kinematic|pioneer3at|both")
        else:
            general.append(item)
    return general, per


def paper_experiment(
    scenario: str,
    variant: str,
    plant: str,
    overrides: Sequence[str] = (),
    variant_overrides: Sequence[str] = (),
) -> Experiment:
    """The paper's ``scenario`` with controller ``variant`` (its defaults unless overridden) on
    ``plant``; validated like a spec file (bad overrides raise :class:`SpecError`)."""
    from trapctl.spec import apply_overrides, parse_spec

    data = copy.deepcopy(PAPER_SPECS[scenario])
    data["controller"] = {"variant": variant}
    data["robot"] = {**data["robot"], "model": plant}
    source = f"reproduce: {scenario} · {variant} · {plant} (--set)"
    data = apply_overrides(data, [*overrides, *variant_overrides], source="--set")
    return parse_spec(data, source)


def _a(noun: str) -> str:
    return ("an " if noun[0] in "aeiou" else "a ") + noun


def _off_paper(exp: Experiment, scenario: str, variant: str, plant: str) -> tuple[tuple[str, ...], str] | None:
    """What makes ``exp`` another experiment than the paper's ``scenario`` with ``variant`` on
    ``plant``: (the field, what the change does), or None.

    The claims are about the paper's experiments: the trajectory's type, the circles' radii
    (claim 1 names them), the controller each run is labelled with, the plant. The values the
    paper leaves open (speeds, start, heading, the square's side, the eight's size and period,
    the duration) and the parameters (limits, sample time, gains, k box, fallback, the plant's
    dynamics, delay, noise and hold) may change: the claims are still about these runs.
    """
    from trapctl.spec import CircleTrajectory

    paper = PAPER_SPECS[scenario]["trajectory"]
    traj = exp.trajectory
    if traj.type != paper["type"]:
        return ("trajectory", "type"), f"make {scenario} {_a(traj.type)}, not the paper's {paper['type']}"
    if isinstance(traj, CircleTrajectory) and traj.radius != paper["radius"]:
        return ("trajectory", "radius"), (
            f"make {scenario} a circle of radius {traj.radius:g} m, not the paper's {paper['radius']:g} m"
        )
    if exp.controller.variant != variant:
        return ("controller", "variant"), f"run {exp.controller.variant} in the runs labelled {variant}"
    if exp.robot.model != plant:
        return ("robot", "model"), f"run the {exp.robot.model} plant in the runs labelled {plant}"
    return None


def _refuse_off_paper(plan: Sequence[RunSpec], overrides: Sequence[str]) -> None:
    """Refuse a ``--set`` that makes a §V run another experiment than the paper's, naming it:
    the claims measured on that run would be judged on data that is not about them.
    Refused before anything runs rather than judged "not applicable":
    the run folders, figures and report would still name the paper's experiment."""
    from trapctl.spec import override_paths, union_tags

    variants = set(_variants())
    # (label, the field path it writes in a run's spec, the variant it is for or None)
    writes: list[tuple[str, tuple[str, ...], str | None]] = []
    for label, keys in override_paths(list(overrides)):
        if keys and keys[0] in variants:
            writes.append((label, ("controller", *keys[1:]), keys[0]))
        else:
            writes.append((label, keys, None))
    found: dict[str, tuple[str, set[str], set[str]]] = {}  # label → (what, claims, experiments)
    for rs in plan:
        off = None if rs.key.startswith("appendix/") else _off_paper(rs.experiment, rs.scenario, rs.variant, rs.plant)
        if off is None:
            continue
        path, what = off
        tag = (path[0], union_tags()[path[0]][0])
        # the last override that sets the field, its block or the block's tag decided the value
        blamed = [
            label for label, keys, v in writes if v in (None, rs.variant) and (keys == path[: len(keys)] or keys == tag)
        ]
        entry = found.setdefault(blamed[-1] if blamed else "--set", (what, set(), set()))
        entry[1].update(c.number for c in CLAIMS if f"{rs.scenario}/{rs.variant}" in c.runs)
        entry[2].add(rs.scenario)
    if found:
        label, (what, claims, scenarios) = next(iter(found.items()))
        if label.partition("=")[0].split(".")[-1] == "variant":
            what += f" of {len(scenarios)} of the paper's experiments"
        elif len(scenarios) > 1:
            what += f" (and likewise {len(scenarios) - 1} more of the paper's experiments)"
        nums = sorted(claims, key=lambda n: (len(n), n))
        which = f"claim {nums[0]} is" if len(nums) == 1 else f"claims {', '.join(nums)} are"
        raise SpecError(
            f"{label}: would {what}, and {which} about the paper's experiments; reproduce keeps "
            f"their trajectories, circle radii and controllers (run others with trapctl run, "
            f"compare or sweep)"
        )


def _trajectory_fields(scenario: str) -> set[str]:
    """The fields of the paper's ``scenario`` trajectory (circle: radius, speed, …)."""
    from trapctl.spec import typing_members

    tag = PAPER_SPECS[scenario]["trajectory"]["type"]
    return next(set(m.model_fields) for m in typing_members("trajectory") if m.model_fields["type"].default == tag)


def _for_scenario(general: Sequence[str]) -> dict[str, list[str]]:
    """The general overrides of each §V experiment: a trajectory field (``trajectory.speed``,
    ``trajectory.period``) applies to the experiments whose trajectory has it, so the values
    the paper leaves open can be set (speed: the circles and the square; period: the eight);
    one that no experiment's trajectory has is refused, naming those that exist."""
    fields = {sc: _trajectory_fields(sc) for sc in PAPER_SPECS}
    out: dict[str, list[str]] = {sc: [] for sc in PAPER_SPECS}
    for item in general:
        keys = [k for k in item.partition("=")[0].strip().split(".") if k]
        if len(keys) == 2 and keys[0] == "trajectory" and keys[1] != "type":
            having = [sc for sc in PAPER_SPECS if keys[1] in fields[sc]]
            if not having:
                known = "; ".join(
                    f"{PAPER_SPECS[sc]['trajectory']['type']}: {', '.join(sorted(fields[sc] - {'type'}))}"
                    for sc in ("circle-r1.5", "square", "eight")
                )
                raise SpecError(f"--set {item}: none of the paper's trajectories has {keys[1]} ({known})")
            for sc in having:
                out[sc].append(item)
        else:
            for sc in out:
                out[sc].append(item)
    return out


def plan_runs(plants: Sequence[str] = PLANTS, overrides: Sequence[str] = ()) -> list[RunSpec]:
    """Every run of the reproduction, validated before anything runs: per plant the circles
    and the square with C1 and C2, the eight with C1-C4, euler and tanh; then the appendix's
    kinematic ZOH runs (which ``overrides`` do not touch)."""
    from trapctl.spec import parse_spec

    for p in plants:
        if p not in PLANTS:
            raise SpecError(f"--plant {p!r}: expected kinematic, pioneer3at or both")
    general, per = split_overrides(overrides)
    unknown = sorted(set(per) - {v for vs in SCENARIO_VARIANTS.values() for v in vs})
    if unknown:
        raise SpecError(
            f"--set {unknown[0]}.…: {unknown[0]} is not run by reproduce; expected one of c1, c2, c3, c4, euler, tanh"
        )
    by_scenario = _for_scenario(general)
    plan: list[RunSpec] = []
    for plant in plants:
        for scenario, variants in SCENARIO_VARIANTS.items():
            for v in variants:
                try:
                    exp = paper_experiment(scenario, v, plant, by_scenario[scenario], per.get(v, ()))
                except SpecError as exc:
                    if plant == "kinematic" and any(o.startswith("robot.") for o in general):
                        raise SpecError(
                            f"{exc}; the kinematic plant has fewer robot fields than pioneer3at: add --plant pioneer3at"
                        ) from None
                    raise
                plan.append(
                    RunSpec(f"{plant}/{scenario}/{v}", exp, f"{RUNS_DIR}/{plant}/{scenario}-{v}", plant, scenario, v)
                )
    _refuse_off_paper(plan, overrides)
    for name, data in APPENDIX_SPECS.items():
        exp = parse_spec(data, f"appendix {name}")
        plan.append(RunSpec(f"appendix/{name}", exp, f"{RUNS_DIR}/appendix/{name}", "kinematic", name, "c2"))
    return plan


# --- verdicts ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Verdict:
    """A rule's outcome: one of :data:`VERDICTS` and the reason, from the measured numbers."""

    verdict: str
    reason: str

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")


def overall(verdicts: Sequence[str]) -> str:
    """All reproduced → reproduced; all not reproduced → not reproduced; else partly."""
    if not verdicts:
        raise ValueError("no verdicts")
    if all(v == "reproduced" for v in verdicts):
        return "reproduced"
    if all(v == "not reproduced" for v in verdicts):
        return "not reproduced"
    return "partly"


def _g(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "never"
    return f"{x:.{digits}g}"


Runs = Mapping[str, "Trace"]  # scenario/variant → Trace, for one plant


def _first_time(t: Any, mask: Any) -> float | None:
    import numpy as np

    idx = np.flatnonzero(mask)
    return None if idx.size == 0 else float(t[idx[0]])


# What a run covers: a claim about a trajectory is tested on at least one lap of it ----------


def lap_s(experiment: Experiment) -> float:
    """The time of one lap of the reference, s: 2πr/V_ref (circle), 4·side/V_ref (square), the
    period (eight)."""
    from trapctl.spec import CircleTrajectory, EightTrajectory, SquareTrajectory

    traj = experiment.trajectory
    if isinstance(traj, CircleTrajectory):
        return 2 * math.pi * traj.radius / traj.speed
    if isinstance(traj, SquareTrajectory):
        return 4 * traj.side / traj.speed
    if isinstance(traj, EightTrajectory):
        return float(traj.period)
    raise ValueError(f"not a trajectory of the paper's experiments: {traj.type}")


def _coverage(runs: Runs, keys: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per run: its length t_N and one lap of its reference, s."""
    return {k: {"duration_s": float(runs[k].t[-1]), "lap_s": lap_s(runs[k].experiment)} for k in keys}


def _too_short(coverage: Mapping[str, Mapping[str, float]]) -> str | None:
    """Why the runs cannot test a claim about their trajectories (a run shorter than one lap of
    its reference), or None."""
    short = [(k, d) for k, d in coverage.items() if d["duration_s"] < d["lap_s"] * (1 - 1e-9)]
    if not short:
        return None
    k, d = short[0]
    more = f" (and {len(short) - 1} more)" if len(short) > 1 else ""
    return (
        f"The runs are too short to test it: {k.split('/')[0]} lasts {d['duration_s']:.3g} s{more}, less "
        f"than one lap of its reference ({d['lap_s']:.3g} s)."
    )


# Claim 1: circles -------------------------------------------------------------------------


def measure_circles(runs: Runs) -> dict[str, Any]:
    """Per circle (C1): when ‖e‖ enters and stays within 5 cm, the largest ‖e‖ after that, and
    the largest ‖e‖ over the last 30 s, m."""
    from trapctl.metrics import compute_metrics

    out: dict[str, Any] = {}
    for sc in CIRCLES:
        tr = runs[f"{sc}/c1"]
        m = compute_metrics(tr)
        settle = m["settle_50mm_s"]
        after = None if settle is None else float(tr.e_norm[tr.t >= settle - 1e-9].max())
        duration = float(tr.t[-1])
        out[sc] = {
            "settle_50mm_s": settle,
            "max_error_after_settle_m": after,
            "steady_state_max_error_m": m["steady_state_max_error"],
            "steady_window_s": m["steady_window_s"],
            "duration_s": duration,
            "lap_s": lap_s(tr.experiment),
            "followed_s": None if settle is None else duration - settle,
        }
    return out


def rule_circles(m: Mapping[str, Any]) -> Verdict:
    """Reproduced: on every circle ‖e‖ settles within 5 cm, stays within for at least one lap of
    the circle, and stays below 1 cm over the steady window (the last 30 s, or the last third of
    a run shorter than 90 s). Not reproduced: some circle never
    settles within 5 cm, or some run ends less than one lap after settling (too short to test).
    Partly: otherwise."""
    short = [
        sc
        for sc, d in m.items()
        if (d["duration_s"] if d["followed_s"] is None else d["followed_s"]) < d["lap_s"] * (1 - 1e-9)
    ]
    if short:
        d = m[short[0]]
        when = (
            "‖e‖ never settles within 5 cm in a run of " + f"{d['duration_s']:.3g} s"
            if d["followed_s"] is None
            else f"the run ends {d['followed_s']:.3g} s after ‖e‖ settles within {FOLLOW_BAND_M * 100:g} cm"
        )
        more = f" (and {len(short) - 1} more)" if len(short) > 1 else ""
        return Verdict(
            "not reproduced",
            f"The runs are too short to test it: on {short[0]}{more} {when}, less "
            f"than one lap of the circle ({d['lap_s']:.3g} s).",
        )
    never = [sc for sc, d in m.items() if d["settle_50mm_s"] is None]
    if never:
        return Verdict("not reproduced", f"‖e‖ never settles within {FOLLOW_BAND_M * 100:g} cm on {', '.join(never)}.")
    worst = max(m, key=lambda sc: m[sc]["steady_state_max_error_m"])
    w = m[worst]["steady_state_max_error_m"]
    settle = max(d["settle_50mm_s"] for d in m.values())
    if w <= CLOSE_TO_ZERO_M:
        return Verdict(
            "reproduced",
            f"Every circle is reached (‖e‖ < {FOLLOW_BAND_M * 100:g} cm for good "
            f"by {settle:.3g} s) and the steady error is at most {w:.2g} m (≤ {CLOSE_TO_ZERO_M * 100:g} cm).",
        )
    return Verdict(
        "partly",
        f"Every circle is reached and followed (‖e‖ < {FOLLOW_BAND_M * 100:g} cm for good by "
        f"{settle:.3g} s), but the steady error stays at {w:.2g} m on {worst}, above "
        f"{CLOSE_TO_ZERO_M * 100:g} cm: the errors are bounded, not close to zero.",
    )


# Claim 2: limits --------------------------------------------------------------------------

_SOURCES = (("commanded", "v_cmd", "w_cmd"), ("applied", "v", "w"), ("achieved", "v_robot", "w_robot"))
LIMIT_RUNS = tuple(f"{sc}/c1" for sc in (*CIRCLES, "square"))


def measure_limits(runs: Runs) -> dict[str, Any]:
    """Per velocity source (commanded before clipping, applied, achieved by the robot) and per
    C1 run of Figs. 4–5 and 9–10: max |V|, max |W| and the samples above the limits (the
    paper's, or the run's own where tighter: ``limits``)."""
    import numpy as np

    limits = {
        key: {
            "v_max": min(PAPER_LIMITS["v_max"], runs[key].experiment.limits.v_max),
            "w_max": min(PAPER_LIMITS["w_max"], runs[key].experiment.limits.w_max),
        }
        for key in LIMIT_RUNS
    }
    out: dict[str, Any] = {"v_max": PAPER_LIMITS["v_max"], "w_max": PAPER_LIMITS["w_max"], "limits": limits}
    for source, vk, wk in _SOURCES:
        per: dict[str, Any] = {}
        for key in LIMIT_RUNS:
            tr = runs[key]
            v_max, w_max = limits[key]["v_max"], limits[key]["w_max"]
            v, w = np.abs(getattr(tr, vk)), np.abs(getattr(tr, wk))
            per[key] = {
                "max_abs_v": float(v.max()),
                "max_abs_w": float(w.max()),
                "samples_over_v": int(np.count_nonzero(v > v_max * (1 + EXCEED_RTOL))),
                "samples_over_w": int(np.count_nonzero(w > w_max * (1 + EXCEED_RTOL))),
                "samples": int(v.size),
            }
        out[source] = {
            "runs": per,
            "max_abs_v": max(d["max_abs_v"] for d in per.values()),
            "max_abs_w": max(d["max_abs_w"] for d in per.values()),
            "samples_over": sum(d["samples_over_v"] + d["samples_over_w"] for d in per.values()),
        }
    out["coverage"] = _coverage(runs, LIMIT_RUNS)
    return out


def rule_limits(m: Mapping[str, Any]) -> Verdict:
    """Checked on every sample of the C1 runs against V_max = 0.55 m/s, W_max = 0.5 rad/s, or
    a run's own limits where tighter. Not reproduced: the applied command exceeds a limit, or a run is shorter than one lap of
    its reference (too short to test). Reproduced: the commanded, applied and achieved
    velocities all stay within. Partly: the applied does, the others do not."""

    def over(source: str) -> str:
        d = m[source]
        return f"{d['samples_over']} samples over, max |V| {d['max_abs_v']:.3g} m/s, max |W| {d['max_abs_w']:.3g} rad/s"

    if m["applied"]["samples_over"]:
        return Verdict("not reproduced", f"The applied command exceeds the limits ({over('applied')}).")
    short = _too_short(m["coverage"])
    if short:
        return Verdict("not reproduced", short)
    bad = [s for s in ("commanded", "achieved") if m[s]["samples_over"]]
    if not bad:
        return Verdict(
            "reproduced",
            "Commanded, applied and achieved V and W stay within the limits "
            f"on every sample (max |V| {m['achieved']['max_abs_v']:.3g} m/s, "
            f"max |W| {m['achieved']['max_abs_w']:.3g} rad/s achieved).",
        )
    parts = [f"{s}: {over(s)}" for s in bad]
    why = []
    if "commanded" in bad:
        why.append("the command leaves the limits where no gain in the box keeps them (the saturator clips it)")
    if "achieved" in bad:
        why.append("the robot's velocity loop overshoots the applied command")
    return Verdict(
        "partly", f"The applied command stays within the limits, but {'; '.join(parts)}: {' and '.join(why)}."
    )


# Claim 3: gains ---------------------------------------------------------------------------

GAIN_RUNS = LIMIT_RUNS


def measure_gains(runs: Runs) -> dict[str, Any]:
    """Per C1 run: the range of k_v and k_w, the samples where a gain is raised above the
    box's k_min, those of them where no limit is active (a raise the limits did not need), the
    feasible samples whose command leaves the limits, and the infeasible samples."""
    import numpy as np

    from trapctl.spec import C1Controller

    out: dict[str, Any] = {"paper_k_bounds": list(PAPER_K_BOUNDS)}
    per: dict[str, Any] = {}
    for key in GAIN_RUNS:
        tr = runs[key]
        spec = tr.experiment.controller
        assert isinstance(spec, C1Controller)  # GAIN_RUNS are C1 runs
        lo, hi = spec.k_bounds
        lim = tr.experiment.limits
        raised = (tr.k_v > lo + GAIN_EPS) | (tr.k_w > lo + GAIN_EPS)
        active = (np.abs(tr.v_cmd) >= lim.v_max * (1 - ACTIVE_RTOL)) | (
            np.abs(tr.w_cmd) >= lim.w_max * (1 - ACTIVE_RTOL)
        )
        over = (np.abs(tr.v_cmd) > lim.v_max * (1 + EXCEED_RTOL)) | (np.abs(tr.w_cmd) > lim.w_max * (1 + EXCEED_RTOL))
        per[key] = {
            "k_bounds": [float(lo), float(hi)],
            "k_v_min": float(tr.k_v.min()),
            "k_v_max": float(tr.k_v.max()),
            "k_w_min": float(tr.k_w.min()),
            "k_w_max": float(tr.k_w.max()),
            "raised_samples": int(np.count_nonzero(raised)),
            "raised_without_active_limit": int(np.count_nonzero(raised & ~active & tr.feasible)),
            "feasible_command_over_limit": int(np.count_nonzero(over & tr.feasible)),
            "infeasible_samples": int(np.count_nonzero(~tr.feasible)),
            "samples": int(tr.t.size),
        }
    out["runs"] = per
    out["k_min"] = min(min(d["k_v_min"], d["k_w_min"]) for d in per.values())
    out["k_max"] = max(max(d["k_v_max"], d["k_w_max"]) for d in per.values())
    for k in ("raised_samples", "raised_without_active_limit", "feasible_command_over_limit", "infeasible_samples"):
        out[k] = sum(d[k] for d in per.values())
    out["coverage"] = _coverage(runs, GAIN_RUNS)
    return out


def rule_gains(m: Mapping[str, Any]) -> Verdict:
    """Not reproduced: a gain leaves the paper's box 0.94 ≤ k < 1, or a run is shorter than one
    lap of its reference (too short to test). Reproduced: the gains stay
    in it, rise above k_min on some samples, every raise has a limit active, and every sample
    keeps the limits. Partly: in the box, but some sample has no gain in the box that keeps the
    limits (infeasible), a raise without an active limit, or no raise at all."""
    lo, hi = PAPER_K_BOUNDS
    if m["k_min"] < lo or m["k_max"] >= hi:
        return Verdict(
            "not reproduced",
            f"The gains leave the paper's box {lo:g} ≤ k < {hi:g} "
            f"(they range over [{m['k_min']:.4g}, {m['k_max']:.4g}]).",
        )
    short = _too_short(m["coverage"])
    if short:
        return Verdict("not reproduced", short)
    if m["raised_samples"] == 0:
        return Verdict("partly", "The gains stay in the box but never move from k_min: the limits were never at risk.")
    issues = []
    if m["infeasible_samples"]:
        issues.append(
            f"on {m['infeasible_samples']} samples no gains in the box keep both limits "
            f"(the fallback is used and the command clipped)"
        )
    if m["raised_without_active_limit"]:
        issues.append(f"{m['raised_without_active_limit']} raises have no active limit")
    if m["feasible_command_over_limit"]:
        issues.append(f"{m['feasible_command_over_limit']} feasible samples command beyond a limit")
    base = (
        f"The gains stay in [{m['k_min']:.4g}, {m['k_max']:.4g}] and rise above k_min on "
        f"{m['raised_samples']} samples, each time with a limit active"
    )
    if not issues:
        return Verdict("reproduced", base + ", and every sample keeps the limits.")
    return Verdict("partly", base + ", but " + "; ".join(issues) + ".")


# Claim 4: square --------------------------------------------------------------------------


def measure_square(runs: Runs) -> dict[str, Any]:
    """C1 on the square: when ‖e‖ first drops below 1 cm ("on the trajectory"), the largest ‖e‖
    after that, and the fraction of the samples after that below 1 cm; the steady max ‖e‖;
    C1's and C2's ISE for context."""
    import numpy as np

    from trapctl.metrics import compute_metrics, ise
    from trapctl.spec import SquareTrajectory

    tr = runs["square/c1"]
    e = tr.e_norm
    below = e < CLOSE_TO_ZERO_M
    enter = _first_time(tr.t, below)
    out: dict[str, Any] = {
        "enter_10mm_s": enter,
        "max_error_after_enter_m": None,
        "fraction_below_10mm_after_enter": None,
    }
    if enter is not None:
        after = tr.t >= enter - 1e-9
        out["max_error_after_enter_m"] = float(e[after].max())
        out["fraction_below_10mm_after_enter"] = float(np.count_nonzero(below & after) / np.count_nonzero(after))
    out["steady_state_max_error_m"] = compute_metrics(tr)["steady_state_max_error"]
    out["infeasible_samples"] = int(np.count_nonzero(~tr.feasible))
    # Why the corners cost: a 90° turn at W_max takes (π/2)/W_max while the reference moves on.
    w_max = tr.experiment.limits.w_max
    out["w_max"] = float(w_max)
    out["corner_turn_time_s"] = float(math.pi / 2 / w_max)
    traj = tr.experiment.trajectory
    assert isinstance(traj, SquareTrajectory)  # the corners claim is measured on the square
    out["reference_travel_during_turn_m"] = float(traj.speed * math.pi / 2 / w_max)
    out["ise_c1"] = ise(tr)
    out["ise_c2"] = ise(runs["square/c2"])
    out["duration_s"] = float(tr.t[-1])
    out["lap_s"] = lap_s(tr.experiment)
    out["after_enter_s"] = None if enter is None else out["duration_s"] - enter
    return out


def rule_square(m: Mapping[str, Any]) -> Verdict:
    """Once ‖e‖ first drops below 1 cm: reproduced if it never exceeds 1 cm again; partly if it
    stays below 1 cm at least half of the time; not reproduced otherwise (or if never below, or
    if the run ends less than one lap of the square after: too short to test its corners)."""
    if m["after_enter_s"] is not None and m["after_enter_s"] < m["lap_s"] * (1 - 1e-9):
        return Verdict(
            "not reproduced",
            f"The run is too short to test it: it ends {m['after_enter_s']:.3g} s after "
            f"‖e‖ first drops below 1 cm, less than one lap of the square ({m['lap_s']:.3g} s).",
        )
    if m["enter_10mm_s"] is None:
        return Verdict("not reproduced", "‖e‖ never drops below 1 cm on the square.")
    mx, frac = m["max_error_after_enter_m"], m["fraction_below_10mm_after_enter"]
    if mx < CLOSE_TO_ZERO_M:
        return Verdict(
            "reproduced",
            f"After reaching the square at {m['enter_10mm_s']:.3g} s, ‖e‖ stays below 1 cm (max {mx:.2g} m).",
        )
    tail = (
        f"after first reaching 1 cm at {m['enter_10mm_s']:.3g} s, ‖e‖ is below 1 cm only "
        f"{frac:.1%} of the time and peaks at {mx:.2g} m at the corners"
    )
    if frac >= SQUARE_PARTLY_FRACTION:
        return Verdict("partly", tail[0].upper() + tail[1:] + ".")
    why = ""
    if "corner_turn_time_s" in m:
        why = (
            f" (a 90° turn at W_max = {m['w_max']:g} rad/s takes {m['corner_turn_time_s']:.3g} s, while the "
            f"reference moves {m['reference_travel_during_turn_m']:.2g} m along the next side)"
        )
    return Verdict("not reproduced", tail[0].upper() + tail[1:] + why + ".")


# Claim 5: comparison ----------------------------------------------------------------------


def measure_comparison(runs: Runs) -> dict[str, Any]:
    """ISE (eq. 28) and its x and y parts per controller on the eight; C1's rank among C1–C4,
    C4/C1 and C1/(lowest of C1–C4)."""
    from trapctl.metrics import ise

    rows: dict[str, Any] = {}
    for v in SCENARIO_VARIANTS["eight"]:
        tr = runs[f"eight/{v}"]
        T0 = tr.experiment.sample_time
        rows[v] = {
            "ise": ise(tr),
            "ise_x": float(T0 * (tr.e_x**2).sum()),
            "ise_y": float(T0 * (tr.e_y**2).sum()),
            "clipped_samples": int(tr.clipped.sum()),
        }
    paper = sorted(PAPER_COMPARISON, key=lambda v: (rows[v]["ise"], v))
    return {
        "controllers": rows,
        "ranking_c1_c4": paper,
        "ranking_all": sorted(rows, key=lambda v: (rows[v]["ise"], v)),
        "c1_rank_c1_c4": paper.index("c1") + 1,
        "c4_over_c1": rows["c4"]["ise"] / rows["c1"]["ise"],
        "c1_over_lowest": rows["c1"]["ise"] / rows[paper[0]]["ise"],
        "coverage": _coverage(runs, [f"eight/{v}" for v in SCENARIO_VARIANTS["eight"]]),
    }


def rule_comparison(m: Mapping[str, Any]) -> Verdict:
    """Two parts: (a) C1 has the lowest ISE of C1–C4; (b) C4 is close: its ISE within 10 % of
    C1's. Both → reproduced, one → partly, neither → not reproduced; not reproduced too if a run
    is shorter than one lap of the eight (too short to test: the ISE would be the approach's)."""
    short = _too_short(m["coverage"])
    if short:
        return Verdict("not reproduced", short)
    a = m["c1_rank_c1_c4"] == 1
    b = abs(m["c4_over_c1"] - 1.0) <= C4_CLOSE_REL
    rk = " < ".join(v.upper() for v in m["ranking_c1_c4"])
    sa = (
        "C1 has the lowest ISE"
        if a
        else f"C1 is {m['c1_rank_c1_c4']}th of C1–C4, {m['c1_over_lowest'] - 1:.1%} above {m['ranking_c1_c4'][0].upper()}"
    )
    sb = f"C4 is {'within' if b else 'not within'} {C4_CLOSE_REL:.0%} of C1 ({m['c4_over_c1'] - 1:+.1%})"
    reason = f"Ranking by ISE: {rk}; {sa}, and {sb}."
    verdict = "reproduced" if a and b else "partly" if a or b else "not reproduced"
    return Verdict(verdict, reason.replace("1th", "1st").replace("2th", "2nd").replace("3th", "3rd"))


# Claim 6: the appendix --------------------------------------------------------------------


def _heading_errors(tr: Trace) -> Any:
    """e_θ,n = θez,n − θ_n for n = 1 .. N (θez,n is computed at sample n − 1), rad."""
    return tr.theta_ez[:-1] - tr.theta[1:]


def _ratios(e: Any, clipped: Any, floor: float) -> Any:
    import numpy as np

    ok = (np.abs(e[:-1]) > floor) & ~clipped[: len(e) - 1]
    return e[1:][ok] / e[:-1][ok]


def measure_appendix(runs: Mapping[str, Trace]) -> dict[str, Any]:
    """Kinematic plant, ZOH, C2 with fixed gains, no limits active: the ratios e_n+1/e_n of the
    heading error (A.6) and of the position error on a straight line (A.20, e_θ = 0), against
    2k − 1; the FOH position rate against the largest |root| of z² − kz + (1 − k)."""
    import numpy as np

    out: dict[str, Any] = {"heading": {}, "position": {}}
    for k in APPENDIX_KS:
        trh = runs[f"heading-zoh-k{k:g}"]
        r = _ratios(_heading_errors(trh), trh.clipped[1:], 1e-5)
        out["heading"][f"{k:g}"] = {
            "k": k,
            "expected": 2 * k - 1,
            "samples": int(r.size),
            "max_abs_deviation": float(np.max(np.abs(r - (2 * k - 1)))) if r.size else None,
        }
        trp = runs[f"position-zoh-k{k:g}"]
        r = _ratios(trp.e_x, trp.clipped, 5e-5)
        out["position"][f"{k:g}"] = {
            "k": k,
            "expected": 2 * k - 1,
            "samples": int(r.size),
            "max_abs_deviation": float(np.max(np.abs(r - (2 * k - 1)))) if r.size else None,
        }
    devs = [d["max_abs_deviation"] for part in ("heading", "position") for d in out[part].values()]
    out["max_abs_deviation"] = None if any(d is None for d in devs) else max(devs)
    out["min_samples"] = min(d["samples"] for part in ("heading", "position") for d in out[part].values())
    trf = runs[f"position-foh-k{FOH_K:g}"]
    e = trf.e_x
    n = np.flatnonzero(np.abs(e) > 1e-8)
    tail = n[len(n) // 2 : -1]
    rate = np.abs(e[tail + 1] / e[tail]) if tail.size else np.array([])
    out["foh"] = {
        "k": FOH_K,
        "expected_zoh": 2 * FOH_K - 1,
        "dominant_root": float(max(abs(z) for z in np.roots([1.0, -FOH_K, 1.0 - FOH_K]))),
        "measured_rate": float(np.median(rate)) if rate.size else None,
    }
    return out


def rule_appendix(m: Mapping[str, Any]) -> Verdict:
    """Under ZOH, for every k tested: reproduced if e_n+1/e_n = 2k − 1 within 1e-6 on every
    sample (heading and position); partly within 0.05; not reproduced otherwise."""
    dev = m["max_abs_deviation"]
    ks = ", ".join(m["heading"])
    foh = m["foh"]
    note = (
        f" Under FOH (velocities ramping as in (2)) it still converges, but at the root "
        f"{foh['dominant_root']:.4g} of z² − kz + (1 − k) (measured {_g(foh['measured_rate'], 4)}) "
        f"instead of 2k − 1 = {foh['expected_zoh']:.4g} at k = {foh['k']:g}."
    )
    if dev is None or m["min_samples"] < 3:
        return Verdict("not reproduced", "Too few unclipped samples with a measurable error to test the ratio.")
    if dev <= APPENDIX_TOL:
        return Verdict(
            "reproduced",
            f"With the command held over the sample, e_n+1/e_n = 2k − 1 within "
            f"{dev:.1e} for k = {ks}, heading and position." + note,
        )
    v = "partly" if dev <= APPENDIX_PARTLY_TOL else "not reproduced"
    return Verdict(v, f"The ratio e_n+1/e_n departs from 2k − 1 by up to {dev:.3g} (k = {ks})." + note)


def measure_one_step(runs: Mapping[str, Trace]) -> dict[str, Any]:
    """k ≈ 0 (``K_ZERO``), ZOH: the first ratios e_1/e_0 of the heading and the position error,
    and the heading ratios of the first ten samples."""
    import numpy as np

    trh = runs[f"heading-zoh-k{K_ZERO:g}"]
    eh = _heading_errors(trh)
    # e_θ,0 := θez,0 − θ_0 with θez,0 := θez,1 (docs/architecture.md#control-law); e_θ,1 from the first sample.
    e0 = float(trh.theta_ez[0] - trh.theta[0])
    rh = eh[:10] / np.concatenate([[e0], eh[:9]])
    trp = runs[f"position-zoh-k{K_ZERO:g}"]
    return {
        "k": K_ZERO,
        "heading_e0": e0,
        "heading_e1": float(eh[0]),
        "heading_ratio_first": float(eh[0] / e0),
        "heading_ratio_first10_max_dev_from_minus1": float(np.max(np.abs(rh + 1.0))),
        "position_e0": float(trp.e_x[0]),
        "position_e1": float(trp.e_x[1]),
        "position_ratio_first": float(trp.e_x[1] / trp.e_x[0]),
        # After the flip the robot is ahead: b points backwards, V = |b| >= 0 with θez = atan2(b)
        # turns the robot round instead of backing up.
        "position_max_abs_w_first10": float(np.max(np.abs(trp.w[:10]))),
        "position_max_error_first20_m": float(np.max(trp.e_norm[:20])),
    }


def rule_one_step(m: Mapping[str, Any]) -> Verdict:
    """Reproduced if |e_1| ≤ 1e-3 |e_0| for the heading and the position; otherwise not
    reproduced, saying what the error does instead."""
    rh, rp = m["heading_ratio_first"], m["position_ratio_first"]
    if abs(rh) <= ONE_STEP_REL and abs(rp) <= ONE_STEP_REL:
        return Verdict("reproduced", f"|e_1|/|e_0| = {abs(rh):.2g} (heading), {abs(rp):.2g} (position).")
    flips = abs(rh + 1) <= ONE_STEP_REL and abs(rp + 1) <= ONE_STEP_REL
    what = (
        "the error only flips sign and keeps its size: 2k − 1 = −1 at k = 0, so it neither "
        "reaches the reference nor decays"
        if flips
        else "the error does not vanish after one step"
    )
    turn = ""
    if flips and m.get("position_max_error_first20_m", 0.0) > abs(m["position_e0"]) * (1 + ONE_STEP_REL):
        turn = (
            f" On the line, the robot is then ahead of the reference and V = |b| ≥ 0 cannot back up: "
            f"the law turns it round (|W| up to {m['position_max_abs_w_first10']:.3g} rad/s) and ‖e‖ grows "
            f"to {m['position_max_error_first20_m']:.2g} m within 2 s."
        )
    return Verdict(
        "not reproduced",
        f"Under ZOH with k = {m['k']:g}, e_1/e_0 = {rh:.10g} (heading) and {rp:.10g} (position): {what}.{turn}",
    )


# --- the claims as data --------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: what it says and where, the runs it needs, how it is measured
    and the rule that judges the numbers."""

    id: str
    number: str
    text: str
    where: str
    runs: tuple[str, ...]
    measure: Callable[[Mapping[str, Any]], dict[str, Any]]
    rule: Callable[[Mapping[str, Any]], Verdict]
    figures: tuple[str, ...] = ()
    appendix: bool = False  # judged once, on the appendix's kinematic ZOH runs

    @property
    def rule_text(self) -> str:
        return " ".join((self.rule.__doc__ or "").split())


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "circles",
        "1",
        "The controller reaches and follows each circle (r = 1.5, 2, 2.5 m), with "
        "bounded tracking errors close to zero once on the trajectory.",
        "§V.A, Figs. 2–3",
        tuple(f"{sc}/c1" for sc in CIRCLES),
        measure_circles,
        rule_circles,
        ("fig02", "fig03"),
    ),
    Claim(
        "limits",
        "2",
        "V and W never exceed V_max = 0.55 m/s and W_max = 0.5 rad/s (commanded, "
        "applied and achieved by the robot, each checked).",
        "§V.A–B, Figs. 4–5, 9–10",
        LIMIT_RUNS,
        measure_limits,
        rule_limits,
        ("fig04", "fig05", "fig09", "fig10"),
    ),
    Claim(
        "gains",
        "3",
        "The gains stay within their bounds (0.94 < k < 1) and change to keep the velocities within the limits.",
        "§V.A–B, Figs. 6, 11",
        GAIN_RUNS,
        measure_gains,
        rule_gains,
        ("fig06", "fig11"),
    ),
    Claim(
        "square",
        "4",
        "On the square, the tracking errors are below 0.01 m once the robot is on the trajectory.",
        "§V.B, Figs. 7–8",
        ("square/c1", "square/c2"),
        measure_square,
        rule_square,
        ("fig07", "fig08"),
    ),
    Claim(
        "comparison",
        "5",
        "On the eight, C1 has the lowest tracking cost (ISE, eq. 28) of C1–C4, with C4 close to it.",
        "§V.C, Figs. 14–17",
        tuple(f"eight/{v}" for v in SCENARIO_VARIANTS["eight"]),
        measure_comparison,
        rule_comparison,
        ("fig14", "fig15", "fig16", "fig17"),
    ),
    Claim(
        "appendix",
        "6a",
        "The errors decay geometrically: e_θ,n+1 = (2k_w − 1) e_θ,n (A.6) and "
        "e_n+1 = (2k_v − 1) e_n + O(e_θ) (A.20–A.21), so 0 < k < 1 converges.",
        "Appendix, Theorem 1",
        tuple(f"appendix/{n}" for n in APPENDIX_SPECS if f"k{K_ZERO:g}" not in n),
        measure_appendix,
        rule_appendix,
        ("figA",),
        appendix=True,
    ),
    Claim(
        "one-step",
        "6b",
        "With k_v = 0 the robot reaches the reference in one step.",
        "§III, after eq. (9)",
        (f"appendix/heading-zoh-k{K_ZERO:g}", f"appendix/position-zoh-k{K_ZERO:g}"),
        measure_one_step,
        rule_one_step,
        ("figA",),
        appendix=True,
    ),
)


def judge(claim: Claim, runs: Mapping[str, Trace]) -> tuple[dict[str, Any], Verdict]:
    """Measure ``claim`` on ``runs`` (its run keys → Trace) and apply its rule."""
    measured = claim.measure(runs)
    return measured, claim.rule(measured)


# --- figures -------------------------------------------------------------------------------


def _circle_label(sc: str) -> str:
    return f"r = {PAPER_SPECS[sc]['trajectory']['radius']:g} m"


def _label(v: str) -> str:
    return v.upper() if v[0] == "c" and v[1:].isdigit() else v


_FIG_SLUGS = {
    "fig02": "circles-paths",
    "fig03": "circles-errors",
    "fig04": "circles-v",
    "fig05": "circles-w",
    "fig06": "circles-gains",
    "fig07": "square-path",
    "fig08": "square-errors",
    "fig09": "square-v",
    "fig10": "square-w",
    "fig11": "square-gains",
    "fig14": "eight-paths",
    "fig15": "eight-abs-ex",
    "fig16": "eight-abs-ey",
    "fig17": "eight-ise",
    "figA": "appendix-decay",
}


def _figures(
    plants: Sequence[str],
    traces: Mapping[str, Trace],
    folder: Path,
    tick: Callable[[str], None],
    optima: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Draw the figures into ``folder``; return [{file, paper, caption, plant}] (file relative
    to the reproduce folder). With ``optima`` (``<plant>/<scenario>`` → Optimum, ``--bound``),
    the paths figures (Figs. 2, 7, 14) also draw each scenario's optimum path."""
    from trapctl import plots
    from trapctl.paper_figures import figure_appendix, figure_velocity_panels, save_png

    folder.mkdir(parents=True, exist_ok=True)
    out: list[dict[str, Any]] = []

    def add(fig_id: str, paper: str, caption: str, plant: str | None, draw: Callable[[Path], Any]) -> None:
        slug = f"{fig_id}-{_FIG_SLUGS[fig_id]}"
        name = f"{slug}-{plant}.png" if plant else f"{slug}.png"
        tick(f"figure {name}")
        draw(folder / name)
        out.append({"id": fig_id, "file": f"{FIGURES_DIR}/{name}", "paper": paper, "caption": caption, "plant": plant})

    for p in plants:
        circ = {_circle_label(sc): traces[f"{p}/{sc}/c1"] for sc in CIRCLES}
        sq = {"C1": traces[f"{p}/square/c1"]}
        eight = {_label(v): traces[f"{p}/eight/{v}"] for v in SCENARIO_VARIANTS["eight"]}

        def paths(ts: Mapping[str, Trace], scenarios: Sequence[str], plant: str) -> Callable[[Path], Any]:
            if not optima:
                return lambda f: plots.plot_paths(ts, f)
            from trapctl.plots import plot_optimum_path

            opts = {_circle_label(sc) if len(scenarios) > 1 else "": optima[f"{plant}/{sc}"] for sc in scenarios}
            return lambda f: plot_optimum_path(dict(ts), opts if len(opts) > 1 else opts[""], f)

        opt_note = " The thick grey line is the best known whole-run optimum's path." if optima else ""
        add("fig02", "Fig. 2", "Circles: reference and robot paths (C1)." + opt_note, p, paths(circ, CIRCLES, p))
        add(
            "fig03",
            "Fig. 3",
            "Circles: tracking errors |e_x|, |e_y| and ‖e‖ vs time (C1).",
            p,
            lambda f: plots.plot_errors(circ, f),
        )
        add(
            "fig04",
            "Fig. 4",
            "Circles: V commanded, applied, achieved by the robot, and ±V_max (C1).",
            p,
            lambda f: save_png(figure_velocity_panels(circ, "v", f"Fig. 4 — circles, V (C1), plant {p}"), f),
        )
        add(
            "fig05",
            "Fig. 5",
            "Circles: W commanded, applied, achieved by the robot, and ±W_max (C1).",
            p,
            lambda f: save_png(figure_velocity_panels(circ, "w", f"Fig. 5 — circles, W (C1), plant {p}"), f),
        )
        add("fig06", "Fig. 6", "Circles: gains k_v, k_w and their box (C1).", p, lambda f: plots.plot_gains(circ, f))
        add("fig07", "Fig. 7", "Square: reference and robot path (C1)." + opt_note, p, paths(sq, ("square",), p))
        add(
            "fig08",
            "Fig. 8",
            "Square: tracking errors and ‖e‖ with the 1 cm band (C1).",
            p,
            lambda f: plots.plot_errors(sq, f),
        )
        add(
            "fig09",
            "Fig. 9",
            "Square: V commanded, applied, achieved, and ±V_max (C1).",
            p,
            lambda f: save_png(figure_velocity_panels(sq, "v", f"Fig. 9 — square, V (C1), plant {p}"), f),
        )
        add(
            "fig10",
            "Fig. 10",
            "Square: W commanded, applied, achieved, and ±W_max (C1).",
            p,
            lambda f: save_png(figure_velocity_panels(sq, "w", f"Fig. 10 — square, W (C1), plant {p}"), f),
        )
        add("fig11", "Fig. 11", "Square: gains k_v, k_w and their box (C1).", p, lambda f: plots.plot_gains(sq, f))
        add(
            "fig14",
            "Fig. 14",
            "Eight: reference and robot paths of every controller." + opt_note,
            p,
            paths(eight, ("eight",), p),
        )
        add(
            "fig15",
            "Fig. 15",
            "Eight: |e_x| vs time per controller.",
            p,
            lambda f: plots.plot_error_component(eight, f, "x"),
        )
        add(
            "fig16",
            "Fig. 16",
            "Eight: |e_y| vs time per controller.",
            p,
            lambda f: plots.plot_error_component(eight, f, "y"),
        )
        add(
            "fig17",
            "Fig. 17",
            "Eight: tracking cost (ISE, eq. 28) per controller.",
            p,
            lambda f: plots.plot_ise(eight, f),
        )

    def appendix(f: Path) -> Any:
        import numpy as np

        series: dict[str, dict[str, Any]] = {"heading": {}, "position": {}}
        for k in APPENDIX_KS:
            eh = _heading_errors(traces[f"appendix/heading-zoh-k{k:g}"])
            ep = traces[f"appendix/position-zoh-k{k:g}"].e_x
            # down to 1e-12: below it float rounding, not the law, sets the ratio
            mh = min(60, int(np.count_nonzero(np.abs(eh) > 1e-12)))
            mp = min(60, int(np.count_nonzero(np.abs(ep) > 1e-12)))
            series["heading"][f"k_w = {k:g}"] = {"n": np.arange(1, mh + 1), "e": eh[:mh], "k": k}
            series["position"][f"k_v = {k:g}"] = {"n": np.arange(mp), "e": ep[:mp], "k": k}
        trh = traces[f"appendix/heading-zoh-k{K_ZERO:g}"]
        e0 = float(trh.theta_ez[0] - trh.theta[0])
        eh = np.concatenate([[e0], _heading_errors(trh)[:10]])
        ep = traces[f"appendix/position-zoh-k{K_ZERO:g}"].e_x[:2]
        signed = {
            f"heading, k_w = {K_ZERO:g}": {"n": np.arange(eh.size), "e": eh / e0},
            f"position, k_v = {K_ZERO:g} (first step)": {"n": np.arange(ep.size), "e": ep / ep[0]},
        }
        return save_png(
            figure_appendix(
                series, "Appendix: error decay under ZOH (kinematic plant, C2 fixed gains, limits lifted)", signed
            ),
            f,
        )

    add(
        "figA",
        "Appendix",
        "Appendix: measured |e_n| against (2k − 1)ⁿ |e_0| under ZOH, heading and "
        "position, for k = " + ", ".join(f"{k:g}" for k in (*APPENDIX_KS, K_ZERO)) + ".",
        None,
        appendix,
    )
    return out


# --- what the numbers depend on ------------------------------------------------------------


def _choices(plants: Sequence[str], overrides: Sequence[str]) -> list[dict[str, str]]:
    return [
        {
            "choice": "plant model",
            "ours": "kinematic: the exact unicycle, command held over the sample (ZOH); pioneer3at: the "
            "unicycle behind the velocity-input model of Martins et al. (2008), RK4, 20 substeps",
            "how": "`--plant kinematic`, `--plant pioneer3at` or `--plant both`",
        },
        {
            "choice": "plant parameter set",
            "ours": "no 3-AT set is published: the Pioneer 3-DX set θ = [0.5338, 0.2168, −0.0134, 0.9560, "
            "−0.0843, 1.0590] (Martins & Brandão 2018); robot limits 0.7 m/s, 140°/s",
            "how": "`--plant pioneer3at --set robot.dynamics=[θ1,θ2,θ3,θ4,θ5,θ6]` "
            "(also `robot.v_limit`, `robot.w_limit`, `robot.delay_samples`, `robot.noise.position_std`)",
        },
        {
            "choice": "infeasible-sample fallback (C1)",
            "ours": "`least_violation`: minimise max(|V|/V_max, |W|/W_max) over the box, then clip",
            "how": "`--set c1.fallback=k_max` (both gains at k_max)",
        },
        {
            "choice": "k bounds (C1)",
            "ours": "[0.94, 0.999] for both gains (the paper: 0.94 < k < 1, eqs. 25–26); NLP solved "
            "exactly (global optimum)",
            "how": "`--set c1.k_bounds=[0.9,0.99]`; `--set c1.solver=slsqp` for the paper's local solver",
        },
        {"choice": "C2 gains", "ours": "k_v = k_w = 0.94 (§V.C)", "how": "`--set c2.k_v=0.9 --set c2.k_w=0.9`"},
        {
            "choice": "our reading of C3 ([18])",
            "ours": "the paper does not identify [18]: Kanayama et al. (ICRA 1990), K_x = 1.2, K_y = 4, "
            "K_θ = 4 (critical damping at 0.3 m/s, ω_n = 0.6 rad/s)",
            "how": "`--set c3.k_x=… --set c3.k_y=… --set c3.k_theta=…`",
        },
        {
            "choice": "our reading of C4 ([3])",
            "ours": "the paper gives no rules: a fuzzy controller built from [3]'s three ingredients, "
            "limits kept by construction, scales E_x = 0.2 m, E_y = 0.1 m, E_θ = 0.15 rad, reserve 0.2",
            "how": "`--set c4.e_x_scale=… --set c4.e_y_scale=… --set c4.e_theta_scale=… --set c4.reserve=…`",
        },
        {
            "choice": "values the paper does not give",
            "ours": "circle and square speed 0.3 m/s, heading 0, ccw; square side 2 m; eight 3 m × 2 m "
            "(Gerono), 60 s per lap; 90 s per run; seed 0",
            "how": "`--set trajectory.speed=…` (circles and square), `trajectory.side=…`, `trajectory.period=…`, "
            "`trajectory.amplitude_x=…` (each where the trajectory has it), `--set duration=…`; per experiment: "
            "`trapctl run configs/<x>.yaml --set …`",
        },
        {
            "choice": "thresholds of the rules",
            "ours": f"close to zero {CLOSE_TO_ZERO_M * 100:g} cm; follows within {FOLLOW_BAND_M * 100:g} cm; "
            f"C4 close within {C4_CLOSE_REL:.0%}; exceeding a limit > (1 + {EXCEED_RTOL:g})·limit; "
            f"one step |e_1| ≤ {ONE_STEP_REL:g}·|e_0|",
            "how": "the constants at the top of `trapctl/reproduce.py`",
        },
    ]


# --- results and report --------------------------------------------------------------------


@dataclass(frozen=True)
class ReproduceResult:
    """What :func:`reproduce` wrote: the folder, the results (results.json) and the files."""

    path: Path
    results: dict[str, Any]
    files: list[Path] = field(default_factory=list)


_SUMMARY_KEYS = (
    "ise",
    "iae",
    "rmse",
    "settle_50mm_s",
    "settle_10mm_s",
    "steady_state_max_error",
    "max_abs_v_cmd",
    "max_abs_w_cmd",
    "max_abs_v",
    "max_abs_w",
    "max_abs_v_robot",
    "max_abs_w_robot",
    "clipped_samples",
    "infeasible_samples",
    "samples",
)


def _command(plants: Sequence[str], fmt: str, overrides: Sequence[str], bound: bool = False) -> str:
    plant = "both" if tuple(plants) == PLANTS else ",".join(plants)
    parts = ["trapctl reproduce", f"--plant {plant}", f"--format {fmt}"]
    parts += [f"--set {o}" for o in overrides]
    parts += ["--bound"] if bound else []
    return " ".join(parts)


def _cell(value: Any) -> str:
    """A Markdown table cell, as comparison.md writes one: numbers to 4 significant digits,
    ``|`` escaped."""
    from trapctl.compare import md_cell
    from trapctl.units import format_value

    return md_cell(format_value(value))


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(_cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return lines + [""]


def _measured_tables(claim_id: str, m: Mapping[str, Any], folders: Mapping[str, str], plant: str) -> list[str]:
    """The measured numbers of one claim on one plant as Markdown tables."""

    def folder(key: str) -> str:
        return f"`{folders[f'{plant}/{key}' if plant != 'appendix' else f'appendix/{key}']}`"

    if claim_id == "circles":
        return _table(
            ["circle", "settles within 5 cm at (s)", "max ‖e‖ after (m)", "max ‖e‖ last 30 s (m)", "run folder"],
            [
                [
                    sc,
                    d["settle_50mm_s"],
                    d["max_error_after_settle_m"],
                    d["steady_state_max_error_m"],
                    folder(f"{sc}/c1"),
                ]
                for sc, d in m.items()
            ],
        )
    if claim_id == "limits":
        rows = []
        for source, _, _ in _SOURCES:
            for key, d in m[source]["runs"].items():
                lim = m["limits"][key]
                rows.append(
                    [
                        source,
                        key.split("/")[0],
                        f"{lim['v_max']:g} / {lim['w_max']:g}",
                        d["max_abs_v"],
                        d["samples_over_v"],
                        d["max_abs_w"],
                        d["samples_over_w"],
                        folder(key),
                    ]
                )
        return _table(
            [
                "velocity",
                "run",
                "V_max / W_max",
                "max |V| (m/s)",
                "samples > V_max",
                "max |W| (rad/s)",
                "samples > W_max",
                "run folder",
            ],
            rows,
        )
    if claim_id == "gains":
        return _table(
            [
                "run",
                "k_v range",
                "k_w range",
                "raised",
                "raised, no limit active",
                "infeasible",
                "feasible, command beyond a limit",
                "run folder",
            ],
            [
                [
                    key.split("/")[0],
                    f"[{d['k_v_min']:.4g}, {d['k_v_max']:.4g}]",
                    f"[{d['k_w_min']:.4g}, {d['k_w_max']:.4g}]",
                    d["raised_samples"],
                    d["raised_without_active_limit"],
                    d["infeasible_samples"],
                    d["feasible_command_over_limit"],
                    folder(key),
                ]
                for key, d in m["runs"].items()
            ],
        )
    if claim_id == "square":
        return _table(
            [
                "below 1 cm first at (s)",
                "max ‖e‖ after (m)",
                "time below 1 cm after",
                "max ‖e‖ last 30 s (m)",
                "infeasible samples",
                "ISE C1",
                "ISE C2",
                "run folders",
            ],
            [
                [
                    m["enter_10mm_s"],
                    m["max_error_after_enter_m"],
                    None
                    if m["fraction_below_10mm_after_enter"] is None
                    else f"{m['fraction_below_10mm_after_enter']:.1%}",
                    m["steady_state_max_error_m"],
                    m["infeasible_samples"],
                    m["ise_c1"],
                    m["ise_c2"],
                    folder("square/c1") + ", " + folder("square/c2"),
                ]
            ],
        )
    if claim_id == "comparison":
        return _table(
            ["rank", "controller", "ISE (m²·s)", "ISE x", "ISE y", "clipped samples", "run folder"],
            [
                [
                    i + 1,
                    _label(v),
                    m["controllers"][v]["ise"],
                    m["controllers"][v]["ise_x"],
                    m["controllers"][v]["ise_y"],
                    m["controllers"][v]["clipped_samples"],
                    folder(f"eight/{v}"),
                ]
                for i, v in enumerate(m["ranking_all"])
            ],
        )
    if claim_id == "appendix":
        rows = [
            [
                part,
                d["k"],
                d["expected"],
                d["samples"],
                None if d["max_abs_deviation"] is None else f"{d['max_abs_deviation']:.1e}",
                folder(f"{part}-zoh-k{d['k']:g}"),
            ]
            for part in ("heading", "position")
            for d in m[part].values()
        ]
        f = m["foh"]
        rows.append(
            [
                "position, FOH",
                f["k"],
                f"root {f['dominant_root']:.4g}",
                "—",
                f"measured {_g(f['measured_rate'], 4)}",
                folder(f"position-foh-k{f['k']:g}"),
            ]
        )
        return _table(["error", "k", "expected ratio", "samples", "max deviation", "run folder"], rows)
    if claim_id == "one-step":
        return _table(
            ["error", "e_0", "e_1", "e_1 / e_0", "run folder"],
            [
                [
                    "heading (rad)",
                    m["heading_e0"],
                    m["heading_e1"],
                    m["heading_ratio_first"],
                    folder(f"heading-zoh-k{m['k']:g}"),
                ],
                [
                    "position (m)",
                    m["position_e0"],
                    m["position_e1"],
                    m["position_ratio_first"],
                    folder(f"position-zoh-k{m['k']:g}"),
                ],
            ],
        )
    return []


def render_markdown(results: Mapping[str, Any]) -> str:
    """report.md from results.json alone (so every number of the report is in results.json)."""
    plants = results["plants"]
    folders = {k: r["folder"] for k, r in results["runs"].items()}
    figs = results["figures"]
    L: list[str] = [
        "# Reproducing Serrano, Godoy, Rómoli, Scaglia in simulation",
        "",
        f"Generated by trapctl {results['trapctl_version']} with `{results['command']}`. "
        f"Plants: {', '.join(plants)}. Every number below is in `{RESULTS_FILE}`; each run folder "
        f"holds its resolved spec, summary and MCAP log.",
        "",
        "Each verdict is computed by a rule written in `trapctl/reproduce.py` from the measured numbers "
        "(the rule is quoted with each claim). Limits are judged against the paper's V_max = 0.55 m/s and "
        "W_max = 0.5 rad/s (or a run's own, where tighter) and the gains against its box 0.94 ≤ k < 1, "
        "whatever the runs were given.",
        "",
        "## Verdicts",
        "",
    ]
    head = ["claim", "where"] + [f"{p}" for p in plants] + ["overall"]
    rows = []
    for c in results["claims"]:
        cells = [f"{c['number']}. {c['text']}", c["where"]]
        for p in plants:
            cells.append(c["results"][p]["verdict"] if p in c["results"] else "—")
        cells.append(f"**{c['verdict']}**")
        rows.append(cells)
    L += _table(head, rows)
    L += [
        "Claims 6a and 6b are checked once, on the kinematic plant with the command held over the "
        "sample (ZOH), where the appendix's substitution is exact.",
        "",
    ]
    for c in results["claims"]:
        L += [f"## Claim {c['number']}: {c['where']}", "", f"> {c['text']}", "", f"**Rule.** {c['rule']}", ""]
        for scope, r in c["results"].items():
            label = "kinematic plant, ZOH" if scope == "appendix" else f"{scope} plant"
            L += [f"### Measured: {label}", ""]
            L += _measured_tables(c["id"], r["measured"], folders, scope)
            L += [f"**Verdict ({label}): {r['verdict']}.** {r['reason']}", ""]
        shown = [f for f in figs if f["id"] in c["figures"]]
        if shown:
            L += [
                "Figures: "
                + ", ".join(f"[{f['paper']} ({f['plant'] or 'kinematic, ZOH'})](#{_anchor(f)})" for f in shown)
                + ".",
                "",
            ]
    L += [
        "## Figures",
        "",
        "Named after the paper's figure numbers; one set per plant. Velocity figures show the command "
        "before clipping, the applied command (after the saturator), the robot's achieved velocity and "
        "the limits.",
        "",
    ]
    for f in figs:
        L += [
            f"### {f['paper']} ({f['plant'] or 'kinematic, ZOH'})",
            "",
            f["caption"],
            "",
            f"![{f['paper']}: {f['caption']}]({f['file']})",
            "",
        ]
    L += [
        "## What the numbers depend on",
        "",
        "Our choices, where the paper leaves one open or ours differs; each can be changed and the report regenerated.",
        "",
    ]
    L += _table(["choice", "ours", "how to change"], [[c["choice"], c["ours"], c["how"]] for c in results["choices"]])
    if results["overrides"]:
        L += ["Overrides in this report: " + ", ".join(f"`{o}`" for o in results["overrides"]) + ".", ""]
    optima = results.get("optima")
    if optima:
        L += _optima_section(optima)
    L += [
        "## Every run",
        "",
        "`trapctl run configs/<x>.yaml --controller <variant> --set robot.model=<plant>` gives the same "
        "numbers as the §V runs here.",
        "",
    ]
    gap_head = ["gap to best known", "gap at most"] if optima else []

    def gap(s: Mapping[str, Any]) -> list[Any]:
        if not optima:
            return []
        return ["—" if s.get(k) is None else f"{s[k]:+.2%}" for k in ("gap_to_optimum", "gap_bound")]

    L += _table(
        [
            "run",
            "ISE (m²·s)",
            *gap_head,
            "settle 5 cm (s)",
            "steady max ‖e‖ (m)",
            "max |V| cmd/applied/robot (m/s)",
            "max |W| cmd/applied/robot (rad/s)",
            "clipped",
            "infeasible",
            "folder",
        ],
        [
            [
                k,
                s["ise"],
                *gap(s),
                s["settle_50mm_s"],
                s["steady_state_max_error"],
                f"{s['max_abs_v_cmd']:.4g} / {s['max_abs_v']:.4g} / {s['max_abs_v_robot']:.4g}",
                f"{s['max_abs_w_cmd']:.4g} / {s['max_abs_w']:.4g} / {s['max_abs_w_robot']:.4g}",
                s["clipped_samples"],
                s["infeasible_samples"],
                f"`{r['folder']}`",
            ]
            for k, r in results["runs"].items()
            for s in (r["summary"],)
        ],
    )
    return "\n".join(L).rstrip("\n") + "\n"


def _optima_section(optima: Mapping[str, Any]) -> list[str]:
    """``--bound``: each §V scenario's best known whole-run optimum and its certified lower bound."""
    L = [
        "## The whole-run optimum of each scenario",
        "",
        "The least ISE that any command sequence within the run's limits |V| ≤ V_max, |W| ≤ W_max reaches "
        "on the scenario (same plant, start pose, reference and duration) is one non-convex NLP per plant and "
        "scenario. CasADi + IPOPT solve it from several starts (a cold start, the runs of C2, C1 and "
        "preview-gn, and every run of the scenario here); each start is a feasible point too. The least ISE "
        "found, the *best known optimum*, is an upper bound on the true optimum, so no run is below it. The "
        "*lower bound* is certified: a relaxation that keeps only the speed limit, solved through its dual. "
        "The true optimum lies between the two. `gap to best known` in the table of every run is ISE / best "
        "known − 1 (the true gap is at least this), `gap at most` ISE / lower bound − 1. The paths figures "
        "(Figs. 2, 7, 14) draw the best known optimum's path. On the pioneer3at plant the optimum is through "
        "the velocity loop, within the robot's own velocity limits.",
        "",
    ]
    L += _table(
        [
            "scenario",
            "best known optimum (m²·s)",
            "lower bound (m²·s)",
            "model",
            "starts agreeing",
            "IPOPT status",
            "source",
        ],
        [
            [
                k,
                o["ise"],
                "—" if o.get("lower_bound") is None else o["lower_bound"],
                o["model"],
                f"{o['starts_agreed']} of {o['n_starts']}",
                o["status"] if o["converged"] else f"**{o['status']} (not converged)**",
                o["source"],
            ]
            for k, o in optima.items()
        ],
    )
    return L


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, spaces to '-', other punctuation dropped."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "-" if ch == " " else "" for ch in heading.lower())


def _anchor(f: Mapping[str, Any]) -> str:
    """The anchor of a figure's heading in report.md (GitHub) and report.html (set by us)."""
    return _slug(f"{f['paper']} ({f['plant'] or 'kinematic, ZOH'})")


_CSS = """
body{font-family:system-ui,sans-serif;max-width:72rem;margin:2rem auto;padding:0 1rem;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:0.5rem 0 1rem;font-size:0.9rem}
th,td{border:1px solid #ccc;padding:0.25rem 0.5rem;vertical-align:top}
th{background:#f3f3f3}
blockquote{border-left:4px solid #ccc;margin:0.5rem 0;padding:0.1rem 1rem;color:#444}
img{max-width:100%;border:1px solid #eee}
code{background:#f6f6f6;padding:0 0.2rem}
"""


def render_html(markdown: str, folder: Path) -> str:
    """report.html: the Markdown rendered by markdown-it-py, every figure embedded as a base64
    PNG data URI, inline CSS, no external reference."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(markdown)
    seen: dict[str, int] = {}
    for i, tok in enumerate(tokens):
        if tok.type == "heading_open":
            # GitHub's heading slugs, made unique with -1, -2 … as GitHub does
            slug = _slug(tokens[i + 1].content)
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            tok.attrSet("id", slug if n == 0 else f"{slug}-{n}")
        for child in tok.children or ():
            if child.type == "image":
                src = str(child.attrGet("src") or "")
                path = folder / src
                try:
                    data = path.read_bytes()
                except OSError as exc:
                    raise OutputError(f"{path}: cannot embed the figure ({exc.strerror or exc})") from None
                child.attrSet("src", "data:image/png;base64," + base64.b64encode(data).decode("ascii"))
    body = md.renderer.render(tokens, md.options, {})
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>trapctl reproduce: claims and verdicts</title>\n"
        f"<style>{_CSS}</style>\n</head>\n<body>\n{body}</body>\n</html>\n"
    )


def _json(data: Any) -> str:
    return json.dumps(data, indent=2, sort_keys=False, allow_nan=False, ensure_ascii=False) + "\n"


#: The reproduce folder: placed like a run folder, never replaced.
REPRODUCE_FOLDER = FolderKind(
    "reproduce", lambda _folder, _entries: "a reproduction is never replaced", replaceable=False
)


def _final_folder(out: str | Path | None, root: str | Path) -> tuple[Path, bool]:
    if out is not None:
        final = Path(out)
        _refuse_non_folder_parent(final, f"--out {final}", "choose another --out")
        if final.exists() or final.is_symlink():
            raise OutputError(f"{final}: already exists; choose another --out (reproduce never replaces a folder)")
        return final, False
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    final = Path(root) / stamp
    _refuse_non_folder_parent(final, f"{final}", "give --out")
    return final, True


def _refuse_non_folder_parent(final: Path, label: str, fix: str) -> None:
    """Refuse ``final`` if the nearest of its parents that exists is not a folder (a file, a
    FIFO, a link to nothing), before anything runs: creating it would only fail with "File
    exists" or "Not a directory". Other failures are mkdir's to report."""
    import errno
    import stat

    from trapctl.folders import special_kind

    for parent in final.parents:
        try:
            mode = os.stat(parent).st_mode
        except OSError as exc:
            if exc.errno == errno.ENOTDIR:  # a parent further up is not a folder
                continue
            if exc.errno != errno.ENOENT:
                if exc.errno == errno.ELOOP:
                    raise SpecError(f"{label}: {parent} is a loop of symbolic links, not a folder; {fix}") from None
                return
            if parent.is_symlink():
                raise SpecError(f"{label}: {parent} is a symbolic link to nothing, not a folder; {fix}") from None
            continue
        if stat.S_ISDIR(mode):
            return
        kind = "a file" if stat.S_ISREG(mode) else special_kind(mode)
        raise SpecError(f"{label}: {parent} is {kind}, not a folder; {fix}")


Progress = Callable[[str, int, int], None]


def reproduce(
    out: str | Path | None = None,
    *,
    root: str | Path = DEFAULT_ROOT,
    plants: Sequence[str] = PLANTS,
    fmt: str = "md",
    overrides: Sequence[str] = (),
    progress: Progress | None = None,
    bound: bool = False,
) -> ReproduceResult:
    """Run the paper's experiments, judge every claim and write the reproduce folder.

    Parameters
    ----------
    out : the folder to create (refused if it exists); default ``<root>/<UTC YYYYmmdd-HHMMSS>``.
    plants : any of ``"kinematic"``, ``"pioneer3at"``.
    fmt : ``"md"`` (report.md) or ``"html"`` (report.md and a self-contained report.html).
    overrides : ``--set`` items (see :func:`split_overrides`).
    progress : ``progress(step description, done, total)`` after each run and figure.
    bound : also solve each §V scenario's whole-run optimum (:func:`trapctl.optimum.cached_optimum`,
        once per plant and scenario; needs ``trapctl[mpc]``): ``optimum_ise`` and
        ``gap_to_optimum`` (ISE / optimum − 1) in every §V run's summary, ``optima`` in
        results.json, a gap column in the report, and the optimum's path on Figs. 2, 7 and 14.

    Raises
    ------
    SpecError : a bad plant, format or override (before anything is written).
    OutputError : ``out`` exists or cannot be written (nothing is left behind).
    """
    from trapctl.runs import run_experiment

    if fmt not in ("md", "html"):
        raise SpecError(f"--format {fmt!r}: expected md or html")
    plants = tuple(dict.fromkeys(plants))
    if not plants:
        raise SpecError("--plant: give kinematic, pioneer3at or both")
    plan = plan_runs(plants, overrides)  # validates everything before anything is written
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    scenarios = list(dict.fromkeys((rs.plant, rs.scenario) for rs in plan if not rs.key.startswith("appendix/")))
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:  # the figures need it: say so before running
        from trapctl.plots import PlotDependencyError

        raise PlotDependencyError(
            "reproduce draws the paper's figures with matplotlib, which is not "
            "installed; install it with: pip install matplotlib"
        )
    final, numbered = _final_folder(out, root)
    n_figs = 14 * len(plants) + 1
    total = len(plan) + n_figs + 1 + (len(scenarios) if bound else 0)
    done = 0

    def tick(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(what, done, total)

    if progress is not None:
        progress("starting", 0, total)
    with placed_folder(final, kind=REPRODUCE_FOLDER, temp_name="reproduce", numbered=numbered) as folder:
        tmp = folder.tmp
        t0 = time.perf_counter()
        traces: dict[str, Trace] = {}
        runs: dict[str, Any] = {}
        for rs in plan:
            res = run_experiment(rs.experiment, out=tmp / rs.folder)
            traces[rs.key] = res.trace
            runs[rs.key] = {
                "folder": rs.folder,
                "plant": rs.plant,
                "scenario": rs.scenario,
                "controller": rs.variant,
                "summary": {k: res.summary[k] for k in _SUMMARY_KEYS},
            }
            tick(f"run {rs.key}")
        optima: dict[str, Any] = {}
        if bound:
            from trapctl.optimum import cached_optimum

            first = {(rs.plant, rs.scenario): rs for rs in reversed(plan)}
            for plant_, scenario in scenarios:
                # Every run of the scenario is one more start (and a feasible point) of its optimum.
                own = {
                    rs.key: traces[rs.key]
                    for rs in plan
                    if (rs.plant, rs.scenario) == (plant_, scenario) and not rs.key.startswith("appendix/")
                }
                optima[f"{plant_}/{scenario}"] = cached_optimum(first[(plant_, scenario)].experiment, runs=own)
                tick(f"optimum {plant_}/{scenario}")
            from trapctl.optimum import gaps

            for rs in plan:
                opt = optima.get(f"{rs.plant}/{rs.scenario}")
                if opt is not None and not rs.key.startswith("appendix/"):
                    s = runs[rs.key]["summary"]
                    s["optimum_ise"] = opt.ise
                    s["optimum_lower_bound"] = opt.lower_bound
                    s["gap_to_optimum"], s["gap_bound"] = gaps(s["ise"], opt.ise, opt.lower_bound)
        t_runs = time.perf_counter()
        _write_compare_logs(tmp, plants, traces)
        claims = []
        for c in CLAIMS:
            scopes = ("appendix",) if c.appendix else plants
            per: dict[str, Any] = {}
            for scope in scopes:
                prefix = "appendix/" if scope == "appendix" else f"{scope}/"
                sub = {k[len(prefix) :]: tr for k, tr in traces.items() if k.startswith(prefix)}
                measured, v = judge(c, sub)
                per[scope] = {
                    "measured": measured,
                    "verdict": v.verdict,
                    "reason": v.reason,
                    "runs": [f"{prefix}{k}" for k in c.runs],
                }
            claims.append(
                {
                    "id": c.id,
                    "number": c.number,
                    "text": c.text,
                    "where": c.where,
                    "rule": c.rule_text,
                    "figures": list(c.figures),
                    "results": per,
                    "verdict": overall([r["verdict"] for r in per.values()]),
                }
            )
        figures = _figures(plants, traces, tmp / FIGURES_DIR, tick, optima)
        t_figs = time.perf_counter()
        results: dict[str, Any] = {
            "trapctl_version": __version__,
            "command": _command(plants, fmt, overrides, bound),
            "plants": list(plants),
            "overrides": list(overrides),
            "paper": {"limits": PAPER_LIMITS, "k_bounds": list(PAPER_K_BOUNDS)},
            "claims": claims,
            "figures": figures,
            "choices": _choices(plants, overrides),
            "runs": runs,
        }
        if bound:
            results["optima"] = {k: o.summary() for k, o in optima.items()}
        files = [tmp / RESULTS_FILE, tmp / REPORT_MD]
        (tmp / RESULTS_FILE).write_text(_json(results), encoding="utf-8")
        markdown = render_markdown(results)
        (tmp / REPORT_MD).write_text(markdown, encoding="utf-8")
        if fmt == "html":
            (tmp / REPORT_HTML).write_text(render_html(markdown, tmp), encoding="utf-8")
            files.append(tmp / REPORT_HTML)
        timing = {
            "started_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "runs_wall_time_s": t_runs - t0,
            "figures_wall_time_s": t_figs - t_runs,
            "total_wall_time_s": time.perf_counter() - t0,
        }
        (tmp / TIMING_FILE).write_text(_json(timing), encoding="utf-8")
        tick("report")
    assert folder.path is not None
    path = folder.path
    return ReproduceResult(path=path, results=results, files=[path / f.relative_to(tmp) for f in files])


def _write_compare_logs(tmp: Path, plants: Sequence[str], traces: Mapping[str, Trace]) -> None:
    """One ``eight-compare.mcap`` per plant: every controller on the eight under its own topic
    prefix (``/c1/…``), so Foxglove replays them side by side, as ``trapctl compare`` does."""
    from trapctl.mcaplog import TraceLogWriter

    for p in plants:
        with TraceLogWriter(tmp / RUNS_DIR / p / "eight-compare.mcap") as w:
            w.add_many([(traces[f"{p}/eight/{v}"], f"/{v}") for v in SCENARIO_VARIANTS["eight"]])
