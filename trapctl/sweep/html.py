"""A sweep's ``report.html`` (docs/architecture.md#sweeps): the results table (sortable), each
metric against each axis per controller, and the paired-difference heatmaps, interactive and
self-contained (:mod:`trapctl.plots.html` draws the page with plotly).

The statistic is always of one grid point over its seeds: a marker is the mean of a point's
runs (one per seed, the same noise and delay for every controller) with the 95 % Student-t
confidence interval of that mean. Points that differ in another axis are never pooled as if
they were replicas: the other axes are a choice (a menu above the figure), and with random
axes every point is its own marker.
"""

from __future__ import annotations

import html
import math
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.sweep.stats import METRICS, PLOTTED, heatmap_layout, mean_ci, paired_stats, short_label, verdicts
from trapctl.units import axis_label, format_value, unit

if TYPE_CHECKING:
    from trapctl.sweep.expand import Expansion

__all__ = ["HTML_FILE", "MAX_SLICES", "axis_slices", "heatmap_panels", "sweep_report_html", "write_html"]

HTML_FILE = "report.html"
#: Above this many combinations of the other axes, an axis figure shows every point at once
#: (markers, no lines), each still the mean over its own seeds.
MAX_SLICES = 64
_GAP = "gap_to_optimum"
_LINTHRESH = 10.0  # %: the heatmaps' colour is linear within ±10 % and logarithmic past it


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _value(v: Any) -> Any:
    """An axis value for a table cell or a hover: a number as is, a block by its short name."""
    return v if _is_number(v) else short_label(v, 40)


def _point_stats(ok: list[dict[str, Any]], metrics: tuple[str, ...]) -> dict[tuple[int, str], dict[str, Any]]:
    """(point, controller) → metric → :func:`mean_ci` over the point's seeds."""
    groups: dict[tuple[int, str], list[dict[str, Any]]] = defaultdict(list)
    for r in ok:
        groups[(r["point"], r["controller"])].append(r)
    out = {}
    for key, rs in groups.items():
        out[key] = {
            m: mean_ci([float(r[m]) for r in rs if _is_number(r.get(m)) and math.isfinite(r[m])]) for m in metrics
        }
    return out


def axis_slices(expansion: Expansion, ok: list[dict[str, Any]], axis: str) -> dict[str, Any] | None:
    """What the figure of the metrics against ``axis`` shows, as numbers; None when the axis
    has fewer than two values among the finished runs.

    ``slices``: one per combination of the other grid axes' values (at most :data:`MAX_SLICES`,
    else one slice of every point), each ``{"label", "series"}`` with ``series[(metric,
    controller)]`` = lists ``x``, ``mean``, ``lo``, ``hi``, ``n``, ``point`` sorted by x: one
    entry per grid point, its mean over the seeds and the 95 % CI of that mean (lo = hi =
    mean with one seed). ``lines``: whether a slice holds one point per x (then lines join
    them), false with random axes or when the slices were given up."""
    points = {p.index: p.values for p in expansion.points}
    xs_all = [points[r["point"]][axis] for r in ok]
    numeric = all(_is_number(v) for v in xs_all)
    distinct = {v if numeric else short_label(v) for v in xs_all}
    if len(distinct) < 2:
        return None
    controllers = [c for c in expansion.controllers if any(r["controller"] == c for r in ok)]
    used = sorted({r["point"] for r in ok})
    others = [
        a
        for a in expansion.sweep.grid
        if a != axis and len({short_label(points[p][a], 60) for p in used}) >= 2 and a in points[used[0]]
    ]
    keys = sorted({tuple(short_label(points[p][a], 60) for a in others) for p in used})
    lines = not expansion.sweep.random
    if len(keys) > MAX_SLICES:
        others, keys, lines = [], [()], False
    stats = _point_stats(ok, PLOTTED)
    slices = []
    for key in keys:
        in_slice = [p for p in used if tuple(short_label(points[p][a], 60) for a in others) == key]
        series: dict[tuple[str, str], dict[str, list[Any]]] = {}
        for metric in PLOTTED:
            for ctrl in controllers:
                entries = []
                for p in in_slice:
                    st = stats.get((p, ctrl), {}).get(metric)
                    if st is None or st["mean"] is None:
                        continue
                    x = points[p][axis] if numeric else short_label(points[p][axis])
                    lo = st["ci_low"] if st["ci_low"] is not None else st["mean"]
                    hi = st["ci_high"] if st["ci_high"] is not None else st["mean"]
                    entries.append((x, st["mean"], lo, hi, st["n"], p))
                if numeric:
                    entries.sort(key=lambda e: (e[0], e[5]))
                if entries:
                    series[(metric, ctrl)] = {
                        k: [e[i] for e in entries] for i, k in enumerate(("x", "mean", "lo", "hi", "n", "point"))
                    }
        label = ", ".join(f"{a} = {k}" for a, k in zip(others, key)) or "every point"
        slices.append({"label": label, "series": series})
    categories = None
    if not numeric:
        order: dict[str, None] = {}
        for p in sorted(points):
            order.setdefault(short_label(points[p][axis]), None)
        categories = [c for c in order if c in distinct]
    return {
        "axis": axis,
        "xlabel": axis_label(axis),
        "numeric": numeric,
        "categories": categories,
        "controllers": controllers,
        "others": others,
        "slices": slices,
        "lines": lines,
    }


