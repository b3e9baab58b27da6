"""Sweep benchmarks (issue 11), every ratio measured side by side in one run.

    python bench/bench_sweep.py [--repeat 7] [--runs 1000] [--big 10000] [--no-ray] [--json out.json]

1. Summary-only run: ``run_one`` (validate the spec JSON, simulate, build_summary; no MCAP)
   against ``simulate`` alone on the 90 s C1 circle (configs/circle.yaml, kinematic plant: the
   closed loop that bench_run.py times at ~8,800× real time), interleaved in this warm process.
2. The sweep's own overhead per run: the marginal wall time per run of a whole 1-worker sweep
   (``(T(N) − T(N/10)) / (0.9·N)``: the pool start-up cancels) against ``simulate`` alone.
3. Throughput (runs/s) of the same N-run sweep: local 1 worker, local 2 workers, Ray with 2
   CPUs (started beforehand and, separately, with its start-up counted).
4. Driver peak RSS of a 10,000-run sweep of short (1 s) runs, in a child process that runs
   the sweep through the library and reports its own VmHWM (the workers are not counted; they
   are separate processes).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from benchlib import CONFIGS, at_least, at_most, load_average, machine, print_goals, write_json  # noqa: E402


def circle_sweep(tmp: Path, runs: int, name: str = "bench", duration: float = 90.0) -> Path:
    """A sweep of ``runs`` runs of the C1 circle (kinematic), varying W_max slightly so every
    run is distinct (its id differs) while the cost stays that of the base run."""
    import yaml

    doc = {
        "name": name,
        "base": str(CONFIGS / "circle.yaml"),
        "grid": {"limits.w_max": [round(0.5 + 1e-6 * i, 9) for i in range(runs)],
                 "robot": [{"model": "kinematic", "initial_pose": [0.0, 0.0, 0.0]}],
                 "duration": [duration]},
    }
    path = tmp / f"{name}-{runs}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def expansion(path: Path) -> Any:
    from trapctl.sweep.expand import expand, load_sweep

    sweep, base = load_sweep(path)
    return expand(sweep, base, str(path))


CPU: dict[str, list[float]] = {}  # CPU seconds per run of the local sweeps (workers + driver)
SIM: dict[str, list[float]] = {}  # mean closed-loop time per run inside the workers (timing.jsonl)


def timed_sweep(path: Path, out: Path, tag: str = "", **kwargs: Any) -> float:
    import resource

    from trapctl.sweep.runner import run_sweep

    exp = expansion(path)
    r0c, r0s = resource.getrusage(resource.RUSAGE_CHILDREN), resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    result = run_sweep(exp, out, analyse=False, **kwargs)
    wall = time.perf_counter() - t0
    r1c, r1s = resource.getrusage(resource.RUSAGE_CHILDREN), resource.getrusage(resource.RUSAGE_SELF)
    assert result.complete and result.failed == 0, result
    if tag:
        sims = [json.loads(line)["simulate_s"] for line in (out / "timing.jsonl").read_text().splitlines()]
        SIM.setdefault(tag, []).append(sum(sims) / len(sims))
        if kwargs.get("executor", "local") == "local":  # the pool's workers are our children
            cpu = (r1c.ru_utime + r1c.ru_stime - r0c.ru_utime - r0c.ru_stime
                   + r1s.ru_utime + r1s.ru_stime - r0s.ru_utime - r0s.ru_stime)
            CPU.setdefault(tag, []).append(cpu / result.total)
    return wall


def bench_single(repeat: int) -> dict[str, Any]:
    from trapctl.closedloop import simulate
    from trapctl.spec import load_spec
    from trapctl.sweep.executors import run_one
    from trapctl.sweep.expand import canonical_json

    exp = load_spec(CONFIGS / "circle.yaml", ["robot={model: kinematic}"])
    text = canonical_json(exp.model_dump(mode="json"))
    simulate(exp)
    run_one(text)  # warm both
    sim, one = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        simulate(exp)
        sim.append(time.perf_counter() - t)
        t = time.perf_counter()
        r = run_one(text)
        one.append(time.perf_counter() - t)
        assert r["status"] == "ok"
    s, o = statistics.median(sim), statistics.median(one)
    # Best of the interleaved repeats for the ratio: the load of a shared machine only adds.
    return {"simulated_s": exp.duration, "simulate_median_s": s, "run_one_median_s": o,
            "rtf_simulate": exp.duration / s, "rtf_run_one": exp.duration / o, "run_one_overhead_median": o / s - 1,
            "simulate_best_s": min(sim), "run_one_best_s": min(one),
            "rtf_run_one_best": exp.duration / min(one), "run_one_overhead": min(one) / min(sim) - 1}


BIG_CHILD = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    import yaml
    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.runner import run_sweep

    tmp = Path(sys.argv[1]); n = int(sys.argv[2]); a = 100; b = n // 2 // a
    doc = {"name": "big", "base": sys.argv[3], "controllers": ["c1", "c2"],
           "grid": {"limits.v_max": [round(0.4 + 0.002 * i, 6) for i in range(b)],
                    "limits.w_max": [round(0.3 + 0.004 * i, 6) for i in range(a)],
                    "duration": [1.0], "robot": [{"model": "kinematic"}]}}
    path = tmp / "big.yaml"
    path.write_text(yaml.safe_dump(doc))
    t0 = time.perf_counter()
    sweep, base = load_sweep(path)
    exp = expand(sweep, base, str(path))
    t1 = time.perf_counter()
    result = run_sweep(exp, tmp / "out", workers=2)
    t2 = time.perf_counter()
    hwm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
    print(json.dumps({"runs": result.total, "failed": result.failed, "expand_s": t1 - t0,
                      "sweep_s": t2 - t1, "peak_rss_mb": hwm / 1024, "files": len(result.files)}))
    """
)


