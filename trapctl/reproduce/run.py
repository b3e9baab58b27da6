"""``reproduce()``: the reproduce folder in one call (docs/architecture.md#reproduce).

It runs the plan (:mod:`trapctl.reproduce.plan`) through :func:`trapctl.runs.run_experiment`
(one run folder each), measures and judges every claim (:mod:`trapctl.reproduce.claims`),
draws the figures (:mod:`trapctl.reproduce.figures`), writes ``results.json`` and the report
(:mod:`trapctl.reproduce.report`), and places the folder atomically like a run folder: a
temporary sibling renamed when complete, never replacing an existing folder.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.compare import label_name
from trapctl.errors import OutputError, SpecError
from trapctl.folders import FolderKind, placed_folder
from trapctl.reproduce.claims import CLAIMS, PAPER_K_BOUNDS, PAPER_LIMITS, judge, judge_comparison_tuned, overall
from trapctl.reproduce.experiments import PLANTS, SCENARIO_VARIANTS
from trapctl.reproduce.figures import FIGURES_DIR, draw_figures
from trapctl.reproduce.plan import RUNS_DIR, TUNED_SCENARIO, Tuned, plan_runs
from trapctl.reproduce.report import RESULTS_FILE, choices, command_line, render_html, render_markdown
from trapctl.version import __version__

if TYPE_CHECKING:
    from trapctl.trace import Trace

__all__ = [
    "REPORT_MD",
    "REPORT_HTML",
    "TIMING_FILE",
    "DEFAULT_ROOT",
    "REPRODUCE_FOLDER",
    "ReproduceResult",
    "Progress",
    "reproduce",
]

REPORT_MD = "report.md"
REPORT_HTML = "report.html"
TIMING_FILE = "timing.json"
DEFAULT_ROOT = Path("reproduce")


@dataclass(frozen=True)
class ReproduceResult:
    """What :func:`reproduce` wrote: the folder, the results (results.json) and the files."""

    path: Path
    results: dict[str, Any]
    files: list[Path] = field(default_factory=list)


_SUMMARY_KEYS = (
    "ise",
    "iae",
    "rmse",
    "settle_50mm_s",
    "settle_10mm_s",
    "steady_state_max_error",
    "max_abs_v_cmd",
    "max_abs_w_cmd",
    "max_abs_v",
    "max_abs_w",
    "max_abs_v_robot",
    "max_abs_w_robot",
    "clipped_samples",
    "infeasible_samples",
    "samples",
)


def _json(data: Any) -> str:
    return json.dumps(data, indent=2, sort_keys=False, allow_nan=False, ensure_ascii=False) + "\n"


#: The reproduce folder: placed like a run folder, never replaced.
REPRODUCE_FOLDER = FolderKind(
    "reproduce", lambda _folder, _entries: "a reproduction is never replaced", replaceable=False
)


def _final_folder(out: str | Path | None, root: str | Path) -> tuple[Path, bool]:
    if out is not None:
        final = Path(out)
        _refuse_non_folder_parent(final, f"--out {final}", "choose another --out")
        if final.exists() or final.is_symlink():
            raise OutputError(f"{final}: already exists; choose another --out (reproduce never replaces a folder)")
        return final, False
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    final = Path(root) / stamp
    _refuse_non_folder_parent(final, f"{final}", "give --out")
    return final, True


def _refuse_non_folder_parent(final: Path, label: str, fix: str) -> None:
    """Refuse ``final`` if the nearest of its parents that exists is not a folder (a file, a
    FIFO, a link to nothing), before anything runs: creating it would only fail with "File
    exists" or "Not a directory". Other failures are mkdir's to report."""
    import errno
    import stat

    from trapctl.folders import special_kind

    for parent in final.parents:
        try:
            mode = os.stat(parent).st_mode
        except OSError as exc:
            if exc.errno == errno.ENOTDIR:  # a parent further up is not a folder
                continue
            if exc.errno != errno.ENOENT:
                if exc.errno == errno.ELOOP:
                    raise SpecError(f"{label}: {parent} is a loop of symbolic links, not a folder; {fix}") from None
                return
            if parent.is_symlink():
                raise SpecError(f"{label}: {parent} is a symbolic link to nothing, not a folder; {fix}") from None
            continue
        if stat.S_ISDIR(mode):
            return
        kind = "a file" if stat.S_ISREG(mode) else special_kind(mode)
        raise SpecError(f"{label}: {parent} is {kind}, not a folder; {fix}")


Progress = Callable[[str, int, int], None]


