"""Self-contained interactive HTML reports (``report.html`` of a sweep or compare folder),
drawn with plotly (docs/architecture.md#layers).

A page holds everything it needs: plotly.js inlined once in the page (no network, no CDN),
each figure's JSON, a small script that sorts a table by the column clicked. The page is a
pure function of the numbers given: no random id, no time stamp, so the same folder gives
the same bytes.

plotly is the optional extra ``trapctl[html]``, imported only inside the functions here.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from trapctl.errors import SpecError
from trapctl.plots.common import as_mapping
from trapctl.plots.runs import prepare_gains, prepare_paths, prepare_velocities, velocity_range
from trapctl.units import format_value
from trapctl.version import __version__

if TYPE_CHECKING:
    from trapctl.trace import Trace

__all__ = [
    "HTML_INSTALL",
    "require_plotly",
    "Column",
    "table_html",
    "figure_html",
    "page_html",
    "controller_colors",
    "compare_figures",
    "compare_report_html",
]

HTML_INSTALL = "pip install 'trapctl[html]'"

#: (key, header, unit) of a table column; a cell is ``row[key]``.
Column = tuple[str, str, str]

_CONFIG = {"displaylogo": False, "responsive": True}
_TEMPLATE = "plotly_white"


def require_plotly() -> Any:
    """The ``plotly`` module, or a one-line error naming the install command (exit 2)."""
    try:
        import plotly
        import plotly.graph_objects  # noqa: F401
    except ImportError:
        raise SpecError(f"an HTML report (--html) needs plotly: {HTML_INSTALL}") from None
    return plotly


def controller_colors(labels: Sequence[str]) -> dict[str, str]:
    """A colour per label as hex, the static figures' colours (matplotlib's tab10, in order)."""
    from matplotlib.colors import to_hex

    from trapctl.plots.common import colors

    return {label: to_hex(c) for label, c in colors(list(labels)).items()}


# --- the page ------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.2em 2em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
p.note { color: #555; max-width: 70em; font-size: 0.92em; }
div.scroll { max-height: 32em; overflow: auto; border: 1px solid #ddd; max-width: 100%; }
table.sortable { border-collapse: collapse; font-size: 0.85em; font-variant-numeric: tabular-nums; }
table.sortable th, table.sortable td { padding: 0.25em 0.6em; border-bottom: 1px solid #eee; white-space: nowrap; }
table.sortable th { position: sticky; top: 0; background: #f4f4f4; cursor: pointer; user-select: none;
  text-align: left; border-bottom: 1px solid #ccc; }
table.sortable th[aria-sort="ascending"]::after { content: " \\25B2"; }
table.sortable th[aria-sort="descending"]::after { content: " \\25BC"; }
table.sortable td.num { text-align: right; }
table.sortable tr.error td { color: #b00; }
table.sortable tbody tr:hover td { background: #f7f7ff; }
div.plot { width: 100%; }
footer { margin-top: 2em; color: #888; font-size: 0.8em; }
"""

# Sorting: a click on a header sorts the rows by that column (numbers by value, empty cells
# last), again to reverse. The value to sort by is the cell's data-v, else its text.
_SORT_JS = """
(function () {
  function key(td) {
    var v = td.getAttribute("data-v");
    if (v === null) { v = td.textContent; }
    if (v === "") { return null; }
    var x = Number(v);
    return isNaN(x) ? v : x;
  }
  function compare(a, b) {
    if (a === null) { return b === null ? 0 : 1; }
    if (b === null) { return -1; }
    if (typeof a === typeof b) { return a < b ? -1 : a > b ? 1 : 0; }
    return typeof a === "number" ? -1 : 1;
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    var heads = table.querySelectorAll("thead th");
    heads.forEach(function (th, col) {
      th.addEventListener("click", function () {
        var down = th.getAttribute("aria-sort") === "ascending";
        heads.forEach(function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", down ? "descending" : "ascending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.forEach(function (r, i) { r._i = i; });
        rows.sort(function (ra, rb) {
          var ka = key(ra.cells[col]), kb = key(rb.cells[col]);
          var c = compare(ka, kb);
          if (ka !== null && kb !== null && down) { c = -c; }
          return c !== 0 ? c : ra._i - rb._i;
        });
        rows.forEach(function (r) { body.appendChild(r); });
      });
    });
  });
})();
"""


def _script_text(text: str) -> str:
    """Text safe inside a <script> element: no ``</`` that could close it."""
    return text.replace("</", "<\\/")


