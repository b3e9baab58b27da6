"""Statistics, figures and the report of a finished sweep.

- ``stats.csv``, long format, one row per (kind, point, controller[, baseline], metric):
  ``kind = point``: over the seeds of a point and controller, ``n``, ``mean``, ``std`` (sample,
  ddof = 1) and the 95 % confidence interval of the mean from Student's t,
  ``mean ± t(0.975, n − 1)·std/√n`` (empty for n = 1);
  ``kind = paired``: ``controller − baseline`` on the same point and replica (hence the same
  spec seed: the same noise and delay), the same statistics of the differences, and
  ``win_rate``, the fraction of replicas where ``controller`` is strictly lower (better: every
  figure here is an error or a count of limit hits, lower is better).
- ``figures/vs_<axis>.png``: each main figure against each axis, one line per controller,
  mean with a 95 % CI band over the runs at that axis value (the other axes and the seeds).
- ``figures/heatmap_<a>_vs_<b>.png``: for two or more grid axes, the paired ISE difference
  in % of the baseline's ISE over the first two numeric grid axes, one panel per value of the
  other grid axes.
- ``report.md``: the sweep, the ranking, for each controller pair the points (the region)
  where each wins, and the figures.

A verdict at a point: with two or more seeds, a controller wins when the 95 % CI of the paired
ISE difference lies entirely on its side of 0; with one seed (a deterministic scenario) the
sign of the difference decides, and the report says so.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.units import unit

if TYPE_CHECKING:
    from trapctl.sweep.expand import Expansion

__all__ = [
    "METRICS",
    "PLOTTED",
    "STATS_FILE",
    "REPORT_FILE",
    "FIGURES_DIR",
    "mean_ci",
    "point_stats",
    "paired_stats",
    "verdicts",
    "write_analysis",
    "marker_and_band",
    "axis_figure_data",
    "heatmap_figure_data",
]

METRICS = ("ise", "iae", "rmse", "steady_state_max_error", "clipped_samples", "infeasible_samples")
PLOTTED = ("ise", "rmse", "steady_state_max_error", "clipped_samples")
GAP = "gap_to_optimum"  # with --bound (trapctl.sweep.bound): in the point statistics and the report


def _metrics(rows: list[dict[str, Any]]) -> tuple[str, ...]:
    """:data:`METRICS`, and the gap to the optimum when the rows carry it (``--bound``)."""
    return METRICS + ((GAP,) if any(GAP in r for r in rows) else ())


STATS_FILE = "stats.csv"
REPORT_FILE = "report.md"
FIGURES_DIR = "figures"
CONFIDENCE = 0.95
_TIE = 1e-12  # relative: |a - b| below this is a tie, not a win


def mean_ci(values: list[float]) -> dict[str, float | None]:
    """n, mean, sample std and the 95 % t confidence interval of the mean."""
    import numpy as np
    from scipy import stats

    x = np.asarray(values, dtype=float)
    n = int(x.size)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci_low": None, "ci_high": None}
    mean = float(np.mean(x))
    if n == 1:
        return {"n": 1, "mean": mean, "std": None, "ci_low": None, "ci_high": None}
    std = float(np.std(x, ddof=1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half}


def _ok(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("status") == "ok"]


def _num(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    return float(value)


def point_stats(rows: list[dict[str, Any]], controllers: list[str]) -> list[dict[str, Any]]:
    """Per point, controller and metric: statistics over the seeds (ok runs only)."""
    groups: dict[tuple[int, str], list[dict[str, Any]]] = defaultdict(list)
    for r in _ok(rows):
        groups[(r["point"], r["controller"])].append(r)
    order = {c: i for i, c in enumerate(controllers)}
    out = []
    metrics = _metrics(rows)
    for point, ctrl in sorted(groups, key=lambda k: (k[0], order.get(k[1], 1 << 30), k[1])):
        for metric in metrics:
            vals = [v for v in (_num(r.get(metric)) for r in groups[(point, ctrl)]) if v is not None]
            out.append(
                {
                    "kind": "point",
                    "point": point,
                    "controller": ctrl,
                    "baseline": None,
                    "metric": metric,
                    **mean_ci(vals),
                    "win_rate": None,
                }
            )
    return out


def _pairs(controllers: list[str]) -> list[tuple[str, str]]:
    return [(a, b) for i, a in enumerate(controllers) for b in controllers[i + 1 :]]


def paired_stats(rows: list[dict[str, Any]], controllers: list[str]) -> list[dict[str, Any]]:
    """Per point, controller pair (a, b) and metric: a − b on matched replicas, and a's win rate."""
    by: dict[tuple[int, str, int], dict[str, Any]] = {}
    points: set[int] = set()
    for r in _ok(rows):
        by[(r["point"], r["controller"], r["replica"])] = r
        points.add(r["point"])
    replicas = sorted({k[2] for k in by})
    out = []
    for point in sorted(points):
        for a, b in _pairs(controllers):
            for metric in METRICS:
                diffs = []
                wins = 0
                for rep in replicas:
                    ra, rb = by.get((point, a, rep)), by.get((point, b, rep))
                    if ra is None or rb is None:
                        continue
                    va, vb = _num(ra.get(metric)), _num(rb.get(metric))
                    if va is None or vb is None:
                        continue
                    diffs.append(va - vb)
                    wins += va < vb - _TIE * max(abs(va), abs(vb))
                if not diffs:
                    continue
                out.append(
                    {
                        "kind": "paired",
                        "point": point,
                        "controller": a,
                        "baseline": b,
                        "metric": metric,
                        **mean_ci(diffs),
                        "win_rate": wins / len(diffs),
                    }
                )
    return out


