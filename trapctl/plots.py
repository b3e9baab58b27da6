"""The paper's figures from one or several Traces, as PNG, SVG or PDF files (headless, matplotlib).

Every figure comes in three layers, so that what is drawn can be checked against the Trace:

- ``prepare_<fig>(traces) -> dict``: the exact arrays the figure plots (no matplotlib needed);
- ``figure_<fig>(traces) -> matplotlib.figure.Figure``: the drawn figure; each plotted series
  carries a ``gid`` naming it (``"robot/C1"``, ``"v_cmd/C1"``, ``"ise/C1"`` …) so tests and
  tools can find it among the artists;
- ``plot_<fig>(traces, path, dpi=None) -> Path``: draws and saves it; the format follows the
  suffix of ``path`` (``.png``, ``.svg``, ``.pdf``), at :data:`DPI` dots per inch by default.

``traces`` is a mapping label → :class:`~trapctl.trace.Trace` (insertion order is the legend
and colour order) or a single Trace (labelled by its controller variant).

Figures (paper numbering):

=====================  ==========================================================  ============
function               content                                                     paper
=====================  ==========================================================  ============
``paths``              reference and robot paths, equal axes, start points marked  Figs. 2, 7, 14
``errors``             |e_x|, |e_y| (linear), ‖e‖ (log), e_θ vs time               Figs. 3, 8
``error_component``    |e_x| or |e_y| vs time, one line per controller             Figs. 15, 16
``velocities``         V and W: commanded, applied, achieved, reference, limits    Figs. 4–5, 9–10
``velocity_comparison`` per controller: V and W commanded, applied, achieved         —
``gains``              k_v and k_w vs time (with the NLP's box for C1)             Figs. 6, 11
``ise``                ISE (eq. 28) per controller as bars, in rank order          Fig. 17
=====================  ==========================================================  ============

The time figures of a run longer than 30 s get a second column, the transient: the first
:data:`TRANSIENT_S` s, where the initial error is taken out. Velocity axes are scaled to the
data and to the limits the data reaches (:func:`velocity_range`), not symmetric. Legends sit
beside the axes, off the data.

:func:`plot_run` writes a single run's figures, :func:`plot_comparison` a comparison's.

matplotlib is a dependency of trapctl, imported only inside the drawing functions, so importing
this module (and ``trapctl --help``) stays cheap. No pyplot: each figure is a
``matplotlib.figure.Figure`` rendered by the Agg canvas, so drawing is headless, leaves no
global state (no backend switch, no open-figure registry) and is safe in worker threads.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from trapctl.errors import OutputError, TrapctlError
from trapctl.folders import read_small
from trapctl.metrics import THRESHOLDS
from trapctl.metrics import ise as ise_of

if TYPE_CHECKING:
    from os import PathLike

    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from trapctl.trace import Trace

__all__ = [
    "DPI",
    "FORMATS",
    "TRANSIENT_S",
    "transient_window",
    "velocity_range",
    "PlotDependencyError",
    "Traces",
    "prepare_paths",
    "prepare_errors",
    "prepare_velocities",
    "prepare_gains",
    "prepare_ise",
    "figure_paths",
    "figure_bytes",
    "save_figure",
    "figure_sweep_axis",
    "figure_sweep_heatmap",
    "figure_errors",
    "figure_error_component",
    "figure_velocities",
    "figure_velocity_comparison",
    "figure_gains",
    "figure_ise",
    "plot_paths",
    "plot_errors",
    "plot_error_component",
    "plot_velocities",
    "plot_velocity_comparison",
    "plot_gains",
    "plot_ise",
    "plot_run",
    "plot_comparison",
    "RUN_FIGURES",
    "COMPARISON_FIGURES",
    "RUN_FIGURE_FILES",
    "COMPARISON_FIGURE_FILES",
    "drawn_by_trapctl",
    "figure_optimum_path",
    "plot_optimum_path",
]

#: Resolution of the saved PNGs, dots per inch.
DPI = 120

#: File names written by :func:`plot_run` (gains only when the controller has gains).
RUN_FIGURES = ("paths.png", "errors.png", "velocities.png", "gains.png")
#: File names written by :func:`plot_comparison`.
COMPARISON_FIGURES = ("paths.png", "error_x.png", "error_y.png", "ise.png", "velocities.png")

# The commanded velocity can be far outside the limits (a square corner asks W ≈ 17 rad/s):
# the velocity axes show ±this factor times the limit (or the other series, if larger), and
# say in the legend how far the command went.
_VIEW_FACTOR = 1.6
# Log-scale floor of the error-norm panel, m (exact zeros are masked by the log axis anyway).
_LOG_FLOOR = 1e-6

_INSTALL_HINT = "pip install matplotlib"
#: File formats of the saved figures.
FORMATS = ("png", "svg", "pdf")
#: Every file name a run folder's / a compare folder's figures can have (``compare --bound``
#: adds the optimum's path), in every format: what the folder rules accept as trapctl's.
RUN_FIGURE_FILES = frozenset(Path(n).stem + "." + f for n in RUN_FIGURES for f in FORMATS)
COMPARISON_FIGURE_FILES = frozenset(
    stem + "." + f for stem in [Path(n).stem for n in COMPARISON_FIGURES] + ["optimum_path"] for f in FORMATS
)
#: Span of the transient panels, s (the first seconds hold all the action on a 90 s run).
TRANSIENT_S = 15.0


class PlotDependencyError(TrapctlError, ImportError):
    """matplotlib, needed for figures, is not installed (exit code 1)."""

    exit_code = 1


Traces = Union["Trace", Mapping[str, "Trace"]]


# --- data ----------------------------------------------------------------------------------


def _label_of(trace: Trace) -> str:
    variant = trace.experiment.controller.variant
    return variant.upper() if variant.startswith("c") and variant[1:].isdigit() else variant


def _as_mapping(traces: Traces) -> dict[str, Trace]:
    if isinstance(traces, Mapping):
        out = dict(traces)
    else:
        out = {_label_of(traces): traces}
    if not out:
        raise ValueError("no traces to plot: give a Trace or a non-empty mapping label -> Trace")
    for label, tr in out.items():
        if not isinstance(label, str) or not label:
            raise ValueError(f"trace labels must be non-empty strings, got {label!r}")
        if not hasattr(tr, "experiment") or not hasattr(tr, "t"):
            raise TypeError(f"{label!r}: expected a trapctl Trace, got {type(tr).__name__}")
    return out


def prepare_paths(traces: Traces) -> dict[str, Any]:
    """The data of the path figure (Figs. 2, 7, 14).

    Returns
    -------
    dict with
        ``references``: {name: (x_ref, y_ref)}, m — one entry per distinct sampled reference
        (a comparison on one scenario has one, named ``"reference"``; otherwise
        ``"reference (<label>)"``);
        ``robots``: {label: (x, y)}, the true robot path, m;
        ``robot_starts``: {label: (x_0, y_0)}; ``reference_starts``: {name: (x_ref,0, y_ref,0)}, m.
    """
    ts = _as_mapping(traces)
    refs: list[tuple[str, np.ndarray, np.ndarray]] = []
    for label, tr in ts.items():
        if not any(np.array_equal(tr.x_ref, rx) and np.array_equal(tr.y_ref, ry) for _, rx, ry in refs):
            refs.append((label, tr.x_ref, tr.y_ref))
    single = len(refs) == 1
    references = {("reference" if single else f"reference ({lab})"): (rx, ry) for lab, rx, ry in refs}
    return {
        "references": references,
        "robots": {label: (tr.x, tr.y) for label, tr in ts.items()},
        "robot_starts": {label: (float(tr.x[0]), float(tr.y[0])) for label, tr in ts.items()},
        "reference_starts": {name: (float(rx[0]), float(ry[0])) for name, (rx, ry) in references.items()},
    }


def prepare_errors(traces: Traces) -> dict[str, dict[str, np.ndarray]]:
    """Per label: ``t`` (s), ``abs_e_x``, ``abs_e_y``, ``e_norm`` (m), ``e_theta`` (θ_ref − θ
    wrapped to (−π, π], rad) — Figs. 3, 8, 15, 16."""
    return {
        label: {
            "t": tr.t,
            "abs_e_x": np.abs(tr.e_x),
            "abs_e_y": np.abs(tr.e_y),
            "e_norm": tr.e_norm,
            "e_theta": tr.e_theta,
        }
        for label, tr in _as_mapping(traces).items()
    }


def prepare_velocities(traces: Traces) -> dict[str, dict[str, Any]]:
    """Per label: ``t`` (s); ``v_cmd``, ``v``, ``v_robot``, ``v_ref`` (m/s); ``w_cmd``, ``w``,
    ``w_robot``, ``w_ref`` (rad/s): commanded (before clipping), applied, achieved by the robot,
    reference; ``v_max``, ``w_max``: the limits (Figs. 4–5, 9–10)."""
    out: dict[str, dict[str, Any]] = {}
    for label, tr in _as_mapping(traces).items():
        lim = tr.experiment.limits
        out[label] = {
            "t": tr.t,
            "v_cmd": tr.v_cmd,
            "v": tr.v,
            "v_robot": tr.v_robot,
            "v_ref": tr.v_ref,
            "w_cmd": tr.w_cmd,
            "w": tr.w,
            "w_robot": tr.w_robot,
            "w_ref": tr.w_ref,
            "v_max": float(lim.v_max),
            "w_max": float(lim.w_max),
        }
    return out


def _has_gains(tr: Trace) -> bool:
    return bool(np.any(tr.k_v != 0.0) or np.any(tr.k_w != 0.0))


def prepare_gains(traces: Traces) -> dict[str, dict[str, Any]]:
    """Per label whose controller has gains (any nonzero k): ``t`` (s), ``k_v``, ``k_w``, and
    ``k_bounds`` = (k_min, k_max) for C1's NLP box, else None (Figs. 6, 11). Controllers
    without gains (C3, C4, tanh log zeros) are left out."""
    out: dict[str, dict[str, Any]] = {}
    for label, tr in _as_mapping(traces).items():
        if not _has_gains(tr):
            continue
        bounds = getattr(tr.experiment.controller, "k_bounds", None)
        out[label] = {
            "t": tr.t,
            "k_v": tr.k_v,
            "k_w": tr.k_w,
            "k_bounds": None if bounds is None else (float(bounds[0]), float(bounds[1])),
        }
    return out


def prepare_ise(traces: Traces) -> dict[str, float]:
    """ISE (eq. 28, m²·s) per label, by :func:`trapctl.metrics.ise` (Fig. 17)."""
    return {label: ise_of(tr) for label, tr in _as_mapping(traces).items()}


# --- drawing -------------------------------------------------------------------------------


def _private_mplconfigdir() -> None:
    """Give matplotlib a private config/cache folder when its default one is not writable
    (a read-only HOME): otherwise it warns on stderr at every run. An explicit MPLCONFIGDIR,
    or a matplotlib already imported, is left alone."""
    import os
    import sys

    if "MPLCONFIGDIR" in os.environ or "matplotlib" in sys.modules:
        return
    home = os.path.expanduser("~")
    wanted = [
        os.path.join(os.environ.get("XDG_CONFIG_HOME") or os.path.join(home, ".config"), "matplotlib"),
        os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(home, ".cache"), "matplotlib"),
    ]

    def writable(path: str) -> bool:
        try:
            os.makedirs(path, exist_ok=True)
        except OSError:
            return False
        return os.access(path, os.W_OK | os.X_OK)

    if all(writable(p) for p in wanted):
        return
    import atexit
    import shutil
    import tempfile

    private = tempfile.mkdtemp(prefix="trapctl-matplotlib-")
    atexit.register(shutil.rmtree, private, ignore_errors=True)
    os.environ["MPLCONFIGDIR"] = private


def _matplotlib() -> tuple[Any, Any]:
    """(Figure, FigureCanvasAgg), imported on first use."""
    _private_mplconfigdir()
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotDependencyError(
            f"figures need matplotlib, a dependency of trapctl that is missing from this "
            f"environment; install it with: {_INSTALL_HINT}"
        ) from None
    return Figure, FigureCanvasAgg


def _new_grid(
    nrows: int,
    ncols: int = 1,
    *,
    height: float,
    width: float,
    sharex: Any = True,
    width_ratios: list[float] | None = None,
) -> tuple[Figure, list[list[Axes]]]:
    """A figure on its own Agg canvas and its axes as rows × columns."""
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)  # the headless Agg canvas, attached to this figure only
    grid = fig.subplots(
        nrows, ncols, sharex=sharex, squeeze=False, gridspec_kw={"width_ratios": width_ratios} if width_ratios else None
    )
    rows = [list(r) for r in grid]
    for row in rows:
        for ax in row:
            ax.grid(True, alpha=0.3)
    return fig, rows


def _new_figure(
    nrows: int = 1, *, height: float = 4.2, width: float = 8.0, sharex: bool = True
) -> tuple[Figure, list[Axes]]:
    fig, rows = _new_grid(nrows, 1, height=height, width=width, sharex=sharex)
    return fig, [r[0] for r in rows]


def _colors(labels: list[str]) -> dict[str, Any]:
    import matplotlib

    cycle = matplotlib.color_sequences["tab10"]
    return {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}


def _scenario_title(ts: dict[str, Trace]) -> str:
    exps = [tr.experiment for tr in ts.values()]
    names = sorted({e.name for e in exps})
    models = sorted({e.robot.model for e in exps})
    return f"{', '.join(names)} — plant: {', '.join(models)}"


def _legend_outside(ax: Axes, **kw: Any) -> None:
    """The legend to the right of ``ax``, off the data (constrained layout makes room)."""
    ax.legend(
        loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=kw.pop("fontsize", "small"), **kw
    )


def transient_window(t_end: float) -> float | None:
    """The span of the transient panels, s: the first :data:`TRANSIENT_S` s of a run longer
    than twice that (the first seconds of a 90 s run hold all the action), else None."""
    return TRANSIENT_S if t_end > 2.0 * TRANSIENT_S else None


def _t_end(ts: dict[str, Trace]) -> float:
    return max(float(tr.t[-1]) for tr in ts.values())


def _in_window(t: np.ndarray, y: np.ndarray, t_max: float | None) -> np.ndarray:
    return y if t_max is None else y[t <= t_max + 1e-9]


def _fit_linear(ax: Axes, values: list[np.ndarray], *, floor: float | None = None) -> None:
    """y-range: the values with a 6 % margin (``floor``: never below it)."""
    vals = np.concatenate([np.ravel(v) for v in values if np.size(v)]) if values else np.zeros(1)
    lo, hi = float(np.min(vals)), float(np.max(vals))
    pad = 0.06 * (hi - lo) if hi > lo else max(abs(hi), 1e-3) * 0.1
    lo, hi = lo - pad, hi + pad
    if floor is not None:
        lo = max(lo, floor)
    ax.set_ylim(lo, hi)


def _fit_log(ax: Axes, values: list[np.ndarray]) -> None:
    pos = [v[v > 0] for v in values]
    lo = min((float(np.min(p)) for p in pos if p.size), default=np.inf)
    hi = max((float(np.max(p)) for p in pos if p.size), default=0.0)
    if np.isfinite(lo) and hi > 0:
        ax.set_ylim(max(lo, _LOG_FLOOR) / 2, hi * 2)


#: Above this many controllers on one scenario, the path figure is one panel per controller.
PATH_PANELS_ABOVE = 4


def figure_paths(traces: Traces) -> Figure:
    """Reference and robot paths in the plane, equal axes, start points marked.

    More than :data:`PATH_PANELS_ABOVE` controllers on one reference are drawn one panel each
    (the reference in every panel, shared axes): overlaid, their laps are a tangle."""
    ts = _as_mapping(traces)
    data = prepare_paths(ts)
    if len(data["references"]) == 1 and len(data["robots"]) > PATH_PANELS_ABOVE:
        return _figure_path_panels(ts, data)
    fig, (ax,) = _new_figure(height=6.0, width=9.0)
    col = _colors(list(ts))
    several = len(data["references"]) > 1
    for i, (name, (rx, ry)) in enumerate(data["references"].items()):
        # Drawn over the robot paths (which converge onto it), thin and dashed; several
        # scenarios' references share one legend entry (each robot's label names its scenario).
        label = ("references" if several else name) if i == 0 else None
        ax.plot(rx, ry, color="black", lw=1.0, ls=(0, (4, 2)), label=label, gid=f"reference/{name}", zorder=4)
        sx, sy = data["reference_starts"][name]
        ax.plot(
            [sx],
            [sy],
            marker="s",
            ms=8,
            color="black",
            ls="none",
            zorder=5,
            label="reference start" if i == 0 else None,
            gid=f"reference_start/{name}",
        )
    for label, (x, y) in data["robots"].items():
        ax.plot(x, y, color=col[label], lw=1.4, label=f"robot {label}", gid=f"robot/{label}", zorder=2)
        sx, sy = data["robot_starts"][label]
        ax.plot(
            [sx],
            [sy],
            marker="o",
            ms=8,
            mfc="white",
            mec=col[label],
            mew=2,
            ls="none",
            label=None,
            gid=f"robot_start/{label}",
            zorder=3,
        )
    ax.plot([], [], marker="o", ms=8, mfc="white", mec="gray", mew=2, ls="none", label="robot start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Reference and robot paths\n{_scenario_title(ts)}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    return fig


def _figure_path_panels(ts: dict[str, Trace], data: dict[str, Any]) -> Figure:
    import math

    labels = list(data["robots"])
    ncols = 3 if len(labels) > 4 else 2
    nrows = math.ceil(len(labels) / ncols)
    fig, grid = _new_grid(nrows, ncols, height=3.1 * nrows + 0.8, width=10.5, sharex="all")
    for row in grid:
        for ax in row:
            ax.sharey(grid[0][0])
    col = _colors(labels)
    ((name, (rx, ry)),) = data["references"].items()
    sx, sy = data["reference_starts"][name]
    axes = [ax for row in grid for ax in row]
    for ax, label in zip(axes, labels):
        x, y = data["robots"][label]
        ax.plot(x, y, color=col[label], lw=1.4, label=f"robot {label}", gid=f"robot/{label}", zorder=2)
        ax.plot(
            rx, ry, color="black", lw=0.9, ls=(0, (4, 2)), label="reference", gid=f"reference/{name}/{label}", zorder=4
        )
        ax.plot([sx], [sy], marker="s", ms=6, color="black", ls="none", zorder=5)
        rsx, rsy = data["robot_starts"][label]
        ax.plot([rsx], [rsy], marker="o", ms=6, mfc="white", mec=col[label], mew=2, ls="none", zorder=3)
        ax.set_title(label, fontsize=9)
        ax.set_aspect("equal", adjustable="box")  # shared x and y: every panel the same scale
        ax.tick_params(labelsize=7)
    for ax in axes[len(labels) :]:
        ax.set_visible(False)
    for row in grid:
        row[0].set_ylabel("y [m]")
    for ax in grid[-1]:
        ax.set_xlabel("x [m]")
    fig.suptitle(
        f"Reference (dashed, ■ start) and robot paths (○ start), one panel per controller\n{_scenario_title(ts)}",
        fontsize=10,
    )
    return fig


def _columns(ts: dict[str, Trace]) -> list[tuple[str, float | None]]:
    """(gid prefix, t_max) of each time column: the whole run, then the transient if any."""
    zoom = transient_window(_t_end(ts))
    return [("", None)] + ([("transient/", zoom)] if zoom is not None else [])


def figure_errors(traces: Traces) -> Figure:
    """|e_x| and |e_y| (linear), ‖e‖ (log) and e_θ vs time; a second column zooms on the
    transient (the first :data:`TRANSIENT_S` s) when the run is longer than twice that."""
    ts = _as_mapping(traces)
    data = prepare_errors(ts)
    cols = _columns(ts)
    fig, grid = _new_grid(
        3,
        len(cols),
        height=8.0,
        width=13.0 if len(cols) > 1 else 9.5,
        sharex="col",
        width_ratios=[2.2, 1.0] if len(cols) > 1 else None,
    )
    col = _colors(list(ts))
    one = len(ts) == 1
    for c, (prefix, t_max) in enumerate(cols):
        ax, axn, axt = grid[0][c], grid[1][c], grid[2][c]
        for label, d in data.items():
            # One run: x and y in two colours; several: a colour per controller, y dashed.
            cx, cy = ("tab:blue", "tab:orange") if one else (col[label], col[label])
            ax.plot(
                d["t"],
                d["abs_e_x"],
                color=cx,
                lw=1.2,
                label="|e_x|" if one else f"|e_x| {label}",
                gid=f"{prefix}abs_e_x/{label}",
            )
            ax.plot(
                d["t"],
                d["abs_e_y"],
                color=cy,
                lw=1.2,
                ls="-" if one else "--",
                label="|e_y|" if one else f"|e_y| {label}",
                gid=f"{prefix}abs_e_y/{label}",
            )
            axn.plot(
                d["t"],
                d["e_norm"],
                color=col[label] if not one else "tab:purple",
                lw=1.2,
                label=f"‖e‖ {label}",
                gid=f"{prefix}e_norm/{label}",
            )
            axt.plot(
                d["t"],
                d["e_theta"],
                color=col[label] if not one else "tab:green",
                lw=1.2,
                label=f"e_θ {label}",
                gid=f"{prefix}e_theta/{label}",
            )
        for band in THRESHOLDS:
            axn.axhline(band, color="gray", ls=":", lw=1.0)
            axn.annotate(
                f"{band * 100:g} cm",
                xy=(1.0, band),
                xycoords=("axes fraction", "data"),
                xytext=(-4, 2),
                textcoords="offset points",
                ha="right",
                fontsize="x-small",
                color="gray",
            )
        axt.axhline(0.0, color="gray", lw=0.8)
        axn.set_yscale("log")
        win = {
            k: [_in_window(d["t"], d[k], t_max) for d in data.values()]
            for k in ("abs_e_x", "abs_e_y", "e_norm", "e_theta")
        }
        _fit_linear(ax, win["abs_e_x"] + win["abs_e_y"], floor=0.0)
        _fit_log(axn, win["e_norm"])
        _fit_linear(axt, win["e_theta"])
        if t_max is not None:
            ax.set_xlim(float(min(d["t"][0] for d in data.values())), t_max)
            ax.set_title(f"transient: first {t_max:g} s", fontsize="medium")
        axt.set_xlabel("t [s]")
    grid[0][0].set_ylabel("|error| [m]")
    grid[1][0].set_ylabel("‖e‖ [m] (log)")
    grid[2][0].set_ylabel("e_θ = θ_ref − θ [rad]")
    if len(cols) > 1:
        grid[0][0].set_title("whole run", fontsize="medium")
    fig.suptitle(f"Tracking errors\n{_scenario_title(ts)}")
    for r in range(3):
        _legend_outside(grid[r][-1], ncols=1)
    return fig


def figure_error_component(traces: Traces, component: str = "x") -> Figure:
    """|e_x| (``component="x"``, Fig. 15) or |e_y| (``"y"``, Fig. 16) vs time per controller,
    with the transient zoomed in a second panel on long runs."""
    if component not in ("x", "y"):
        raise ValueError(f"component must be 'x' or 'y', got {component!r}")
    ts = _as_mapping(traces)
    data = prepare_errors(ts)
    cols = _columns(ts)
    fig, grid = _new_grid(
        1,
        len(cols),
        height=4.4,
        width=12.0 if len(cols) > 1 else 8.5,
        sharex=False,
        width_ratios=[2.2, 1.0] if len(cols) > 1 else None,
    )
    col = _colors(list(ts))
    key = f"abs_e_{component}"
    for c, (prefix, t_max) in enumerate(cols):
        ax = grid[0][c]
        for label, d in data.items():
            ax.plot(d["t"], d[key], color=col[label], lw=1.2, label=label, gid=f"{prefix}{key}/{label}")
        _fit_linear(ax, [_in_window(d["t"], d[key], t_max) for d in data.values()], floor=0.0)
        ax.set_xlabel("t [s]")
        if t_max is not None:
            ax.set_xlim(float(min(d["t"][0] for d in data.values())), t_max)
            ax.set_title(f"transient: first {t_max:g} s", fontsize="medium")
    grid[0][0].set_ylabel(f"|e_{component}| [m]")
    if len(cols) > 1:
        grid[0][0].set_title("whole run", fontsize="medium")
    fig.suptitle(f"Absolute tracking error in {component}\n{_scenario_title(ts)}")
    _legend_outside(grid[0][-1])
    return fig


def _limit_lines(ax: Axes, limit: float, name: str, signs: tuple[float, ...] = (1.0, -1.0)) -> None:
    both = len(signs) == 2
    for k, sign in enumerate(signs):
        text = f"±{name}_max = {limit:g}" if both else f"{'+' if sign > 0 else '−'}{name}_max = {limit:g}"
        ax.axhline(
            sign * limit,
            color="red",
            ls="--",
            lw=1.0,
            gid=f"limit/{name}/{'+' if sign > 0 else '-'}",
            label=text if k == 0 else None,
        )


def velocity_range(
    limit: float, shown: Sequence[np.ndarray], commanded: Sequence[np.ndarray] = ()
) -> tuple[float, float, tuple[float, ...]]:
    """The y-range of a velocity panel and the limit lines it draws: (lo, hi, signs).

    Scaled to the data and the limits, not symmetric: the range covers every series in
    ``shown`` (applied, achieved, reference), the commanded values up to
    :data:`_VIEW_FACTOR` × the limit (a square corner commands W ≈ 17 rad/s: that stays off
    scale, and the legend says so), and the limit on each side the data reaches (+limit when
    some value is > 0, −limit when some value is < 0), with a 6 % margin.
    """
    cap = _VIEW_FACTOR * limit
    vals = [np.ravel(a) for a in shown if np.size(a)]
    vals += [np.clip(np.ravel(a), -cap, cap) for a in commanded if np.size(a)]
    allv = np.concatenate(vals) if vals else np.zeros(1)
    lo, hi = float(np.min(allv)), float(np.max(allv))
    signs = tuple(s for s, reached in ((1.0, hi > 0), (-1.0, lo < 0)) if reached) or (1.0,)
    for s in signs:
        lo, hi = min(lo, s * limit), max(hi, s * limit)
    pad = 0.06 * (hi - lo)
    return lo - pad, hi + pad, signs


def _velocity_panel(
    ax: Axes,
    d: dict[str, Any],
    q: str,
    label: str,
    t_max: float | None,
    prefix: str,
    *,
    full_labels: bool = True,
    reference: bool = True,
) -> float:
    """Draw one V or W panel (commanded, applied, achieved, reference, limits); return the
    commanded peak |value| off the axis range (0 when on scale)."""
    Q = q.upper()
    lim = d[f"{q}_max"]
    t = d["t"]
    cmd = d[f"{q}_cmd"]
    if reference:
        ax.plot(
            t,
            d[f"{q}_ref"],
            color="black",
            lw=1.0,
            ls=":",
            label=f"{Q}_ref (reference)" if full_labels else "reference",
            gid=f"{prefix}{q}_ref/{label}",
        )
    ax.plot(
        t,
        cmd,
        color="tab:orange",
        lw=0.9,
        alpha=0.8,
        label=f"{Q} commanded (before clipping)" if full_labels else "commanded",
        gid=f"{prefix}{q}_cmd/{label}",
    )
    ax.plot(
        t,
        d[q],
        color="tab:blue",
        lw=1.3,
        label=f"{Q} applied (after clipping, |{Q}| ≤ {Q}_max)" if full_labels else "applied",
        gid=f"{prefix}{q}/{label}",
    )
    ax.plot(
        t,
        d[f"{q}_robot"],
        color="tab:green",
        lw=1.1,
        ls="-.",
        label=f"{Q} achieved by the robot" if full_labels else "achieved by the robot",
        gid=f"{prefix}{q}_robot/{label}",
    )
    shown = [_in_window(t, d[k], t_max) for k in (q, f"{q}_robot") + ((f"{q}_ref",) if reference else ())]
    lo, hi, signs = velocity_range(lim, shown, [_in_window(t, cmd, t_max)])
    _limit_lines(ax, lim, Q, signs)
    ax.set_ylim(lo, hi)
    peak = float(np.max(np.abs(_in_window(t, cmd, t_max))))
    return peak if (peak > hi or -peak < lo) and peak > _VIEW_FACTOR * lim else 0.0


def _off_scale_note(ax: Axes, Q: str, peak: float, unit: str) -> None:
    ax.annotate(
        f"commanded peak |{Q}| = {peak:.3g} {unit}, off scale",
        xy=(0.99, 0.97),
        xycoords="axes fraction",
        ha="right",
        va="top",
        fontsize="x-small",
        color="tab:orange",
        bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none", "alpha": 0.85},
        gid="off_scale_note",
    )


def figure_velocities(traces: Traces) -> Figure:
    """A single run's V and W: commanded, applied, achieved by the robot, reference; limits dashed.

    The applied command respects the limits; the robot's achieved velocity (its own velocity
    loop) may overshoot them. The axes are scaled to the data and the limits; a commanded value
    beyond :data:`_VIEW_FACTOR` × the limit is off scale, and the legend gives its peak. A
    second column zooms on the transient on long runs.
    """
    ts = _as_mapping(traces)
    if len(ts) != 1:
        raise ValueError("figure_velocities draws one run; use figure_velocity_comparison for several")
    ((label, d),) = prepare_velocities(ts).items()
    cols = _columns(ts)
    fig, grid = _new_grid(
        2,
        len(cols),
        height=6.8,
        width=14.0 if len(cols) > 1 else 11.0,
        sharex="col",
        width_ratios=[2.2, 1.0] if len(cols) > 1 else None,
    )
    for r, (q, unit) in enumerate((("v", "m/s"), ("w", "rad/s"))):
        peaks = []
        for c, (prefix, t_max) in enumerate(cols):
            ax = grid[r][c]
            peaks.append(_velocity_panel(ax, d, q, label, t_max, prefix))
            if t_max is not None:
                ax.set_xlim(float(d["t"][0]), t_max)
                if r == 0:
                    ax.set_title(f"transient: first {t_max:g} s", fontsize="medium")
        Q = q.upper()
        grid[r][0].set_ylabel(f"{Q} [{unit}]")
        _legend_outside(grid[r][-1], fontsize="x-small")
        if max(peaks) > 0:
            _off_scale_note(grid[r][0], Q, max(peaks), unit)
    for c in range(len(cols)):
        grid[-1][c].set_xlabel("t [s]")
    if len(cols) > 1:
        grid[0][0].set_title("whole run", fontsize="medium")
    fig.suptitle(f"Control actions of {label}\n{_scenario_title(ts)}")
    return fig


def figure_velocity_comparison(traces: Traces) -> Figure:
    """V and W per controller, one row each: commanded (before clipping), applied (after
    clipping: within the limits) and achieved by the robot; limits dashed. The rows share
    their axes, so the controllers compare at a glance."""
    ts = _as_mapping(traces)
    data = prepare_velocities(ts)
    n = len(data)
    fig, grid = _new_grid(n, 2, height=1.9 * n + 1.6, width=12.0, sharex=True)
    ranges: dict[str, list[float]] = {}
    for r, (label, d) in enumerate(data.items()):
        for c, q in enumerate(("v", "w")):
            ax = grid[r][c]
            _velocity_panel(ax, d, q, label, None, "", full_labels=False, reference=False)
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
                _off_scale_note(grid[r][c], q.upper(), peak, "m/s" if q == "v" else "rad/s")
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
    fig.suptitle(f"Velocities: commanded, applied, achieved\n{_scenario_title(ts)}")
    return fig


def figure_gains(traces: Traces) -> Figure:
    """k_v and k_w vs time per controller with gains; C1's box [k_min, k_max] dashed; the
    legend beside the axes, off the data."""
    ts = _as_mapping(traces)
    data = prepare_gains(ts)
    if not data:
        raise ValueError("none of these controllers has gains (k_v = k_w = 0 throughout)")
    fig, (axv, axw) = _new_figure(2, height=6.0, width=9.5)
    col = _colors(list(ts))
    boxes: set[tuple[float, float]] = set()
    for label, d in data.items():
        # above the bounds (zorder): a gain held on its bound stays visible over the dashes
        axv.plot(d["t"], d["k_v"], color=col[label], lw=1.6, label=label, gid=f"k_v/{label}", zorder=3)
        axw.plot(d["t"], d["k_w"], color=col[label], lw=1.6, label=label, gid=f"k_w/{label}", zorder=3)
        if d["k_bounds"] is not None:
            boxes.add(d["k_bounds"])
    for ax in (axv, axw):
        for i, (lo, hi) in enumerate(sorted(boxes)):
            for j, k in enumerate((lo, hi)):
                ax.axhline(
                    k,
                    color="red",
                    ls=(0, (4, 4)),
                    lw=0.9,
                    alpha=0.7,
                    zorder=2,
                    gid=f"k_bound/{'min' if j == 0 else 'max'}/{i}",
                    label=f"k bounds [{lo:g}, {hi:g}]" if j == 0 else None,
                )
        vals = np.concatenate([d[k] for d in data.values() for k in ("k_v", "k_w")] + [np.ravel(list(boxes))])
        lo, hi = float(np.min(vals)), float(np.max(vals))
        pad = max(0.05 * (hi - lo), 0.005)
        ax.set_ylim(lo - pad, hi + pad)
    _legend_outside(axv)
    axv.set_ylabel("k_v [-]")
    axw.set_ylabel("k_w [-]")
    axw.set_xlabel("t [s]")
    axv.set_title(f"Controller parameters\n{_scenario_title(ts)}")
    return fig


def figure_ise(traces: Traces) -> Figure:
    """ISE (eq. 28) per controller as bars in rank order (lowest first, ties by label), values
    written on the bars."""
    ts = _as_mapping(traces)
    data = prepare_ise(ts)
    fig, (ax,) = _new_figure(width=max(5.0, 1.2 * len(data) + 2.5), height=4.5)
    col = _colors(list(ts))
    labels = sorted(data, key=lambda k: (data[k], k))  # the comparison table's ranking
    bars = ax.bar(labels, [data[k] for k in labels], color=[col[k] for k in labels])
    for label, bar in zip(labels, bars):
        bar.set_gid(f"ise/{label}")
    ax.bar_label(bars, labels=[f"{data[k]:.3g}" for k in labels], padding=2, fontsize="small")
    ax.set_ylabel("ISE [m²·s]")
    ax.set_xlabel("controller (ranked by ISE)")
    ax.set_ylim(0, 1.15 * max(max(data.values()), 1e-12))
    ax.set_title(f"Tracking cost (ISE, eq. 28)\n{_scenario_title(ts)}")
    ax.grid(True, axis="y", alpha=0.3)
    ax.grid(False, axis="x")
    return fig


# --- saving --------------------------------------------------------------------------------


def _format_of(path: Path, fmt: str | None) -> str:
    if fmt is None:
        suffix = path.suffix.lower().lstrip(".")
        fmt = suffix if suffix in FORMATS else "png"
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    return fmt


def figure_bytes(fig: Figure, fmt: str, dpi: float | None = None) -> bytes:
    """``fig`` rendered as a ``fmt`` (png, svg, pdf) file's bytes: no date, SVG ids salted by a
    constant, so the same figure gives the same bytes."""
    import io

    import matplotlib

    metadata = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}[fmt]
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "trapctl"}):
        fig.savefig(buf, dpi=DPI if dpi is None else dpi, format=fmt, metadata=metadata)
    return buf.getvalue()


def figure_sweep_axis(data: dict[str, Any]) -> Figure:
    """A sweep's figures of merit against one axis (``trapctl.sweep.stats.axis_figure_data``
    gives ``data``): a row per metric, a column per facet (trajectory, plant); lines with a band
    on a numeric axis, markers with bars dodged per controller on a categorical one."""
    from matplotlib.ticker import MaxNLocator

    facets, metrics, controllers = data["facets"], data["metrics"], data["controllers"]
    ncols = len(facets)
    if ncols == 1:
        fig, grid = _new_grid(2, 2, height=7.0, width=10.0, sharex=False)
        axes = {(0, i): ax for i, ax in enumerate(a for row in grid for a in row)}
    else:
        fig, grid = _new_grid(len(metrics), ncols, height=9.0, width=max(10.0, 3.0 * ncols + 1.6), sharex=False)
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
        title = f"{metric} ({metric_unit})"
        ax.set_title(f"{facets[col]}: {title}" if facets[col] else title, fontsize=8)
        ax.set_xlabel(data["xlabel"], fontsize=8)
        if data["ticklabels"] is not None:
            ax.set_xticks(xs, data["ticklabels"], rotation=20, fontsize=7)
            ax.set_xlim(-0.5, len(xs) - 0.5)
        elif data["integer"]:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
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
    fig, grid = _new_grid(1, len(panels), height=4.4, width=min(4.6 * len(panels), 14) + 1.0, sharex=False)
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


def save_figure(fig: Figure, path: str | Path, *, fmt: str | None = None, dpi: float | None = None) -> Path:
    """Save ``fig`` at ``path`` (see :func:`figure_bytes`); a file that cannot be written is an
    :class:`~trapctl.errors.OutputError` naming it."""
    return _save(fig, path, fmt=fmt, dpi=dpi)


def _save(fig: Figure, path: str | Path, *, fmt: str | None = None, dpi: float | None = None) -> Path:
    """Save ``fig``; the format is ``fmt`` or the suffix of ``path`` (png when neither says).

    The files carry no date and SVG ids are salted by a constant, so the same figure gives the
    same bytes (PNG, SVG and PDF).
    """
    path = Path(path)
    fmt = _format_of(path, fmt)
    try:
        with open(path, "wb") as f:
            f.write(figure_bytes(fig, fmt, dpi))
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the figure ({exc.strerror or exc})") from None
    return path


def plot_paths(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_paths` at ``path`` (format from its suffix: png, svg or pdf)."""
    return _save(figure_paths(traces), path, dpi=dpi)


