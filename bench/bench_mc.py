"""Monte Carlo at scale (issue 28), every before/after pair measured side by side in one session.

    python bench/bench_mc.py --baseline DIR [--rounds 3] [--repeat 15] [--sections summary,expand,driver,ray]
                             [--callgrind] [--ray-seeds 10] [--json out.json]

``DIR`` is the source tree before the change (``git worktree add --detach DIR main``, or
``git archive REV | tar -x -C DIR``); its trapctl is imported by child processes through
``PYTHONPATH``, this tree's by the others, alternating, so the machine's load hits both alike.

1. ``summary``: the summary-only run (``run_one``: validate the spec JSON, simulate, summary;
   no MCAP) of the 90 s C1 circle (kinematic), before/after, ``--rounds`` alternating child
   processes of ``--repeat`` runs each (bench/mc_one_child.py): RTF = 90 s / wall; the summaries
   must be equal. ``--callgrind``: instructions per run by valgrind (repeatable under load).
2. ``expand``: expansion of 10⁴, 10⁵, 10⁶-run sweeps (the noise study with many seeds; and a
   grid of points × 2 controllers × 10 seeds up to 10⁵ runs, 10⁴ specs) in child processes
   (bench/mc_expand_child.py): wall time and peak RSS, before/after.
3. ``driver``: a real short sweep (the noise study, 1 s runs, 2 local workers, statistics and
   figures on) of 10⁴ runs: the driver's peak RSS and CPU, before/after (bench/mc_sweep_child.py).
4. ``ray``: the noise study's 90 s runs on local Ray, 1 CPU against 2, alternating rounds:
   throughput ratio, per-run cost, and the hours the 100,000-run study takes on N cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CONFIGS = ROOT / "configs"
PY = sys.executable


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def child(script: str, args: list[str], tree: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([PY, str(HERE / script), *args], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"{script} {' '.join(args)} ({tree}) failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def spread(xs: list[float]) -> str:
    return f"{min(xs):.4g}–{max(xs):.4g}"


def section_summary(trees: dict[str, Path], rounds: int, repeat: int, callgrind: bool) -> dict[str, Any]:
    res: dict[str, list[dict[str, Any]]] = {k: [] for k in trees}
    loads = [load()]
    for r in range(rounds):
        for name, tree in (trees.items() if r % 2 == 0 else reversed(list(trees.items()))):
            res[name].append(child("mc_one_child.py", [str(repeat), str(CONFIGS)], tree))
        loads.append(load())
    out: dict[str, Any] = {"loads": loads}
    for name in trees:
        meds = [c["run_one_median_s"] for c in res[name]]
        bests = [c["run_one_best_s"] for c in res[name]]
        sims = [c["simulate_median_s"] for c in res[name]]
        out[name] = {"run_one_median_s": statistics.median(meds), "run_one_best_s": min(bests),
                     "child_medians_s": meds, "simulate_median_s": statistics.median(sims),
                     "rtf_median": 90.0 / statistics.median(meds), "rtf_best": 90.0 / min(bests)}
    a, b = res["before"][0]["summary"], res["after"][0]["summary"]
    out["summaries_equal"] = a == b
    out["summary_keys_differing"] = sorted(k for k in a if a.get(k) != b.get(k))
    out["speedup_median"] = out["before"]["run_one_median_s"] / out["after"]["run_one_median_s"]
    out["speedup_best"] = out["before"]["run_one_best_s"] / out["after"]["run_one_best_s"]
    if callgrind:
        instr: dict[str, float] = {}
        for name, tree in trees.items():
            counts = []
            for k in (1, 11):
                with tempfile.TemporaryDirectory() as tmp:
                    env = {**os.environ, "PYTHONPATH": str(tree)}
                    proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out",
                                           PY, str(HERE / "mc_one_child.py"), "0", str(CONFIGS), "--count", str(k)],
                                          capture_output=True, text=True, env=env)
                    line = next(x for x in proc.stderr.splitlines() if "Collected" in x)
                    counts.append(int(line.split()[-1]))
            instr[name] = (counts[1] - counts[0]) / 10
        out["instructions_per_run"] = instr
        out["instruction_ratio"] = instr["before"] / instr["after"]
    print(f"1. summary-only 90 s C1 circle (kinematic), {rounds} alternating children × {repeat} runs; load {loads}")
    for name in trees:
        o = out[name]
        print(f"   {name:6s}: run_one median {o['run_one_median_s'] * 1e3:.2f} ms (children {spread([m * 1e3 for m in o['child_medians_s']])} ms), "
              f"best {o['run_one_best_s'] * 1e3:.2f} ms; RTF median {o['rtf_median']:.0f}×, best {o['rtf_best']:.0f}×")
    print(f"   speed-up: median {out['speedup_median']:.2f}×, best {out['speedup_best']:.2f}×; summaries equal: {out['summaries_equal']}"
          + (f"; instructions per run {out['instructions_per_run']['before'] / 1e6:.1f} M → {out['instructions_per_run']['after'] / 1e6:.1f} M "
             f"({out['instruction_ratio']:.2f}×)" if callgrind else ""), flush=True)
    return out


def section_expand(trees: dict[str, Path], big_points: bool) -> dict[str, Any]:
    cases = [("replicas", 10_000), ("replicas", 100_000), ("replicas", 1_000_000), ("points", 10_000), ("points", 100_000)]
    if big_points:
        cases.append(("points", 1_000_000))
    out: dict[str, Any] = {"loads": [load()], "cases": []}
    print("2. expansion (load_sweep + expand; then a walk over every run's id and spec text)")
    for shape, n in cases:
        row: dict[str, Any] = {"shape": shape, "runs": n}
        for name, tree in trees.items():
            row[name] = child("mc_expand_child.py", [shape, str(n), str(CONFIGS)], tree)
        out["cases"].append(row)
        b, a = row["before"], row["after"]
        print(f"   {shape:8s} {n:>9,} runs ({a['specs']} specs): expand {b['expand_s']:.2f} → {a['expand_s']:.2f} s, "
              f"walk {b['walk_s']:.2f} → {a['walk_s']:.2f} s, peak RSS {b['peak_rss_mb']:.0f} → {a['peak_rss_mb']:.0f} MB "
              f"(before expanding: {a['rss_before_mb']:.0f} MB); load {load()}", flush=True)
    return out


def section_driver(trees: dict[str, Path], seeds: int) -> dict[str, Any]:
    out: dict[str, Any] = {"loads": [load()]}
    print(f"3. a real short sweep: the noise study, 1 s runs, {12 * seeds} runs, 2 local workers, statistics and figures")
    for name, tree in trees.items():
        with tempfile.TemporaryDirectory() as tmp:
            out[name] = child("mc_sweep_child.py", [str(seeds), "1", "local", "2", f"{tmp}/s", str(CONFIGS), "--analyse"], tree)
        o = out[name]
        print(f"   {name:6s}: sweep {o['sweep_s']:.1f} s ({o['runs_per_s']:.0f} runs/s), expansion {o['expand_s']:.2f} s, "
              f"driver peak RSS {o['driver_peak_rss_mb']:.0f} MB, driver CPU {o['driver_cpu_s']:.1f} s; load {load()}", flush=True)
    return out


def section_ray(tree: Path, seeds: int, rounds: int) -> dict[str, Any]:
    res: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
    loads = [load()]
    print(f"4. Ray (local), the noise study's 90 s runs, {12 * seeds} runs a sweep, 1 vs 2 CPUs, {rounds} alternating rounds")
    for r in range(rounds):
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            with tempfile.TemporaryDirectory() as tmp:
                c = child("mc_sweep_child.py", [str(seeds), "90", "ray", str(w), f"{tmp}/s", str(CONFIGS), "--warm", "1"], tree)
            res[w].append(c)
            print(f"   round {r + 1}, {w} worker(s): {c['sweep_s']:.1f} s, {c['runs_per_s']:.2f} runs/s, worker wall per run "
                  f"{c['worker_wall_per_run_s'] * 1e3:.0f} ms (CPU {c['worker_cpu_per_run_s'] * 1e3:.0f} ms), Ray start {c['ray_start_s']:.1f} s; load {load()}", flush=True)
            loads.append(load())
    tput = {w: statistics.median(c["runs_per_s"] for c in res[w]) for w in res}
    ratio_rounds = [b["runs_per_s"] / a["runs_per_s"] for a, b in zip(res[1], res[2])]
    # The cost of a run on a core: the workers' own CPU seconds per run (timing.jsonl's cpu_s),
    # all rounds pooled; the load stretches wall time, not CPU time.
    every = res[1] + res[2]
    per_run = statistics.median(c["worker_cpu_per_run_s"] for c in every)
    by_ctrl = {k: statistics.median(c["worker_cpu_per_run_by_controller_s"][k] for c in every)
               for k in every[0]["worker_cpu_per_run_by_controller_s"]}
    n_runs = 100_000
    efficiency = min(1.0, (tput[2] / tput[1]) / 2)
    table = {n: {"ideal_h": n_runs * per_run / n / 3600, "at_measured_efficiency_h": n_runs * per_run / (n * efficiency) / 3600}
             for n in (2, 16, 128)}
    out = {"runs_per_s": tput, "ratio_2_vs_1": tput[2] / tput[1], "ratio_per_round": ratio_rounds,
           "per_run_s": per_run, "per_run_by_controller_s": by_ctrl, "loads": loads, "rounds": res,
           "efficiency_2": efficiency, "study_100k": table}
    print(f"   2 vs 1 CPUs: {out['ratio_2_vs_1']:.2f}× (rounds {', '.join(f'{x:.2f}' for x in ratio_rounds)}); CPU per run "
          f"{per_run * 1e3:.0f} ms (" + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in by_ctrl.items()) + " ms)")
    for n, row in table.items():
        print(f"   100,000 runs on {n:>3} cores: {row['ideal_h']:.2f} h at the measured per-run cost, "
              f"{row['at_measured_efficiency_h']:.2f} h at the measured 2-worker efficiency ({efficiency:.0%})", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="source tree before the change")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--sections", default="summary,expand,driver,ray")
    ap.add_argument("--callgrind", action="store_true")
    ap.add_argument("--big-points", action="store_true", help="also the 10⁶-run grid (10⁵ specs)")
    ap.add_argument("--driver-seeds", type=int, default=834, help="12 × this runs in the driver check")
    ap.add_argument("--ray-seeds", type=int, default=10)
    ap.add_argument("--ray-rounds", type=int, default=4)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    trees = {"before": args.baseline.resolve(), "after": ROOT}
    sections = args.sections.split(",")
    t0 = time.time()
    out: dict[str, Any] = {"started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(t0)), "load_start": load(),
                           "baseline": str(args.baseline), "cores": os.cpu_count()}
    if "summary" in sections:
        out["summary"] = section_summary(trees, args.rounds, args.repeat, args.callgrind)
    if "expand" in sections:
        out["expand"] = section_expand(trees, args.big_points)
    if "driver" in sections:
        out["driver"] = section_driver(trees, args.driver_seeds)
    if "ray" in sections:
        out["ray"] = section_ray(ROOT, args.ray_seeds, args.ray_rounds)
    out["minutes"] = (time.time() - t0) / 60
    out["load_end"] = load()
    print(f"done in {out['minutes']:.1f} min; load {out['load_start']} → {out['load_end']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
