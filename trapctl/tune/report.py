"""A study's report.md and its optimisation-history figure, drawn from results.json and the
trials alone (no wall-clock figure: the same study gives the same bytes)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.tune.store import OK, Trial
from trapctl.units import format_value

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "SAMPLER_NAMES",
    "log_labels",
    "history_data",
    "figure_history",
    "plot_history",
    "report_text",
    "objective_text",
    "objective_value",
]


#: The samplers as the report names them.
SAMPLER_NAMES = {"tpe": "TPE", "cmaes": "CMA-ES"}


def objective_text(objective: str) -> str:
    """What the objective is, in words."""
    return "mean gap to the optimum (ISE / best known optimum − 1)" if objective == "gap" else "mean ISE (m²·s)"


def objective_value(value: Any, gap: bool) -> str:
    """An objective as the tables print it: a gap as a signed percentage, an ISE to 4 digits."""
    return format_value(value, key="gap_to_optimum" if gap else "ise")


def history_data(trials: Sequence[Trial], batch: int = 0) -> dict[str, Any]:
    """The history as numbers: each successful trial's objective, the running best after each
    trial, the failed trials' numbers, trial 0's objective, and where each batch of ``batch``
    trials starts (none for 0)."""
    ordered = sorted(trials, key=lambda t: t.number)
    ok = [(t.number, float(t.objective)) for t in ordered if t.status == OK and t.objective is not None]
    running: list[tuple[int, float]] = []
    best: float | None = None
    for t in ordered:
        if t.status == OK and t.objective is not None and (best is None or t.objective < best):
            best = t.objective
        if best is not None:
            running.append((t.number, best))
    first = ordered[0] if ordered and ordered[0].number == 0 else None
    return {
        "ok": ok,
        "running": running,
        "failed": [t.number for t in ordered if t.status != OK],
        "trial0": None if first is None else first.objective,
        "batches": list(range(batch, (ordered[-1].number + 1) if ordered else 0, batch)) if batch else [],
    }


def log_labels(axis: Any, low: float, high: float) -> None:
    """Label a log axis at round values only: 1, 2, 3, 5 × 10ⁿ over at most one decade of data
    (``low`` to ``high``), 1, 2, 5 over two, 1 over more; the other ticks stay unlabelled.
    Every minor tick labelled crowds the axis (…, 6, 7, 8, 9, 10 a few pixels apart)."""
    import math

    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    decades = math.log10(high / low) if low > 0 and high > low else 0.0
    subs = (1.0, 2.0, 3.0, 5.0) if decades <= 1.0 else (1.0, 2.0, 5.0) if decades <= 2.0 else (1.0,)
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _extent(studies: Sequence[Mapping[str, Any]], specs: Sequence[str]) -> tuple[float, float]:
    """The least and the largest ISE that :func:`figure_default_vs_tuned` draws."""
    values = [
        float(row[k])
        for r in studies
        for row in r["specs"]
        if row["name"] in specs
        for k in ("default", "tuned")
        if isinstance(row.get(k), (int, float)) and row[k] > 0
    ]
    return (min(values), max(values)) if values else (1.0, 10.0)


def figure_history(data: Mapping[str, Any], title: str, ylabel: str) -> Figure:
    """Above: the objective per trial (dots), the best so far (steps), trial 0's level
    (dashed), failed trials as crosses on the top edge, the batches' starts as faint vertical
    lines. Below, with trial 0 the defaults: the best so far against trial 0, in %."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    relative = data["trial0"] is not None and data["trial0"] != 0 and bool(data["running"])
    fig = Figure(figsize=(8.0, 5.4 if relative else 4.2), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2 if relative else 1, 1, sharex=True, squeeze=False, height_ratios=[3, 1] if relative else None)
    ax = axes[0][0]
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
        for start in data["batches"]:
            a.axvline(start - 0.5, color="0.85", linewidth=0.8, zorder=0)
    values = [v for _, v in data["ok"]]
    if values and min(values) > 0 and max(values) / min(values) > 4:
        ax.set_yscale("log")  # the few bad draws would flatten the best ones
        log_labels(ax.yaxis, min(values), max(values))
    if data["ok"]:
        xs, ys = zip(*data["ok"])
        ax.plot(xs, ys, "o", color="tab:blue", markersize=4, alpha=0.7, label="trial")
    if data["running"]:
        xs, ys = zip(*data["running"])
        ax.step(xs, ys, where="post", color="tab:orange", linewidth=1.8, label="best so far")
    if data["trial0"] is not None:
        ax.axhline(data["trial0"], color="0.3", linestyle="--", linewidth=1.0, label="default (trial 0)")
    if data["failed"]:
        top = ax.get_ylim()[1] if values else 1.0
        ax.plot(data["failed"], [top] * len(data["failed"]), "x", color="tab:red", clip_on=False, label="failed")
    ax.set_ylabel(ylabel)
    if relative:
        low = axes[1][0]
        xs, ys = zip(*data["running"])
        low.step(xs, [100.0 * (y / data["trial0"] - 1.0) for y in ys], where="post", color="tab:orange", linewidth=1.8)
        low.axhline(0.0, color="0.3", linestyle="--", linewidth=1.0)
        low.set_ylabel("best vs default, %")
    axes[-1][0].set_xlabel("trial")
    fig.suptitle(title, fontsize=10)
    if ax.get_legend_handles_labels()[0]:  # above the axes: never over a trial
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=4, fontsize=8, frameon=False)
    return fig


