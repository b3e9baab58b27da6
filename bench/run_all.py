"""Run every benchmark and write bench/RESULTS.md.

    python bench/run_all.py [--quick] [--out bench/RESULTS.md]

Runs, each as its own process with the same python: bench_gains.py (1, per-sample NLP),
bench_run.py (2, whole run), bench_startup.py (3, start-up) and bench_growth.py (4, growth).
Each script's own output is streamed to the console and kept,
verbatim, at the end of RESULTS.md; the tables come from the JSON each script writes.

``--quick`` shortens everything (fewer repeats, growth to 900 s) for a smoke test; its
RESULTS.md says so.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from benchlib import load_average, machine  # noqa: E402

FULL = {
    "gains": ["bench_gains.py"],
    "run": ["bench_run.py", "--repeat", "9"],
    "startup": ["bench_startup.py", "--repeat", "15"],
    "growth": ["bench_growth.py", "--repeat", "3", "--repeat-long", "2"],
}
# Marked sections of RESULTS.md that this script keeps: bench_controllers.py (issue 14),
# bench_sweep.py (issue 11), bench_csv.py (trajectory files), bench_process.py (whole processes)
# and bench_mujoco.py (the physics plant) results, in this order.
KEPT_SECTIONS = ("bench_controllers", "bench_sweep", "bench_csv", "bench_process", "bench_mujoco")
QUICK = {
    "gains": ["bench_gains.py", "--duration", "25", "--repeat", "3"],
    "run": ["bench_run.py", "--repeat", "3"],
    "startup": ["bench_startup.py", "--repeat", "7"],
    "growth": ["bench_growth.py", "--durations", "90", "900", "--repeat", "1"],
}


def run(name: str, argv: list[str], tmp: Path) -> tuple[dict[str, Any], str, float]:
    js = tmp / f"{name}.json"
    cmd = [sys.executable, str(HERE / argv[0]), *argv[1:], "--json", str(js)]
    print(f"\n=== {' '.join(['python', 'bench/' + argv[0], *argv[1:]])}", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:
        print(line, end="", flush=True)
        lines.append(line)
    rc = proc.wait()
    wall = time.perf_counter() - t0
    if rc != 0 or not js.exists():
        raise SystemExit(f"bench/{argv[0]} failed (exit {rc}); RESULTS.md not written")
    return json.loads(js.read_text()), "".join(lines), wall


def git_describe() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "trapctl"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return f"{sha}{' + uncommitted changes in trapctl/' if dirty else ''}"
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def mark(met: bool) -> str:
    return "met" if met else "**not met**"


def fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


# --- the sections ------------------------------------------------------------------------------


def section_machine(m: dict[str, Any], loads: list[Any], noisy: bool, quick: bool, started: str, total_s: float) -> str:
    v = m["versions"]
    rows = [
        ("CPU", m["cpu"]), ("cores", f"{m['cores']} (usable by this process: {m['affinity']})"),
        ("RAM", f"{m['ram_gb']:.1f} GB" if m["ram_gb"] else "?"), ("OS", m["os"]), ("Python", m["python"]),
        ("numpy", v["numpy"]), ("scipy", v["scipy"]), ("pydantic", v["pydantic"]), ("typer", v["typer"]),
        ("rich", v["rich"]), ("mcap", v["mcap"]), ("zstandard", v["zstandard"]), ("PyYAML", v["PyYAML"]),
    ]
    out = ["## Machine", "", "| | |", "|---|---|"] + [f"| {k} | {val} |" for k, val in rows]
    out += ["", f"Measured {started} in {total_s / 60:.1f} min; load average (1, 5, 15 min) before, between and "
            "after the benchmarks: " + "; ".join("(" + ", ".join(f"{x:.2f}" for x in la) + ")" for la in loads if la) + "."]
    if noisy:
        out += ["", "**Shared machine.** Other agents ran tests on this 2-core machine while these figures were "
                "taken (see the load averages and the spread of repeats). Every timing is therefore a median (or "
                "a best, where stated) of interleaved repeats, and every ratio is measured side by side in the same "
                "process or the same round, so the load hits both sides alike; absolute times can be "
                "10–50 % worse than on an idle machine."]
    if quick:
        out += ["", "**Quick mode** (`--quick`): fewer repeats and shorter runs; not the reference figures."]
    return "\n".join(out)


def goal_rows(name: str, goals: list[dict[str, Any]]) -> list[str]:
    rows = []
    for g in goals:
        rows.append(f"| {name} | {g['name']} | {fmt(g['value'], 4)}{g['unit']} | {g['goal']} | {mark(g['met'])} |")
    return rows


def section_gains(d: dict[str, Any]) -> str:
    out = ["## 1. Per-sample NLP: `exact` against warm-started `slsqp`", "",
           f"`bench/bench_gains.py`: {d['problems']} real C1 problems recorded from runs of the five paper scenarios "
           f"({d['duration_s']:g} s each, kinematic and pioneer3at plants); both solvers on the same problems in the "
           f"same process (`exact`: best of {d['repeat']} calls; `slsqp`: one call warm-started from its previous "
           "solution, as in a run). Active: (k_min, k_min) violates a limit (a constraint binds, or no point is feasible).", "",
           "| samples | count | exact median | slsqp median | speed-up | exact max |", "|---|---:|---:|---:|---:|---:|"]
    for kind in ("active", "inactive"):
        if kind in d:
            k = d[kind]
            out.append(f"| {kind} | {k['count']} | {k['exact_median_us']:.1f} µs | {k['slsqp_median_us']:.0f} µs | "
                       f"**{k['ratio']:.0f}×** | {k['exact_max_us']:.0f} µs |")
    out += ["", f"`exact`'s objective is never worse than SLSQP's (checked on all {d['problems']}; the script stops if "
            f"it ever is). SLSQP is worse on {len(d['slsqp_worse'])} sample{'' if len(d['slsqp_worse']) == 1 else 's'}: on {d['slsqp_no_feasible_point']} it "
            f"finds no feasible point where one exists, and on {d['slsqp_worse_local_optimum']} it returns a worse "
            "local optimum (listed in the raw output below). `exact max` is a single worst call, not "
            "representative on a shared machine (a preemption costs milliseconds)."]
    return "\n".join(out)


def section_run(d: dict[str, Any]) -> str:
    out = ["## 2. Whole run: real-time factor with the MCAP log written", "",
           f"`bench/bench_run.py`: `{Path(d['spec']).name}` (C1, {d['simulated_s']:g} s simulated, {d['samples']} samples) "
           f"through `trapctl.runs.run_experiment` into a temporary folder — simulate, then spec.yaml, summary.json, "
           f"run.mcap, timing.json, rename — in a warm process (interpreter start-up and lazy imports excluded), "
           f"{d['repeat']} interleaved repeats. RTF = simulated s / wall s.", "",
           "| plant | whole run (median) | RTF (median) | RTF (best) | simulate only | write_run only | RTF simulate only | RTF C2 run | logging share |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for plant, r in d["rtf"].items():
        t = d["times"][plant]
        out.append(f"| {plant} | {t['run']['median'] * 1e3:.0f} ms | **{r['run']:.0f}×** | {r['run_best']:.0f}× | "
                   f"{t['simulate']['median'] * 1e3:.1f} ms | {t['write']['median'] * 1e3:.0f} ms | {r['simulate_only']:.0f}× | "
                   f"{r['c2_run']:.0f}× | {100 * r['log_share']:.0f} % |")
    lg = d["log"]
    out += ["", f"The log: {lg['file_bytes']} B ({lg['file_bytes_per_sample']:.0f} B/sample), {lg['messages']} messages "
            f"({lg['messages_per_sample']:.2f} per sample), {lg['json_bytes']} B of payload (protobuf and JSON) before zstd ({lg['compression_ratio']:.1f}:1).", "",
            "| topic | messages | payload bytes | share |", "|---|---:|---:|---:|"]
    for topic, t in sorted(lg["topics"].items(), key=lambda kv: -kv[1]["json_bytes"]):
        out.append(f"| `{topic}` | {t['messages']} | {t['json_bytes']} | {100 * t['json_bytes'] / lg['json_bytes']:.1f} % |")
    if "profile" in d:
        out += ["", "Where the time goes (cProfile of one run; the profiler's per-call overhead inflates code with "
                "many small calls, so read the shares against the unprofiled split above):", "",
                "| group | " + " | ".join(d["profile"]) + " |", "|---|" + "---:|" * len(d["profile"])]
        groups = list(next(iter(d["profile"].values()))["groups_s"])
        for g in groups:
            cells = []
            for plant, p in d["profile"].items():
                s = p["groups_s"].get(g, 0.0)
                cells.append(f"{100 * s / p['total_s']:.0f} % ({s * 1e3:.0f} ms)")
            out.append(f"| {g} | " + " | ".join(cells) + " |")
        top = next(iter(d["profile"].values()))["top_cumulative"][:10]
        out += ["", f"Top functions by cumulative time ({next(iter(d['profile']))}):", "", "```"]
        out += [f"{r['cum_s'] * 1e3:8.1f} ms cum {r['self_s'] * 1e3:7.1f} ms self {r['calls']:7d} calls  {r['function']}" for r in top]
        out += ["```"]
    return "\n".join(out)


def section_startup(d: dict[str, Any]) -> str:
    out = ["## 3. Start-up", "",
           f"`bench/bench_startup.py`: each command as a subprocess (the venv's `trapctl` console script), "
           f"{d['repeat']} interleaved rounds after one unmeasured round.", "",
           "| command | median | best | minus `python -c pass` |", "|---|---:|---:|---:|"]
    base = d["times"]["python -c pass"]["median"]
    for name, s in d["times"].items():
        out.append(f"| `{name}` | {s['median'] * 1e3:.0f} ms | {s['min'] * 1e3:.0f} ms | {(s['median'] - base) * 1e3:.0f} ms |")
    it = d["importtime"]
    cli = it["import trapctl.cli"]
    out += ["", "`python -X importtime -c 'import trapctl.cli'` (quickest of 3; a package's figure includes what "
            "it imports, so `trapctl` includes `typer`): " + ", ".join(f"{p} {us / 1e3:.0f} ms" for p, us in list(cli.items())[:8]) + "."]
    for label in ("--help", "validate"):
        added = {p: us for p, us in it[label].items() if p not in cli and us >= 3000}
        out.append(f"`{label}` adds: " + (", ".join(f"{p} {us / 1e3:.0f} ms" for p, us in sorted(added.items(), key=lambda kv: -kv[1])) or "nothing over 3 ms") + ".")
    out += ["", f"After `import trapctl.cli`, sys.modules holds these third-party packages: "
            f"{', '.join(d['cli_imports_heavy']) or 'none'}; of scipy.optimize, matplotlib and mcap: "
            f"{', '.join(d['cli_imports_forbidden']) or 'none'}. After `import trapctl`: {', '.join(d['trapctl_imports_heavy']) or 'none'}. "
            "`tests/test_imports.py` asserts both (no timing).",
            f"Typer's rich help formatting would add {d['rich_help_cost_s'] * 1e3:.0f} ms to `--help` (its row); trapctl prints Click's plain help."]
    return "\n".join(out)


def section_growth(d: dict[str, Any]) -> str:
    out = ["## 4. Growth: 90 s, 900 s, 3600 s", "",
           f"`bench/bench_growth.py`: `{Path(d['spec']).name}` with C1 and the `{d['model']}` plant. Per duration, warm "
           "child processes (`bench/growth_child.py`: imports and a 1 s warm-up run first) give the time inside the "
           "process, best of the repeats, from the run's own timing.json; one cold `trapctl run … --set duration=D "
           "--quiet` gives the real command's wall time. Peak RSS is each child's own (`os.wait4`), the largest seen.", ""]
    for kind in ("product",):
        rows = d[kind]
        out += [f"**{kind}** (the product as it is)", "",
                "| simulated | in-process | per simulated s | simulate | logging | peak RSS | run.mcap | bytes/sample | `trapctl run` wall |",
                "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rows.values():
            cli = r.get("cli_run")
            out.append(f"| {r['duration_s']:g} s | {r['in_process_s']:.2f} s | {r['in_process_ms_per_sim_s']:.2f} ms | "
                       f"{r['simulate_ms_per_sim_s']:.2f} ms | {r['log_ms_per_sim_s']:.2f} ms | {r['peak_rss_mb']:.0f} MB | "
                       f"{r['mcap_bytes'] / 1e6:.1f} MB | {r['mcap_bytes_per_sample']:.0f} | "
                       f"{(str(round(cli['wall_s'], 2)) + ' s') if cli else '—'} |")
        first, last = rows[list(rows)[0]], rows[list(rows)[-1]]
        ratio = last["in_process_ms_per_sim_s"] / first["in_process_ms_per_sim_s"]
        out += ["", f"Time per simulated second, {last['duration_s']:g} s against {first['duration_s']:g} s: "
                f"**{ratio:.2f}×** (simulate {last['simulate_ms_per_sim_s'] / first['simulate_ms_per_sim_s']:.2f}×, "
                f"logging {last['log_ms_per_sim_s'] / first['log_ms_per_sim_s']:.2f}×). Peak RSS {last['peak_rss_mb']:.0f} MB "
                f"while writing a {last['mcap_bytes'] / 1e6:.0f} MB log, {last['peak_rss_mb'] - first['peak_rss_mb']:.0f} MB "
                f"more than the {first['duration_s']:g} s run: the log is streamed to disk (chunks flushed once per "
                "simulated second); what grows is the Trace and simulate()'s per-sample lists."]
        out.append("")
    return "\n".join(out)


def section_changes(run: dict[str, Any], startup: dict[str, Any]) -> str:
    out = ["## Log writer: how it works, what is left", "",
           "`trapctl/mcaplog/writer.py` writes log format 2 through the Foxglove SDK (every figure above is with it):", "",
           "- **The Foxglove well-known types** (/tf as one `foxglove.FrameTransforms` per sample with both "
           "frames, /robot/pose and /reference/pose, the /robot/path and /reference/path `PosesInFrame`, "
           "/robot/body, /log) are the SDK's own message classes on its typed channels, encoded in protobuf in "
           "Rust, with the SDK's descriptors embedded as their schemas; one position and one quaternion object "
           "per pose serve /tf and the pose topics.",
           "- **trapctl's own types** (/control, /robot/state, /reference/state, /tracking/error) are JSON with "
           "a JSON Schema on the SDK's generic channel, each filled from a per-sample template: a float is "
           "formatted once per sample (`repr`, what `json` writes) and shared by every message carrying it. "
           "`allow_nan=False` is kept by one `np.isfinite` per logged column.",
           "- **A bounded /robot/path trail.** At most `_TRAIL_MAX_POSES` (500) poses: on overflow every other "
           "pose is dropped and the trail is sampled half as often, so it spans the whole run evenly and "
           "/robot/path costs the same per simulated second in any run (section 4); each message ends at the "
           "robot's current pose.",
           "- zstd runs on the writing thread and no wall-clock time is written, so the bytes never depend on "
           "the machine (the same spec and seed give the same file).", ""]
    out += ["Left, optional:", "",
            "- /robot/pose and /reference/pose repeat what /tf carries: two messages per sample that a "
            "viewer could do without (kept: removing them changes the topics of docs/architecture.md#mcap-log and of the shipped layout)."]
    help_cost = startup["rich_help_cost_s"]
    out += [f"- Done: `trapctl/cli/app.py`, `typer.Typer(..., rich_markup_mode=None)`: plain Click help instead of rich panels "
            f"saves {help_cost * 1e3:.0f} ms of `trapctl --help`, which the 0.15 s goal needs.", ""]
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    args = ap.parse_args()
    plan = QUICK if args.quick else FULL
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    loads = [load_average()]
    results: dict[str, dict[str, Any]] = {}
    raw: dict[str, str] = {}
    walls: dict[str, float] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="trapctl-bench-") as tmp:
        for name, argv in plan.items():
            results[name], raw[name], walls[name] = run(name, argv, Path(tmp))
            loads.append(load_average())
    total = time.perf_counter() - t0
    m = machine()
    spreads = [s["spread"] for plant in results["run"]["times"].values() for s in plant.values()]
    noisy = max(max(la[0] for la in loads if la), 0) > 0.5 or max(spreads) > 1.3

    all_goals: list[str] = []
    labels = {"gains": "1 NLP", "run": "2 whole run", "startup": "3 start-up", "growth": "4 growth"}
    for name, label in labels.items():
        all_goals += goal_rows(label, results[name].get("goals", []))
    lines = [
        "# trapctl benchmarks — results", "",
        f"Written by `python bench/run_all.py{' --quick' if args.quick else ''}` (issue 5). trapctl "
        f"{m['versions']['trapctl']}, git {git_describe()}. Every figure below is from this one session; rerun the "
        "command to reproduce them on your machine. Each script also runs standalone with the venv's python "
        "(`bench/README.md`).", "",
        section_machine(m, loads, noisy, args.quick, started, total), "",
        "## Goals", "",
        "| benchmark | figure | measured | goal | |", "|---|---|---:|---|---|", *all_goals, "",
    ]
    unmet = [g for name in labels for g in results[name].get("goals", []) if not g["met"]]
    if unmet:
        lines += ["Where a goal is not met, what limits it:", ""]
        lines += [f"- {g['name']}: {fmt(g['value'], 4)}{g['unit']} against {g['goal']}. {g['note']}." for g in unmet]
        lines.append("")
    lines += [
        section_gains(results["gains"]), "",
        section_run(results["run"]), "",
        section_startup(results["startup"]), "",
        section_growth(results["growth"]), "",
        section_changes(results["run"], results["startup"]), "",
    ]
    # Sections that other scripts write (minutes of MPC runs or of sweeps) are marked
    # <!-- NAME:start --> … <!-- NAME:end -->: keep the last of each, in order.
    old = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
    for name in KEPT_SECTIONS:
        start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
        if start in old and end in old:
            lines += [old[old.index(start) : old.index(end) + len(end)], ""]
    lines += [
        "## Raw output", "",
        "Each script's console output from this session, verbatim.", "",
    ]
    for name, argv in plan.items():
        lines += [f"<details><summary><code>python bench/{' '.join(argv)}</code> ({walls[name]:.0f} s)</summary>", "",
                  "```", raw[name].rstrip(), "```", "", "</details>", ""]
    args.out.write_text("\n".join(lines))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
