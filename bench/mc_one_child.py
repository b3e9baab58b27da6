"""Child of bench_mc.py: the summary-only run of the 90 s C1 circle (kinematic) in this process.

    python bench/mc_one_child.py REPEAT CONFIGS_DIR [--count K]

Times ``run_one`` (validate the spec JSON, simulate, build the summary; no MCAP: what a sweep
worker does per run) and ``simulate`` alone, interleaved, after one warm-up of each, and prints
one JSON line. The trapctl imported is whatever ``PYTHONPATH`` puts first (bench_mc.py points
it at the tree before the change, or at this one). ``--count K``: run ``run_one`` K times and
time nothing (for ``valgrind --tool=callgrind``, which counts instructions: two counts, K and
K + 10, give the instructions of ten runs without the start-up).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("repeat", type=int)
    ap.add_argument("configs", type=Path)
    ap.add_argument("--count", type=int, default=None)
    args = ap.parse_args()
    import trapctl
    from trapctl.closedloop import simulate
    from trapctl.spec import load_spec
    from trapctl.sweep.executors import run_one
    from trapctl.sweep.expand import canonical_json

    exp = load_spec(args.configs / "circle.yaml", ["robot={model: kinematic}"])
    text = canonical_json(exp.model_dump(mode="json"))
    if args.count is not None:
        for _ in range(args.count):
            assert run_one(text)["status"] == "ok"
        return
    first = run_one(text)
    simulate(exp)
    sim, one = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        simulate(exp)
        sim.append(time.perf_counter() - t)
        t = time.perf_counter()
        r = run_one(text)
        one.append(time.perf_counter() - t)
        assert r["status"] == "ok"
    print(json.dumps({
        "tree": str(Path(trapctl.__file__).parent.parent),
        "simulated_s": exp.duration,
        "run_one_s": one, "simulate_s": sim,
        "run_one_median_s": statistics.median(one), "run_one_best_s": min(one),
        "simulate_median_s": statistics.median(sim), "simulate_best_s": min(sim),
        "summary": first["summary"],
    }))


if __name__ == "__main__":
    main()
