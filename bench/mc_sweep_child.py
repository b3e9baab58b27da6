"""Child of bench_mc.py: run one real sweep through the library and report it.

    python bench/mc_sweep_child.py SEEDS DURATION EXECUTOR WORKERS OUT CONFIGS_DIR [--warm N]

The noise study (configs/sweeps/noise.yaml: the eight, pioneer3at with odometry noise and a
delay of 0 or 2 samples, six controllers) with ``SEEDS`` replicas per point (12 × SEEDS runs)
of ``DURATION`` s each. ``EXECUTOR`` local or ray (Ray started first, with ``WORKERS`` CPUs,
its start-up timed apart; with ``--warm N`` a sweep of N seeds warms its workers first).
Prints one JSON line: expansion and sweep wall time, runs/s, the workers' mean wall time per
run (timing.jsonl), the driver's CPU time and its peak RSS (VmHWM; the workers are other
processes), and the sweep's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import time
from pathlib import Path


def vm(key: str) -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key + ":")) / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("seeds", type=int)
    ap.add_argument("duration", type=float)
    ap.add_argument("executor")
    ap.add_argument("workers", type=int)
    ap.add_argument("out", type=Path)
    ap.add_argument("configs", type=Path)
    ap.add_argument("--warm", type=int, default=0)
    ap.add_argument("--analyse", action="store_true")
    args = ap.parse_args()
    import yaml

    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.runner import run_sweep

    args.out.mkdir(parents=True, exist_ok=True)
    doc = yaml.safe_load((args.configs / "sweeps" / "noise.yaml").read_text())
    doc["base"] = str((args.configs / "eight.yaml").resolve())
    doc["grid"]["duration"] = [args.duration]

    def sweep_file(seeds: int, name: str) -> Path:
        path = args.out / f"{name}.yaml"
        path.write_text(yaml.safe_dump({**doc, "name": name, "seeds": seeds}, sort_keys=False))
        return path

    ray_start = None
    if args.executor == "ray":
        import ray

        t = time.perf_counter()
        ray.init(address="local", num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
        ray_start = time.perf_counter() - t
    if args.warm:
        path = sweep_file(args.warm, "warm")
        sweep, base = load_sweep(path)
        run_sweep(expand(sweep, base, str(path)), args.out / "warm-out", executor=args.executor,
                  workers=args.workers, analyse=False)
    path = sweep_file(args.seeds, "mc")
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    sweep, base = load_sweep(path)
    exp = expand(sweep, base, str(path))
    t1 = time.perf_counter()
    result = run_sweep(exp, args.out / "mc-out", executor=args.executor, workers=args.workers,
                       analyse=args.analyse)
    t2 = time.perf_counter()
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    load1 = os.getloadavg()
    lines = (args.out / "mc-out" / "timing.jsonl").read_text().splitlines()
    walls = [json.loads(line)["wall_s"] for line in lines]
    cpus = [json.loads(line)["cpu_s"] for line in lines if "cpu_s" in line]
    by_ctrl: dict[str, list[float]] = {}
    for line in lines:
        rec = json.loads(line)
        rid = rec["run_id"]
        ctrl = json.loads((args.out / "mc-out" / "runs" / f"{rid}.json").read_text())["controller"]
        by_ctrl.setdefault(ctrl, []).append(rec.get("cpu_s", rec["wall_s"]))
    print(json.dumps({
        "executor": args.executor, "workers": args.workers, "runs": result.total, "failed": result.failed,
        "duration_s": args.duration, "expand_s": t1 - t0, "sweep_s": t2 - t1, "runs_per_s": result.total / (t2 - t1),
        "ray_start_s": ray_start, "worker_wall_per_run_s": sum(walls) / len(walls),
        "worker_cpu_per_run_s": sum(cpus) / len(cpus) if cpus else None,
        "worker_cpu_per_run_by_controller_s": {k: sum(v) / len(v) for k, v in by_ctrl.items()},
        "driver_cpu_s": cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime,
        "driver_peak_rss_mb": vm("VmHWM"), "load_before": load0, "load_after": load1,
    }))
    if args.executor == "ray":
        import ray

        ray.shutdown()
    shutil.rmtree(args.out, ignore_errors=True)


if __name__ == "__main__":
    main()