def verdicts(paired: list[dict[str, Any]], metric: str = "ise") -> dict[tuple[str, str], dict[int, str]]:
    """For each pair (a, b): point → ``a`` / ``b`` (who is lower, by the CI with ≥ 2 seeds or
    the sign with one) or ``undecided``."""
    out: dict[tuple[str, str], dict[int, str]] = defaultdict(dict)
    for s in paired:
        if s["metric"] != metric:
            continue
        a, b = s["controller"], s["baseline"]
        if s["n"] >= 2:
            verdict = a if s["ci_high"] < 0 else b if s["ci_low"] > 0 else "undecided"
        else:
            verdict = a if s["win_rate"] == 1 else b if s["mean"] > 0 else "undecided"
        out[(a, b)][s["point"]] = verdict
    return dict(out)


# --- files --------------------------------------------------------------------------------

STATS_COLUMNS = (
    "kind",
    "point",
    "controller",
    "baseline",
    "metric",
    "n",
    "mean",
    "std",
    "ci_low",
    "ci_high",
    "win_rate",
)


def stats_text(stats: list[dict[str, Any]], expansion: Expansion) -> str:
    """stats.csv: the statistics with every axis value of the point beside them."""
    from trapctl.sweep.store import format_cell

    axes = expansion.sweep.axes
    points = {p.index: p.values for p in expansion.points}
    columns = list(STATS_COLUMNS[:2]) + axes + list(STATS_COLUMNS[2:])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for s in stats:
        values = points.get(s["point"], {})
        w.writerow([format_cell(values.get(c) if c in axes else s.get(c)) for c in columns])
    return buf.getvalue()


def write_analysis(
    folder: Path, expansion: Expansion, rows: list[dict[str, Any]], *, fmt: str = "png", dpi: float | None = None
) -> list[Path]:
    """stats.csv, the figures (when matplotlib is installed; ``fmt`` png, svg or pdf at ``dpi``,
    default 80) and report.md; their paths."""
    from trapctl.folders import atomic_write

    controllers = expansion.controllers
    pstats = point_stats(rows, controllers)
    paired = paired_stats(rows, controllers)
    written = []
    path = folder / STATS_FILE
    atomic_write(path, stats_text(pstats + paired, expansion).encode("utf-8"))
    written.append(path)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        figures: list[Path] = []
        note = "matplotlib is not installed (pip install 'trapctl[plot]'): no figures."
    else:
        figures = write_figures(folder / FIGURES_DIR, expansion, rows, paired, fmt=fmt, dpi=dpi)
        note = ""
    written.extend(figures)
    report = folder / REPORT_FILE
    atomic_write(report, report_text(folder, expansion, rows, paired, figures, note).encode("utf-8"))
    written.append(report)
    return written