def _cell_value(value: Any) -> str | None:
    """The data-v of a cell: an exact number to sort by, or None (sort by the text)."""
    if isinstance(value, bool) or value is None:
        return "" if value is None else None
    if isinstance(value, (int, float)):
        return repr(value) if math.isfinite(value) else ""
    return None


def table_html(columns: Sequence[Column], rows: Sequence[Mapping[str, Any]], *, table_id: str, text: Any = None) -> str:
    """A sortable table (a click on a header sorts by it): one ``<tr>`` per row. ``text(key,
    value)`` writes a cell (default :func:`trapctl.units.format_value`); numbers keep their
    exact value to sort by."""
    fmt = text or (lambda key, value: format_value(value, key=key))
    head = "".join(
        f"<th>{html.escape(h)}{'<br><small>' + html.escape(u) + '</small>' if u else ''}</th>" for _, h, u in columns
    )
    body = []
    for r in rows:
        cells = []
        for key, _, _ in columns:
            v = r.get(key)
            sort = _cell_value(v)
            num = isinstance(v, (int, float)) and not isinstance(v, bool)
            attrs = (f' data-v="{sort}"' if sort is not None else "") + (' class="num"' if num else "")
            cells.append(f"<td{attrs}>{html.escape(str(fmt(key, v)))}</td>")
        cls = ' class="error"' if r.get("status") not in (None, "ok") else ""
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return (
        f'<div class="scroll"><table class="sortable" id="{html.escape(table_id)}"><thead><tr>{head}</tr></thead>'
        f"<tbody>\n" + "\n".join(body) + "\n</tbody></table></div>"
    )


def figure_html(fig: Any, div_id: str) -> str:
    """A plotly figure as a ``<div>`` and the script that draws it (the page's plotly.js)."""
    spec = _script_text(fig.to_json())
    return (
        f'<div class="plot" id="{div_id}"></div>\n<script>(function () {{ var f = {spec};\n'
        f'Plotly.newPlot("{div_id}", f.data, f.layout, {json.dumps(_CONFIG)}); }})();</script>'
    )


def page_html(title: str, body: Sequence[str]) -> str:
    """The whole page: ``body``'s HTML fragments after the title, plotly.js inlined once in the
    head, the sorting script at the end."""
    import plotly
    from plotly.offline import get_plotlyjs

    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n"
        f"<script>/* plotly.js, bundled with plotly {plotly.__version__} */\n{_script_text(get_plotlyjs())}</script>\n"
        "</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n" + "\n".join(body) + "\n"
        f"<footer>trapctl {html.escape(__version__)}, plotly {html.escape(plotly.__version__)}</footer>\n"
        f"<script>{_SORT_JS}</script>\n</body>\n</html>\n"
    )


def _figure(**layout: Any) -> Any:
    import plotly.graph_objects as go

    fig = go.Figure()
    fig.update_layout(template=_TEMPLATE, **layout)
    return fig


# --- a comparison --------------------------------------------------------------------------


def _grid(rows: int, cols: int, **kw: Any) -> Any:
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=rows, cols=cols, **kw)
    fig.update_layout(template=_TEMPLATE)
    return fig


def _axis_name(kind: str, i: int) -> str:
    return f"{kind}axis" if i == 1 else f"{kind}axis{i}"


