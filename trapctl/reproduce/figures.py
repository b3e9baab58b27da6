"""The reproduction's figures, named after the paper's (docs/architecture.md#reproduce): Figs.
2–11 and 14–17 per plant, drawn by :mod:`trapctl.plots`, and the appendix's error decay.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.reproduce.claims import heading_errors
from trapctl.reproduce.experiments import (
    APPENDIX_KS,
    CIRCLES,
    K_ZERO,
    PAPER_COMPARISON,
    PAPER_SPECS,
    SCENARIO_VARIANTS,
    tuned_key,
    variant_label,
)

if TYPE_CHECKING:
    from trapctl.trace import Trace

__all__ = ["FIGURES_DIR", "draw_figures"]

FIGURES_DIR = "figures"


def _circle_label(sc: str) -> str:
    return f"r = {PAPER_SPECS[sc]['trajectory']['radius']:g} m"


_FIG_SLUGS = {
    "fig02": "circles-paths",
    "fig03": "circles-errors",
    "fig04": "circles-v",
    "fig05": "circles-w",
    "fig06": "circles-gains",
    "fig07": "square-path",
    "fig08": "square-errors",
    "fig09": "square-v",
    "fig10": "square-w",
    "fig11": "square-gains",
    "fig14": "eight-paths",
    "fig15": "eight-abs-ex",
    "fig16": "eight-abs-ey",
    "fig17": "eight-ise",
    "fig17t": "eight-ise-tuned",
    "figA": "appendix-decay",
}


def draw_figures(
    plants: Sequence[str],
    traces: Mapping[str, Trace],
    folder: Path,
    tick: Callable[[str], None],
    optima: Mapping[str, Any] | None = None,
    tuned: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Draw the figures into ``folder``; return [{file, paper, caption, plant}] (file relative
    to the reproduce folder). With ``optima`` (``<plant>/<scenario>`` → Optimum, ``--bound``),
    the paths figures (Figs. 2, 7, 14) also draw each scenario's optimum path. With ``tuned``
    (variants whose tuned runs ``<plant>/eight/<v>*`` exist), Fig. 17 is drawn a second time
    (``fig17t``) with C1–C4 and every tuned controller beside its defaults."""
    from trapctl import plots
    from trapctl.plots import figure_appendix, figure_velocity_panels, save_png

    folder.mkdir(parents=True, exist_ok=True)
    out: list[dict[str, Any]] = []

    def add(fig_id: str, paper: str, caption: str, plant: str | None, draw: Callable[[Path], Any]) -> None:
        slug = f"{fig_id}-{_FIG_SLUGS[fig_id]}"
        name = f"{slug}-{plant}.png" if plant else f"{slug}.png"
        tick(f"figure {name}")
        draw(folder / name)
        out.append({"id": fig_id, "file": f"{FIGURES_DIR}/{name}", "paper": paper, "caption": caption, "plant": plant})

    for p in plants:
        circ = {_circle_label(sc): traces[f"{p}/{sc}/c1"] for sc in CIRCLES}
        sq = {"C1": traces[f"{p}/square/c1"]}
        eight = {variant_label(v): traces[f"{p}/eight/{v}"] for v in SCENARIO_VARIANTS["eight"]}

        def paths(ts: Mapping[str, Trace], scenarios: Sequence[str], plant: str) -> Callable[[Path], Any]:
            if not optima:
                return lambda f: plots.plot_paths(ts, f)
            from trapctl.plots import plot_optimum_path

            opts = {_circle_label(sc) if len(scenarios) > 1 else "": optima[f"{plant}/{sc}"] for sc in scenarios}
            return lambda f: plot_optimum_path(dict(ts), opts if len(opts) > 1 else opts[""], f)

        def velocity(ts: Mapping[str, Trace], q: str, title: str) -> Callable[[Path], Any]:
            return lambda f: save_png(figure_velocity_panels(ts, q, title), f)

        opt_note = " The thick grey line is the best known whole-run optimum's path." if optima else ""
        add("fig02", "Fig. 2", "Circles: reference and robot paths (C1)." + opt_note, p, paths(circ, CIRCLES, p))
        add(
            "fig03",
            "Fig. 3",
            "Circles: tracking errors |e_x|, |e_y| and ‖e‖ vs time (C1).",
            p,
            lambda f: plots.plot_errors(circ, f),
        )
        add(
            "fig04",
            "Fig. 4",
            "Circles: V commanded, applied, achieved by the robot, and ±V_max (C1).",
            p,
            velocity(circ, "v", f"Fig. 4 — circles, V (C1), plant {p}"),
        )
        add(
            "fig05",
            "Fig. 5",
            "Circles: W commanded, applied, achieved by the robot, and ±W_max (C1).",
            p,
            velocity(circ, "w", f"Fig. 5 — circles, W (C1), plant {p}"),
        )
        add("fig06", "Fig. 6", "Circles: gains k_v, k_w and their box (C1).", p, lambda f: plots.plot_gains(circ, f))
        add("fig07", "Fig. 7", "Square: reference and robot path (C1)." + opt_note, p, paths(sq, ("square",), p))
        add(
            "fig08",
            "Fig. 8",
            "Square: tracking errors and ‖e‖ with the 1 cm band (C1).",
            p,
            lambda f: plots.plot_errors(sq, f),
        )
        add(
            "fig09",
            "Fig. 9",
            "Square: V commanded, applied, achieved, and ±V_max (C1).",
            p,
            velocity(sq, "v", f"Fig. 9 — square, V (C1), plant {p}"),
        )
        add(
            "fig10",
            "Fig. 10",
            "Square: W commanded, applied, achieved, and ±W_max (C1).",
            p,
            velocity(sq, "w", f"Fig. 10 — square, W (C1), plant {p}"),
        )
        add("fig11", "Fig. 11", "Square: gains k_v, k_w and their box (C1).", p, lambda f: plots.plot_gains(sq, f))
        add(
            "fig14",
            "Fig. 14",
            "Eight: reference and robot paths of every controller." + opt_note,
            p,
            paths(eight, ("eight",), p),
        )
        add(
            "fig15",
            "Fig. 15",
            "Eight: |e_x| vs time per controller.",
            p,
            lambda f: plots.plot_error_component(eight, f, "x"),
        )
        add(
            "fig16",
            "Fig. 16",
            "Eight: |e_y| vs time per controller.",
            p,
            lambda f: plots.plot_error_component(eight, f, "y"),
        )
        add(
            "fig17",
            "Fig. 17",
            "Eight: tracking cost (ISE, eq. 28) per controller.",
            p,
            lambda f: plots.plot_ise(eight, f),
        )
        if tuned:
            both: dict[str, Trace] = {
                variant_label(x): traces[f"{p}/eight/{x}"]
                for v in SCENARIO_VARIANTS["eight"]
                if v in PAPER_COMPARISON or v in tuned
                for x in ((v, tuned_key(v)) if v in tuned else (v,))
            }
            add(
                "fig17t",
                "Fig. 17, tuned",
                "Eight: tracking cost (ISE, eq. 28) of C1–C4 at the paper's defaults and of each tuned "
                "controller (C2*: tuned by trapctl tune) beside its defaults.",
                p,
                lambda f: plots.plot_ise(both, f),
            )

    def appendix(f: Path) -> Any:
        import numpy as np

        series: dict[str, dict[str, Any]] = {"heading": {}, "position": {}}
        for k in APPENDIX_KS:
            eh = heading_errors(traces[f"appendix/heading-zoh-k{k:g}"])
            ep = traces[f"appendix/position-zoh-k{k:g}"].e_x
            # down to 1e-12: below it float rounding, not the law, sets the ratio
            mh = min(60, int(np.count_nonzero(np.abs(eh) > 1e-12)))
            mp = min(60, int(np.count_nonzero(np.abs(ep) > 1e-12)))
            series["heading"][f"k_w = {k:g}"] = {"n": np.arange(1, mh + 1), "e": eh[:mh], "k": k}
            series["position"][f"k_v = {k:g}"] = {"n": np.arange(mp), "e": ep[:mp], "k": k}
        trh = traces[f"appendix/heading-zoh-k{K_ZERO:g}"]
        e0 = float(trh.theta_ez[0] - trh.theta[0])
        eh = np.concatenate([[e0], heading_errors(trh)[:10]])
        ep = traces[f"appendix/position-zoh-k{K_ZERO:g}"].e_x[:2]
        signed = {
            f"heading, k_w = {K_ZERO:g}": {"n": np.arange(eh.size), "e": eh / e0},
            f"position, k_v = {K_ZERO:g} (first step)": {"n": np.arange(ep.size), "e": ep / ep[0]},
        }
        return save_png(
            figure_appendix(
                series, "Appendix: error decay under ZOH (kinematic plant, C2 fixed gains, limits lifted)", signed
            ),
            f,
        )

    add(
        "figA",
        "Appendix",
        "Appendix: measured |e_n| against (2k − 1)ⁿ |e_0| under ZOH, heading and "
        "position, for k = " + ", ".join(f"{k:g}" for k in (*APPENDIX_KS, K_ZERO)) + ".",
        None,
        appendix,
    )
    return out