# --- figures ------------------------------------------------------------------------------


def _save_figure(fig: Any, path: Path, fmt: str, dpi: float) -> None:
    """Write as every file of the sweep folder is written (atomically: a full disk is an error
    naming the file, not a half-written figure), the bytes trapctl's figures always have."""
    from trapctl.folders import atomic_write
    from trapctl.plots import figure_bytes

    atomic_write(path, figure_bytes(fig, fmt, dpi))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _axis_groups(
    axis: str, rows: list[dict[str, Any]]
) -> tuple[list[Any], list[str], dict[Any, list[dict[str, Any]]], bool]:
    """(x keys in order, their labels, rows per key, numeric) for one axis; a numeric axis
    with more than 20 distinct values (a random axis) is cut into 10 equal-count bins."""
    from trapctl.sweep.expand import value_text

    values = [r[axis] for r in rows]
    numeric = all(_is_number(v) for v in values)
    groups: dict[Any, list[dict[str, Any]]] = defaultdict(list)
    if numeric:
        distinct = sorted(set(values))
        if len(distinct) > 20:
            edges = [distinct[min(len(distinct) - 1, round(i * len(distinct) / 10))] for i in range(11)]
            for r in rows:
                k = next((i for i in range(10) if r[axis] < edges[i + 1]), 9)
                groups[k].append(r)
            keys = sorted(groups)
            centres = {k: sum(r[axis] for r in groups[k]) / len(groups[k]) for k in keys}
            return (
                [centres[k] for k in keys],
                [f"{centres[k]:.3g}" for k in keys],
                {centres[k]: groups[k] for k in keys},
                True,
            )
        for r in rows:
            groups[r[axis]].append(r)
        return distinct, [f"{v:g}" for v in distinct], groups, True
    labels: dict[str, Any] = {}
    for r in rows:
        label = value_text(r[axis])
        labels.setdefault(label, label)
        groups[label].append(r)
    keys = list(labels)
    return keys, keys, groups, False


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)


def short_label(value: Any, width: int = 28) -> str:
    """A short name for an axis value: a block's tag (``circle``, ``pioneer3at``) when it has
    one, else its one-line YAML, cut to ``width`` characters."""
    from trapctl.sweep.expand import value_text

    if isinstance(value, dict):
        for key in ("type", "variant", "model"):
            if isinstance(value.get(key), str):
                return value[key]
    if _is_number(value):
        return f"{value:g}"
    text = value_text(value)
    return text if len(text) <= width else text[: width - 1] + "…"


def _facets(
    expansion: Expansion, rows: list[dict[str, Any]], exclude: tuple[str, ...]
) -> tuple[list[str], list[tuple[str, ...]]]:
    """The non-numeric grid axes with 2+ values (e.g. the trajectory block) other than
    ``exclude``, and their value combinations in the rows (at most 6, else no facets)."""
    axes = [
        a
        for a, v in expansion.sweep.grid.items()
        if a not in exclude and len(v) >= 2 and not all(_is_number(x) for x in v)
    ]
    keys = sorted({tuple(short_label(r[a]) for a in axes) for r in rows})
    if not axes or len(keys) > 6:
        return [], [()]
    return axes, keys


def _point_means(group: list[dict[str, Any]], metric: str) -> tuple[list[float], list[float]]:
    """(the mean over its seeds of each point in ``group``, every run's value) for ``metric``."""
    per: dict[int, list[float]] = defaultdict(list)
    for r in group:
        v = _num(r.get(metric))
        if v is not None:
            per[int(r["point"])].append(v)
    return [sum(v) / len(v) for v in per.values()], [x for v in per.values() for x in v]


def marker_and_band(means: list[float], values: list[float]) -> tuple[float, float, float, bool]:
    """(marker, band low, band high, whether the band is a spread of points) at one axis value.

    ``means``: each point's mean over its seeds; ``values``: every run. One point: the mean of
    its seeds and the 95 % CI of that mean (its seeds are replicas). Several points (other axes
    vary): they are not replicas, so no CI: the mean of their means and their lowest and
    highest."""
    if len(means) == 1:
        st = mean_ci(values)
        m = st["mean"] if st["mean"] is not None else means[0]
        low = st["ci_low"] if st["ci_low"] is not None else m
        high = st["ci_high"] if st["ci_high"] is not None else m
        return m, low, high, False
    return sum(means) / len(means), min(means), max(means), True


