"""Child of bench_mc.py: expand one sweep of ``runs`` runs and report its time and memory.

    python bench/mc_expand_child.py SHAPE RUNS CONFIGS_DIR

SHAPE: ``replicas`` (the noise study: 2 points × 6 controllers, seeds = RUNS / 12) or
``points`` (a grid of RUNS / 20 points × 2 controllers × 10 seeds; at most 100,000 specs).
Prints one JSON line: expansion wall time (load_sweep + expand, and a walk over every run's id
and spec text, as the driver's hand-out does), the process's peak RSS (VmHWM) and its RSS
before the expansion.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path


def rss_kb(key: str) -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key + ":"))


def main() -> None:
    shape, runs, configs = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3]).resolve()
    import yaml

    from trapctl.sweep.expand import expand, load_sweep

    tmp = Path(tempfile.mkdtemp(prefix="bench-mc-"))
    if shape == "replicas":
        doc = {
            "name": "noise-big",
            "base": str(configs / "eight.yaml"),
            "controllers": ["c1", "c2", "c3", "c4", "euler", "tanh"],
            "grid": {
                "robot.noise": [{"position_std": 0.01, "heading_std": 0.02}],
                "robot.delay_samples": [0, 2],
            },
            "seeds": runs // 12,
            "seed": 2026,
        }
    else:
        n_points = runs // 20
        a = 100
        doc = {
            "name": "grid-big",
            "base": str(configs / "circle.yaml"),
            "controllers": ["c1", "c2"],
            "grid": {
                "limits.v_max": [round(0.4 + 1e-5 * i, 9) for i in range(n_points // a)],
                "limits.w_max": [round(0.3 + 0.004 * i, 6) for i in range(a)],
                "robot": [{"model": "kinematic"}],
            },
            "seeds": 10,
        }
    path = tmp / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    rss0 = rss_kb("VmRSS")
    t0 = time.perf_counter()
    sweep, base = load_sweep(path)
    exp = expand(sweep, base, str(path))
    t1 = time.perf_counter()
    n = 0
    size = 0
    for run in exp.runs:  # what the driver does with every run: its id and its spec text
        size += len(exp.spec_json(run)) + len(run.run_id)
        n += 1
    t2 = time.perf_counter()
    print(
        json.dumps(
            {
                "shape": shape,
                "runs": n,
                "specs": len(exp.points) * len(exp.controllers),
                "expand_s": t1 - t0,
                "walk_s": t2 - t1,
                "rss_before_mb": rss0 / 1024,
                "peak_rss_mb": rss_kb("VmHWM") / 1024,
            }
        )
    )


if __name__ == "__main__":
    main()
