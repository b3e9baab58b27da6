"""The figures of a comparison (docs/architecture.md#compare-folder): |e_x| and |e_y| per
controller (Figs. 15, 16), the ISE bars in rank order (Fig. 17), each controller's velocities;
:func:`plot_comparison` writes a compare folder's figures, with the paths overlay of
:mod:`trapctl.plots.runs` (Fig. 14).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from trapctl.metrics import ise as ise_of
from trapctl.plots.common import (
    FORMATS,
    Traces,
    as_mapping,
    colors,
    figure_dir,
    figure_file,
    fit_linear,
    format_of,
    in_window,
    legend_outside,
    new_figure,
    new_grid,
    save_figure,
    scenario_title,
    time_columns,
)
from trapctl.plots.runs import off_scale_note, plot_paths, prepare_errors, prepare_velocities, velocity_panel

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

    from trapctl.trace import Trace

__all__ = [
    "COMPARISON_FIGURES",
    "COMPARISON_FIGURE_FILES",
    "prepare_ise",
    "figure_error_component",
    "figure_velocity_comparison",
    "figure_ise",
    "plot_error_component",
    "plot_velocity_comparison",
    "plot_ise",
    "plot_comparison",
]

#: File names written by :func:`plot_comparison`.
COMPARISON_FIGURES = ("paths.png", "error_x.png", "error_y.png", "ise.png", "velocities.png")
#: Every file name a compare folder's figures can have (``compare --bound`` adds the
#: optimum's path), in every format: what the folder rules accept as trapctl's.
COMPARISON_FIGURE_FILES = frozenset(
    stem + "." + f for stem in [Path(n).stem for n in COMPARISON_FIGURES] + ["optimum_path"] for f in FORMATS
)


def prepare_ise(traces: Traces) -> dict[str, float]:
    """ISE (eq. 28, m²·s) per label, by :func:`trapctl.metrics.ise` (Fig. 17)."""
    return {label: ise_of(tr) for label, tr in as_mapping(traces).items()}


def figure_error_component(traces: Traces, component: str = "x") -> Figure:
    """|e_x| (``component="x"``, Fig. 15) or |e_y| (``"y"``, Fig. 16) vs time per controller,
    with the transient zoomed in a second panel on long runs."""
    if component not in ("x", "y"):
        raise ValueError(f"component must be 'x' or 'y', got {component!r}")
    ts = as_mapping(traces)
    data = prepare_errors(ts)
    cols = time_columns(ts)
    fig, grid = new_grid(
        1,
        len(cols),
        height=4.4,
        width=12.0 if len(cols) > 1 else 8.5,
        sharex=False,
        width_ratios=[2.2, 1.0] if len(cols) > 1 else None,
    )
    col = colors(list(ts))
    key = f"abs_e_{component}"
    for c, (prefix, t_max) in enumerate(cols):
        ax = grid[0][c]
        for label, d in data.items():
            ax.plot(d["t"], d[key], color=col[label], lw=1.2, label=label, gid=f"{prefix}{key}/{label}")
        fit_linear(ax, [in_window(d["t"], d[key], t_max) for d in data.values()], floor=0.0)
        ax.set_xlabel("t [s]")
        if t_max is not None:
            ax.set_xlim(float(min(d["t"][0] for d in data.values())), t_max)
            ax.set_title(f"transient: first {t_max:g} s", fontsize="medium")
    grid[0][0].set_ylabel(f"|e_{component}| [m]")
    if len(cols) > 1:
        grid[0][0].set_title("whole run", fontsize="medium")
    fig.suptitle(f"Absolute tracking error in {component}\n{scenario_title(ts)}")
    legend_outside(grid[0][-1])
    return fig


def figure_velocity_comparison(traces: Traces) -> Figure:
    """V and W per controller, one row each: commanded (before clipping), applied (after
    clipping: within the limits) and achieved by the robot; limits dashed. The rows share
    their axes, so the controllers compare at a glance."""
    ts = as_mapping(traces)
    data = prepare_velocities(ts)
    n = len(data)
    fig, grid = new_grid(n, 2, height=1.9 * n + 1.6, width=12.0, sharex=True)
    ranges: dict[str, list[float]] = {}
    for r, (label, d) in enumerate(data.items()):
        for c, q in enumerate(("v", "w")):
            ax = grid[r][c]
            velocity_panel(ax, d, q, label, None, "", full_labels=False, reference=False)
            lo, hi = ax.get_ylim()
            rng = ranges.setdefault(q, [lo, hi])
            rng[0], rng[1] = min(rng[0], lo), max(rng[1], hi)
        grid[r][0].set_ylabel(f"{label}\nV [m/s]")
        grid[r][1].set_ylabel("W [rad/s]")
    for r, d in enumerate(data.values()):
        for c, q in enumerate(("v", "w")):
            grid[r][c].set_ylim(*ranges[q])  # one scale per column: the rows compare directly
            lo, hi = ranges[q]
            peak = float(np.max(np.abs(d[f"{q}_cmd"])))
            if peak > max(hi, -lo):
                off_scale_note(grid[r][c], q.upper(), peak, "m/s" if q == "v" else "rad/s")
    for c in range(2):
        grid[-1][c].set_xlabel("t [s]")
    grid[0][0].set_title("V", fontsize="medium")
    grid[0][1].set_title("W", fontsize="medium")
    handles, labels = grid[0][1].get_legend_handles_labels()
    keep: dict[str, tuple[Artist, str]] = {}
    for h, lab in zip(handles, labels):
        keep.setdefault("limit" if "max" in lab else lab, (h, "limit" if "max" in lab else lab))
    fig.legend(
        [h for h, _ in keep.values()],
        [lab for _, lab in keep.values()],
        loc="outside lower center",
        ncols=len(keep),
        fontsize="small",
    )
    fig.suptitle(f"Velocities: commanded, applied, achieved\n{scenario_title(ts)}")
    return fig


def _untuned(label: str) -> str:
    """The variant of a tuned controller's label (``c2*``, as trapctl.compare marks it): ``c2``."""
    return label.removesuffix("*")