def _symlog(v: float) -> float:
    return math.copysign(math.log10(1.0 + abs(v) / _LINTHRESH), v)


def heatmap_panels(expansion: Expansion, ok: list[dict[str, Any]], a: str, b: str) -> dict[str, Any] | None:
    """The paired-difference heatmap of ``a`` against ``b`` as numbers: over the first two
    numeric grid axes (:func:`~trapctl.sweep.stats.heatmap_layout`), one panel per value of the
    other grid axes; per cell the mean over matched runs (same point and seed) of
    100·(ISE(a) − ISE(b))/ISE(b), with the points it covers and, when it is one point, that
    point's paired statistics (n, mean difference and its 95 % CI in m²·s, a's win rate, the
    verdict). None without two numeric grid axes."""
    layout = heatmap_layout(expansion, ok)
    if layout is None:
        return None
    ax_x, ax_y, others, facet_keys, xv, yv = layout
    by = {(r["point"], r["controller"], r["replica"]): r for r in ok}
    paired = {
        s["point"]: s
        for s in paired_stats(ok, [a, b])
        if s["metric"] == "ise" and (s["controller"], s["baseline"]) == (a, b)
    }
    verdict = verdicts(list(paired.values())).get((a, b), {})
    panels = []
    for fk in facet_keys:
        cells: dict[tuple[int, int], dict[str, Any]] = {}
        for r in ok:
            if r["controller"] != a or tuple(short_label(r[o]) for o in others) != fk:
                continue
            rb = by.get((r["point"], b, r["replica"]))
            if rb is None or not rb.get("ise"):
                continue
            cell = cells.setdefault((yv.index(r[ax_y]), xv.index(r[ax_x])), {"pct": [], "points": set()})
            cell["pct"].append(100.0 * (r["ise"] - rb["ise"]) / rb["ise"])
            cell["points"].add(r["point"])
        z: list[list[float | None]] = [[None] * len(xv) for _ in yv]
        info: list[list[dict[str, Any] | None]] = [[None] * len(xv) for _ in yv]
        for (iy, ix), cell in cells.items():
            pct = sum(cell["pct"]) / len(cell["pct"])
            z[iy][ix] = pct
            pts = sorted(cell["points"])
            one = paired.get(pts[0]) if len(pts) == 1 else None
            info[iy][ix] = {
                "pct": pct,
                "runs": len(cell["pct"]),
                "points": pts,
                "stats": one,
                "verdict": verdict.get(pts[0]) if one is not None else None,
            }
        title = ", ".join(f"{o} = {k}" for o, k in zip(others, fk)) or "every point"
        panels.append({"title": title, "z": z, "info": info})
    return {"a": a, "b": b, "x": ax_x, "y": ax_y, "xv": xv, "yv": yv, "panels": panels}


