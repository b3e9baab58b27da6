"""Benchmark: a trajectory file of 100,000 rows — `trapctl validate` and `trapctl run`, whole process.

    python bench/bench_csv.py [--rows 100000] [--duration 900] [--repeat 3] [--json out.json]

Writes the built-in eight (configs/eight.yaml's lemniscate) as ``t,x,y`` rows at seeded
irregular times (steps 0.05-0.15 s, so 100,000 rows span ~10,000 s) into a temporary folder,
then times, as child processes of the venv's console script, interleaved round by round:

- ``trapctl validate csv.yaml`` against ``trapctl validate eight.yaml`` (the same spec with
  the built-in eight: the baseline, measured in the same rounds);
- ``trapctl run csv.yaml`` against ``trapctl run eight.yaml`` (C1, kinematic robot,
  ``--duration`` simulated seconds, run folder and MCAP log written).

Each child's wall time and its own peak RSS (``os.wait4``: Linux ru_maxrss, KiB); medians of
``--repeat`` rounds after one unmeasured round. In this process, with tracemalloc: the peak of
Python allocations while validating the file, against the bytes of the spline it keeps (the
file is streamed: its parsed columns are the one copy besides the spline).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import BIN, ROOT, machine, write_json  # noqa: E402


def write_csv(path: Path, rows: int, seed: int = 2026) -> float:
    import numpy as np

    from trapctl.reference import reference_at
    from trapctl.spec import EightTrajectory

    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.15, size=rows - 1))])
    x, y, *_ = reference_at(EightTrajectory(), t)
    with open(path, "w") as f:
        f.write("# bench/bench_csv.py: the built-in eight at irregular times\nt,x,y\n")
        for a, b, c in zip(t.tolist(), x.tolist(), y.tolist()):
            f.write(f"{a:.6f},{b:.9f},{c:.9f}\n")
    return float(t[-1])


SPEC = """name: {name}
duration: {duration}
trajectory: {trajectory}
controller: {{variant: c1}}
robot: {{model: kinematic}}
"""


def child(cmd: list[str], cwd: Path) -> dict[str, float]:
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err}")
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024}


def in_process_memory(spec: Path) -> dict[str, float]:
    from trapctl.spec import load_spec

    load_spec(spec)  # imports (scipy.interpolate, numpy) outside the measurement
    tracemalloc.start()
    t0 = time.perf_counter()
    exp = load_spec(spec)
    seconds = time.perf_counter() - t0
    _now, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    sp = exp.trajectory.path.spline  # type: ignore[union-attr]
    kept = sp.c.nbytes + sp.x.nbytes + exp.trajectory.path.knot_heading.nbytes  # type: ignore[union-attr]
    return {"validate_in_process_s": seconds, "peak_alloc_mb": peak / 2**20, "spline_mb": kept / 2**20}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--duration", type=float, default=900.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-csv-"))
    try:
        span = write_csv(tmp / "path.csv", args.rows)
        size = (tmp / "path.csv").stat().st_size
        (tmp / "csv.yaml").write_text(
            SPEC.format(name="csv", duration=args.duration, trajectory="{type: csv, file: path.csv}")
        )
        (tmp / "eight.yaml").write_text(SPEC.format(name="eight", duration=args.duration, trajectory="{type: eight}"))
        trapctl = str(BIN / "trapctl")
        cmds = {
            "validate eight (built-in)": [trapctl, "validate", "eight.yaml"],
            f"validate csv ({args.rows} rows)": [trapctl, "validate", "csv.yaml"],
            "run eight (built-in)": [trapctl, "run", "eight.yaml", "-q", "--out", "out-eight", "--force"],
            f"run csv ({args.rows} rows)": [trapctl, "run", "csv.yaml", "-q", "--out", "out-csv", "--force"],
        }
        rows: dict[str, list[dict[str, float]]] = {name: [] for name in cmds}
        for name, cmd in cmds.items():  # unmeasured: disk cache, .pyc files
            child(cmd, tmp)
        for _ in range(args.repeat):
            for name, cmd in cmds.items():
                rows[name].append(child(cmd, tmp))
        memory = in_process_memory(tmp / "csv.yaml")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"file: {args.rows} rows, {size / 2**20:.2f} MiB, spanning {span:.0f} s; runs of {args.duration:g} s, C1, kinematic")
    print(f"{'command':32s} {'wall s (median)':>16s} {'peak RSS MB (max)':>18s}")
    result: dict[str, Any] = {"machine": machine(), "rows": args.rows, "file_bytes": size, "duration_s": args.duration}
    for name, samples in rows.items():
        wall = statistics.median(r["wall_s"] for r in samples)
        rss = max(r["peak_rss_mb"] for r in samples)
        result[name] = {"wall_s_median": wall, "peak_rss_mb_max": rss, "samples": samples}
        print(f"{name:32s} {wall:16.3f} {rss:18.1f}")
    names = list(rows)
    for what, (base, csv) in {"validate": names[0:2], "run": names[2:4]}.items():
        extra = result[csv]["wall_s_median"] - result[base]["wall_s_median"]
        extra_rss = result[csv]["peak_rss_mb_max"] - result[base]["peak_rss_mb_max"]
        print(f"{what}: the file adds {extra:.3f} s and {extra_rss:.1f} MB of peak RSS to the built-in eight")
    print(
        f"in process: validate {memory['validate_in_process_s']:.3f} s; peak Python allocations "
        f"{memory['peak_alloc_mb']:.1f} MB while validating, the spline kept {memory['spline_mb']:.1f} MB"
    )
    result["in_process"] = memory
    write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
