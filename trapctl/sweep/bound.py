"""``trapctl sweep --bound``: the gap of every run to its scenario's whole-run optimum.

A sweep's runs fall into *scenarios*: runs whose optimum is the same NLP
(:func:`trapctl.optimum.scenario_key`: the spec without controller, name and seed; for a
pioneer3at plant without odometry noise, which only disturbs what a controller sees). Each
scenario's optimum is solved once, by :func:`trapctl.optimum.whole_run_optimum` (the one
optimum path of trapctl), in the workers through the same executor as the runs (so it runs in
parallel, and on Ray), as a task whose id starts with :data:`PREFIX`. The driver stores its
record in ``optima/<optimum id>.json`` as it stores run records (atomically, skipped on
``--resume``), and adds to each row of results.csv:

- ``optimum_ise``: the scenario's best known optimum, m²·s: the least ISE of the multi-start
  NLP's solutions and of every run of the scenario in the sweep (each run's commands are a
  feasible point of the NLP); never above any run of its scenario;
- ``optimum_lower_bound``: the certified lower bound of :func:`trapctl.optimum.lower_bound`;
- ``gap_to_optimum``: ISE / optimum_ise − 1, the least the true gap can be (empty for a failed
  run or optimum); ``gap_bound``: ISE / optimum_lower_bound − 1, the most it can be;
- ``optimum_source``: where the best known optimum came from (``nlp from <start>``,
  ``start <start>``, or ``run <run id>`` when a run of the sweep beat every NLP start);
- ``optimum_status``, ``optimum_converged``: IPOPT's return status and success flag of the
  solve the best came from (``error`` when the solve raised), ``optimum_starts_agreed`` how
  many of its starts reached it, ``optimum_model`` the NLP's plant model.

Noise and seeds: the optimum is of the true pose, so one optimum serves every seed of a
scenario and bounds each seed's ISE (a noisy run's commands are one admissible command
sequence among all those the NLP ranges over). With ``robot.model: pioneer3at`` the bound is
through the velocity loop, within the robot's own velocity limits; a run whose velocities the
plant clipped is outside the NLP's set (the record's ``max_clip`` says whether the optimum's was).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from trapctl.sweep.expand import Expansion

__all__ = ["PREFIX", "COLUMNS", "optimum_id", "plan_optima", "optimum_one", "add_optimum_columns"]

PREFIX = "optimum-"
COLUMNS = (
    "optimum_ise",
    "optimum_lower_bound",
    "gap_to_optimum",
    "gap_bound",
    "optimum_source",
    "optimum_status",
    "optimum_converged",
    "optimum_starts_agreed",
    "optimum_model",
)


def optimum_id(key: str) -> str:
    """``optimum-`` and the first 16 hex digits of SHA-256 of the scenario key."""
    return PREFIX + hashlib.sha256(key.encode("utf-8")).hexdigest()[:16]


def plan_optima(expansion: Expansion) -> tuple[dict[str, str], dict[str, str]]:
    """(optimum id → spec text to solve from, run id → optimum id), deterministic.

    The scenario key is computed once per (point, controller) template: within one, runs differ
    by their seed alone, which the key leaves out."""
    from trapctl.optimum import scenario_key
    from trapctl.spec import Experiment

    tasks: dict[str, str] = {}
    of_run: dict[str, str] = {}
    by_template: dict[tuple[int, str], str] = {}
    for run in expansion.runs:
        tk = (run.point, run.controller)
        if tk not in by_template:
            text = expansion.spec_json(run)
            key = scenario_key(Experiment.model_validate(json.loads(text)))
            oid = optimum_id(key)
            by_template[tk] = oid
            tasks.setdefault(oid, text)
        of_run[run.run_id] = by_template[tk]
    return dict(sorted(tasks.items())), of_run


def optimum_one(spec_text: str) -> dict[str, Any]:
    """Solve one scenario's optimum in this process: the record's ``status``/``error``/``optimum``
    (:meth:`trapctl.optimum.Optimum.summary` plus ``max_clip``) and its wall-clock ``timing``."""
    import os
    import socket

    from trapctl.errors import one_line
    from trapctl.optimum import scenario_experiment, scenario_key, whole_run_optimum
    from trapctl.spec import Experiment

    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "ok", "error": None, "optimum": None, "scenario": None}
    timing: dict[str, Any] = {"worker": f"{socket.gethostname()}:{os.getpid()}", "kind": "optimum"}
    try:
        experiment = Experiment.model_validate(json.loads(spec_text))
        out["scenario"] = json.loads(scenario_key(experiment))
        opt = whole_run_optimum(scenario_experiment(experiment))
        summary = {**opt.summary(), "max_clip": opt.max_clip}
        json.dumps(summary, allow_nan=False)
        out["optimum"] = summary
        timing.update(solve_s=opt.solve_time)
    except Exception as exc:  # noqa: BLE001 - a failed solve is a record, not the end of the sweep
        out.update(status="error", error=one_line(exc), optimum=None)
    timing["wall_s"] = time.perf_counter() - t0
    out["timing"] = timing
    return out


def add_optimum_columns(rows: list[dict[str, Any]], of_run: dict[str, str], records: dict[str, dict[str, Any]]) -> None:
    """Append :data:`COLUMNS` to every row, in place (empty where no optimum record exists).

    The best known optimum of a scenario is the least of its NLP record's and of the ISE of
    every finished run of the scenario: a run is a feasible point of the same NLP, so a table
    never holds a run below its optimum."""
    from trapctl.optimum import gaps

    best_run: dict[str, tuple[float, str]] = {}
    for row in rows:
        oid = of_run.get(row["run_id"], "")
        ise = row.get("ise")
        if row.get("status") == "ok" and isinstance(ise, (int, float)) and math.isfinite(ise):
            if oid not in best_run or (ise, row["run_id"]) < best_run[oid]:
                best_run[oid] = (float(ise), row["run_id"])
    for row in rows:
        oid = of_run.get(row["run_id"], "")
        rec = records.get(oid)
        opt = (rec or {}).get("optimum") or {}
        ise_opt = opt.get("ise")
        source = opt.get("source")
        if isinstance(ise_opt, (int, float)) and oid in best_run and best_run[oid][0] < ise_opt:
            ise_opt, source = best_run[oid][0], f"run {best_run[oid][1]}"
        lb = opt.get("lower_bound")
        ise = row.get("ise")
        ok = row.get("status") == "ok" and isinstance(ise, (int, float))
        row["optimum_ise"] = ise_opt
        row["optimum_lower_bound"] = lb
        row["gap_to_optimum"], row["gap_bound"] = gaps(ise if ok else None, ise_opt, lb)
        row["optimum_source"] = source
        row["optimum_status"] = None if rec is None else (opt.get("status") if rec["status"] == "ok" else "error")
        row["optimum_converged"] = opt.get("converged")
        row["optimum_starts_agreed"] = (
            f"{opt['starts_agreed']} of {opt['n_starts']}" if "starts_agreed" in opt and "n_starts" in opt else None
        )
        row["optimum_model"] = opt.get("model")
