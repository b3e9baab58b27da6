"""The figures of a sweep (docs/architecture.md#sweeps), drawn from the numbers that
:mod:`trapctl.sweep.stats` computes: the metrics against one axis, and the paired ISE
difference of two controllers over two axes as a heatmap.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from trapctl.plots.common import new_grid

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["figure_sweep_axis", "figure_sweep_heatmap"]


def figure_sweep_axis(data: dict[str, Any]) -> Figure:
    """A sweep's metrics against one axis (``trapctl.sweep.stats.axis_figure_data``
    gives ``data``): a row per metric, a column per facet (trajectory, plant); lines with a band
    on a numeric axis, markers with bars dodged per controller on a categorical one."""
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    facets, metrics, controllers = data["facets"], data["metrics"], data["controllers"]
    ncols = len(facets)
    if ncols == 1:
        fig, grid = new_grid(2, 2, height=7.0, width=10.0, sharex=False)
        axes = {(0, i): ax for i, ax in enumerate(a for row in grid for a in row)}
    else:
        fig, grid = new_grid(len(metrics), ncols, height=9.0, width=max(10.0, 3.0 * ncols + 1.6), sharex=False)
        axes = {(c, r): grid[r][c] for r in range(len(metrics)) for c in range(ncols)}
    handles: dict[str, Any] = {}
    xs = data["xs"]
    n = len(controllers)
    for (col, row), ax in axes.items():
        metric, metric_unit = metrics[row]
        values: list[float] = []
        for ci, ctrl in enumerate(controllers):
            got = data["series"].get((col, row, ctrl))
            if got is None:
                continue
            xx, mean, lo, hi = got
            line: Any
            if data["numeric"]:
                (line,) = ax.plot(xx, mean, marker="o", ms=3, label=ctrl)
                ax.fill_between(xx, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
            else:  # categories: dodged per controller, no line between categories
                off = (ci - (n - 1) / 2) * min(0.6 / max(n, 1), 0.15)
                line = ax.errorbar(
                    [x + off for x in xx],
                    mean,
                    yerr=[[m - a for m, a in zip(mean, lo)], [b - m for m, b in zip(mean, hi)]],
                    fmt="o",
                    ms=4,
                    capsize=3,
                    label=ctrl,
                )
            handles.setdefault(ctrl, line)
            values.extend(mean)
        positive = [v for v in values if v > 0]
        if positive and len(positive) == len(values) and max(positive) / min(positive) > 10:
            ax.set_yscale("log")  # a breakdown spans decades: keep the rest readable
            # plain labels (20, 50, 100), at 2 and 5 too when few decades show, never 2×10¹ 3×10¹ …
            plain = FuncFormatter(lambda v, _pos: f"{v:g}")
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
            few = math.log10(max(positive) / min(positive)) < 2.5
            ax.yaxis.set_minor_formatter(plain if few else NullFormatter())
        title = f"{metric} ({metric_unit})"
        ax.set_title(f"{facets[col]}: {title}" if facets[col] else title, fontsize=8)
        ax.set_xlabel(data["xlabel"], fontsize=8)
        if data["ticklabels"] is not None:
            ax.set_xticks(xs, data["ticklabels"], rotation=20, fontsize=7)
            ax.set_xlim(-0.5, len(xs) - 0.5)
        elif data["integer"]:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(which="both", labelsize=7)
    fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=8)
    stat = (
        "marker: mean over the other axes' points (each a mean over its seeds); band or bar: "
        "lowest to highest of those points"
        if data["pooled"]
        else "marker: mean over the seeds; band or bar: 95 % CI of that mean"
    )
    fig.suptitle(f"{data['title']}\n({stat})", fontsize=10)
    return fig


def figure_sweep_heatmap(data: dict[str, Any]) -> Figure:
    """A sweep's paired ISE difference of two controllers over two numeric axes
    (``trapctl.sweep.stats.heatmap_figure_data`` gives ``data``), one panel per value of the
    other axes, on a symmetric log scale past ±10 % so that a +5000 % breakdown and a −90 %
    region keep their own colours; cell labels compact (``+5.1k``)."""
    from matplotlib.colors import SymLogNorm

    panels, xv, yv = data["panels"], data["xv"], data["yv"]
    fig, grid = new_grid(1, len(panels), height=4.4, width=min(4.6 * len(panels), 14) + 1.0, sharex=False)
    axs = grid[0]
    finite = np.concatenate([m[np.isfinite(m)] for _, m in panels]) if panels else np.array([])
    lim = float(np.max(np.abs(finite))) if finite.size else 1.0
    lim = lim if lim > 0 else 1.0
    norm = SymLogNorm(linthresh=min(10.0, lim), vmin=-lim, vmax=lim, base=10)
    n_cells = max((m.size for _, m in panels), default=1)
    size = 7 if n_cells <= 30 else 6 if n_cells <= 64 else 5
    im = None
    for ax, (title, m) in zip(axs, panels):
        ax.grid(False)
        im = ax.imshow(m, origin="lower", cmap="RdBu_r", norm=norm, aspect="auto")
        ax.set_xticks(range(len(xv)), [f"{v:g}" for v in xv], fontsize=7)
        ax.set_yticks(range(len(yv)), [f"{v:g}" for v in yv], fontsize=7)
        ax.set_xlabel(data["xlabel"], fontsize=8)
        ax.set_ylabel(data["ylabel"], fontsize=8)
        ax.set_title(title, fontsize=8)
        if m.size <= 100:
            for iy in range(m.shape[0]):
                for ix in range(m.shape[1]):
                    if np.isfinite(m[iy, ix]):
                        v = float(m[iy, ix])
                        ax.text(
                            ix,
                            iy,
                            f"{v:+.0f}" if abs(v) < 1000 else f"{v / 1000:+.1f}k",
                            ha="center",
                            va="center",
                            fontsize=size,
                            color="white" if abs(float(norm(v)) - 0.5) > 0.3 else "black",
                        )
    if im is not None:
        fig.colorbar(im, ax=list(axs), label=data["colorbar"])
    fig.suptitle(data["title"], fontsize=10)
    return fig
