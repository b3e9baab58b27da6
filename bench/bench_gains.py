"""Benchmark 1: the per-sample gain NLP, `exact` against warm-started `slsqp`.

Records the C1 problems of real runs of the five paper scenarios (both plants), then times both
solvers on the same problems in the same process, split into active samples (a constraint
binds or the problem is infeasible: (k_min, k_min) is not feasible) and inactive ones.

    python bench/bench_gains.py [--duration 90] [--repeat 5]

Prints medians, the ratios, and every sample where SLSQP returns a worse objective.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import at_least, at_most, machine, print_goals, write_json  # noqa: E402
from conftest import PAPER_SCENARIOS, paper_experiment  # noqa: E402

from trapctl.controllers.trapezoidal import gain_problem  # noqa: E402
from trapctl.gains import GainProblem, evaluate, solve_exact, solve_slsqp  # noqa: E402
from trapctl.reference import sample_reference  # noqa: E402
from trapctl.closedloop import simulate  # noqa: E402


def record(duration: float) -> list[tuple[str, list[GainProblem]]]:
    """The problems each C1 run solved, in order (one list per run, for warm starts)."""
    runs = []
    for scen in PAPER_SCENARIOS:
        for model in ("kinematic", "pioneer3at"):
            exp = paper_experiment(scen, model=model, duration=duration)
            tr = simulate(exp)
            ref = sample_reference(exp.trajectory, exp.sample_time, exp.n_samples + 1)
            kmin, kmax = exp.controller.k_bounds
            probs = []
            for n in range(len(tr)):
                prev = None if n == 0 else float(tr.theta_ez[n - 1])
                probs.append(gain_problem(n, float(tr.x_meas[n]), float(tr.y_meas[n]),
                                          float(tr.theta_meas[n]), ref, prev, exp.sample_time,
                                          exp.limits.v_max, exp.limits.w_max, kmin, kmax))
            runs.append((f"{scen}/{model}", probs))
    return runs


def active(p: GainProblem) -> bool:
    v, w, _ = evaluate(p, p.k_min, p.k_min)
    return not (v <= p.v_max and abs(w) <= p.w_max)


def time_call(fn, repeat: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        out = fn()
        best = min(best, time.perf_counter_ns() - t0)
    return best * 1e-9, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()
    runs = record(args.duration)
    rows = {"active": {"exact": [], "slsqp": []}, "inactive": {"exact": [], "slsqp": []}}
    worse = []
    failures = 0
    n_total = 0
    for name, probs in runs:
        warm = None
        for n, p in enumerate(probs):
            n_total += 1
            kind = "active" if active(p) else "inactive"
            te, ex = time_call(lambda: solve_exact(p), args.repeat)
            ts, sq = time_call(lambda: solve_slsqp(p, warm), 1)  # warm start: previous solution
            warm = (sq.k_v, sq.k_w)
            failures += sq.solver_failure
            rows[kind]["exact"].append(te)
            rows[kind]["slsqp"].append(ts)
            f_ex, f_sq = ex.k_v**2 + ex.k_w**2, sq.k_v**2 + sq.k_w**2
            if ex.feasible and (sq.solver_failure or not sq.feasible or f_sq > f_ex + 1e-9):
                worse.append((name, n, f_ex, None if sq.solver_failure or not sq.feasible else f_sq))
            if sq.feasible and not ex.feasible:
                raise SystemExit(f"{name} n={n}: SLSQP feasible where exact is not — a bug")
            if ex.feasible and sq.feasible and f_ex > f_sq + 1e-9:
                raise SystemExit(f"{name} n={n}: exact worse than SLSQP ({f_ex} > {f_sq}) — a bug")
    out: dict = {"problems": n_total, "duration_s": args.duration, "repeat": args.repeat, "machine": machine()}
    print(f"{n_total} problems from {len(runs)} runs of {args.duration:g} s "
          f"(exact: best of {args.repeat} calls; slsqp: one warm-started call); load {out['machine']['load_average']}")
    print(f"{'samples':10} {'count':>6} {'exact median':>14} {'slsqp median':>14} {'ratio':>8}")
    for kind, d in rows.items():
        if not d["exact"]:
            continue
        me, ms = statistics.median(d["exact"]), statistics.median(d["slsqp"])
        ratio = ms / me
        out[kind] = {"count": len(d["exact"]), "exact_median_us": me * 1e6,
                     "slsqp_median_us": ms * 1e6, "ratio": ratio,
                     "exact_max_us": max(d["exact"]) * 1e6}
        print(f"{kind:10} {len(d['exact']):6d} {me * 1e6:11.1f} µs {ms * 1e6:11.1f} µs {ratio:7.1f}×")
    print(f"exact never worse than SLSQP: yes (checked on all {n_total})")
    no_point = [w for w in worse if w[3] is None]
    local = [w for w in worse if w[3] is not None]
    print(f"samples where SLSQP is worse than exact: {len(worse)} — {len(no_point)} where SLSQP found no "
          f"feasible point that exact found, {len(local)} worse local optima (both feasible)")
    for label, group in (("no feasible point", no_point), ("worse local optimum", local)):
        by_run: dict[str, int] = {}
        for w in group:
            by_run[w[0]] = by_run.get(w[0], 0) + 1
        if by_run:
            print(f"  {label}: " + ", ".join(f"{k} {v}" for k, v in sorted(by_run.items())))
    for w in local[:10]:
        print(f"    {w[0]} n={w[1]}: exact {w[2]:.9f}, slsqp {w[3]:.9f} (+{w[3] - w[2]:.3g})")
    print(f"SLSQP solver failures (no feasible point from the warm and cold starts, where exact has one): {failures}")
    out["slsqp_solver_failures"] = failures
    out["slsqp_worse"] = [list(w) for w in worse]
    out["slsqp_no_feasible_point"] = len(no_point)
    out["slsqp_worse_local_optimum"] = len(local)
    goals = []
    if "active" in out:
        goals.append(at_least("exact vs slsqp speed-up, active samples (median)", out["active"]["ratio"], 30, "×"))
        goals.append(at_most("exact median, active samples", out["active"]["exact_median_us"], 50, " µs"))
    if "inactive" in out:
        goals.append(at_least("exact vs slsqp speed-up, inactive samples (median)", out["inactive"]["ratio"], 50, "×"))
    goals.append(at_least("samples where exact's objective is not worse than SLSQP's", float(n_total), n_total, ""))
    out["goals"] = goals
    print_goals(goals)
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
