"""The paper's figures from one or several Traces, as PNG files (headless, matplotlib).

Every figure comes in three layers, so that what is drawn can be checked against the Trace:

- ``prepare_<fig>(traces) -> dict``: the exact arrays the figure plots (no matplotlib needed);
- ``figure_<fig>(traces) -> matplotlib.figure.Figure``: the drawn figure; each plotted series
  carries a ``gid`` naming it (``"robot/C1"``, ``"v_cmd/C1"``, ``"ise/C1"`` …) so tests and
  tools can find it among the artists;
- ``plot_<fig>(traces, path) -> Path``: draws and saves a PNG (:data:`DPI` dots per inch).

``traces`` is a mapping label → :class:`~trapctl.trace.Trace` (insertion order is the legend
and colour order) or a single Trace (labelled by its controller variant).

Figures (paper numbering):

=====================  ==========================================================  ============
function               content                                                     paper
=====================  ==========================================================  ============
``paths``              reference and robot paths, equal axes, start points marked  Figs. 2, 7, 14
``errors``             |e_x|, |e_y| (linear) and ‖e‖ (log) vs time                 Figs. 3, 8
``error_component``    |e_x| or |e_y| vs time, one line per controller             Figs. 15, 16
``velocities``         V and W: commanded, applied, achieved, reference, limits    Figs. 4–5, 9–10
``velocity_comparison`` applied V and W per controller, limits                      —
``gains``              k_v and k_w vs time (with the NLP's box for C1)             Figs. 6, 11
``ise``                ISE (eq. 28) per controller as bars                         Fig. 17
=====================  ==========================================================  ============

:func:`plot_run` writes a single run's figures, :func:`plot_comparison` a comparison's.

matplotlib is optional (``pip install 'trapctl[plot]'``) and imported only inside the drawing
functions, so importing this module is cheap. No pyplot: each figure is a
``matplotlib.figure.Figure`` rendered by the Agg canvas, so drawing is headless, leaves no
global state (no backend switch, no open-figure registry) and is safe in worker threads.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from trapctl.errors import OutputError, TrapctlError
from trapctl.metrics import ise as ise_of

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from trapctl.trace import Trace

__all__ = [
    "DPI",
    "PlotDependencyError",
    "Traces",
    "prepare_paths",
    "prepare_errors",
    "prepare_velocities",
    "prepare_gains",
    "prepare_ise",
    "figure_paths",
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

_INSTALL_HINT = "pip install 'trapctl[plot]'"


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
    """Per label: ``t`` (s), ``abs_e_x``, ``abs_e_y``, ``e_norm`` (m) — Figs. 3, 8, 15, 16."""
    return {
        label: {"t": tr.t, "abs_e_x": np.abs(tr.e_x), "abs_e_y": np.abs(tr.e_y), "e_norm": tr.e_norm}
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
            "v_cmd": tr.v_cmd, "v": tr.v, "v_robot": tr.v_robot, "v_ref": tr.v_ref,
            "w_cmd": tr.w_cmd, "w": tr.w, "w_robot": tr.w_robot, "w_ref": tr.w_ref,
            "v_max": float(lim.v_max), "w_max": float(lim.w_max),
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
            "t": tr.t, "k_v": tr.k_v, "k_w": tr.k_w,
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
            f"figures need matplotlib, which is not installed; install it with: {_INSTALL_HINT}"
        ) from None
    return Figure, FigureCanvasAgg


def _new_figure(
    nrows: int = 1, *, height: float = 4.2, width: float = 8.0, sharex: bool = True
) -> tuple[Figure, list[Axes]]:
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)  # the headless Agg canvas, attached to this figure only
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0].tolist()
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _colors(labels: list[str]) -> dict[str, Any]:
    import matplotlib

    cycle = matplotlib.colormaps["tab10"].colors
    return {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}


def _scenario_title(ts: dict[str, Trace]) -> str:
    exps = [tr.experiment for tr in ts.values()]
    names = sorted({e.name for e in exps})
    models = sorted({e.robot.model for e in exps})
    return f"{', '.join(names)} — plant: {', '.join(models)}"


def figure_paths(traces: Traces) -> Figure:
    """Reference and robot paths in the plane, equal axes, start points marked."""
    ts = _as_mapping(traces)
    data = prepare_paths(ts)
    fig, (ax,) = _new_figure(height=6.0, width=9.0)
    col = _colors(list(ts))
    for i, (name, (rx, ry)) in enumerate(data["references"].items()):
        # Drawn over the robot paths (which converge onto it), thin and dashed.
        ax.plot(rx, ry, color="black", lw=1.0, ls=(0, (4, 2 + 2 * i)), label=name,
                gid=f"reference/{name}", zorder=4)
        sx, sy = data["reference_starts"][name]
        ax.plot([sx], [sy], marker="s", ms=8, color="black", ls="none", zorder=5,
                label="reference start" if i == 0 else None, gid=f"reference_start/{name}")
    for label, (x, y) in data["robots"].items():
        ax.plot(x, y, color=col[label], lw=1.4, label=f"robot {label}", gid=f"robot/{label}", zorder=2)
        sx, sy = data["robot_starts"][label]
        ax.plot([sx], [sy], marker="o", ms=8, mfc="white", mec=col[label], mew=2, ls="none",
                label=None, gid=f"robot_start/{label}", zorder=3)
    ax.plot([], [], marker="o", ms=8, mfc="white", mec="gray", mew=2, ls="none", label="robot start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Reference and robot paths\n{_scenario_title(ts)}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    return fig


def figure_errors(traces: Traces) -> Figure:
    """|e_x| and |e_y| vs time (linear), and ‖e‖ vs time on a log axis."""
    ts = _as_mapping(traces)
    data = prepare_errors(ts)
    fig, (ax, axn) = _new_figure(2, height=6.0)
    col = _colors(list(ts))
    one = len(ts) == 1
    for label, d in data.items():
        # One run: x and y in two colours; several: a colour per controller, y dashed.
        cx, cy = ("tab:blue", "tab:orange") if one else (col[label], col[label])
        ax.plot(d["t"], d["abs_e_x"], color=cx, lw=1.2, label="|e_x|" if one else f"|e_x| {label}",
                gid=f"abs_e_x/{label}")
        ax.plot(d["t"], d["abs_e_y"], color=cy, lw=1.2, ls="-" if one else "--",
                label="|e_y|" if one else f"|e_y| {label}", gid=f"abs_e_y/{label}")
        axn.plot(d["t"], d["e_norm"], color=col[label] if not one else "tab:purple", lw=1.2,
                 label=f"‖e‖ {label}", gid=f"e_norm/{label}")
    for band in (0.05, 0.01):
        axn.axhline(band, color="gray", ls=":", lw=1.0)
        axn.annotate(f"{band * 100:g} cm", xy=(1.0, band), xycoords=("axes fraction", "data"),
                     xytext=(-4, 2), textcoords="offset points", ha="right", fontsize="x-small", color="gray")
    axn.set_yscale("log")
    lo = min(float(np.min(d["e_norm"][d["e_norm"] > 0], initial=np.inf)) for d in data.values())
    hi = max(float(np.max(d["e_norm"])) for d in data.values())
    if np.isfinite(lo) and hi > 0:
        axn.set_ylim(max(lo, _LOG_FLOOR) / 2, hi * 2)
    ax.set_ylabel("|error| [m]")
    axn.set_ylabel("‖e‖ [m] (log)")
    axn.set_xlabel("t [s]")
    ax.set_title(f"Tracking errors\n{_scenario_title(ts)}")
    ax.legend(loc="upper right", fontsize="small", ncols=2 if not one else 1)
    axn.legend(loc="upper right", fontsize="small")
    return fig


def figure_error_component(traces: Traces, component: str = "x") -> Figure:
    """|e_x| (``component="x"``, Fig. 15) or |e_y| (``"y"``, Fig. 16) vs time per controller."""
    if component not in ("x", "y"):
        raise ValueError(f"component must be 'x' or 'y', got {component!r}")
    ts = _as_mapping(traces)
    data = prepare_errors(ts)
    fig, (ax,) = _new_figure()
    col = _colors(list(ts))
    key = f"abs_e_{component}"
    for label, d in data.items():
        ax.plot(d["t"], d[key], color=col[label], lw=1.2, label=label, gid=f"{key}/{label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"|e_{component}| [m]")
    ax.set_title(f"Absolute tracking error in {component}\n{_scenario_title(ts)}")
    ax.legend(loc="upper right", fontsize="small")
    return fig


def _limit_lines(ax: Axes, limit: float, name: str) -> None:
    for sign in (1.0, -1.0):
        ax.axhline(sign * limit, color="red", ls="--", lw=1.0, gid=f"limit/{name}/{'+' if sign > 0 else '-'}",
                   label=f"±{name}_max = {limit:g}" if sign > 0 else None)


def _view(ax: Axes, limit: float, shown: list[np.ndarray]) -> None:
    """y-range: the limits with margin, widened to every series in ``shown``."""
    hi = max([_VIEW_FACTOR * limit] + [1.05 * float(np.max(np.abs(a))) for a in shown if a.size])
    ax.set_ylim(-hi, hi)


def figure_velocities(traces: Traces) -> Figure:
    """A single run's V and W: commanded, applied, achieved by the robot, reference; limits dashed.

    The commanded velocity may leave the axis range (it is drawn in full; the range is set by
    the limits, the applied, achieved and reference velocities); the legend then gives its peak.
    """
    ts = _as_mapping(traces)
    if len(ts) != 1:
        raise ValueError(
            "figure_velocities draws one run; use figure_velocity_comparison for several"
        )
    (label, d), = prepare_velocities(ts).items()
    fig, (axv, axw) = _new_figure(2, height=6.5, width=11.0)
    for ax, q, unit, lim in ((axv, "v", "m/s", d["v_max"]), (axw, "w", "rad/s", d["w_max"])):
        Q = q.upper()
        t, cmd = d["t"], d[f"{q}_cmd"]
        others = (d[q], d[f"{q}_robot"], d[f"{q}_ref"])
        view_hi = max([_VIEW_FACTOR * lim] + [1.05 * float(np.max(np.abs(a))) for a in others])
        peak = float(np.max(np.abs(cmd)))
        off = f"\npeak |{Q}| = {peak:.3g} {unit}, off scale" if peak > view_hi else ""
        ax.plot(t, d[f"{q}_ref"], color="black", lw=1.0, ls=":",
                label=f"{Q}_ref (reference)", gid=f"{q}_ref/{label}")
        ax.plot(t, cmd, color="tab:orange", lw=0.9, alpha=0.8,
                label=f"{Q} commanded (before clipping){off}", gid=f"{q}_cmd/{label}")
        ax.plot(t, d[q], color="tab:blue", lw=1.3,
                label=f"{Q} applied (after clipping)", gid=f"{q}/{label}")
        ax.plot(t, d[f"{q}_robot"], color="tab:green", lw=1.1, ls="-.",
                label=f"{Q} achieved by the robot", gid=f"{q}_robot/{label}")
        _limit_lines(ax, lim, Q)
        ax.set_ylim(-view_hi, view_hi)
        ax.set_ylabel(f"{Q} [{unit}]")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    axw.set_xlabel("t [s]")
    axv.set_title(f"Control actions of {label}\n{_scenario_title(ts)}")
    return fig


def figure_velocity_comparison(traces: Traces) -> Figure:
    """Applied V and W (after clipping) per controller, with the limits dashed."""
    ts = _as_mapping(traces)
    data = prepare_velocities(ts)
    fig, (axv, axw) = _new_figure(2, height=6.5, width=10.0)
    col = _colors(list(ts))
    for label, d in data.items():
        axv.plot(d["t"], d["v"], color=col[label], lw=1.1, label=label, gid=f"v/{label}")
        axw.plot(d["t"], d["w"], color=col[label], lw=1.1, label=label, gid=f"w/{label}")
    lims_v = {d["v_max"] for d in data.values()}
    lims_w = {d["w_max"] for d in data.values()}
    for lim in sorted(lims_v):
        _limit_lines(axv, lim, "V")
    for lim in sorted(lims_w):
        _limit_lines(axw, lim, "W")
    _view(axv, max(lims_v), [d["v"] for d in data.values()])
    _view(axw, max(lims_w), [d["w"] for d in data.values()])
    axv.set_ylabel("V applied [m/s]")
    axw.set_ylabel("W applied [rad/s]")
    axw.set_xlabel("t [s]")
    axv.set_title(f"Applied velocities\n{_scenario_title(ts)}")
    axv.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    axw.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def figure_gains(traces: Traces) -> Figure:
    """k_v and k_w vs time per controller with gains; C1's box [k_min, k_max] dashed."""
    ts = _as_mapping(traces)
    data = prepare_gains(ts)
    if not data:
        raise ValueError("none of these controllers has gains (k_v = k_w = 0 throughout)")
    fig, (axv, axw) = _new_figure(2, height=6.0)
    col = _colors(list(ts))
    boxes: set[tuple[float, float]] = set()
    for label, d in data.items():
        axv.plot(d["t"], d["k_v"], color=col[label], lw=1.2, label=label, gid=f"k_v/{label}")
        axw.plot(d["t"], d["k_w"], color=col[label], lw=1.2, label=label, gid=f"k_w/{label}")
        if d["k_bounds"] is not None:
            boxes.add(d["k_bounds"])
    for ax in (axv, axw):
        for i, (lo, hi) in enumerate(sorted(boxes)):
            for j, k in enumerate((lo, hi)):
                ax.axhline(k, color="red", ls="--", lw=1.0, gid=f"k_bound/{'min' if j == 0 else 'max'}/{i}",
                           label=f"k bounds [{lo:g}, {hi:g}]" if j == 0 else None)
        vals = np.concatenate([d[k] for d in data.values() for k in ("k_v", "k_w")] + [np.ravel(list(boxes))])
        lo, hi = float(np.min(vals)), float(np.max(vals))
        pad = max(0.05 * (hi - lo), 0.005)
        ax.set_ylim(lo - pad, hi + pad)
        ax.legend(loc="lower right", fontsize="small")
    axv.set_ylabel("k_v [-]")
    axw.set_ylabel("k_w [-]")
    axw.set_xlabel("t [s]")
    axv.set_title(f"Controller parameters\n{_scenario_title(ts)}")
    return fig