# --- the figures ---------------------------------------------------------------------------


def _axis_figure(data: dict[str, Any]) -> Any:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from trapctl.plots.html import controller_colors

    ctrls = data["controllers"]
    col = controller_colors(ctrls)
    fig = make_subplots(
        rows=len(PLOTTED),
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.05,
        subplot_titles=[f"{m} ({unit(m)})" for m in PLOTTED],
    )
    visible_sets = []
    for s, sl in enumerate(data["slices"]):
        mask = []
        for mi, metric in enumerate(PLOTTED):
            for ctrl in ctrls:
                got = sl["series"].get((metric, ctrl))
                if got is None:
                    continue
                err_plus = [h - m for m, h in zip(got["mean"], got["hi"])]
                err_minus = [m - lo for m, lo in zip(got["mean"], got["lo"])]
                custom = [
                    [n, lo, hi, p, f"{lo:.4g} … {hi:.4g}" if n >= 2 else "none (one seed)"]
                    for n, lo, hi, p in zip(got["n"], got["lo"], got["hi"], got["point"])
                ]
                fig.add_trace(
                    go.Scatter(
                        x=got["x"],
                        y=got["mean"],
                        mode="lines+markers" if data["lines"] and data["numeric"] else "markers",
                        marker={"color": col[ctrl], "size": 7},
                        line={"color": col[ctrl], "width": 1.6},
                        error_y={
                            "type": "data",
                            "symmetric": False,
                            "array": err_plus,
                            "arrayminus": err_minus,
                            "thickness": 1.2,
                            "width": 4,
                        },
                        name=ctrl,
                        legendgroup=ctrl,
                        showlegend=mi == 0,
                        visible=s == 0,
                        offsetgroup=None if data["numeric"] else ctrl,
                        customdata=custom,
                        hovertemplate=(
                            f"<b>{html.escape(ctrl)}</b>, point %{{customdata[3]}}<br>{html.escape(data['axis'])} = %{{x}}"
                            f"<br>{metric}: mean %{{y:.4g}} over %{{customdata[0]}} seed(s)"
                            "<br>95 % CI: %{customdata[4]}<extra></extra>"
                        ),
                    ),
                    row=mi + 1,
                    col=1,
                )
                mask.append(s)
        visible_sets.append(mask)
    owners = [s for mask in visible_sets for s in mask]
    menus = []
    if len(data["slices"]) > 1:
        menus.append(
            {
                "buttons": [
                    {"label": sl["label"], "method": "restyle", "args": [{"visible": [o == s for o in owners]}]}
                    for s, sl in enumerate(data["slices"])
                ],
                "direction": "down",
                "x": 0.0,
                "xanchor": "left",
                "y": 1.0,
                "yanchor": "bottom",
                "pad": {"b": 30},
                "showactive": True,
            }
        )
    log = {f"yaxis{'' if i == 0 else i + 1}.type": "log" for i in range(len(PLOTTED))}
    lin = dict.fromkeys(log, "linear")
    menus.append(
        {
            "type": "buttons",
            "direction": "right",
            "buttons": [
                {"label": "linear y", "method": "relayout", "args": [lin]},
                {"label": "log y", "method": "relayout", "args": [log]},
            ],
            "x": 1.0,
            "xanchor": "right",
            "y": 1.0,
            "yanchor": "bottom",
            "pad": {"b": 30},
            "showactive": True,
        }
    )
    if data["numeric"]:
        xs = sorted({x for sl in data["slices"] for g in sl["series"].values() for x in g["x"]})
        if all(float(x).is_integer() for x in xs):
            fig.update_xaxes(tickformat="d", dtick=max(1, math.ceil((xs[-1] - xs[0]) / 10)))
    else:
        fig.update_xaxes(type="category", categoryorder="array", categoryarray=data["categories"])
    fig.update_xaxes(title_text=data["xlabel"], row=len(PLOTTED), col=1)
    fig.update_layout(
        template="plotly_white",
        height=250 * len(PLOTTED) + 160,
        margin={"t": 90},
        updatemenus=menus,
        scattermode="group" if not data["numeric"] else None,
        hovermode="closest",
        legend={"title": {"text": "controller"}},
    )
    return fig