def compare_figures(traces: Mapping[str, Trace]) -> dict[str, Any]:
    """The interactive figures of a comparison, by name: ``paths`` (one panel per controller,
    the reference dashed in each, equal and shared axes), ``velocities`` (a row per controller:
    V and W commanded, applied and achieved, the limits), ``gains`` (k_v and k_w of the
    controllers that have gains; absent when none has), ``errors`` (‖e‖ per controller, log)."""
    import plotly.graph_objects as go

    ts = as_mapping(traces)
    labels = list(ts)
    col = controller_colors(labels)
    out: dict[str, Any] = {}

    # paths: small multiples, so that each controller can be told apart
    paths = prepare_paths(ts)
    ncols = 1 if len(labels) == 1 else 2 if len(labels) <= 4 else 3
    nrows = math.ceil(len(labels) / ncols)
    fig = _grid(nrows, ncols, subplot_titles=labels, horizontal_spacing=0.06, vertical_spacing=0.08 / max(1, nrows - 2))
    refs = paths["references"]
    for i, label in enumerate(labels):
        r, c = i // ncols + 1, i % ncols + 1
        tr = ts[label]
        name = next(iter(refs)) if len(refs) == 1 else f"reference ({label})"
        rx, ry = refs.get(name, (tr.x_ref, tr.y_ref))
        fig.add_trace(
            go.Scatter(
                x=rx,
                y=ry,
                mode="lines",
                line={"color": "black", "width": 1, "dash": "dash"},
                name="reference",
                legendgroup="reference",
                showlegend=i == 0,
                customdata=tr.t,
                hovertemplate="reference<br>t = %{customdata:.3f} s<br>x = %{x:.4f} m<br>y = %{y:.4f} m<extra></extra>",
            ),
            row=r,
            col=c,
        )
        x, y = paths["robots"][label]
        fig.add_trace(
            go.Scatter(
                x=x,
                y=y,
                mode="lines",
                line={"color": col[label], "width": 1.5},
                name=label,
                customdata=tr.t,
                hovertemplate=f"{html.escape(label)}<br>t = %{{customdata:.3f}} s<br>x = %{{x:.4f}} m<br>"
                "y = %{y:.4f} m<extra></extra>",
            ),
            row=r,
            col=c,
        )
        fig.add_trace(
            go.Scatter(
                x=[float(x[0])],
                y=[float(y[0])],
                mode="markers",
                marker={"symbol": "circle-open", "size": 10, "color": col[label], "line": {"width": 2}},
                name="robot start",
                legendgroup="start",
                showlegend=i == 0,
                hovertemplate="robot start<br>x = %{x:.4f} m<br>y = %{y:.4f} m<extra></extra>",
            ),
            row=r,
            col=c,
        )
    for i in range(1, nrows * ncols + 1):
        fig.layout[_axis_name("x", i)].update(matches="x", title_text="x (m)" if i > (nrows - 1) * ncols else None)
        fig.layout[_axis_name("y", i)].update(
            scaleanchor="x", scaleratio=1, matches="y", title_text="y (m)" if (i - 1) % ncols == 0 else None
        )
    fig.update_layout(
        title="Reference (dashed) and robot paths, one panel per controller (zoom and pan are shared)",
        height=max(380, 330 * nrows + 90),
        hovermode="closest",
    )
    out["paths"] = fig

    # velocities: one row per controller, V and W side by side, the time axes shared
    vel = prepare_velocities(ts)
    n = len(labels)
    fig = _grid(
        n,
        2,
        shared_xaxes="all",
        row_titles=labels if n > 1 else None,
        column_titles=["V (m/s)", "W (rad/s)"],
        vertical_spacing=min(0.06, 0.3 / n),
        horizontal_spacing=0.07,
    )
    kinds = (
        ("cmd", "commanded", {"width": 1, "dash": "dot"}, 0.8),
        ("", "applied", {"width": 1.5}, 1.0),
        ("robot", "achieved", {"width": 1, "dash": "dash"}, 0.8),
    )
    for i, label in enumerate(labels):
        d = vel[label]
        for c, q, unit_ in ((1, "v", "m/s"), (2, "w", "rad/s")):
            for suffix, what, line, opacity in kinds:
                key = f"{q}_{suffix}" if suffix else q
                fig.add_trace(
                    go.Scatter(
                        x=d["t"],
                        y=d[key],
                        mode="lines",
                        line={"color": col[label], **line},
                        opacity=opacity,
                        name=what,
                        legendgroup=what,
                        showlegend=i == 0 and c == 1,
                        hovertemplate=f"{html.escape(label)} {q.upper()} {what}: %{{y:.4f}} {unit_}<extra></extra>",
                    ),
                    row=i + 1,
                    col=c,
                )
            lim = d[f"{q}_max"]
            fig.add_trace(
                go.Scatter(
                    x=[float(d["t"][0]), float(d["t"][-1]), None, float(d["t"][0]), float(d["t"][-1])],
                    y=[lim, lim, None, -lim, -lim],
                    mode="lines",
                    line={"color": "red", "width": 1, "dash": "dash"},
                    name="limits",
                    legendgroup="limits",
                    showlegend=i == 0 and c == 1,
                    hovertemplate=f"{q.upper()} limit ±{lim:g} {unit_}<extra></extra>",
                ),
                row=i + 1,
                col=c,
            )
    for c, q in ((1, "v"), (2, "w")):  # one scale per column, so that the rows compare directly
        lo, hi, _ = velocity_range(
            max(vel[label][f"{q}_max"] for label in labels),
            [vel[label][k] for label in labels for k in (q, f"{q}_robot")],
            [vel[label][f"{q}_cmd"] for label in labels],
        )
        fig.update_yaxes(range=[lo, hi], col=c)
    fig.update_xaxes(title_text="t (s)", row=n, col=1)
    fig.update_xaxes(title_text="t (s)", row=n, col=2)
    fig.update_layout(
        title="V and W: commanded (dotted), applied (solid), achieved by the robot (dashed); limits red<br>"
        "<sup>one scale per column; a command far past a limit is off the scale (autoscale in the toolbar shows it)</sup>",
        height=max(420, 190 * n + 140),
        hovermode="x",
    )
    out["velocities"] = fig

    gains = prepare_gains(ts)
    if gains:
        fig = _grid(2, 1, shared_xaxes=True, vertical_spacing=0.08, subplot_titles=["k_v", "k_w"])
        boxes = sorted({d["k_bounds"] for d in gains.values() if d["k_bounds"] is not None})
        t0 = min(float(d["t"][0]) for d in gains.values())
        t1 = max(float(d["t"][-1]) for d in gains.values())
        for j, (lo, hi) in enumerate(boxes):  # first: a gain held on its bound is drawn over it
            for r in (1, 2):
                fig.add_trace(
                    go.Scatter(
                        x=[t0, t1, None, t0, t1],
                        y=[lo, lo, None, hi, hi],
                        mode="lines",
                        line={"color": "red", "width": 1, "dash": "dash"},
                        opacity=0.6,
                        name=f"k bounds [{lo:g}, {hi:g}]",
                        legendgroup=f"bounds{j}",
                        showlegend=r == 1,
                        hoverinfo="skip",
                    ),
                    row=r,
                    col=1,
                )
        for label, d in gains.items():
            for r, k in ((1, "k_v"), (2, "k_w")):
                fig.add_trace(
                    go.Scatter(
                        x=d["t"],
                        y=d[k],
                        mode="lines",
                        line={"color": col[label], "width": 1.6},
                        name=label,
                        legendgroup=label,
                        showlegend=r == 1,
                        hovertemplate=f"{html.escape(label)} {k}: %{{y:.5f}}<extra></extra>",
                    ),
                    row=r,
                    col=1,
                )
        for r, k in ((1, "k_v"), (2, "k_w")):  # a margin: a gain on its bound is not on the frame
            vals = [float(v) for d in gains.values() for v in (min(d[k]), max(d[k]))] + [v for bx in boxes for v in bx]
            lo, hi = min(vals), max(vals)
            pad = max(0.06 * (hi - lo), 0.005)
            fig.update_yaxes(range=[lo - pad, hi + pad], row=r, col=1)
        fig.update_xaxes(title_text="t (s)", row=2, col=1)
        fig.update_layout(title="Controller gains over time", height=560, hovermode="x")
        out["gains"] = fig

    fig = _figure(
        title="Position error ‖e‖ over time",
        height=420,
        hovermode="x",
        xaxis={"title": {"text": "t (s)"}},
        yaxis={"title": {"text": "‖e‖ (m)"}, "type": "log", "exponentformat": "power"},
    )
    for label, tr in ts.items():
        e = tr.e_norm
        fig.add_trace(
            go.Scatter(
                x=tr.t,
                y=[float(v) if v > 0 else None for v in e],
                mode="lines",
                line={"color": col[label], "width": 1.4},
                name=label,
                hovertemplate=f"{html.escape(label)} ‖e‖ = %{{y:.4g}} m<extra></extra>",
            )
        )
    out["errors"] = fig
    return out