def axis_figure_data(expansion: Expansion, ok: list[dict[str, Any]], axis: str) -> dict[str, Any] | None:
    """What the figure of merit against ``axis`` shows, as numbers (:func:`trapctl.plots.figure_sweep_axis`
    draws it); None when the axis has fewer than two values among the finished runs.

    At an axis value that holds one point per controller (the axis is the only one that
    varies), the marker is the mean over the seeds and the band its 95 % CI. Where other axes
    vary too, the points at that value are not replicas of one another: the marker is the mean
    of the points' means (each over its seeds) and the band spans the lowest and highest of
    them; ``pooled`` says which."""
    from trapctl.units import axis_label

    keys, _labels, groups, numeric = _axis_groups(axis, ok)
    if len(keys) < 2:
        return None
    controllers = [c for c in expansion.controllers if any(r["controller"] == c for r in ok)]
    facet_axes, facet_keys = _facets(expansion, ok, (axis,))
    xs = list(keys) if numeric else list(range(len(keys)))
    pooled = False
    series: dict[tuple[int, int, str], tuple[list[float], list[float], list[float], list[float]]] = {}
    for col, fk in enumerate(facet_keys):
        for row_i, metric in enumerate(PLOTTED):
            for ctrl in controllers:
                xx: list[float] = []
                mean: list[float] = []
                lo: list[float] = []
                hi: list[float] = []
                for x, k in zip(xs, keys):
                    sel = [
                        r
                        for r in groups[k]
                        if r["controller"] == ctrl and tuple(short_label(r[a]) for a in facet_axes) == fk
                    ]
                    means, values = _point_means(sel, metric)
                    if not means:
                        continue
                    m, low, high, spread = marker_and_band(means, values)
                    pooled = pooled or spread
                    xx.append(x)
                    mean.append(m)
                    lo.append(low)
                    hi.append(high)
                if xx:
                    series[(col, row_i, ctrl)] = (xx, mean, lo, hi)
    return {
        "title": f"{expansion.sweep.name}: metrics vs {axis}",
        "xlabel": axis_label(axis),
        "metrics": [(m, unit(m)) for m in PLOTTED],
        "facets": [", ".join(fk) for fk in facet_keys] if facet_axes else [""],
        "controllers": controllers,
        "numeric": numeric,
        "integer": numeric and all(float(x).is_integer() for x in xs),
        "xs": xs,
        "ticklabels": None if numeric else [short_label(groups[k][0][axis]) for k in keys],
        "series": series,
        "pooled": pooled,
    }


def write_figures(
    folder: Path,
    expansion: Expansion,
    rows: list[dict[str, Any]],
    paired: list[dict[str, Any]],
    *,
    fmt: str = "png",
    dpi: float | None = None,
) -> list[Path]:
    """The metrics against each axis (:func:`axis_figure_data`), and the pairwise
    heatmaps (:func:`heatmap_figure_data`), drawn by :mod:`trapctl.plots`. ``fmt``: png, svg or
    pdf; ``dpi``: default 80 (800 × 560 px for one panel set)."""
    from trapctl.plots import figure_sweep_axis, figure_sweep_heatmap

    ok = _ok(rows)
    if not ok:
        return []
    dpi = 80.0 if dpi is None else dpi
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for axis in expansion.sweep.axes:
        data = axis_figure_data(expansion, ok, axis)
        if data is None:
            continue
        path = folder / f"vs_{_safe(axis)}.{fmt}"
        _save_figure(figure_sweep_axis(data), path, fmt, dpi)
        written.append(path)
    controllers = [c for c in expansion.controllers if any(r["controller"] == c for r in ok)]
    for i, a in enumerate(controllers):
        for b in controllers[i + 1 :]:
            hm = heatmap_figure_data(expansion, ok, a, b)
            if hm is None:
                continue
            path = folder / f"heatmap_{_safe(a)}_vs_{_safe(b)}.{fmt}"
            _save_figure(figure_sweep_heatmap(hm), path, fmt, dpi)
            written.append(path)
    return written