def _heatmap_figure(hm: dict[str, Any]) -> Any:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    panels = hm["panels"]
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig = make_subplots(
        rows=nrows,
        cols=ncols,
        subplot_titles=[p["title"] for p in panels],
        horizontal_spacing=0.08,
        vertical_spacing=0.14,
    )
    finite = [abs(v) for p in panels for row in p["z"] for v in row if v is not None]
    top = max(finite, default=1.0) or 1.0
    zmax = _symlog(top)
    # 0, the decades past the linear band and the largest value; ±10 % only when it does not
    # crowd 0 (the colour of ±10 % is a third of a decade from it)
    decades = [d for d in (10.0, 100.0, 1000.0, 10000.0, 100000.0) if d <= top]
    if len(decades) > 2:
        decades = decades[1:]
    if not decades or _symlog(top) - _symlog(decades[-1]) > 0.25:
        decades.append(top)
    tickvals = sorted({0.0} | {s * _symlog(t) for t in decades for s in (1.0, -1.0)})
    ticktext = [f"{math.copysign(_LINTHRESH * (10 ** abs(v) - 1), v):+.0f} %" if v else "0 %" for v in tickvals]
    a, b = hm["a"], hm["b"]
    for i, p in enumerate(panels):
        z = [[None if v is None else _symlog(v) for v in row] for row in p["z"]]
        text = [
            ["" if v is None else (f"{v:+.0f}" if abs(v) < 1000 else f"{v / 1000:+.1f}k") for v in row]
            for row in p["z"]
        ]
        hover = []
        for row in p["info"]:
            hrow = []
            for c in row:
                if c is None:
                    hrow.append("no pair")
                    continue
                line = f"ISE({a}) − ISE({b}) = {c['pct']:+.3g} % of ISE({b})"
                st = c["stats"]
                if st is not None:
                    ci = "none (one seed)" if st["ci_low"] is None else f"[{st['ci_low']:+.4g}, {st['ci_high']:+.4g}]"
                    line += (
                        f"<br>point {c['points'][0]}, {st['n']} seed(s): mean difference {st['mean']:+.4g} m²·s,"
                        f"<br>95 % CI {ci}; {a} lower in {st['win_rate']:.0%} of seeds; verdict: {c['verdict']}"
                    )
                else:
                    line += f"<br>mean over {c['runs']} runs of {len(c['points'])} points (the axes not drawn)"
                hrow.append(line)
            hover.append(hrow)
        fig.add_trace(
            go.Heatmap(
                x=[f"{v:g}" for v in hm["xv"]],
                y=[f"{v:g}" for v in hm["yv"]],
                z=z,
                text=text,
                texttemplate="%{text}",
                customdata=hover,
                hovertemplate=f"{html.escape(hm['x'])} = %{{x}}<br>{html.escape(hm['y'])} = %{{y}}<br>%{{customdata}}<extra></extra>",
                colorscale=[[0.0, "#2166ac"], [0.5, "#f7f7f7"], [1.0, "#b2182b"]],
                zmin=-zmax,
                zmax=zmax,
                zmid=0.0,
                showscale=i == 0,
                colorbar={
                    "title": {"text": f"ISE({a}) − ISE({b})<br>% of ISE({b})"},
                    "tickvals": tickvals,
                    "ticktext": ticktext,
                },
                xgap=1,
                ygap=1,
            ),
            row=i // ncols + 1,
            col=i % ncols + 1,
        )
    fig.update_xaxes(title_text=axis_label(hm["x"]), type="category")
    fig.update_yaxes(title_text=axis_label(hm["y"]), type="category")
    fig.update_layout(
        template="plotly_white",
        height=max(420, 380 * nrows + 80),
        title=f"{html.escape(a)} vs {html.escape(b)}: blue where {html.escape(a)} has the lower ISE, red where {html.escape(b)} has "
        "(colour logarithmic past ±10 %)",
    )
    return fig


