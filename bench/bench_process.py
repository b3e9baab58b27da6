"""Benchmark 8: whole processes — the fixed costs of one command, and the log at any run length.

    python bench/bench_process.py [--before BIN] [--repeat 11] [--pairs 3]
                                  [--durations 90 900 3600] [--json out.json]

Every figure is a whole process, timed from outside (wall: perf_counter around the child;
cpu: the child's own user + system time from ``os.wait4``), as a user waits for it.

1. **Fixed costs**: ``python -c pass``, ``trapctl --help``, ``trapctl validate
   configs/circle.yaml`` and ``trapctl run`` of a 1 s spec (the kinematic C1 circle), each
   build in turn, round after round (``--repeat`` rounds after one unmeasured round), so that
   the machine's load hits all alike; median, min and max.
2. **Run length**: ``trapctl run configs/circle.yaml --set robot.model=kinematic --set
   duration=D`` for each D and a 1 s run, in ``--pairs`` rounds: run.mcap bytes per sample
   (the file over the samples, and the marginal bytes: (bytes(D) − bytes(1 s)) / (samples(D) −
   samples(1 s))), and the marginal real-time factor, (D − 1 s) / (wall(D) − wall(1 s)) per
   round (so the start-up cancels), median of the rounds; the same by the children's cpu time.

``--before BIN`` names the ``bin/`` folder of a second install (a virtual environment with
``python`` and ``trapctl``, e.g. one of another checkout): each figure is then measured for
both builds in the same rounds, and the ratio after/before is taken round by round. Without
it, this checkout's environment alone (the python running this script).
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
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import BIN, CONFIGS, ROOT, load_average, machine, write_json  # noqa: E402

ONE_SECOND_SPEC = "name: one-second\nduration: 1.0\ntrajectory: {type: circle}\nrobot: {model: kinematic}\n"


def child(cmd: list[str]) -> tuple[float, float]:
    """(wall s, cpu s) of one child process run to completion; its output is discarded."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err[-2000:]}")
    return wall, usage.ru_utime + usage.ru_stime


def summary(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "n": len(values)}


