"""``trapctl tune``'s library: the search spaces, determinism with 1 and 2 workers (and Ray,
CMA-ES), the defaults as trial 0, tuned specs that rerun to the recorded ISE, resume after an
interruption (and a real SIGINT), failed trials, the gap objective.

Small studies: two kinematic specs of 4 s, 12 trials in batches of 4 (a few seconds each, most
of it the worker pool's start). The command line, its bad inputs and ``compare --tuned``:
tests/test_tune_cli.py."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import in_process, write_tune_spec

from trapctl.controllers import VARIANTS
from trapctl.controllers.tunable import TUNABLE
from trapctl.spec import load_spec, parse_spec
from trapctl.tune.space import check_space, default_space, field_value
from trapctl.tune.store import BEST_FILE, STUDY_FILE, TRIALS_FILE
from trapctl.tune.study import make_study, resume_tune, run_tune

pytest.importorskip("optuna")

FILES = ("best.yaml", "results.json", "report.md", "history.png", "study.yaml", "trials.csv")


def small_study(specs: dict[str, Path], variant: str = "c3", **kwargs: Any) -> Any:
    kwargs.setdefault("trials", 12)
    kwargs.setdefault("batch", 4)
    train = [load_spec(specs["circ"]), load_spec(specs["eight"])]
    return make_study(train, variant, holdout=[load_spec(specs["sq"])], **kwargs)


def rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


@pytest.fixture(scope="module")
def reference(tune_specs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The study on one worker."""
    return run_tune(small_study(tune_specs), tmp_path_factory.mktemp("one") / "tune", workers=1)


# --- the search spaces ---------------------------------------------------------------------------


def test_every_built_in_controller_declares_a_space_inside_its_fields() -> None:
    assert set(TUNABLE) == set(VARIANTS)
    for variant in TUNABLE:
        base = parse_spec({"controller": {"variant": variant}}).controller.model_dump(mode="json")
        space = default_space(variant)
        assert space, variant

        def validate(block: dict[str, Any], label: str) -> None:
            parse_spec({"controller": block}, label)

        check_space(space, base, validate, variant)  # every field exists, both ends are valid values
        for dim in space:  # the defaults are a point of the space: trial 0
            assert dim.contains(field_value(base, dim.path)), (variant, dim)


def test_docs_list_every_declared_field() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "tune.md").read_text(encoding="utf-8")
    text = text[text.index("## Search spaces") : text.index("## Objective")]
    table = {line.split("|")[1].strip(" `"): line for line in text.splitlines() if line.startswith("| `")}
    for variant, fields in TUNABLE.items():
        assert variant in table, variant
        for path, (low, high, _) in fields.items():
            assert f"`{path}`" in table[variant], (variant, path)
            for end in (low, high):  # 1e-07 written 1e-7
                assert f"{end:g}".replace("e-0", "e-") in table[variant], (variant, path, end)


def test_c1_space_keeps_k_min_below_k_max() -> None:
    k_min, k_max = default_space("c1")
    assert (k_min.path, k_max.path) == ("k_bounds.0", "k_bounds.1") and k_min.high <= k_max.low


# --- determinism, defaults, reruns ---------------------------------------------------------------


def test_same_seed_gives_the_same_trials_with_one_and_two_workers(reference: Any, tune_specs: dict[str, Path],
                                                                  tmp_path: Path) -> None:
    two = run_tune(small_study(tune_specs), tmp_path / "two", workers=2)
    assert two.workers == 2 and reference.workers == 1
    assert two.best is not None and reference.best is not None
    assert two.best.params == reference.best.params
    for name in FILES:  # byte for byte: trials.csv, and everything drawn from it
        assert (two.path / name).read_bytes() == (reference.path / name).read_bytes(), name
    table = rows(reference.path / TRIALS_FILE)
    assert [int(r["trial"]) for r in table] == list(range(12))
    assert list(table[0]) == ["trial", "status", "controller.k_x", "controller.k_y", "controller.k_theta",
                              "ise:circ", "ise:eight", "objective", "error"]


def test_a_smaller_budget_gives_the_first_trials_of_the_same_study(reference: Any, tune_specs: dict[str, Path],
                                                                    tmp_path: Path) -> None:
    """Batches are fixed: 8 trials in batches of 4 are the 12-trial study's first two batches."""
    short = run_tune(small_study(tune_specs, trials=8), tmp_path / "short", workers=2)
    lines = (reference.path / TRIALS_FILE).read_text().splitlines()
    assert (short.path / TRIALS_FILE).read_text().splitlines() == lines[:9]