# --- the page ------------------------------------------------------------------------------


def _table_columns(expansion: Expansion, rows: list[dict[str, Any]]) -> list[tuple[str, str, str]]:
    metrics = METRICS + ((_GAP,) if any(_GAP in r for r in rows) else ())
    return (
        [("run_id", "run id", ""), ("point", "point", "")]
        + [(a, a, "") for a in expansion.sweep.axes]
        + [("controller", "controller", ""), ("replica", "replica", ""), ("seed", "seed", ""), ("status", "status", "")]
        + [(m, m, unit(m)) for m in metrics]
        + [("error", "error", "")]
    )


def sweep_report_html(expansion: Expansion, rows: list[dict[str, Any]]) -> str:
    """The whole page of a sweep's ``report.html`` (``rows``: results.csv's rows)."""
    from trapctl.plots.html import figure_html, page_html, require_plotly, table_html

    require_plotly()
    sw = expansion.sweep
    ok = [r for r in rows if r.get("status") == "ok"]
    axes = set(sw.axes)

    def cell(key: str, value: Any) -> str:
        if key in axes:
            return format_value(_value(value))
        if key == "seed" or key == "point" or key == "replica":
            return str(value)
        return format_value(value, key=key)

    shown = [{**r, **{a: _value(r[a]) for a in sw.axes}} for r in rows]
    body = [
        f'<p class="note">{len(rows)} runs: {len(expansion.points)} points × {len(expansion.controllers)} controllers '
        f"({html.escape(', '.join(expansion.controllers))}) × {sw.seeds} seed(s); {len(ok)} ok, "
        f"{len(rows) - len(ok)} failed. Base scenario <b>{html.escape(str(expansion.base['name']))}</b>. "
        "Each marker below is one grid point: the mean of its runs over the seeds, its bar the 95 % "
        "Student-t confidence interval of that mean (none with one seed). Points that differ in another axis "
        "are never pooled: choose the other axes' values in the menu above a figure. Hover for values, "
        "drag to zoom, double-click to reset, click a legend entry to hide a controller.</p>",
        f"<h2>Results ({len(rows)} runs)</h2>",
        '<p class="note">One row per run, as in results.csv; click a column header to sort by it.</p>',
        table_html(_table_columns(expansion, rows), shown, table_id="results-table", text=cell),
    ]
    figures = []
    for axis in sw.axes:
        data = axis_slices(expansion, ok, axis) if ok else None
        if data is not None:
            figures.append((f"Metrics vs {axis}", f"vs-{_safe(axis)}", _axis_figure(data)))
    ctrls = [c for c in expansion.controllers if any(r["controller"] == c for r in ok)]
    for i, a in enumerate(ctrls):
        for b in ctrls[i + 1 :]:
            hm = heatmap_panels(expansion, ok, a, b)
            if hm is not None:
                figures.append(
                    (f"{a} vs {b}: paired ISE difference", f"heatmap-{_safe(a)}-vs-{_safe(b)}", _heatmap_figure(hm))
                )
    for heading, div_id, fig in figures:
        body += [f"<h2>{html.escape(heading)}</h2>", figure_html(fig, div_id)]
    return page_html(f"Sweep {sw.name}", body)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)


def write_html(folder: Path, expansion: Expansion, rows: list[dict[str, Any]]) -> Path:
    """Write ``report.html`` into the sweep ``folder`` atomically; its path."""
    from trapctl.folders import atomic_write

    path = Path(folder) / HTML_FILE
    atomic_write(path, sweep_report_html(expansion, rows).encode("utf-8"))
    return path
