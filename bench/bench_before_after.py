"""The whole run before and after a change, in one run: bench_run.py on two source trees.

    git archive <commit> | tar -x -C /tmp/trapctl-before      # e.g. the last format-1 writer
    python bench/bench_before_after.py --baseline /tmp/trapctl-before [--rounds 5] [--repeat 3]

Each round runs this tree's ``bench_run.py --repeat R --no-profile`` in a fresh child process
twice, once with ``PYTHONPATH`` at the baseline tree and once at this tree, in alternating
order, so drift in the machine's load hits both alike. Per plant it reports the
median over rounds of each child's median run time (real-time factor), and the run.mcap bytes
per sample, before and after, with their ratios (and the run's CPU time, which a shared
machine's load inflates less than the wall time; the goals are on the wall time); then the goals of issues 13 and 16:
≥ 2,000× kinematic, ≥ 1,200× pioneer3at (after), bytes per sample not larger than before.
Both trees run in this venv (the baseline needs only what it needed then: mcap, zstandard).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import ROOT, Goal, at_least, at_most, machine, print_goals, write_json  # noqa: E402

PLANTS = ("kinematic", "pioneer3at")
GOALS = {"kinematic": 2000.0, "pioneer3at": 1200.0}


def one(src: Path, repeat: int, spec: str | None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        cmd = [sys.executable, str(ROOT / "bench" / "bench_run.py"), "--repeat", str(repeat), "--no-profile",
               "--json", str(out)] + (["--spec", spec] if spec else [])
        env = {**os.environ, "PYTHONPATH": str(src)}
        p = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if p.returncode != 0:
            raise SystemExit(f"bench_run.py failed on {src}:\n{p.stderr[-3000:]}")
        return json.loads(out.read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="source tree of the 'before' trapctl")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3, help="repeats inside each child (its median is taken)")
    ap.add_argument("--spec", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if not (args.baseline / "trapctl" / "__init__.py").is_file():
        raise SystemExit(f"--baseline {args.baseline}: no trapctl/ source there (git archive <commit> | tar -x -C DIR)")
    sides = {"before": args.baseline.resolve(), "after": ROOT}
    runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    for r in range(args.rounds):
        order = ("before", "after") if r % 2 == 0 else ("after", "before")
        for side in order:
            runs[side].append(one(sides[side], args.repeat, args.spec))
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
    sim_s = runs["after"][0]["simulated_s"]
    out: dict[str, Any] = {"machine": machine(), "rounds": args.rounds, "repeat": args.repeat, "simulated_s": sim_s,
                           "baseline": str(sides["before"]), "plants": {}}
    print(f"{sim_s:g} s simulated, C1; {args.rounds} rounds x {args.repeat} repeats, interleaved; "
          f"load {out['machine']['load_average']}")
    print(f"{'plant':11} {'figure':28} {'before':>12} {'after':>12} {'after/before':>13}")
    goals: list[Goal] = []
    for plant in PLANTS:
        fig: dict[str, dict[str, float]] = {}
        for side in sides:
            run_s = statistics.median(d["times"][plant]["run"]["median"] for d in runs[side])
            write_s = statistics.median(d["times"][plant]["write"]["median"] for d in runs[side])
            cpu_s = statistics.median(d["times"][plant]["run_cpu"]["median"] for d in runs[side])
            fig[side] = {"run_s": run_s, "rtf": sim_s / run_s, "write_s": write_s,
                         "run_cpu_s": cpu_s, "rtf_cpu": sim_s / cpu_s}
        for side in sides:
            fig[side]["bytes_per_sample"] = statistics.median(d["log"]["file_bytes_per_sample"] for d in runs[side])
            fig[side]["messages_per_sample"] = runs[side][0]["log"]["messages_per_sample"]
        out["plants"][plant] = fig
        b, a = fig["before"], fig["after"]
        print(f"{plant:11} {'run, real-time factor':28} {b['rtf']:11.0f}× {a['rtf']:11.0f}× {a['rtf'] / b['rtf']:12.2f}×")
        print(f"{'':11} {'run, ms':28} {b['run_s'] * 1e3:12.2f} {a['run_s'] * 1e3:12.2f} {a['run_s'] / b['run_s']:13.2f}")
        print(f"{'':11} {'run, CPU-time factor':28} {b['rtf_cpu']:11.0f}× {a['rtf_cpu']:11.0f}× "
              f"{a['rtf_cpu'] / b['rtf_cpu']:12.2f}×")
        print(f"{'':11} {'write_run only, ms':28} {b['write_s'] * 1e3:12.2f} {a['write_s'] * 1e3:12.2f} "
              f"{a['write_s'] / b['write_s']:13.2f}")
        goals.append(at_least(f"real-time factor after, C1 {plant}, run with MCAP log (median)", a["rtf"], GOALS[plant], "×",
                              f"before {b['rtf']:.0f}×"))
    k = out["plants"]["kinematic"]
    print(f"{'kinematic':11} {'run.mcap bytes/sample':28} {k['before']['bytes_per_sample']:12.1f} "
          f"{k['after']['bytes_per_sample']:12.1f} {k['after']['bytes_per_sample'] / k['before']['bytes_per_sample']:13.2f}")
    print(f"{'':11} {'messages/sample':28} {k['before']['messages_per_sample']:12.2f} {k['after']['messages_per_sample']:12.2f}")
    goals.append(at_most("run.mcap bytes per sample after (kinematic, 90 s)", k["after"]["bytes_per_sample"],
                         k["before"]["bytes_per_sample"], " B", "larger than before"))
    out["goals"] = goals
    print()
    print_goals(goals)
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