def test_trial_0_is_the_defaults_so_tuned_is_never_worse_on_training(reference: Any) -> None:
    """By construction: trial 0 runs the default block and the best is the least of all trials."""
    table = rows(reference.path / TRIALS_FILE)
    assert [float(table[0][f"controller.{k}"]) for k in ("k_x", "k_y", "k_theta")] == [1.2, 4.0, 4.0]
    objectives = [float(r["objective"]) for r in table if r["status"] == "ok"]
    assert reference.best.objective == min(objectives) <= float(table[0]["objective"])
    results = json.loads((reference.path / "results.json").read_text())
    train = [r for r in results["specs"] if r["role"] == "train"]
    assert sum(r["tuned"] for r in train) <= sum(r["default"] for r in train)
    assert [r["name"] for r in results["specs"]] == ["circ", "eight", "sq"]
    assert all(isinstance(r["default"], float) and isinstance(r["tuned"], float) for r in results["specs"])
    best = yaml.safe_load((reference.path / BEST_FILE).read_text())
    assert best == {"variant": "c3", **reference.best.params}
    report = (reference.path / "report.md").read_text()
    assert "![optimisation history](history.png)" in report and "| sq | held out |" in report


def test_tuned_specs_rerun_to_exactly_the_ise_in_trials_csv(reference: Any, tmp_path: Path) -> None:
    best = next(r for r in rows(reference.path / TRIALS_FILE) if int(r["trial"]) == reference.best.number)
    for name in ("circ", "eight"):
        out = tmp_path / name
        code, _, err = in_process(["run", str(reference.path / "specs" / f"{name}.yaml"), "--out", str(out), "-q"],
                                  tmp_path)
        assert code == 0, err
        assert json.loads((out / "summary.json").read_text())["ise"] == float(best[f"ise:{name}"])
    held = json.loads((reference.path / "results.json").read_text())["specs"][2]
    code, _, err = in_process(["run", str(reference.path / "specs" / "sq.yaml"), "--out", str(tmp_path / "sq"), "-q"],
                              tmp_path)
    assert code == 0 and json.loads((tmp_path / "sq" / "summary.json").read_text())["ise"] == held["tuned"]


def test_history_figure_is_a_png(reference: Any) -> None:
    assert (reference.path / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _shown_labels(axis: Any) -> list[tuple[float, str, Any]]:
    """(value, text, window extent) of every tick label the drawn axis shows, major and minor."""
    fig = axis.axes.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    lo, hi = sorted(axis.get_view_interval())
    out = []
    for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]:
        label = tick.label1
        if label.get_visible() and label.get_text() and lo <= tick.get_loc() <= hi:
            out.append((tick.get_loc(), label.get_text(), label.get_window_extent(renderer)))
    return sorted(out, key=lambda x: x[0])


@pytest.mark.parametrize("spread", [4.5, 10.0, 60.0, 2000.0])
def test_history_log_axis_labels_round_values_apart(spread: float) -> None:
    """On a log axis (the objective spreading more than 4×) only round values are labelled
    (1, 2, 3, 5 × 10ⁿ), at least two of them, and no two labels touch: a gap of at least
    half a label's height between neighbours."""
    import math

    from trapctl.tune.report import figure_history

    values = [3.0 * spread ** (i / 19) for i in range(20)]
    data = {"ok": list(enumerate(values)), "running": [(i, 3.0) for i in range(20)], "failed": [],
            "trial0": values[0], "batches": []}
    fig = figure_history(data, "t", "mean ISE")
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    shown = _shown_labels(ax.yaxis)
    assert len(shown) >= 2, shown
    for value, text, _ in shown:
        mantissa = value / 10 ** math.floor(math.log10(value) + 1e-9)
        assert round(mantissa, 6) in (1.0, 2.0, 3.0, 5.0), (value, text)
        assert float(text) == pytest.approx(value)
    for (_, a, box_a), (_, b, box_b) in zip(shown, shown[1:]):
        assert box_b.y0 - box_a.y1 >= 0.5 * box_a.height, (a, b)