def plot_errors(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_errors` at ``path``."""
    return _save(figure_errors(traces), path, dpi=dpi)


def plot_error_component(traces: Traces, path: str | Path, component: str = "x", *, dpi: float | None = None) -> Path:
    """Save :func:`figure_error_component` at ``path``."""
    return _save(figure_error_component(traces, component), path, dpi=dpi)


def plot_velocities(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_velocities` (one run) at ``path``."""
    return _save(figure_velocities(traces), path, dpi=dpi)


def plot_velocity_comparison(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_velocity_comparison` at ``path``."""
    return _save(figure_velocity_comparison(traces), path, dpi=dpi)


def plot_gains(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_gains` at ``path``."""
    return _save(figure_gains(traces), path, dpi=dpi)


def plot_ise(traces: Traces, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save :func:`figure_ise` at ``path``."""
    return _save(figure_ise(traces), path, dpi=dpi)


def _out_dir(out_dir: str | PathLike[str]) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the figure folder ({exc.strerror or exc})") from None
    return out


def _named(out: Path, name: str, fmt: str) -> Path:
    return out / Path(name).with_suffix(f".{_format_of(Path(name), fmt)}").name


def plot_run(trace: Trace, out_dir: str | PathLike[str], *, fmt: str = "png", dpi: float | None = None) -> list[Path]:
    """A single run's figures in ``out_dir`` (created if needed): paths, errors, velocities, and
    gains when the controller has gains (C1, C2, euler), as ``fmt`` files (png, svg, pdf) at
    ``dpi`` dots per inch (default :data:`DPI`). Returns the files written."""
    ts = _as_mapping(trace)
    if len(ts) != 1:
        raise ValueError("plot_run draws one run; use plot_comparison for several")
    _format_of(Path("x"), fmt)
    out = _out_dir(out_dir)
    names = [_named(out, n, fmt) for n in RUN_FIGURES]
    files = [
        plot_paths(ts, names[0], dpi=dpi),
        plot_errors(ts, names[1], dpi=dpi),
        plot_velocities(ts, names[2], dpi=dpi),
    ]
    if prepare_gains(ts):
        files.append(plot_gains(ts, names[3], dpi=dpi))
    return files


def plot_comparison(
    traces: Mapping[str, Trace], out_dir: str | Path, *, fmt: str = "png", dpi: float | None = None
) -> list[Path]:
    """A comparison's figures in ``out_dir`` (created if needed): paths overlay (Fig. 14), |e_x|
    (Fig. 15), |e_y| (Fig. 16), ISE bars in rank order (Fig. 17), and the velocities of each
    controller (commanded, applied, achieved), as ``fmt`` files. Returns the files."""
    ts = _as_mapping(traces)
    _format_of(Path("x"), fmt)
    out = _out_dir(out_dir)
    names = dict(zip(("paths", "x", "y", "ise", "vel"), (_named(out, n, fmt) for n in COMPARISON_FIGURES)))
    return [
        plot_paths(ts, names["paths"], dpi=dpi),
        plot_error_component(ts, names["x"], "x", dpi=dpi),
        plot_error_component(ts, names["y"], "y", dpi=dpi),
        plot_ise(ts, names["ise"], dpi=dpi),
        plot_velocity_comparison(ts, names["vel"], dpi=dpi),
    ]


def figure_optimum_path(traces: dict[str, Any], opt: Any) -> Any:
    """The paths figure of a comparison with the optimum's path drawn over it.

    The optimum's path is the re-simulated one (its poses through our plant), a thick grey
    line with ``gid="optimum"``. A mapping label → Optimum draws one optimum per scenario
    (``gid="optimum/<label>"``), for a figure of several scenarios (the paper's Fig. 2).
    ``opt`` is a :class:`trapctl.optimum.Optimum` (its ``x``, ``y``, ``ise``, ``converged``)."""
    opts = dict(opt) if isinstance(opt, dict) else {"": opt}
    fig = figure_paths(traces)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    for i, ax in enumerate(panels if len(panels) > 1 else panels[:1]):
        for name, o in opts.items():
            ax.plot(
                o.x,
                o.y,
                color="0.35",
                lw=4.0,
                alpha=0.35,
                zorder=1,
                gid=(f"optimum/{name}" if name else "optimum") + (f"/{i}" if i else ""),
                label=f"best known optimum{' ' + name if name else ''} "
                f"(ISE {o.ise:.4g}{'' if o.converged else ', not converged'})",
            )
    if len(panels) == 1:
        panels[0].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    else:
        handles, labels = panels[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize="small")
    return fig


def plot_optimum_path(traces: dict[str, Any], opt: Any, path: Any, *, dpi: float | None = None) -> Any:
    """Save :func:`figure_optimum_path` at ``path`` (format from its suffix); returns the path."""
    return _save(figure_optimum_path(traces, opt), path, dpi=dpi)


def drawn_by_trapctl(path: Path) -> bool:
    """A regular file written by matplotlib (its PNG, SVG and PDF writers sign files): how the
    folder rules tell a figure of trapctl's from another file of the same name."""
    raw = read_small(path)
    return raw is not None and b"Matplotlib" in raw
