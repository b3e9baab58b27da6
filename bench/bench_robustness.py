"""Controllers on a robot that is not nominal: delay, odometry noise, model error, combined.

    python bench/bench_robustness.py [--duration 90] [--seeds 5] [--json out.json] [--no-write]
    python bench/bench_robustness.py --from-json out.json      # rewrite the section only
    python bench/bench_robustness.py --scenarios square --controllers preview-gn --update out.json
        # rerun one controller's rows of a saved file (and every controller of a condition the
        # file lacks); the optimum is solved again where a new run is below it

On the pioneer3at plant (paper limits, T0 0.1 s, start (0, 0, 0)), for the circle (r = 1.5 m),
the square and the eight, every shipped controller under each condition:

- nominal: the default preset (p3dx-aurora), no delay, no noise;
- delay d = 1, 2, 3 samples: the plant's commands arrive d samples late, and the model-based
  controllers (nmpc, ltv-mpc, preview-gn) are told so in their own block (``delay_samples: d``),
  the same knowledge for the three;
- model error: the plant runs another published set (p3dx-laser), or p3dx-aurora with its
  time constants 1.5× longer (θ1, θ2 × 1.2 and θ4, θ6 × 0.8: "slow") or 1.5× shorter ("fast"),
  or p3dx-aurora with each θi scaled by 1 + U(−0.2, 0.2) (three seeded draws, "θ ±20 % #k");
  the controllers keep their nominal model;
- noise: odometry noise 1 cm on x and y, 0.02 rad on θ, over ``--seeds`` seeds (the mean, and
  the spread as min–max);
- combined: p3dx-laser, a 2-sample delay (told) and the noise, over the seeds.

ISE (eq. 28) on the true pose; rank among the controllers by ISE (the mean for the noisy
conditions); gap = ISE / optimum − 1, where the optimum is the whole-run NLP on the noise-free
plant of the condition (its delay and parameters: the optimum knows the truth), started cold,
from preview-gn's default run and from the condition's two best runs, so that no run is below it. Step time: the wall time of one
``step`` call (bench_controllers.timed_run), median and p95 over the condition's runs.

Writes the section between the markers in bench/RESULTS.md (``--no-write`` to skip).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

from bench_controllers import CONTROLLERS, OURS, timed_run, write_section  # noqa: E402
from benchlib import load_average, machine  # noqa: E402

START, END = "<!-- bench_robustness:start -->", "<!-- bench_robustness:end -->"
SCENARIOS = ("circle-r1.5", "square", "eight")
MODEL_BASED = ("nmpc", "ltv-mpc", "preview-gn")
AURORA = (0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590)
NOISE = {"position_std": 0.01, "heading_std": 0.02}
GOAL_GAP, GOAL_NOISE_GAP, GOAL_STEP_US = 0.03, 0.05, 150.0


def _scaled(inertia: float, damping: float) -> list[float]:
    th = list(AURORA)
    th[0] *= inertia
    th[1] *= inertia
    th[3] *= damping
    th[5] *= damping
    return th


def _perturbed(draw: int) -> list[float]:
    """p3dx-aurora with each of θ1..θ6 scaled by 1 + U(−0.2, 0.2), seeded by the draw."""
    rng = np.random.default_rng(draw)
    return [float(t * (1.0 + f)) for t, f in zip(AURORA, rng.uniform(-0.2, 0.2, 6), strict=True)]


# name → (robot block overrides, delay the model-based controllers are told, noisy)
CONDITIONS: dict[str, tuple[dict[str, Any], int, bool]] = {
    "nominal": ({}, 0, False),
    "delay 1": ({"delay_samples": 1}, 1, False),
    "delay 2": ({"delay_samples": 2}, 2, False),
    "delay 3": ({"delay_samples": 3}, 3, False),
    "p3dx-laser": ({"preset": "p3dx-laser"}, 0, False),
    "θ slow": ({"preset": "custom", "dynamics": _scaled(1.2, 0.8)}, 0, False),
    "θ fast": ({"preset": "custom", "dynamics": _scaled(0.8, 1.2)}, 0, False),
    **{f"θ ±20 % #{k}": ({"preset": "custom", "dynamics": _perturbed(k)}, 0, False) for k in (1, 2, 3)},
    "noise": ({"noise": NOISE}, 0, True),
    "laser + delay 2 + noise": ({"preset": "p3dx-laser", "delay_samples": 2, "noise": NOISE}, 2, True),
}


def experiment(scenario: str, condition: str, controller: str, duration: float, seed: int = 0, noisy: bool = True) -> Any:
    from conftest import paper_experiment

    robot, told, _ = CONDITIONS[condition]
    if not noisy:
        robot = {k: v for k, v in robot.items() if k != "noise"}
    block: dict[str, Any] = {"variant": controller}
    if told and controller in MODEL_BASED:
        block["delay_samples"] = told
    exp = paper_experiment(scenario, model="pioneer3at", duration=duration, controller=block, **robot)
    return exp.model_copy(update={"seed": seed})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="with --update: the controllers to rerun")
    ap.add_argument("--update", type=Path, default=None,
                    help="a saved --json file: keep its rows but the --controllers', rewrite it in place")
    ap.add_argument("--from-json", type=Path, nargs="+", default=None,
                    help="rewrite the section from saved --json files (no runs): several, e.g. one per scenario run in parallel, are merged")
    args = ap.parse_args()
    if args.from_json:
        parts = [json.loads(p.read_text()) for p in args.from_json]
        data = {**parts[0], "rows": [r for d in parts for r in d["rows"]], "optima": [o for d in parts for o in d["optima"]],
                "loads": [la for d in parts for la in d["loads"]], "total_s": max(d["total_s"] for d in parts),
                "processes": len(parts)}
        data["goals"] = goals(data["rows"])
        if any("updated" in d for d in parts):
            data["updated"] = next(d["updated"] for d in parts if "updated" in d)
        write_section(HERE / "RESULTS.md", section(data), START, END)
        return 0

    from trapctl.closedloop import simulate
    from trapctl.optimum import whole_run_optimum

    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    loads = [load_average()]
    t_all = time.perf_counter()
    rows: list[dict[str, Any]] = []
    optima: list[dict[str, Any]] = []
    old = json.loads(args.update.read_text()) if args.update else None
    rerun = args.controllers.split(",")
    for scen in args.scenarios.split(","):
        for cond in args.conditions.split(","):
            noisy = CONDITIONS[cond][2]
            seeds = range(args.seeds) if noisy else range(1)
            per: dict[str, dict[str, Any]] = {}
            runs: dict[str, Any] = {}
            kept = {r["controller"]: r for r in (old["rows"] if old else []) if r["scenario"] == scen and r["condition"] == cond}
            old_opt = next((o for o in (old["optima"] if old else []) if o["scenario"] == scen and o["condition"] == cond), None)
            for c in CONTROLLERS:
                if c in kept and c not in rerun:
                    per[c] = {k: kept[c][k] for k in ("ise", "ise_min", "ise_max", "median_us", "p95_us", "clipped", "failures")}
                    continue
                ises, times, clipped, fails = [], [], 0, 0
                for seed in seeds:
                    j, t, cl, fl, _ = timed_run(experiment(scen, cond, c, args.duration, seed))
                    ises.append(j)
                    times.append(t)
                    clipped += cl
                    fails += fl
                t_all_c = np.concatenate(times)
                per[c] = {"ise": float(np.mean(ises)), "ise_min": float(min(ises)), "ise_max": float(max(ises)),
                          "median_us": float(np.median(t_all_c) * 1e6), "p95_us": float(np.percentile(t_all_c, 95) * 1e6),
                          "clipped": clipped, "failures": fails}
                if not noisy:  # the noise-free runs may start the optimum too
                    runs[c] = simulate(experiment(scen, cond, c, args.duration))
            base = experiment(scen, cond, "c1", args.duration, noisy=False)
            best = sorted(per, key=lambda c: per[c]["ise"])[:2]
            if old_opt is not None and min(per[c]["ise"] for c in per) >= old_opt["optimum"]:
                optima.append(old_opt)  # no run below the saved optimum: it stands
                opt_ise = old_opt["optimum"]
            else:
                # Started cold, from preview-gn's default run and from the best two runs of the
                # condition (so that no run is below the optimum; every run would cost 9 solves).
                for c in best:
                    runs.setdefault(c, simulate(experiment(scen, cond, c, args.duration)))
                opt = whole_run_optimum(base, warm_controllers=("preview-gn",), runs={c: runs[c] for c in best} or None)
                optima.append({"scenario": scen, "condition": cond, "optimum": opt.ise, "lower_bound": opt.lower_bound,
                               "converged": opt.converged, "solve_s": opt.solve_time})
                opt_ise = opt.ise
            order = sorted(CONTROLLERS, key=lambda c: per[c]["ise"])
            for c in CONTROLLERS:
                r = {"scenario": scen, "condition": cond, "controller": c, "seeds": len(seeds),
                     "rank": order.index(c) + 1, "gap": per[c]["ise"] / opt_ise - 1.0, **per[c]}
                rows.append(r)
            o = per[OURS]
            print(f"{scen:12} {cond:24} optimum {opt_ise:8.4f}  ours ISE {o['ise']:8.4f} rank {order.index(OURS) + 1} "
                  f"gap {o['ise'] / opt_ise - 1:+7.2%}  best other {order[0] if order[0] != OURS else order[1]}  "
                  f"median {o['median_us']:.0f} µs", flush=True)
            loads.append(load_average())
    data = {"started": started, "duration_s": args.duration, "seeds": args.seeds, "rows": rows, "optima": optima,
            "loads": loads, "total_s": time.perf_counter() - t_all, "machine": machine()}
    if old is not None:
        data["updated"] = {"controllers": rerun, "from": old["started"]}
        args.json = args.json or args.update
    data["goals"] = goals(rows)
    if args.json:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    for g in data["goals"]:
        print(f"  [{'MET' if g['met'] else 'NOT MET':7}] {g['name']}: {g['value']}")
    if not args.no_write:
        write_section(HERE / "RESULTS.md", section(data), START, END)
    return 0


def goals(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    ours = [r for r in rows if r["controller"] == OURS]
    not_first = [f"{r['scenario']}/{r['condition']} (rank {r['rank']})" for r in ours if r["rank"] != 1]
    too_far = [f"{r['scenario']}/{r['condition']} ({r['gap']:+.2%})" for r in ours
               if r["gap"] > (GOAL_NOISE_GAP if r["seeds"] > 1 else GOAL_GAP)]
    steps = [r["median_us"] for r in ours]
    return [
        {"name": "preview-gn ranks first by ISE in every scenario and condition", "value": "all" if not not_first else "; ".join(not_first),
         "goal": f"all {len(ours)}", "met": not not_first},
        {"name": "preview-gn within 3 % of the optimum (noisy: the mean within 5 % of the noise-free optimum)",
         "value": "all" if not too_far else "; ".join(too_far), "goal": f"all {len(ours)}", "met": not too_far},
        {"name": "preview-gn clipped samples", "value": str(sum(r["clipped"] for r in ours)), "goal": "0",
         "met": all(r["clipped"] == 0 for r in ours)},
        {"name": "preview-gn median step time (worst condition); ratio to the 100 ms budget of a 10 Hz robot computer",
         "value": f"{max(steps):.0f} µs; 1 : {100e3 / max(steps):.0f}", "goal": f"<= {GOAL_STEP_US:g} µs", "met": max(steps) <= GOAL_STEP_US},
    ]


def section(d: dict[str, Any]) -> str:
    out = [START, "## 8. Robustness: delay, noise, model error (pioneer3at)", "",
           f"`python bench/bench_robustness.py` ({d['started']}, {d['total_s'] / 60:.1f} min"
           + (f" in {d['processes']} processes, one per scenario, side by side" if d.get("processes", 1) > 1 else "")
           + f", {d['duration_s']:g} s runs, "
           f"{d['seeds']} seeds for the noisy conditions; load averages "
           + "; ".join("(" + ", ".join(f"{x:.1f}" for x in la) + ")" for la in d["loads"][:: max(1, len(d["loads"]) // 4)] if la)
           + ")"
           + (f"; the rows of {', '.join(d['updated']['controllers'])} and the conditions new since were run again "
              f"on {d['started']} over the saved run of {d['updated']['from']} (`--update`), the other rows are that run's"
              if d.get("updated") else "")
           + ". The conditions are in the script's docstring: the model-based controllers (nmpc, ltv-mpc, "
           "preview-gn) are told a delay in their own block, never the plant's parameters; gap = ISE / optimum − 1 "
           "with the optimum of the noise-free plant of the condition (noisy rows: the mean ISE over the seeds, "
           "min–max in brackets).", "",
           "| goal | measured | target | |", "|---|---|---|---|"]
    out += [f"| {g['name']} | {g['value']} | {g['goal']} | {'met' if g['met'] else '**not met**'} |" for g in d["goals"]]
    conds = list(dict.fromkeys(r["condition"] for r in d["rows"]))
    scens = list(dict.fromkeys(r["scenario"] for r in d["rows"]))
    out += ["", "preview-gn per scenario and condition: ISE, rank among the 9 controllers, gap to the optimum, "
            "and the best other controller:", "",
            "| condition | " + " | ".join(scens) + " |", "|---|" + "---:|" * len(scens)]
    for cond in conds:
        cells = []
        for scen in scens:
            rs = [r for r in d["rows"] if r["scenario"] == scen and r["condition"] == cond]
            o = next(r for r in rs if r["controller"] == OURS)
            other = min((r for r in rs if r["controller"] != OURS), key=lambda r: r["ise"])
            spread = f" [{o['ise_min']:.3f}–{o['ise_max']:.3f}]" if o["seeds"] > 1 else ""
            cells.append(f"{o['ise']:.3f}{spread}, rank {o['rank']}, {o['gap']:+.2%} ({other['controller']} {other['gap']:+.1%})")
        out.append(f"| {cond} | " + " | ".join(cells) + " |")
    out += ["", "Every controller (ISE; gap; clipped samples; median / p95 step time in µs):", "",
            "| scenario | condition | " + " | ".join(CONTROLLERS) + " |", "|---|---|" + "---:|" * len(CONTROLLERS)]
    for scen in scens:
        for cond in conds:
            rs = {r["controller"]: r for r in d["rows"] if r["scenario"] == scen and r["condition"] == cond}
            cells = [f"{rs[c]['ise']:.3f}; {rs[c]['gap']:+.1%}; {rs[c]['clipped']}; {rs[c]['median_us']:.0f}/{rs[c]['p95_us']:.0f}"
                     for c in CONTROLLERS]
            out.append(f"| {scen} | {cond} | " + " | ".join(cells) + " |")
    out += ["", "| scenario | condition | optimum ISE | certified lower bound | converged | solve s |", "|---|---|---:|---:|---|---:|"]
    for o in d["optima"]:
        lb = "—" if o["lower_bound"] is None else f"{o['lower_bound']:.4f}"
        out.append(f"| {o['scenario']} | {o['condition']} | {o['optimum']:.4f} | {lb} | {o['converged']} | {o['solve_s']:.1f} |")
    out += [END]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