def compile_bytecode(bin_dir: Path) -> None:
    """Write the bytecode of the build's trapctl package, as an installed package has it (with
    PYTHONDONTWRITEBYTECODE set, an editable install would otherwise compile every module on
    every start, a cost no installed trapctl pays)."""
    python = str(bin_dir / "python")
    where = subprocess.run(
        [python, "-c", "import os, trapctl; print(os.path.dirname(trapctl.__file__))"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout.strip()
    subprocess.run([python, "-m", "compileall", "-q", where], check=True, stdout=subprocess.DEVNULL)


def fixed_costs(builds: dict[str, Path], repeat: int, tmp: Path) -> dict[str, Any]:
    spec = tmp / "one.yaml"
    spec.write_text(ONE_SECOND_SPEC)
    out = tmp / "out"

    def commands(bin_dir: Path) -> dict[str, list[str]]:
        trapctl = str(bin_dir / "trapctl")
        return {
            "python -c pass": [str(bin_dir / "python"), "-c", "pass"],
            "trapctl --help": [trapctl, "--help"],
            "trapctl validate configs/circle.yaml": [trapctl, "validate", str(CONFIGS / "circle.yaml")],
            "trapctl run (1 s spec)": [trapctl, "run", str(spec), "--quiet", "--out", str(out)],
        }

    rows: dict[str, dict[str, dict[str, list[float]]]] = {}
    for round_ in range(repeat + 1):  # round 0 warms the file cache, unmeasured
        for build, bin_dir in builds.items():
            for name, cmd in commands(bin_dir).items():
                shutil.rmtree(out, ignore_errors=True)
                wall, cpu = child(cmd)
                if round_:
                    row = rows.setdefault(name, {}).setdefault(build, {"wall": [], "cpu": []})
                    row["wall"].append(wall)
                    row["cpu"].append(cpu)
    result: dict[str, Any] = {}
    for name, by_build in rows.items():
        result[name] = {b: {k: summary(v) for k, v in r.items()} for b, r in by_build.items()}
        if "before" in by_build:
            pairs = zip(by_build["after"]["wall"], by_build["before"]["wall"], strict=True)
            result[name]["after/before wall"] = summary([a / b for a, b in pairs])
    return result


def run_lengths(builds: dict[str, Path], durations: list[float], pairs: int, tmp: Path) -> dict[str, Any]:
    out = tmp / "len"
    walls: dict[tuple[str, float], list[float]] = {}
    cpus: dict[tuple[str, float], list[float]] = {}
    sizes: dict[tuple[str, float], int] = {}
    for _round in range(pairs):
        for build, bin_dir in builds.items():
            for d in [1.0, *durations]:
                shutil.rmtree(out, ignore_errors=True)
                cmd = [
                    str(bin_dir / "trapctl"),
                    "run",
                    str(CONFIGS / "circle.yaml"),
                    "--quiet",
                    "--out",
                    str(out),
                    "--set",
                    "robot.model=kinematic",
                    "--set",
                    f"duration={d:g}",
                ]
                wall, cpu = child(cmd)
                walls.setdefault((build, d), []).append(wall)
                cpus.setdefault((build, d), []).append(cpu)
                sizes[(build, d)] = (out / "run.mcap").stat().st_size  # the same bytes every round
    shutil.rmtree(out, ignore_errors=True)
    result: dict[str, Any] = {}
    for build in builds:
        samples_1 = 11
        for d in durations:
            samples = round(d / 0.1) + 1
            marginal = [(d - 1.0) / (w - w1) for w, w1 in zip(walls[(build, d)], walls[(build, 1.0)], strict=True)]
            # The same by cpu time (the child's own): steadier than the wall clock on a loaded machine.
            marginal_cpu = [(d - 1.0) / (c - c1) for c, c1 in zip(cpus[(build, d)], cpus[(build, 1.0)], strict=True)]
            result.setdefault(build, {})[f"{d:g}"] = {
                "wall_s": summary(walls[(build, d)]),
                "wall_1s_s": summary(walls[(build, 1.0)]),
                "marginal_real_time_factor": summary(marginal),
                "marginal_real_time_factor_cpu": summary(marginal_cpu),
                "mcap_bytes": sizes[(build, d)],
                "bytes_per_sample": sizes[(build, d)] / samples,
                "marginal_bytes_per_sample": (sizes[(build, d)] - sizes[(build, 1.0)]) / (samples - samples_1),
            }
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", type=Path, help="bin/ of a second install to measure beside this one")
    ap.add_argument("--repeat", type=int, default=11, help="measured rounds of the fixed costs")
    ap.add_argument("--pairs", type=int, default=3, help="rounds of the run-length series")
    ap.add_argument("--durations", type=float, nargs="+", default=[90.0, 900.0, 3600.0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-fixed", action="store_true", help="the run-length series only")
    args = ap.parse_args()
    builds = {"after": BIN}
    if args.before is not None:
        builds = {"before": args.before.resolve(), "after": BIN}
    for bin_dir in builds.values():
        compile_bytecode(bin_dir)
    load_start = load_average()
    with tempfile.TemporaryDirectory(prefix="trapctl-bench-process-") as name:
        tmp = Path(name)
        fixed = {} if args.no_fixed else fixed_costs(builds, args.repeat, tmp)
        lengths = run_lengths(builds, args.durations, args.pairs, tmp)
    load_end = load_average()

    print(f"load average at start {load_start}, at end {load_end}")
    print("\nFixed costs (whole process; median [min, max] over rounds):")
    for name, by_build in fixed.items():
        for build in builds:
            w, c = by_build[build]["wall"], by_build[build]["cpu"]
            print(
                f"  {name:40} {build:6} wall {w['median'] * 1e3:6.0f} ms [{w['min'] * 1e3:.0f}, {w['max'] * 1e3:.0f}]"
                f"  cpu {c['median'] * 1e3:6.0f} ms"
            )
        if "after/before wall" in by_build:
            r = by_build["after/before wall"]
            print(f"  {'':40} after/before wall {r['median']:.3f} [{r['min']:.3f}, {r['max']:.3f}]")
    print("\nRun length (kinematic C1 circle):")
    for build in builds:
        for d, row in lengths[build].items():
            rtf, rtf_cpu = row["marginal_real_time_factor"], row["marginal_real_time_factor_cpu"]
            print(
                f"  {build:6} {d:>5} s  bytes/sample {row['bytes_per_sample']:7.1f}  marginal {row['marginal_bytes_per_sample']:7.1f}"
                f"  marginal RTF {rtf['median']:7.0f}x [{rtf['min']:.0f}, {rtf['max']:.0f}] (by cpu {rtf_cpu['median']:.0f}x)"
                f"  wall {row['wall_s']['median']:.2f} s"
            )
        per = [row["bytes_per_sample"] for row in lengths[build].values()]
        print(f"  {build:6} bytes/sample max/min across lengths: {max(per) / min(per):.3f}")
    if args.json:
        write_json(
            args.json, {"machine": machine(), "load": [load_start, load_end], "fixed": fixed, "lengths": lengths}
        )


if __name__ == "__main__":
    main()