def heatmap_layout(
    expansion: Expansion, ok: list[dict[str, Any]]
) -> tuple[str, str, list[str], list[tuple[str, ...]], list[Any], list[Any]] | None:
    """(x axis, y axis, facet axes, facet keys, x values, y values) of the pairwise heatmaps:
    the first two numeric grid axes with 2+ values, one panel per value of the other grid
    axes (at most 8 panels, else one panel over everything); None without two such axes."""
    grid = expansion.sweep.grid
    numeric = [a for a, v in grid.items() if len(v) >= 2 and all(_is_number(x) for x in v)]
    if len(numeric) < 2:
        return None
    ax_x, ax_y = numeric[0], numeric[1]
    others = [a for a in grid if a not in (ax_x, ax_y) and len(grid[a]) >= 2]
    facet_keys = sorted({tuple(short_label(r[a]) for a in others) for r in ok})
    if len(facet_keys) > 8:
        others, facet_keys = [], [()]
    return ax_x, ax_y, others, facet_keys, sorted(grid[ax_x]), sorted(grid[ax_y])


def heatmap_cells(expansion: Expansion, ok: list[dict[str, Any]], a: str, b: str) -> list[Any]:
    """Per panel, the matrix [y, x] of the mean over matched runs (same point and replica)
    of 100·(ISE(a) − ISE(b))/ISE(b); NaN where no pair exists."""
    import numpy as np

    layout = heatmap_layout(expansion, ok)
    if layout is None:
        return []
    ax_x, ax_y, others, facet_keys, xv, yv = layout
    by = {(r["point"], r["controller"], r["replica"]): r["ise"] for r in ok}
    cells = []
    for fk in facet_keys:
        acc: dict[tuple[int, int], list[float]] = defaultdict(list)
        for r in ok:
            if r["controller"] != a or tuple(short_label(r[o]) for o in others) != fk:
                continue
            vb = by.get((r["point"], b, r["replica"]))
            if vb is None or vb == 0:
                continue
            acc[(yv.index(r[ax_y]), xv.index(r[ax_x]))].append(100.0 * (r["ise"] - vb) / vb)
        m = np.full((len(yv), len(xv)), np.nan)
        for (iy, ix), vals in acc.items():
            m[iy, ix] = float(np.mean(vals))
        cells.append(m)
    return cells


def heatmap_figure_data(expansion: Expansion, ok: list[dict[str, Any]], a: str, b: str) -> dict[str, Any] | None:
    """What the heatmap of ``a`` against ``b`` shows (:func:`trapctl.plots.figure_sweep_heatmap`
    draws it): per panel the mean paired ISE difference in % of ``b``'s; None without two
    numeric grid axes."""
    from trapctl.units import axis_label

    layout = heatmap_layout(expansion, ok)
    if layout is None:
        return None
    ax_x, ax_y, others, facet_keys, xv, yv = layout
    cells = heatmap_cells(expansion, ok, a, b)
    return {
        "title": f"{expansion.sweep.name}: where {a} beats {b} (blue: {a} lower ISE; red: {b} lower)",
        "xlabel": axis_label(ax_x),
        "ylabel": axis_label(ax_y),
        "xv": xv,
        "yv": yv,
        "panels": [
            (", ".join(f"{o}={k}" for o, k in zip(others, fk)) or "all points", m) for fk, m in zip(facet_keys, cells)
        ],
        "colorbar": f"ISE({a}) − ISE({b}), % of ISE({b}) (log past ±10 %)",
    }


# --- report -------------------------------------------------------------------------------


def _cell(v: Any) -> str:
    from trapctl.sweep.expand import value_text

    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (int, str)):
        text = str(v)
    else:
        text = value_text(v)
    return text.replace("|", "\\|")


def _values_text(values: list[Any]) -> str:
    from trapctl.sweep.expand import value_text

    distinct = sorted(set(values)) if all(_is_number(v) for v in values) else sorted({value_text(v) for v in values})
    if len(distinct) > 8 and all(_is_number(v) for v in distinct):
        return f"{distinct[0]:g} … {distinct[-1]:g} ({len(distinct)} values)"
    return ", ".join(f"{v:g}" if _is_number(v) else str(v) for v in distinct)