def figure_ise(traces: Traces) -> Figure:
    """ISE (eq. 28) per controller as bars, values written on the bars."""
    ts = _as_mapping(traces)
    data = prepare_ise(ts)
    fig, (ax,) = _new_figure(width=max(5.0, 1.2 * len(data) + 2.5), height=4.5)
    col = _colors(list(ts))
    labels = list(data)
    bars = ax.bar(labels, [data[k] for k in labels], color=[col[k] for k in labels])
    for label, bar in zip(labels, bars):
        bar.set_gid(f"ise/{label}")
    ax.bar_label(bars, labels=[f"{data[k]:.3g}" for k in labels], padding=2, fontsize="small")
    ax.set_ylabel("ISE [m²·s]")
    ax.set_xlabel("controller")
    ax.set_ylim(0, 1.15 * max(max(data.values()), 1e-12))
    ax.set_title(f"Tracking cost (ISE, eq. 28)\n{_scenario_title(ts)}")
    ax.grid(True, axis="y", alpha=0.3)
    ax.grid(False, axis="x")
    return fig


# --- saving --------------------------------------------------------------------------------


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    try:
        fig.savefig(path, dpi=DPI, format="png")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the figure ({exc.strerror or exc})") from None
    return path


def plot_paths(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_paths` as a PNG at ``path``; returns the path."""
    return _save(figure_paths(traces), path)


def plot_errors(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_errors` as a PNG at ``path``."""
    return _save(figure_errors(traces), path)


def plot_error_component(traces: Traces, path: str | Path, component: str = "x") -> Path:
    """Save :func:`figure_error_component` as a PNG at ``path``."""
    return _save(figure_error_component(traces, component), path)


def plot_velocities(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_velocities` (one run) as a PNG at ``path``."""
    return _save(figure_velocities(traces), path)


def plot_velocity_comparison(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_velocity_comparison` as a PNG at ``path``."""
    return _save(figure_velocity_comparison(traces), path)


def plot_gains(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_gains` as a PNG at ``path``."""
    return _save(figure_gains(traces), path)


def plot_ise(traces: Traces, path: str | Path) -> Path:
    """Save :func:`figure_ise` as a PNG at ``path``."""
    return _save(figure_ise(traces), path)


def _out_dir(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the figure folder ({exc.strerror or exc})") from None
    return out


def plot_run(trace: Trace, out_dir: str | Path) -> list[Path]:
    """A single run's figures in ``out_dir`` (created if needed): paths, errors, velocities, and
    gains when the controller has gains (C1, C2, euler). Returns the files written."""
    ts = _as_mapping(trace)
    if len(ts) != 1:
        raise ValueError("plot_run draws one run; use plot_comparison for several")
    out = _out_dir(out_dir)
    files = [
        plot_paths(ts, out / RUN_FIGURES[0]),
        plot_errors(ts, out / RUN_FIGURES[1]),
        plot_velocities(ts, out / RUN_FIGURES[2]),
    ]
    if prepare_gains(ts):
        files.append(plot_gains(ts, out / RUN_FIGURES[3]))
    return files


def plot_comparison(traces: Mapping[str, Trace], out_dir: str | Path) -> list[Path]:
    """A comparison's figures in ``out_dir`` (created if needed): paths overlay (Fig. 14), |e_x|
    (Fig. 15), |e_y| (Fig. 16), ISE bars (Fig. 17), applied velocities. Returns the files."""
    ts = _as_mapping(traces)
    out = _out_dir(out_dir)
    names = dict(zip(("paths", "x", "y", "ise", "vel"), COMPARISON_FIGURES))
    return [
        plot_paths(ts, out / names["paths"]),
        plot_error_component(ts, out / names["x"], "x"),
        plot_error_component(ts, out / names["y"], "y"),
        plot_ise(ts, out / names["ise"]),
        plot_velocity_comparison(ts, out / names["vel"]),
    ]