def plot_history(
    trials: Sequence[Trial], objective: str, path: Path, *, title: str = "optimisation history", batch: int = 0
) -> Path:
    """Save :func:`figure_history` of ``trials`` as a PNG at ``path``."""
    from trapctl.plots import save_figure

    data = history_data(trials, batch)
    return save_figure(figure_history(data, title, objective_text(objective)), path, fmt="png")


def figure_default_vs_tuned(studies: Sequence[Mapping[str, Any]], specs: Sequence[str]) -> Figure:
    """Several studies side by side (``studies``: their results.json): for each spec of
    ``specs``, one row per controller from its default ISE (open circle) to its tuned ISE
    (filled), on a log scale; rows in the order given, a held-out spec's panel says so."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0 * len(specs) + 1.0, 0.42 * len(studies) + 1.4), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(specs), sharey=True, squeeze=False)[0]
    labels = [str(r["controller"]) for r in studies]
    ys = list(range(len(studies)))[::-1]
    for ax, name in zip(axes, specs):
        role = "training"
        for y, r in zip(ys, studies):
            row = next((x for x in r["specs"] if x["name"] == name), None)
            if row is None or row["default"] is None or row["tuned"] is None:
                continue
            role = "training" if row["role"] == "train" else "held out"
            better = row["tuned"] <= row["default"]
            color = "tab:blue" if better else "tab:red"
            ax.plot([row["default"], row["tuned"]], [y, y], color=color, linewidth=1.5, alpha=0.7)
            ax.plot(row["default"], y, "o", markerfacecolor="white", markeredgecolor=color, markersize=6)
            ax.plot(row["tuned"], y, "o", color=color, markersize=6)
        ax.set_xscale("log")
        log_labels(ax.xaxis, *_extent(studies, [name]))
        ax.grid(True, axis="x", which="major", alpha=0.3)
        ax.set_title(f"{name} ({role})", fontsize=10)
        ax.set_xlabel("ISE (m²·s), log scale")
    axes[0].set_yticks(ys, [f"{x} → {x}*" for x in labels])
    fig.suptitle("default (open) → tuned (filled); blue: tuned better, red: worse", fontsize=10)
    return fig


def plot_default_vs_tuned(folders: Sequence[Path], specs: Sequence[str], path: Path) -> Path:
    """Save :func:`figure_default_vs_tuned` of finished tune folders as a PNG at ``path``."""
    import json

    from trapctl.plots import save_figure
    from trapctl.tune.store import RESULTS_FILE

    studies = [json.loads((Path(f) / RESULTS_FILE).read_text(encoding="utf-8")) for f in folders]
    return save_figure(figure_default_vs_tuned(studies, specs), path, fmt="png")


def _cell(value: Any, key: str = "ise") -> str:
    return format_value(value, key=key)


def _change(default: Any, tuned: Any) -> str:
    if not isinstance(default, (int, float)) or not isinstance(tuned, (int, float)) or not default:
        return "—"
    return format_value(tuned / default - 1.0, key="gap_to_optimum")


def _mean(values: list[Any]) -> float | None:
    nums = [v for v in values if isinstance(v, (int, float))]
    return sum(nums) / len(nums) if nums and len(nums) == len(values) else None


def report_text(results: Mapping[str, Any], history: str) -> str:
    """report.md of a finished study (``results``: results.json's content)."""
    variant, label = results["controller"], results["label"]
    train, holdout = results["train"], results["holdout"]
    best, default = results["best"], results["default"]
    gap = results["objective"] == "gap"
    lines = [
        f"# {variant} tuned on {', '.join(train)}",
        "",
        f"Objective: {objective_text(results['objective'])} over the {len(train)} training "
        f"spec{'s' if len(train) != 1 else ''}, minimised by {SAMPLER_NAMES.get(results['sampler'], results['sampler'])} "
        f"(seed {results['seed']}) in {results['trials']} trials, asked in batches of {results['batch']}; "
        f"{results['failed']} failed. Held out: {', '.join(holdout) if holdout else 'none'}.",
        "",
        f"![optimisation history]({history})",
        "",
    ]
    if best is None:
        lines += ["No trial succeeded: there is no tuned controller (see the errors in trials.csv).", ""]
        return "\n".join(lines)
    lines += [
        f"## Best parameters: trial {best['trial']}, objective {objective_value(best['objective'], gap)}",
        "",
        "| field | default | tuned | range |",
        "|---|---|---|---|",
    ]
    for path, rng in results["space"].items():
        kind, bounds = next(iter(rng.items()))
        shown = ", ".join(map(str, bounds))
        lines.append(
            f"| controller.{path} | {_cell(default['params'].get(path))} | {_cell(best['params'].get(path))} "
            f"| {kind} [{shown}] |"
        )
    lines.append("")
    if default["in_space"]:
        lines.append(
            "Trial 0 ran the default parameters, so the tuned objective is never above the default's on the "
            "training specs (by construction: the best of the trials includes the default)."
        )
    else:
        lines.append("The default parameters lie outside this space: they were not a trial, only run for the table.")
    lines += ["", f"## Default ({variant}) vs tuned ({label})", ""]
    head = "| spec | role | ISE default (m²·s) | ISE tuned (m²·s) | change |"
    rule = "|---|---|---|---|---|"
    if gap:
        head += " gap default | gap tuned |"
        rule += "---|---|"
    lines += [head, rule]
    rows = results["specs"]
    for row in rows:
        role = "training" if row["role"] == "train" else "held out"
        cells = [row["name"], role, _cell(row["default"]), _cell(row["tuned"]), _change(row["default"], row["tuned"])]
        if gap:
            cells += [_cell(row.get("default_gap"), "gap_to_optimum"), _cell(row.get("tuned_gap"), "gap_to_optimum")]
        lines.append("| " + " | ".join(cells) + " |")
    for role, name in (("train", "mean, training"), ("holdout", "mean, held out")):
        mine = [r for r in rows if r["role"] == role]
        if not mine:
            continue
        d, t = _mean([r["default"] for r in mine]), _mean([r["tuned"] for r in mine])
        cells = [f"**{name}**", "", _cell(d), _cell(t), _change(d, t)]
        if gap:
            cells += [
                _cell(_mean([r.get("default_gap") for r in mine]), "gap_to_optimum"),
                _cell(_mean([r.get("tuned_gap") for r in mine]), "gap_to_optimum"),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "The held-out specs were never seen by the tuner: their figures say whether the tuning carries over.",
        f"best.yaml is the tuned block; specs/<name>.yaml runs each spec with it (`trapctl run`), and "
        f"`trapctl compare SPEC --tuned DIR` ranks it as {label} beside the defaults.",
        "",
    ]
    return "\n".join(lines)
