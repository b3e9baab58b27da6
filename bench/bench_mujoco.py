"""Benchmark 8: the physics plant (robot.model: mujoco) — real-time factor of a 90 s run.

    python bench/bench_mujoco.py [--spec configs/circle.yaml] [--repeat 5] [--json out.json]

The spec's scenario with C1 on the ``mujoco`` plant (its defaults: RK4, 10 ms steps), beside
the same run on ``pioneer3at`` as the baseline, interleaved so the machine's load hits both:

- whole process: ``trapctl run SPEC --set robot.model=… --out TMP`` as a subprocess (the
  interpreter's start-up, the imports, the run, the folder and its MCAP log);
- in process (warm): :func:`trapctl.runs.run_experiment` (simulate and write the run folder),
  :func:`trapctl.closedloop.simulate` alone, and the plant alone (900 steps of a constant
  command, with its per-sample physics state).

Real-time factor = simulated seconds / wall seconds (median of the repeats); the process's CPU
seconds too, since on a shared machine the wall time also counts the time other jobs held the
cores. The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import BIN, CONFIGS, at_least, load_average, machine, print_goals, stats, timed, write_json  # noqa: E402

from trapctl.closedloop import plant_of, simulate  # noqa: E402
from trapctl.runs import run_experiment  # noqa: E402
from trapctl.spec import Experiment, load_spec  # noqa: E402

PLANTS = ("mujoco", "pioneer3at")
GOAL = 100.0  # real-time factor of a 90 s mujoco run


def experiments(spec: Path) -> dict[str, Experiment]:
    return {p: load_spec(spec, [f"robot.model={p}", 'controller={"variant": "c1"}']) for p in PLANTS}


def plant_alone(exp: Experiment) -> None:
    plant = plant_of(exp, np.random.default_rng(exp.seed))
    state = getattr(plant, "physics_state", None)
    for _ in range(exp.n_samples):
        plant.step(0.3, 0.2)
        if state is not None:
            state()


def measure(spec: Path, exps: dict[str, Experiment], repeat: int, tmp: Path) -> dict[str, Any]:
    wall: dict[str, dict[str, list[float]]] = {p: defaultdict(list) for p in PLANTS}
    for plant, exp in exps.items():  # warm-up: the lazy imports (mujoco, mcap, yaml)
        run_experiment(exp, out=tmp / f"warm-{plant}")
    for r in range(repeat):
        for plant, exp in exps.items():
            cmd = [str(BIN / "trapctl"), "run", str(spec), "--set", f"robot.model={plant}", "--set",
                   'controller={"variant": "c1"}', "--out", str(tmp / f"proc-{r}-{plant}")]
            t, proc = timed(lambda: subprocess.run(cmd, capture_output=True, text=True))
            if proc.returncode != 0:
                raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
            wall[plant]["process"].append(t)
            cpu0 = time.process_time()
            t, _ = timed(lambda: run_experiment(exp, out=tmp / f"{r}-{plant}"))
            wall[plant]["run"].append(t)
            wall[plant]["run_cpu"].append(time.process_time() - cpu0)
            t, _ = timed(lambda: simulate(exp))
            wall[plant]["simulate"].append(t)
            t, _ = timed(lambda: plant_alone(exp))
            wall[plant]["plant"].append(t)
    return {p: {k: stats(v) for k, v in by.items()} for p, by in wall.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", type=Path, default=CONFIGS / "circle.yaml")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    exps = experiments(args.spec)
    duration = exps["mujoco"].duration
    load_before = load_average()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = measure(args.spec, exps, args.repeat, Path(tmp))
    load_after = load_average()
    print(f"{args.spec.name}, C1, {duration:g} s simulated, {exps['mujoco'].n_samples + 1} samples, "
          f"{args.repeat} interleaved repeats, {time.perf_counter() - t0:.0f} s")
    print(f"load average before {load_before}, after {load_after}")
    print()
    print("| plant | whole process | RTF | run in process | RTF | RTF (CPU s) | simulate only | RTF | plant only | RTF |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for p in PLANTS:
        s = res[p]
        cells = [p]
        for key in ("process", "run"):
            med = s[key]["median"]
            cells += [f"{med:.3f} s", f"**{duration / med:.0f}×**" if p == "mujoco" else f"{duration / med:.0f}×"]
            if key == "run":
                cells.append(f"{duration / s['run_cpu']['median']:.0f}×")
        for key in ("simulate", "plant"):
            med = s[key]["median"]
            cells += [f"{med:.3f} s", f"{duration / med:.0f}×"]
        print("| " + " | ".join(cells) + " |")
    mj = res["mujoco"]
    ratio = mj["run"]["median"] / res["pioneer3at"]["run"]["median"]
    print()
    print(f"mujoco / pioneer3at, run in process: {ratio:.1f}× the time")
    goals = [
        at_least("real-time factor, C1 mujoco, 90 s run in process (median)", duration / mj["run"]["median"], GOAL,
                 "×", note="the machine's load; see the CPU-seconds column"),
        at_least("real-time factor, C1 mujoco, 90 s run as a whole process (median)",
                 duration / mj["process"]["median"], GOAL, "×", note="the machine's load and start-up"),
    ]
    print_goals(goals)
    write_json(args.json, {"machine": machine(), "load_before": load_before, "load_after": load_after,
                           "duration_s": duration, "results": res, "goals": goals})


if __name__ == "__main__":
    main()