def compare_report_html(
    title: str, rows: Sequence[Mapping[str, Any]], traces: Mapping[str, Trace], columns: Sequence[Column]
) -> str:
    """A comparison's ``report.html``: the table (sortable, ``columns`` after rank and
    controller), then :func:`compare_figures`."""
    require_plotly()
    ts = as_mapping(traces)
    table = table_html(
        [("rank", "rank", ""), ("controller", "controller", ""), *columns], rows, table_id="comparison-table"
    )
    exp = next(iter(ts.values())).experiment
    body = [
        f'<p class="note">{len(ts)} controllers on the scenario <b>{html.escape(exp.name)}</b> '
        f"({html.escape(exp.trajectory.type)}, plant {html.escape(exp.robot.model)}, T0 = {exp.sample_time:g} s, "
        f"{exp.duration:g} s), ranked by ISE (eq. 28). Click a column's header to sort by it; "
        "hover a curve for its values; drag to zoom, double-click to reset; click a legend entry to hide it.</p>",
        "<h2>Metrics</h2>",
        table,
    ]
    figs = compare_figures(ts)
    for name, heading in (
        ("paths", "Paths"),
        ("velocities", "V and W"),
        ("gains", "Gains"),
        ("errors", "Tracking error"),
    ):
        if name not in figs:
            continue
        body += [f"<h2>{heading}</h2>", figure_html(figs[name], f"fig-{name}")]
    return page_html(title, body)
