"""The paper's experiments in one call, each claim with a verdict (``trapctl reproduce``;
docs/architecture.md#reproduce).

The paper's claims are data (:data:`CLAIMS`): the claim in one line with its section or
figure, the runs it needs, a function that measures numbers from those runs' Traces, and a rule
(a plain function of the measured numbers only) that returns a verdict — reproduced, partly or
not reproduced — with a one- or two-sentence reason built from the numbers. Nothing in a
verdict is typed in: change the runs (a looser limit, another k box) or the numbers and the
verdict follows.

:func:`reproduce` runs every experiment of §V through :func:`trapctl.runs.run_experiment`
(one run folder each) on the chosen plants, the appendix's check on the kinematic plant with
the command held over the sample (ZOH), measures, judges, draws the figures named after the
paper's (Figs. 2–11 and 14–17) and writes ``results.json`` (every number of the report),
``report.md`` (rendered from ``results.json`` alone) and, on request, a self-contained
``report.html``. The folder is written atomically like a run folder: a temporary sibling
renamed when complete.

The experiments are built in code (:data:`PAPER_SPECS`) from the same values as the shipped
``configs/*.yaml`` (a test checks they are equal), so an installed package needs no
checkout.

The package, each module importing only those above it in this list:
:mod:`~trapctl.reproduce.experiments` (the paper's experiments as data),
:mod:`~trapctl.reproduce.claims` (the claims, their measures, rules and thresholds),
:mod:`~trapctl.reproduce.plan` (the runs, ``--set``, the off-paper refusal),
:mod:`~trapctl.reproduce.figures` (the figures named after the paper's),
:mod:`~trapctl.reproduce.report` (report.md, report.html) and
:mod:`~trapctl.reproduce.run` (:func:`reproduce`, the reproduce folder). This module
re-exports their public names.
"""

from __future__ import annotations

from trapctl.reproduce.claims import (
    CLAIMS,
    GAIN_RUNS,
    LIMIT_RUNS,
    PAPER_K_BOUNDS,
    PAPER_LIMITS,
    VERDICTS,
    Claim,
    Verdict,
    judge,
    judge_comparison_tuned,
    lap_s,
    measure_appendix,
    measure_circles,
    measure_comparison,
    measure_gains,
    measure_limits,
    measure_one_step,
    measure_square,
    overall,
    rule_appendix,
    rule_circles,
    rule_comparison,
    rule_gains,
    rule_limits,
    rule_one_step,
    rule_square,
)
from trapctl.reproduce.experiments import (
    APPENDIX_KS,
    APPENDIX_SPECS,
    CIRCLES,
    CONFIG_FILES,
    K_ZERO,
    PAPER_SPECS,
    PLANT_CHOICES,
    PLANTS,
    SCENARIO_VARIANTS,
)
from trapctl.reproduce.figures import FIGURES_DIR
from trapctl.reproduce.plan import RunSpec, Tuned, check_tuned, paper_experiment, plan_runs, split_overrides
from trapctl.reproduce.report import RESULTS_FILE, render_html, render_markdown
from trapctl.reproduce.run import (
    DEFAULT_ROOT,
    REPORT_HTML,
    REPORT_MD,
    REPRODUCE_FOLDER,
    TIMING_FILE,
    ReproduceResult,
    reproduce,
)

__all__ = [
    "PLANTS",
    "PLANT_CHOICES",
    "VERDICTS",
    "PAPER_LIMITS",
    "PAPER_K_BOUNDS",
    "PAPER_SPECS",
    "CONFIG_FILES",
    "SCENARIO_VARIANTS",
    "Verdict",
    "Claim",
    "lap_s",
    "CLAIMS",
    "APPENDIX_SPECS",
    "APPENDIX_KS",
    "K_ZERO",
    "CIRCLES",
    "LIMIT_RUNS",
    "GAIN_RUNS",
    "measure_circles",
    "rule_circles",
    "measure_limits",
    "rule_limits",
    "measure_gains",
    "rule_gains",
    "measure_square",
    "rule_square",
    "measure_comparison",
    "rule_comparison",
    "measure_appendix",
    "rule_appendix",
    "measure_one_step",
    "rule_one_step",
    "RunSpec",
    "Tuned",
    "check_tuned",
    "judge_comparison_tuned",
    "ReproduceResult",
    "plan_runs",
    "paper_experiment",
    "split_overrides",
    "judge",
    "overall",
    "render_markdown",
    "render_html",
    "reproduce",
    "REPRODUCE_FOLDER",
    "RESULTS_FILE",
    "REPORT_MD",
    "REPORT_HTML",
    "TIMING_FILE",
    "FIGURES_DIR",
    "DEFAULT_ROOT",
]