def _point_rankings(expansion: Expansion, ok: list[dict[str, Any]]) -> list[str]:
    """Per point: the controllers ranked by mean ISE over the seeds, with the 95 % CI."""
    out = ["## Ranking at each point (ISE over the seeds)", ""]
    for p in expansion.points:
        ranked = []
        for ctrl in expansion.controllers:
            vals = [
                float(r["ise"])
                for r in ok
                if r["point"] == p.index and r["controller"] == ctrl and r.get("ise") is not None
            ]
            if vals:
                ranked.append((mean_ci(vals), ctrl))
        if not ranked:
            continue
        ranked.sort(key=lambda t: t[0]["mean"] if t[0]["mean"] is not None else math.inf)
        out += [
            f"{p.where()}:",
            "",
            "| rank | controller | seeds | ISE mean (m²·s) | 95 % CI | std |",
            "|---:|---|---:|---:|---|---:|",
        ]
        for i, (st, ctrl) in enumerate(ranked, 1):
            ci = "—" if st["ci_low"] is None else f"[{st['ci_low']:.4g}, {st['ci_high']:.4g}]"
            std = "—" if st["std"] is None else f"{st['std']:.3g}"
            out.append(f"| {i} | {ctrl} | {st['n']} | {st['mean']:.4g} | {ci} | {std} |")
        out.append("")
    return out


def _region_table(expansion: Expansion, per_point: dict[int, str], a: str, b: str) -> list[str]:
    """Where each controller wins: per value of each axis (within each facet, e.g. each
    trajectory), the points won by ``a``, by ``b``, and undecided."""
    points = {p.index: p for p in expansion.points}
    rows = [{**points[p].values, "_p": p} for p in per_point]
    facet_axes, facet_keys = _facets(expansion, rows, ())
    axes = [ax for ax in expansion.sweep.axes if ax not in facet_axes and len({short_label(r[ax]) for r in rows}) <= 12]
    if not axes and not facet_axes:
        return []
    head = (["where"] if facet_axes else []) + ["axis", "value", f"{a} wins", f"{b} wins", "undecided"]
    out = [
        "",
        "Where each wins (count of points at each axis value):",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * (len(head) - 3) + "---:|---:|---:|",
    ]
    for fk in facet_keys:
        sub = [r for r in rows if tuple(short_label(r[f]) for f in facet_axes) == fk]
        for ax in axes or facet_axes:
            values = sorted({r[ax] for r in sub}) if all(_is_number(r[ax]) for r in sub) else None
            groups: dict[str, list[int]] = defaultdict(list)
            order: list[str] = []
            for r in sorted(sub, key=lambda r: r[ax]) if values else sub:
                key = short_label(r[ax])
                if key not in groups:
                    order.append(key)
                groups[key].append(r["_p"])
            for key in order:
                pts = groups[key]
                counts = [sum(per_point[p] == who for p in pts) for who in (a, b, "undecided")]
                cells = ([", ".join(fk)] if facet_axes else []) + [f"`{ax}`", key] + [str(c) for c in counts]
                out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return out + [""]


