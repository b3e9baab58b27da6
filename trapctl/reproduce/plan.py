"""The runs of the reproduction (docs/architecture.md#reproduce): the paper's experiments with
``--set`` applied, every run validated before anything runs, and a change that would make a
run another experiment than the paper's refused, naming the claims it would touch.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from trapctl.compare import label_name
from trapctl.errors import SpecError
from trapctl.reproduce.claims import CLAIMS
from trapctl.reproduce.experiments import (
    APPENDIX_SPECS,
    PAPER_SPECS,
    PLANT_CHOICES,
    PLANTS,
    SCENARIO_VARIANTS,
    tuned_key,
)

if TYPE_CHECKING:
    from trapctl.spec import Experiment

__all__ = [
    "RUNS_DIR",
    "TUNED_SCENARIO",
    "RunSpec",
    "Tuned",
    "check_tuned",
    "split_overrides",
    "paper_experiment",
    "plan_runs",
]

RUNS_DIR = "runs"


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


#: The experiment the tuned controllers run on: claim 5's, the eight.
TUNED_SCENARIO = "eight"


@dataclass(frozen=True)
class Tuned:
    """A tuned controller for ``reproduce --tuned``: its whole controller block (a tune
    folder's best.yaml), where it comes from (the folder, for messages and the report), and
    the budget it was tuned under (trials, sampler, seed, objective, training specs: a tune
    folder's study), compared across the tuned controllers in the report."""

    block: Mapping[str, Any]
    source: str
    budget: Mapping[str, Any] = field(default_factory=dict)

    @property
    def variant(self) -> str:
        return str(self.block.get("variant"))

    @property
    def label(self) -> str:
        """``c2*``."""
        return tuned_key(self.variant)


def check_tuned(tuned: Sequence[Tuned]) -> None:
    """Refuse a tuned controller reproduce does not run on the eight, or two of one variant."""
    runs = SCENARIO_VARIANTS[TUNED_SCENARIO]
    seen: dict[str, str] = {}
    for t in tuned:
        if t.variant not in runs:
            raise SpecError(
                f"--tuned {t.source}: a tuned {t.variant}, and reproduce runs {', '.join(runs)} on the eight; "
                f"rank it with trapctl compare configs/eight.yaml --tuned {t.source}"
            )
        if t.variant in seen:
            raise SpecError(
                f"--tuned {t.source}: tunes {t.variant}, as --tuned {seen[t.variant]} does; give one tune folder "
                f"per controller"
            )
        seen[t.variant] = t.source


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
            raise SpecError(
                f"--set {item!r}: choose the plant with --plant kinematic|pioneer3at|both|skid-steer|mujoco"
            )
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


def _tuned_experiment(t: Tuned, plant: str, overrides: Sequence[str]) -> Experiment:
    """The eight with ``t``'s block on ``plant``, the general ``overrides`` applied (not a
    ``<variant>.<field>`` one: the tuned block is run as it was tuned)."""
    from trapctl.spec import apply_overrides, parse_spec

    data = copy.deepcopy(PAPER_SPECS[TUNED_SCENARIO])
    data["controller"] = copy.deepcopy(dict(t.block))
    data["robot"] = {**data["robot"], "model": plant}
    data = apply_overrides(data, list(overrides), source="--set")
    return parse_spec(data, f"--tuned {t.source}: {TUNED_SCENARIO} · {t.label} · {plant}")


def plan_runs(
    plants: Sequence[str] = PLANTS, overrides: Sequence[str] = (), tuned: Sequence[Tuned] = ()
) -> list[RunSpec]:
    """Every run of the reproduction, validated before anything runs: per plant the circles
    and the square with C1 and C2, the eight with C1-C4, euler and tanh, then each of
    ``tuned`` on the eight (key ``<plant>/eight/c2*``, folder ``eight-c2-tuned``); then the
    appendix's kinematic ZOH runs (which ``overrides`` do not touch)."""
    from trapctl.spec import parse_spec

    check_tuned(tuned)

    for p in plants:
        if p not in PLANT_CHOICES:
            raise SpecError(f"--plant {p!r}: expected kinematic, pioneer3at, both, skid-steer or mujoco")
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
    for t in tuned:  # after the paper's runs of every plant, so their keys keep the order they had
        for plant in plants:
            folder = f"{RUNS_DIR}/{plant}/{TUNED_SCENARIO}-{label_name(t.label)}"
            exp = _tuned_experiment(t, plant, by_scenario[TUNED_SCENARIO])
            plan.append(RunSpec(f"{plant}/{TUNED_SCENARIO}/{t.label}", exp, folder, plant, TUNED_SCENARIO, t.label))
    for name, data in APPENDIX_SPECS.items():
        exp = parse_spec(data, f"appendix {name}")
        plan.append(RunSpec(f"appendix/{name}", exp, f"{RUNS_DIR}/appendix/{name}", "kinematic", name, "c2"))
    return plan
