"""The paper's claims as data and the rules that judge them (docs/architecture.md#reproduce).

:data:`CLAIMS` holds each claim in one line with its section or figure, the runs it needs, a
function that measures numbers from those runs' Traces, and a rule (a plain function of the
measured numbers only) that returns a :class:`Verdict` — reproduced, partly or not reproduced —
with a one- or two-sentence reason built from the numbers. Nothing in a verdict is typed in:
change the runs (a looser limit, another k box) or the numbers and the verdict follows. The
constants below are the thresholds of the rules, stated in the report with each rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from trapctl.reproduce.experiments import (
    APPENDIX_KS,
    APPENDIX_SPECS,
    CIRCLES,
    FOH_K,
    K_ZERO,
    PAPER_COMPARISON,
    SCENARIO_VARIANTS,
    tuned_key,
    variant_label,
)

if TYPE_CHECKING:
    from trapctl.spec import Experiment
    from trapctl.trace import Trace

__all__ = [
    "VERDICTS",
    "PAPER_LIMITS",
    "PAPER_K_BOUNDS",
    "CLOSE_TO_ZERO_M",
    "FOLLOW_BAND_M",
    "SQUARE_PARTLY_FRACTION",
    "C4_CLOSE_REL",
    "EXCEED_RTOL",
    "ACTIVE_RTOL",
    "GAIN_EPS",
    "APPENDIX_TOL",
    "APPENDIX_PARTLY_TOL",
    "ONE_STEP_REL",
    "Verdict",
    "overall",
    "number_or_never",
    "Runs",
    "lap_s",
    "VELOCITY_SOURCES",
    "LIMIT_RUNS",
    "GAIN_RUNS",
    "heading_errors",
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
    "judge_comparison_tuned",
    "measure_appendix",
    "rule_appendix",
    "measure_one_step",
    "rule_one_step",
    "Claim",
    "CLAIMS",
    "judge",
]

VERDICTS = ("reproduced", "partly", "not reproduced")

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


def number_or_never(x: float | None, digits: int = 3) -> str:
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
    from trapctl.reference import period
    from trapctl.spec import CircleTrajectory, EightTrajectory, SquareTrajectory

    traj = experiment.trajectory
    lap = period(traj) if isinstance(traj, CircleTrajectory | SquareTrajectory | EightTrajectory) else None
    if lap is None:
        raise ValueError(f"not a trajectory of the paper's experiments: {traj.type}")
    return lap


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

VELOCITY_SOURCES = (("commanded", "v_cmd", "w_cmd"), ("applied", "v", "w"), ("achieved", "v_robot", "w_robot"))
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
    for source, vk, wk in VELOCITY_SOURCES:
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


def measure_comparison(runs: Runs, tuned: Collection[str] = ()) -> dict[str, Any]:
    """ISE (eq. 28) and its x and y parts per controller on the eight; C1's rank among C1–C4,
    C4/C1 and C1/(lowest of C1–C4).

    ``tuned``: the variants measured tuned instead, each from its run ``eight/<v>*`` and
    labelled ``<v>*`` (``reproduce --tuned``); the others at the paper's defaults."""
    from trapctl.metrics import ise

    label = {v: tuned_key(v) if v in tuned else v for v in SCENARIO_VARIANTS["eight"]}
    rows: dict[str, Any] = {}
    for v in SCENARIO_VARIANTS["eight"]:
        tr = runs[f"eight/{label[v]}"]
        T0 = tr.experiment.sample_time
        rows[label[v]] = {
            "ise": ise(tr),
            "ise_x": float(T0 * (tr.e_x**2).sum()),
            "ise_y": float(T0 * (tr.e_y**2).sum()),
            "clipped_samples": int(tr.clipped.sum()),
        }
    paper = sorted((label[v] for v in PAPER_COMPARISON), key=lambda x: (rows[x]["ise"], x))
    c1, c4 = label["c1"], label["c4"]
    return {
        "controllers": rows,
        "paper_controllers": [label[v] for v in PAPER_COMPARISON],
        "tuned": [label[v] for v in SCENARIO_VARIANTS["eight"] if v in tuned],
        "ranking_c1_c4": paper,
        "ranking_all": sorted(rows, key=lambda x: (rows[x]["ise"], x)),
        "c1_rank_c1_c4": paper.index(c1) + 1,
        "c4_over_c1": rows[c4]["ise"] / rows[c1]["ise"],
        "c1_over_lowest": rows[c1]["ise"] / rows[paper[0]]["ise"],
        "coverage": _coverage(runs, [f"eight/{label[v]}" for v in SCENARIO_VARIANTS["eight"]]),
    }


def rule_comparison(m: Mapping[str, Any]) -> Verdict:
    """Two parts: (a) C1 has the lowest ISE of C1–C4; (b) C4 is close: its ISE within 10 % of
    C1's. Both → reproduced, one → partly, neither → not reproduced; not reproduced too if a run
    is shorter than one lap of the eight (too short to test: the ISE would be the approach's)."""
    short = _too_short(m["coverage"])
    if short:
        return Verdict("not reproduced", short)
    names = [variant_label(x) for x in m.get("paper_controllers", PAPER_COMPARISON)]
    c1, c4 = names[0], names[-1]
    four = f"{c1}–{c4}" if len({n.endswith("*") for n in names}) == 1 else ", ".join(names)
    a = m["c1_rank_c1_c4"] == 1
    b = abs(m["c4_over_c1"] - 1.0) <= C4_CLOSE_REL
    rk = " < ".join(variant_label(v) for v in m["ranking_c1_c4"])
    sa = (
        f"{c1} has the lowest ISE"
        if a
        else f"{c1} is {m['c1_rank_c1_c4']}th of {four}, {m['c1_over_lowest'] - 1:.1%} above "
        f"{variant_label(m['ranking_c1_c4'][0])}"
    )
    sb = f"{c4} is {'within' if b else 'not within'} {C4_CLOSE_REL:.0%} of {c1} ({m['c4_over_c1'] - 1:+.1%})"
    reason = f"Ranking by ISE: {rk}; {sa}, and {sb}."
    verdict = "reproduced" if a and b else "partly" if a or b else "not reproduced"
    return Verdict(verdict, reason.replace("1th", "1st").replace("2th", "2nd").replace("3th", "3rd"))


def judge_comparison_tuned(runs: Runs, tuned: Collection[str]) -> tuple[dict[str, Any], Verdict]:
    """Claim 5 judged with the variants of ``tuned`` tuned (their runs ``eight/<v>*``), the
    rest at the paper's defaults: the same measure and rule as the defaults' verdict."""
    measured = measure_comparison(runs, tuned)
    return measured, rule_comparison(measured)


# Claim 6: the appendix --------------------------------------------------------------------


def heading_errors(tr: Trace) -> Any:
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
        r = _ratios(heading_errors(trh), trh.clipped[1:], 1e-5)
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
        f"{foh['dominant_root']:.4g} of z² − kz + (1 − k) (measured {number_or_never(foh['measured_rate'], 4)}) "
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
    eh = heading_errors(trh)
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