def bench_big(n: int, tmp: Path) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-c", BIG_CHILD, str(tmp), str(n), str(CONFIGS / "circle.yaml")],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"10,000-run sweep failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--runs", type=int, default=1000, help="runs of the throughput sweeps")
    ap.add_argument("--big", type=int, default=10_000, help="runs of the RSS sweep (0: skip)")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    loads = [load_average()]
    single = bench_single(args.repeat)
    print(f"1. 90 s C1 circle (kinematic), median [best] of {args.repeat}: simulate alone "
          f"{single['simulate_median_s'] * 1e3:.2f} [{single['simulate_best_s'] * 1e3:.2f}] ms, summary-only run "
          f"{single['run_one_median_s'] * 1e3:.2f} [{single['run_one_best_s'] * 1e3:.2f}] ms; RTF "
          f"{single['rtf_run_one']:.0f}× [{single['rtf_run_one_best']:.0f}×]; overhead "
          f"{single['run_one_overhead_median']:+.1%} [{single['run_one_overhead']:+.1%}]", flush=True)
    out: dict[str, Any] = {"machine": machine(), "single": single}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as t:
        tmp = Path(t)
        n, small = args.runs, max(10, args.runs // 10)
        big_path, small_path = circle_sweep(tmp, n), circle_sweep(tmp, small, "small")
        execs = {"local1": {"workers": 1}, "local2": {"workers": 2}}
        ray = None
        if not args.no_ray:
            import ray as ray_mod

            t0 = time.perf_counter()
            ray_mod.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
            ray_start = time.perf_counter() - t0
            ray = ray_mod
            execs["ray"] = {"executor": "ray", "workers": 2}
            # Ray's workers stay up between sweeps (a local pool is started per sweep): warm
            # them once, and count the pool start-up out of both by the marginal figures.
            timed_sweep(small_path, tmp / "ray-warm", executor="ray", workers=2)
        walls: dict[str, list[float]] = {f"{k}{suffix}": [] for k in execs for suffix in ("", "_small")}
        rounds = 2
        for k in range(rounds):  # interleaved, so the machine's load hits every executor alike
            for name, kw in execs.items():
                walls[f"{name}_small"].append(timed_sweep(small_path, tmp / f"{name}-s{k}", **kw))
                walls[name].append(timed_sweep(big_path, tmp / f"{name}-{k}", tag=name, **kw))
            loads.append(load_average())
            print(f"   round {k + 1}: " + ", ".join(f"{key} {v[-1]:.2f} s" for key, v in walls.items() if v), flush=True)
        identical = len({(tmp / f"{name}-0" / "results.csv").read_bytes() for name in execs}) == 1
        if ray is not None:
            ray.shutdown()
        med = {k: statistics.median(v) for k, v in walls.items() if v}
        marginal = (med["local1"] - med["local1_small"]) / (n - small)
        tput = {k: n / med[k] for k in execs}
        tput_marginal = {k: (n - small) / (med[k] - med[f"{k}_small"]) for k in execs}
        sim1 = statistics.median(SIM["local1"])
        cpu = {k: statistics.median(v) for k, v in CPU.items()}
        sweep = {"runs": n, "small_runs": small, "walls_s": walls, "median_s": med, "marginal_per_run_s": marginal,
                 "closed_loop_per_run_in_worker_s": sim1,
                 "sweep_overhead": marginal / sim1 - 1,
                 "cpu_per_run_s": cpu,
                 "cpu_efficiency_2_vs_1": cpu["local1"] / cpu["local2"],
                 "throughput_runs_per_s": tput, "marginal_throughput_runs_per_s": tput_marginal,
                 "speedup_2_vs_1": tput["local2"] / tput["local1"],
                 "speedup_2_vs_1_marginal": tput_marginal["local2"] / tput_marginal["local1"],
                 "identical_results_csv": identical}
        if ray is not None:
            sweep["ray_start_s"] = ray_start
            sweep["ray_vs_local2"] = tput["ray"] / tput["local2"]
            sweep["ray_vs_local2_marginal"] = tput_marginal["ray"] / tput_marginal["local2"]
            sweep["ray_with_start_vs_local2"] = (n / (med["ray"] + ray_start)) / tput["local2"]
        out["sweep"] = sweep
        print(f"2. 1-worker sweep: marginal wall per run {marginal * 1e3:.2f} ms against {sim1 * 1e3:.2f} ms of "
              f"closed loop per run inside the worker (timing.jsonl, same sweep): overhead "
              f"{sweep['sweep_overhead']:+.1%}; CPU per run (workers + driver): "
              + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in cpu.items())
              + f" (2 workers spend {1 / sweep['cpu_efficiency_2_vs_1']:.2f}× the CPU per run of 1)")
        print(f"3. {n}-run sweep, whole (pool start-up included): "
              + ", ".join(f"{k} {v:.1f} runs/s" for k, v in tput.items())
              + f"; marginal (start-up out): " + ", ".join(f"{k} {v:.1f}" for k, v in tput_marginal.items())
              + f"; 2 vs 1 workers {sweep['speedup_2_vs_1']:.2f}× whole, {sweep['speedup_2_vs_1_marginal']:.2f}× marginal"
              + (f"; Ray/local(2) {sweep['ray_vs_local2']:.2f} whole, {sweep['ray_vs_local2_marginal']:.2f} marginal, "
                 f"{sweep['ray_with_start_vs_local2']:.2f} with Ray's {ray_start:.1f} s start-up" if ray is not None else "")
              + f"; results.csv identical: {identical}", flush=True)
        if args.big:
            big = bench_big(args.big, tmp)
            out["big"] = big
            print(f"4. {big['runs']}-run sweep (1 s runs, 2 workers): {big['sweep_s']:.1f} s, expansion "
                  f"{big['expand_s']:.2f} s, driver peak RSS {big['peak_rss_mb']:.0f} MB", flush=True)
    loads.append(load_average())
    out["load_average"] = loads
    goals = [
        at_least("summary-only 90 s C1 circle, real-time factor (median)", single["rtf_run_one"], 5000, "×",
                 note="shared machine: see the best figure and the load"),
        at_least("summary-only 90 s C1 circle, real-time factor (best)", single["rtf_run_one_best"], 5000, "×"),
        at_most("summary-only run vs closed loop alone (overhead, best of each)",
                100 * single["run_one_overhead"], 15, " %"),
        at_most("sweep overhead per run (1 worker, marginal)", 100 * out["sweep"]["sweep_overhead"], 15, " %"),
        at_least("2 workers vs 1, throughput of the whole sweep", out["sweep"]["speedup_2_vs_1"], 1.8, "×",
                 note="2 cores shared with other agents (see the load averages)"),
        at_least("2 workers vs 1, marginal throughput", out["sweep"]["speedup_2_vs_1_marginal"], 1.8, "×",
                 note="2 cores shared with other agents (see the load averages)"),
    ]
    if "ray_vs_local2" in out["sweep"]:
        goals.append(at_least("Ray vs local (2 workers), whole sweep, Ray started before",
                              out["sweep"]["ray_vs_local2"], 0.75, "×"))
        goals.append(at_least("Ray vs local (2 workers), marginal throughput",
                              out["sweep"]["ray_vs_local2_marginal"], 0.75, "×"))
    if "big" in out:
        goals.append(at_most("driver peak RSS, 10,000-run sweep", out["big"]["peak_rss_mb"], 400, " MB"))
    out["goals"] = goals
    print(f"load averages: {loads}")
    print_goals(goals)
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