def test_default_vs_tuned_figure_of_several_studies(reference: Any, tmp_path: Path) -> None:
    from trapctl.tune.report import figure_default_vs_tuned, plot_default_vs_tuned

    results = json.loads((reference.path / "results.json").read_text())
    fig = figure_default_vs_tuned([results, {**results, "controller": "other"}], ["eight", "sq"])
    left, right = fig.axes
    assert [t.get_text() for t in left.get_yticklabels()] == ["c3 → c3*", "other → other*"]  # top down
    assert left.get_title() == "eight (training)" and right.get_title() == "sq (held out)"
    path = plot_default_vs_tuned([reference.path], ["circ"], tmp_path / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_ray_gives_the_same_trials(reference: Any, tune_specs: dict[str, Path], tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = run_tune(small_study(tune_specs), tmp_path / "ray", executor="ray", workers=2)
    finally:
        ray.shutdown()
    for name in FILES:
        assert (result.path / name).read_bytes() == (reference.path / name).read_bytes(), name


# --- interruption and resume --------------------------------------------------------------------


@pytest.mark.slow  # a real SIGINT and a resume (~2.5 s)
def test_interrupt_keeps_finished_trials_and_resume_ends_in_the_same_folder(reference: Any, tune_specs: dict[str, Path],
                                                                           tmp_path: Path) -> None:
    def stop(phase: str, done: int, total: int, best: float | None) -> None:
        if phase == "trials" and done >= 6:  # in the middle of the second batch (4-7)
            raise KeyboardInterrupt

    cut = run_tune(small_study(tune_specs), tmp_path / "cut", workers=2, progress=stop)
    assert cut.interrupt is not None and not cut.complete
    assert sorted(os.listdir(cut.path)) == ["study.yaml", "timing.json", "trials.csv"]
    kept = [int(r["trial"]) for r in rows(cut.path / TRIALS_FILE)]
    assert 6 <= len(kept) < 8 and set(range(4)) <= set(kept)
    code, _, err = in_process(["compare", str(tune_specs["circ"]), "--tuned", str(cut.path)], tmp_path)
    assert code == 2 and "--resume" in err
    resumed = resume_tune(cut.path, workers=1)
    assert resumed.complete and resumed.resumed == len(kept)
    held_out = 1 if reference.best.number == 0 else 2  # the held-out spec, with the defaults and the tuned block
    assert resumed.runs == 2 * (12 - len(kept)) + held_out  # nothing run twice
    for name in FILES:
        assert (cut.path / name).read_bytes() == (reference.path / name).read_bytes(), name


def test_resume_refuses_a_trial_the_replay_does_not_ask(reference: Any, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(reference.path, copy)
    text = (copy / TRIALS_FILE).read_text().splitlines()
    cells = text[3].split(",")
    cells[2] = "0.5"  # trial 2's k_x
    text[3] = ",".join(cells)
    (copy / TRIALS_FILE).write_text("\n".join(text) + "\n")
    before = (copy / TRIALS_FILE).read_bytes()
    code, _, err = in_process(["tune", "--resume", str(copy)], tmp_path)
    assert code == 2 and "trial 2" in err and "cannot be continued" in err, err
    assert (copy / TRIALS_FILE).read_bytes() == before  # the folder is left as it was


@pytest.mark.slow
def test_sigint_keeps_finished_trials_and_resume_gives_the_uninterrupted_study(tmp_path: Path) -> None:
    paths = [str(write_tune_spec(tmp_path, n, duration=30.0)) for n in ("circ", "eight")]
    args = [*paths, "--controller", "c1", "--trials", "24", "--batch", "4", "-q"]
    whole = tmp_path / "whole"
    proc = subprocess.run([sys.executable, "-m", "trapctl", "tune", *args, "--out", str(whole)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "cut"
    proc2 = subprocess.Popen([sys.executable, "-m", "trapctl", "tune", *args, "--out", str(out), "--workers", "2"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(tmp_path.glob(".partial-tune-c1-*/trials.csv")):
        time.sleep(0.05)  # the first batch is told: trials.csv is written after each batch
    os.killpg(proc2.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the driver and its workers
    _, err = proc2.communicate(timeout=60)
    assert proc2.returncode == 130, err
    assert "--resume" in err and len(err.strip().splitlines()) == 1, err
    assert not (out / BEST_FILE).exists() and 4 <= len(rows(out / TRIALS_FILE)) < 24
    assert not list(tmp_path.glob(".partial-*"))
    resumed = subprocess.run([sys.executable, "-m", "trapctl", "tune", "--resume", str(out), "-q"],
                             capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    for name in FILES:
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name


# --- failures, the gap objective, the CLI, compare --tuned ---------------------------------------

RAISES = """
    from pydantic import BaseModel
    from trapctl.controllers import Command

    class Params(BaseModel):
        scale: float = 1.0

    class Scaled:
        '''The reference's (V_ref, W_ref) scaled; fails above 1.5.'''
        Params = Params

        def __init__(self, setup):
            if setup.params.scale > 1.5:
                raise ValueError("scale above 1.5")
            self.setup = setup

        def step(self, n, x, y, theta):
            k = self.setup.params.scale
            return Command(k * float(self.setup.reference.v[n]), k * float(self.setup.reference.w[n]))
"""


def test_failed_runs_are_failed_trials_not_the_end(tmp_path: Path) -> None:
    (tmp_path / "scaled.py").write_text(textwrap.dedent(RAISES))
    spec = write_tune_spec(tmp_path, "circ", controller={"variant": "custom", "target": "scaled.py:Scaled"})
    (tmp_path / "space.yaml").write_text("params.scale: {uniform: [0.5, 2.0]}\n")
    code, out, err = in_process(["tune", str(spec), "--controller", "custom", "--space", "space.yaml", "--trials",
                                 "8", "--batch", "4", "--out", "t", "-q"], tmp_path)
    assert code == 0, err
    table = rows(tmp_path / "t" / TRIALS_FILE)
    failed = [r for r in table if r["status"] == "fail"]
    assert failed and all(float(r["controller.params.scale"]) > 1.5 for r in failed)
    assert all("scale above 1.5" in r["error"] and r["objective"] == "" and r["ise:circ"] == "" for r in failed)
    assert all(float(r["controller.params.scale"]) <= 1.5 for r in table if r["status"] == "ok")
    block = yaml.safe_load((tmp_path / "t" / BEST_FILE).read_text())
    assert block["variant"] == "custom" and block["target"].endswith("scaled.py:Scaled")


def test_invalid_parameters_are_failed_trials(tune_specs: dict[str, Path], tmp_path: Path) -> None:
    # Overlapping ranges: some draws have k_min > k_max, which the spec refuses.
    (tmp_path / "space.yaml").write_text("k_bounds.0: {uniform: [0.5, 0.99]}\nk_bounds.1: {uniform: [0.6, 0.999]}\n")
    from trapctl.tune.space import read_space

    study = make_study([load_spec(tune_specs["circ"])], "c1", space=read_space(tmp_path / "space.yaml"), trials=12,
                       batch=4)
    result = run_tune(study, tmp_path / "t", workers=1)
    failed = [t for t in result.trials if t.status == "fail"]
    assert failed and all(t.params["k_bounds.0"] > t.params["k_bounds.1"] for t in failed)
    assert all("k_min <= k_max" in t.error for t in failed)


def test_gap_objective_is_the_mean_gap_to_each_optimum(tune_specs: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("casadi")
    study = make_study([load_spec(tune_specs["circ"])], "c2", holdout=[load_spec(tune_specs["sq"])], objective="gap",
                       trials=4, batch=4)
    result = run_tune(study, tmp_path / "gap", workers=2)
    optima = json.loads((result.path / "optima.json").read_text())
    assert set(optima) == {"circ", "sq"}
    for r in rows(result.path / TRIALS_FILE):
        gap = float(r["ise:circ"]) / optima["circ"]["ise"] - 1
        assert float(r["gap:circ"]) == pytest.approx(gap, rel=1e-12) and float(r["objective"]) == float(r["gap:circ"])
        assert gap > -1e-9  # no run beats the best known optimum by more than rounding
    held = json.loads((result.path / "results.json").read_text())["specs"][1]
    assert held["tuned_gap"] == pytest.approx(held["tuned"] / optima["sq"]["ise"] - 1)


@pytest.mark.slow
def test_cmaes_gives_the_same_trials_with_one_and_two_workers(tune_specs: dict[str, Path], tmp_path: Path) -> None:
    one = run_tune(small_study(tune_specs, "c2", sampler="cmaes"), tmp_path / "one", workers=1)
    two = run_tune(small_study(tune_specs, "c2", sampler="cmaes"), tmp_path / "two", workers=2)
    assert yaml.safe_load((one.path / STUDY_FILE).read_text())["sampler"] == "cmaes"
    assert one.trials[0].params == {"k_v": 0.94, "k_w": 0.94}
    for name in FILES:
        assert (one.path / name).read_bytes() == (two.path / name).read_bytes(), name