def report_text(
    folder: Path,
    expansion: Expansion,
    rows: list[dict[str, Any]],
    paired: list[dict[str, Any]],
    figures: list[Path],
    note: str = "",
) -> str:
    """report.md: the sweep, ranking, each pair's winning region, the figures."""
    sw = expansion.sweep
    ok = _ok(rows)
    failed = len(rows) - len(ok)
    lines = [f"# Sweep `{sw.name}`", ""]
    lines.append(
        f"{len(rows)} runs: {len(expansion.points)} points × {len(expansion.controllers)} "
        f"controllers ({', '.join(expansion.controllers)}) × {sw.seeds} seed(s); "
        f"{len(ok)} ok, {failed} failed. Base scenario `{expansion.base['name']}` "
        f"({expansion.base['trajectory']['type']}, {expansion.base['robot']['model']}, "
        f"T0 = {expansion.base['sample_time']:g} s, {expansion.base['duration']:g} s). "
        f"Every run: `results.csv`; statistics: `stats.csv`; the resolved sweep: `sweep.yaml`."
    )
    lines.append("")
    lines += ["## Axes", "", "| axis | kind | values |", "|---|---|---|"]
    for axis, values in sw.grid.items():
        lines.append(f"| `{axis}` | grid | {_cell(_values_text(values))} |")
    if sw.random:
        for axis, dist in sw.random.axes.items():
            desc = ", ".join(f"{k}: {_cell(v)}" for k, v in dist.model_dump().items())
            lines.append(
                f"| `{axis}` | random ({sw.random.samples} samples"
                f"{', Latin hypercube' if sw.random.latin_hypercube else ''}) | {desc} |"
            )
    if not sw.axes:
        lines.append("| — | — | the base scenario only |")
    lines.append("")
    if failed:
        lines += ["## Failed runs", ""]
        msgs: dict[str, int] = defaultdict(int)
        for r in rows:
            if r.get("status") != "ok":
                msgs[str(r.get("error"))] += 1
        lines += ["| runs | error |", "|---:|---|"]
        lines += [f"| {n} | {_cell(m)} |" for m, n in sorted(msgs.items(), key=lambda kv: -kv[1])]
        lines.append("")
    # ranking
    lines += [
        "## Ranking over the whole sweep",
        "",
        "Mean over every point and seed (ok runs), with the 95 % t interval of that mean "
        "(the spread of the points dominates it: read the paired comparisons for verdicts).",
        "",
    ]
    metrics = _metrics(rows)
    head = ["controller", "runs"] + [f"{m} ({unit(m)})" for m in metrics]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    ranking = []
    for ctrl in expansion.controllers:
        rs = [r for r in ok if r["controller"] == ctrl]
        cells = []
        ise_mean = math.inf
        for m in metrics:
            vals = [v for v in (_num(r.get(m)) for r in rs) if v is not None]
            s = mean_ci(vals)
            if m == "ise" and s["mean"] is not None:
                ise_mean = s["mean"]
            if s["mean"] is None:
                cells.append("—")
            elif s["ci_low"] is None:
                cells.append(f"{s['mean']:.4g}")
            else:
                cells.append(f"{s['mean']:.4g} [{s['ci_low']:.4g}, {s['ci_high']:.4g}]")
        ranking.append((ise_mean, ctrl, len(rs), cells))
    for _, ctrl, n, cells in sorted(ranking, key=lambda t: t[0]):
        lines.append(f"| {ctrl} | {n} | " + " | ".join(cells) + " |")
    lines.append("")
    if GAP in metrics:
        lines += _optimum_section(expansion, rows)
    if sw.seeds >= 2 and len(expansion.points) <= 12:
        lines += _point_rankings(expansion, ok)
    # pairs
    verdict = verdicts(paired)
    points = {p.index: p for p in expansion.points}
    ise_paired = {(s["controller"], s["baseline"], s["point"]): s for s in paired if s["metric"] == "ise"}
    if verdict:
        lines += ["## Who wins where (ISE, paired on the same point and seed)", ""]
        if sw.seeds >= 2:
            lines.append(
                f"A controller wins at a point when the {CONFIDENCE:.0%} CI of the paired ISE "
                f"difference over the {sw.seeds} seeds lies entirely on its side of 0."
            )
        else:
            lines.append(
                "One seed per point: the sign of the ISE difference decides (no CI; the "
                "scenarios are deterministic unless the base has noise)."
            )
        lines.append("")
    for (a, b), per_point in verdict.items():
        wins_a = [p for p, v in per_point.items() if v == a]
        wins_b = [p for p, v in per_point.items() if v == b]
        und = [p for p, v in per_point.items() if v == "undecided"]
        lines.append(f"### {a} vs {b}")
        lines.append("")
        diffs = [ise_paired[(a, b, p)]["mean"] for p in per_point]
        lines.append(
            f"- **{a}** lower ISE at **{len(wins_a)}** of {len(per_point)} points; "
            f"**{b}** at **{len(wins_b)}**; undecided at {len(und)}. "
            f"Mean paired difference ISE({a}) − ISE({b}) over the points: "
            f"{sum(diffs) / len(diffs):+.4g} m²·s."
        )
        lines += _region_table(expansion, per_point, a, b)
        shown = sorted(per_point)[:40]
        head = (
            ["point"] + [f"`{ax}`" for ax in sw.axes] + [f"ISE({a}) − ISE({b})", "95 % CI", f"{a} win rate", "verdict"]
        )
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for p in shown:
            s = ise_paired[(a, b, p)]
            ci = "—" if s["ci_low"] is None else f"[{s['ci_low']:+.4g}, {s['ci_high']:+.4g}]"
            cells = (
                [str(p)]
                + [_cell(short_label(points[p].values[ax], 40)) for ax in sw.axes]
                + [f"{s['mean']:+.4g}", ci, f"{s['win_rate']:.0%}", per_point[p]]
            )
            lines.append("| " + " | ".join(cells) + " |")
        if len(per_point) > len(shown):
            lines.append("")
            lines.append(f"({len(per_point) - len(shown)} more points in `stats.csv`.)")
        lines.append("")
    if figures or note:
        lines += ["## Figures", ""]
        if note:
            lines += [note, ""]
        for f in figures:
            rel = f.relative_to(folder).as_posix()
            lines += [f"![{f.stem}]({rel})", ""]
    return "\n".join(lines).rstrip() + "\n"