def figure_ise(traces: Traces) -> Figure:
    """ISE (eq. 28) per controller as bars in rank order (lowest first, ties by label), values
    written on the bars. A tuned controller (``c2*``) has its variant's colour, hatched."""
    ts = as_mapping(traces)
    data = prepare_ise(ts)
    fig, (ax,) = new_figure(width=max(5.0, 1.2 * len(data) + 2.5), height=4.5)
    col = colors(list(dict.fromkeys(_untuned(k) for k in ts)))
    labels = sorted(data, key=lambda k: (data[k], k))  # the comparison table's ranking
    bars = ax.bar(labels, [data[k] for k in labels], color=[col[_untuned(k)] for k in labels])
    for label, bar in zip(labels, bars):
        bar.set_gid(f"ise/{label}")
        if label != _untuned(label):
            bar.set_hatch("//")
            bar.set_edgecolor("white")
    ax.bar_label(bars, labels=[f"{data[k]:.3g}" for k in labels], padding=2, fontsize="small")
    ax.set_ylabel("ISE [m²·s]")
    ax.set_xlabel("controller (ranked by ISE)")
    ax.set_ylim(0, 1.15 * max(max(data.values()), 1e-12))
    ax.set_title(f"Tracking cost (ISE, eq. 28)\n{scenario_title(ts)}")
    ax.grid(True, axis="y", alpha=0.3)
    ax.grid(False, axis="x")
    return fig


def plot_error_component(traces: Traces, path: str | Path, component: str = "x", *, dpi: float | None = None) -> Path:
    """Save :func:`figure_error_component` at ``path``."""
    return save_figure(figure_error_component(traces, component), path, dpi=dpi)


def plot_velocity_comparison(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_velocity_comparison` at ``path``."""
    return save_figure(figure_velocity_comparison(traces), path, dpi=dpi)


def plot_ise(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_ise` at ``path``."""
    return save_figure(figure_ise(traces), path, dpi=dpi)


def plot_comparison(
    traces: Mapping[str, Trace], out_dir: str | Path, *, fmt: str = "png", dpi: float | None = None
) -> list[Path]:
    """A comparison's figures in ``out_dir`` (created if needed): paths overlay (Fig. 14), |e_x|
    (Fig. 15), |e_y| (Fig. 16), ISE bars in rank order (Fig. 17), and the velocities of each
    controller (commanded, applied, achieved), as ``fmt`` files. Returns the files."""
    ts = as_mapping(traces)
    format_of(Path("x"), fmt)
    out = figure_dir(out_dir)
    names = dict(zip(("paths", "x", "y", "ise", "vel"), (figure_file(out, n, fmt) for n in COMPARISON_FIGURES)))
    return [
        plot_paths(ts, names["paths"], dpi=dpi),
        plot_error_component(ts, names["x"], "x", dpi=dpi),
        plot_error_component(ts, names["y"], "y", dpi=dpi),
        plot_ise(ts, names["ise"], dpi=dpi),
        plot_velocity_comparison(ts, names["vel"], dpi=dpi),
    ]
