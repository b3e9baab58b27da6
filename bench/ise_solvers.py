"""The paper scenarios' figures under both C1 solvers: ISE, infeasible samples, solver failures.

    python bench/ise_solvers.py [--json out.json]

Runs configs/*.yaml × {kinematic, pioneer3at} × {exact, slsqp} (90 s each, as in the configs)
and prints one Markdown row per run: the numbers issue 10 asks to compare before and after a
change to trapctl/gains.py (save the JSON of both and compare).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from trapctl.closedloop import simulate
from trapctl.metrics import compute_metrics
from trapctl.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()
    out: dict[str, dict[str, float | int]] = {}
    print("| scenario | plant | solver | ISE m²·s | infeasible | solver failures |")
    print("|---|---|---|---|---|---|")
    for cfg in sorted((ROOT / "configs").glob("*.yaml")):
        for model in ("kinematic", "pioneer3at"):
            for solver in ("exact", "slsqp"):
                d = load_spec(cfg).model_dump()
                if d["robot"]["model"] != model:
                    d["robot"] = {"model": model, "initial_pose": d["robot"]["initial_pose"]}
                d["controller"]["solver"] = solver
                m = compute_metrics(simulate(parse_spec(d)))
                key = f"{cfg.stem}/{model}/{solver}"
                out[key] = {"ise": m["ise"], "infeasible": m["infeasible_samples"],
                            "solver_failures": m["solver_failures"]}
                print(f"| {cfg.stem} | {model} | {solver} | {m['ise']!r} | {m['infeasible_samples']} | "
                      f"{m['solver_failures']} |", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
