"""The units of trapctl's figures, in one table, and the one formatter of a figure.

Every table that names a unit (``trapctl run``, ``inspect``, ``compare``, ``bound``, a sweep's
report and figures, comparison.md) takes it from :func:`unit`, and every table that prints a
figure formats it with :func:`format_value`. Imports nothing of trapctl: every layer may use it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["UNITS", "SHORT_UNITS", "SPEC_UNITS", "COUNTS", "PERCENTS", "unit", "axis_label", "format_value"]

#: The unit of each figure that has one, by its key in summary.json, a comparison's rows, a
#: sweep's results.csv or a whole-run optimum's summary. A key ending in ``_s`` not listed here
#: is a time in seconds.
UNITS: dict[str, str] = {
    "ise": "m²·s",
    "iae": "m·s",
    "rmse": "m",
    "final_error": "m",
    "steady_state_max_error": "m",
    "max_abs_v": "m/s",
    "max_abs_v_cmd": "m/s",
    "max_abs_w": "rad/s",
    "max_abs_w_cmd": "rad/s",
    "max_abs_v_robot": "m/s",
    "max_abs_w_robot": "rad/s",
    "reference_max_v": "m/s",
    "reference_max_abs_w": "rad/s",
    "clipped_samples": "samples",
    "infeasible_samples": "samples",
    # The whole-run optimum (trapctl.optimum, and the columns that --bound adds).
    "ise_nlp": "m²·s",
    "lower_bound": "m²·s",
    "optimum_ise": "m²·s",
    "optimum_lower_bound": "m²·s",
    "gap_to_optimum": "ISE / best known optimum − 1",
    "gap_bound": "ISE / certified lower bound − 1",
}

#: Narrower forms for a column's header, where the full one would widen a terminal table.
SHORT_UNITS: dict[str, str] = {
    "gap_to_optimum": "ISE/best − 1",
    "gap_bound": "ISE/lower − 1",
}

#: The unit of a spec field a sweep varies, by its path (a sweep figure's axis label).
SPEC_UNITS: dict[str, str] = {
    "sample_time": "s",
    "duration": "s",
    "limits.v_max": "m/s",
    "limits.w_max": "rad/s",
    "trajectory.speed": "m/s",
    "trajectory.radius": "m",
    "trajectory.side": "m",
    "trajectory.period": "s",
    "trajectory.amplitude_x": "m",
    "trajectory.amplitude_y": "m",
    "robot.delay_samples": "samples",
    "robot.substeps": "per sample",
    "robot.noise.position_std": "m",
    "robot.noise.heading_std": "rad",
    "controller.horizon": "samples",
}


def axis_label(path: str) -> str:
    """A spec path as an axis label, with its unit where it has one: ``limits.w_max (rad/s)``."""
    u = SPEC_UNITS.get(path)
    return f"{path} ({u})" if u else path


#: The counts of samples among :data:`UNITS` (unit ``samples``).
COUNTS = frozenset(k for k, u in UNITS.items() if u == "samples")


def unit(key: str, *, short: bool = False, counts: bool = True) -> str:
    """The unit of the figure ``key``: :data:`UNITS`, else ``s`` for ``*_s``, else ``""``.

    Parameters
    ----------
    key : the figure's key (``ise``, ``settle_50mm_s``, ``clipped_samples``)
    short : the narrow form of :data:`SHORT_UNITS` where there is one (the comparison table's
        column headers)
    counts : False leaves a count of samples without a unit, as the figure tables of
        ``trapctl run`` print them (the comparison and sweep tables write ``samples``)
    """
    if short and key in SHORT_UNITS:
        return SHORT_UNITS[key]
    if not counts and key in COUNTS:
        return ""
    return UNITS.get(key, "s" if key.endswith("_s") else "")


#: Figures that are ratios minus one: printed as signed percentages (the files keep the ratio).
PERCENTS = frozenset({"gap_to_optimum", "gap_bound"})


def format_value(value: Any, digits: int = 4, *, key: str | None = None) -> str:
    """A figure as trapctl's tables print it: ``—`` for None, ``yes``/``no`` for a bool, a float
    to ``digits`` significant digits, anything else as ``str``.

    ``digits`` is 4 in the comparison and reproduce tables (comparison.md, report.md, the
    ranked terminal table) and 6 where one run's figures are listed (``trapctl run``,
    ``inspect``, ``bound``). ``key``: the figure's key; a gap (:data:`PERCENTS`) prints as a
    signed percentage, ``+1.86 %`` for 0.0186.
    """
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if key in PERCENTS:
            pct = 100.0 * value
            return f"{pct:+.2f} %" if abs(pct) < 10 else f"{pct:+.1f} %"
        return f"{value:.{digits}g}"
    return str(value)