def _optimum_section(expansion: Expansion, rows: list[dict[str, Any]]) -> list[str]:
    """``--bound``: what the optimum is, and the gap per controller and point (mean over seeds)."""
    scen: dict[Any, dict[str, Any]] = {}
    for r in rows:
        if r.get("optimum_ise") is not None:
            scen.setdefault(r["optimum_ise"], r)
    statuses = [r.get("optimum_status") for r in scen.values()]
    not_conv = sum(1 for r in scen.values() if r.get("optimum_converged") is False)
    missing = sum(1 for r in rows if r.get("optimum_ise") is None)
    models = sorted({str(r.get("optimum_model")) for r in scen.values()})
    from_runs = sum(1 for r in scen.values() if str(r.get("optimum_source") or "").startswith("run "))
    lines = [
        "## Gap to the whole-run optimum",
        "",
        "The optimum of a scenario (plant model, start pose, limits, reference, duration) is the least ISE "
        "any command sequence within |V| ≤ V_max, |W| ≤ W_max reaches: one non-convex NLP per scenario "
        f"(`optima/`; model {', '.join(f'`{m}`' for m in models) or '—'}), solved from several starts. "
        "The *best known optimum* (`optimum_ise`) is the least ISE of its solutions and of every run of "
        "the scenario here (each run is a feasible point), so it is an upper bound on the true optimum "
        "and no run is below it; `optimum_lower_bound` is a certified lower bound (a relaxation that "
        "keeps only the speed limit, through its dual). `gap_to_optimum` = ISE / best known − 1 is the "
        "least the true gap can be, `gap_bound` = ISE / lower bound − 1 the most. The optimum is of the "
        "true pose, so it serves every seed of a scenario, odometry noise included.",
        "",
    ]
    lines.append(
        f"{len(scen)} distinct optima; IPOPT status: "
        + ", ".join(f"{s} ×{statuses.count(s)}" for s in sorted(set(map(str, statuses))))
        + (f"; **{not_conv} did not converge** (the best of their starts)." if not_conv else ".")
        + (f" {from_runs} are a run of the sweep that beat every NLP start." if from_runs else "")
        + (f" {missing} rows have no optimum (a failed solve)." if missing else "")
    )
    lines.append("")
    ok = [r for r in _ok(rows) if r.get(GAP) is not None]
    pts = sorted({r["point"] for r in ok})[:40]
    if not pts:
        return lines
    head = ["point", "optimum ISE (m²·s)"] + [f"gap {c}" for c in expansion.controllers]
    lines += ["| " + " | ".join(head) + " |", "|---:|" + "---:|" * (len(head) - 1)]
    for p in pts:
        rp = [r for r in ok if r["point"] == p]
        cells = [str(p), f"{rp[0]['optimum_ise']:.4g}"]
        for c in expansion.controllers:
            g = [r[GAP] for r in rp if r["controller"] == c]
            cells.append(f"{sum(g) / len(g):+.2%}" if g else "—")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return lines