def reproduce(
    out: str | Path | None = None,
    *,
    root: str | Path = DEFAULT_ROOT,
    plants: Sequence[str] = PLANTS,
    fmt: str = "md",
    overrides: Sequence[str] = (),
    progress: Progress | None = None,
    bound: bool = False,
    tuned: Sequence[Tuned] = (),
) -> ReproduceResult:
    """Run the paper's experiments, judge every claim and write the reproduce folder.

    Parameters
    ----------
    out : the folder to create (refused if it exists); default ``<root>/<UTC YYYYmmdd-HHMMSS>``.
    plants : any of ``"kinematic"``, ``"pioneer3at"``.
    fmt : ``"md"`` (report.md) or ``"html"`` (report.md and a self-contained report.html).
    overrides : ``--set`` items (see :func:`trapctl.reproduce.plan.split_overrides`).
    progress : ``progress(step description, done, total)`` after each run and figure.
    bound : also solve each §V scenario's whole-run optimum (:func:`trapctl.optimum.cached_optimum`,
        once per plant and scenario; needs ``trapctl[mpc]``): ``optimum_ise`` and
        ``gap_to_optimum`` (ISE / optimum − 1) in every §V run's summary, ``optima`` in
        results.json, a gap column in the report, and the optimum's path on Figs. 2, 7 and 14.
    tuned : tuned controllers (``reproduce --tuned``, one per variant of the eight): each also
        runs on the eight of every plant, labelled ``c2*``, and claim 5 is judged a second time
        with each of them in place of its variant at the paper's defaults (``tuned`` in claim
        5's entry of results.json, a row of the verdicts, a section of the report, Fig. 17
        with both).

    Raises
    ------
    SpecError : a bad plant, format or override (before anything is written).
    OutputError : ``out`` exists or cannot be written (nothing is left behind).
    """
    from trapctl.runs import run_experiment

    if fmt not in ("md", "html"):
        raise SpecError(f"--format {fmt!r}: expected md or html")
    plants = tuple(dict.fromkeys(plants))
    if not plants:
        raise SpecError("--plant: give kinematic, pioneer3at or both")
    tuned = tuple(tuned)
    plan = plan_runs(plants, overrides, tuned)  # validates everything before anything is written
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    scenarios = list(dict.fromkeys((rs.plant, rs.scenario) for rs in plan if not rs.key.startswith("appendix/")))
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:  # the figures need it: say so before running
        from trapctl.plots import PlotDependencyError

        raise PlotDependencyError(
            "reproduce draws the paper's figures with matplotlib, which is not "
            "installed; install it with: pip install matplotlib"
        )
    final, numbered = _final_folder(out, root)
    n_figs = (15 if tuned else 14) * len(plants) + 1
    total = len(plan) + n_figs + 1 + (len(scenarios) if bound else 0)
    done = 0

    def tick(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(what, done, total)

    if progress is not None:
        progress("starting", 0, total)
    with placed_folder(final, kind=REPRODUCE_FOLDER, temp_name="reproduce", numbered=numbered) as folder:
        tmp = folder.tmp
        t0 = time.perf_counter()
        traces: dict[str, Trace] = {}
        runs: dict[str, Any] = {}
        for rs in plan:
            res = run_experiment(rs.experiment, out=tmp / rs.folder)
            traces[rs.key] = res.trace
            runs[rs.key] = {
                "folder": rs.folder,
                "plant": rs.plant,
                "scenario": rs.scenario,
                "controller": rs.variant,
                "summary": {k: res.summary[k] for k in _SUMMARY_KEYS},
            }
            tick(f"run {rs.key}")
        optima: dict[str, Any] = {}
        if bound:
            from trapctl.optimum import cached_optimum

            first = {(rs.plant, rs.scenario): rs for rs in reversed(plan)}
            for plant_, scenario in scenarios:
                # Every run of the scenario is one more start (and a feasible point) of its optimum.
                own = {
                    rs.key: traces[rs.key]
                    for rs in plan
                    if (rs.plant, rs.scenario) == (plant_, scenario) and not rs.key.startswith("appendix/")
                }
                optima[f"{plant_}/{scenario}"] = cached_optimum(first[(plant_, scenario)].experiment, runs=own)
                tick(f"optimum {plant_}/{scenario}")
            from trapctl.optimum import gaps

            for rs in plan:
                opt = optima.get(f"{rs.plant}/{rs.scenario}")
                if opt is not None and not rs.key.startswith("appendix/"):
                    s = runs[rs.key]["summary"]
                    s["optimum_ise"] = opt.ise
                    s["optimum_lower_bound"] = opt.lower_bound
                    s["gap_to_optimum"], s["gap_bound"] = gaps(s["ise"], opt.ise, opt.lower_bound)
        t_runs = time.perf_counter()
        _write_compare_logs(tmp, plants, traces, [t.label for t in tuned])
        claims = []
        for c in CLAIMS:
            scopes = ("appendix",) if c.appendix else plants
            per: dict[str, Any] = {}
            for scope in scopes:
                prefix = "appendix/" if scope == "appendix" else f"{scope}/"
                sub = {k[len(prefix) :]: tr for k, tr in traces.items() if k.startswith(prefix)}
                measured, v = judge(c, sub)
                per[scope] = {
                    "measured": measured,
                    "verdict": v.verdict,
                    "reason": v.reason,
                    "runs": [f"{prefix}{k}" for k in c.runs],
                }
            entry: dict[str, Any] = {
                "id": c.id,
                "number": c.number,
                "text": c.text,
                "where": c.where,
                "rule": c.rule_text,
                "figures": list(c.figures),
                "results": per,
                "verdict": overall([r["verdict"] for r in per.values()]),
            }
            if c.id == "comparison" and tuned:
                entry["tuned"] = _judged_tuned(plants, traces, tuned)
                entry["figures"] = [*c.figures, "fig17t"]
            claims.append(entry)
        figures = draw_figures(plants, traces, tmp / FIGURES_DIR, tick, optima, [t.variant for t in tuned])
        t_figs = time.perf_counter()
        results: dict[str, Any] = {
            "trapctl_version": __version__,
            "command": command_line(plants, fmt, overrides, bound, [t.source for t in tuned]),
            "plants": list(plants),
            "overrides": list(overrides),
            "paper": {"limits": PAPER_LIMITS, "k_bounds": list(PAPER_K_BOUNDS)},
            "claims": claims,
            "figures": figures,
            "choices": choices(plants, overrides),
            "runs": runs,
        }
        if bound:
            results["optima"] = {k: o.summary() for k, o in optima.items()}
        files = [tmp / RESULTS_FILE, tmp / REPORT_MD]
        (tmp / RESULTS_FILE).write_text(_json(results), encoding="utf-8")
        markdown = render_markdown(results)
        (tmp / REPORT_MD).write_text(markdown, encoding="utf-8")
        if fmt == "html":
            (tmp / REPORT_HTML).write_text(render_html(markdown, tmp), encoding="utf-8")
            files.append(tmp / REPORT_HTML)
        timing = {
            "started_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "runs_wall_time_s": t_runs - t0,
            "figures_wall_time_s": t_figs - t_runs,
            "total_wall_time_s": time.perf_counter() - t0,
        }
        (tmp / TIMING_FILE).write_text(_json(timing), encoding="utf-8")
        tick("report")
    assert folder.path is not None
    path = folder.path
    return ReproduceResult(path=path, results=results, files=[path / f.relative_to(tmp) for f in files])


def _write_compare_logs(
    tmp: Path, plants: Sequence[str], traces: Mapping[str, Trace], tuned: Sequence[str] = ()
) -> None:
    """One ``eight-compare.mcap`` per plant: every controller on the eight under its own topic
    prefix (``/c1/…``; a tuned one ``/c2-tuned/…``), so Foxglove replays them side by side, as
    ``trapctl compare`` does."""
    from trapctl.mcaplog import TraceLogWriter

    for p in plants:
        with TraceLogWriter(tmp / RUNS_DIR / p / "eight-compare.mcap") as w:
            labels = [*SCENARIO_VARIANTS["eight"], *tuned]
            w.add_many([(traces[f"{p}/eight/{v}"], f"/{label_name(v)}") for v in labels])


def _judged_tuned(plants: Sequence[str], traces: Mapping[str, Trace], tuned: Sequence[Tuned]) -> dict[str, Any]:
    """Claim 5 with the tuned controllers: per plant the measured numbers, verdict and reason
    (as for the defaults), the tuned controllers with their folders and budgets, and whether
    the budgets are one (every field of a budget equal)."""
    variants = [t.variant for t in tuned]
    per: dict[str, Any] = {}
    for p in plants:
        prefix = f"{p}/"
        sub = {k[len(prefix) :]: tr for k, tr in traces.items() if k.startswith(prefix)}
        measured, v = judge_comparison_tuned(sub, variants)
        per[p] = {
            "measured": measured,
            "verdict": v.verdict,
            "reason": v.reason,
            "runs": [f"{prefix}{TUNED_SCENARIO}/{x}" for x in measured["controllers"]],
        }
    budgets = [dict(t.budget) for t in tuned]
    differ = sorted({k for b in budgets for k in b if any(b.get(k) != o.get(k) for o in budgets)})
    return {
        "controllers": [
            {
                "label": t.label,
                "variant": t.variant,
                "source": t.source,
                "block": dict(t.block),
                "budget": dict(t.budget),
            }
            for t in tuned
        ],
        "at_defaults": [v for v in SCENARIO_VARIANTS[TUNED_SCENARIO] if v not in variants],
        "same_budget": not differ,
        "budget_differs_in": differ,
        "results": per,
        "verdict": overall([r["verdict"] for r in per.values()]),
    }
