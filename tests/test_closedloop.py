"""The closed loop: limits never exceeded, finite traces of the expected length, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from trapctl.closedloop import fast_path, simulate
from trapctl.controllers import VARIANTS, TrapezoidalController

from conftest import PAPER_SCENARIOS, paper_experiment


@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
@pytest.mark.parametrize("variant", ["c1", "c2"])
@pytest.mark.parametrize("model", ["kinematic", "pioneer3at"])
def test_limits_and_finiteness(scenario: str, variant: str, model: str) -> None:
    exp = paper_experiment(scenario, controller={"variant": variant}, model=model)
    tr = simulate(exp)
    assert len(tr) == exp.n_samples + 1 == 901
    # the applied command never exceeds the limits: no tolerance at all
    assert np.all(np.abs(tr.v) <= exp.limits.v_max)
    assert np.all(np.abs(tr.w) <= exp.limits.w_max)
    for name, arr in tr.arrays().items():
        assert arr.shape == (901,), name
        if arr.dtype.kind == "f":
            assert np.all(np.isfinite(arr)), name
    # clipped marks exactly the samples whose command was changed by the saturator
    changed = (tr.v != tr.v_cmd) | (tr.w != tr.w_cmd)
    assert np.array_equal(changed, tr.clipped)
    # every sample the NLP solved is within the limits before clipping
    if variant == "c1":
        ok = tr.feasible
        assert np.all(np.abs(tr.v_cmd[ok]) <= exp.limits.v_max)
        assert np.all(np.abs(tr.w_cmd[ok]) <= exp.limits.w_max)
        kmin, kmax = exp.controller.k_bounds
        assert np.all((tr.k_v >= kmin) & (tr.k_v <= kmax) & (tr.k_w >= kmin) & (tr.k_w <= kmax))
    # the robot converges onto every reference but the square (whose corners it cannot follow)
    if scenario != "square":
        assert tr.e_norm[-1] < 0.05


def test_same_spec_same_numbers() -> None:
    exp = paper_experiment("eight", model="pioneer3at", duration=20.0,
                           noise={"position_std": 0.01, "heading_std": 0.01})
    a, b = simulate(exp), simulate(exp)
    for name in a.arrays():
        if name != "solve_time":
            assert np.array_equal(a.arrays()[name], b.arrays()[name]), name
    c = simulate(exp.model_copy(update={"seed": 1}))
    assert not np.array_equal(a.x, c.x)


def test_progress_reports_to_the_end() -> None:
    calls: list[tuple[int, int]] = []
    simulate(paper_experiment("circle-r2", duration=10.0), progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (101, 101)
    assert all(d1 <= d2 for (d1, _), (d2, _) in zip(calls, calls[1:]))


class _ThroughStep(TrapezoidalController):
    """The trapezoidal controller itself, registered under another factory: the closed loop then
    calls its ``step`` each sample instead of taking the fast path."""


_FAST_CONTROLLERS = {
    "c1": {"variant": "c1"},
    "c1-k_max": {"variant": "c1", "fallback": "k_max"},
    "c1-wide": {"variant": "c1", "k_bounds": [0.5, 0.99]},  # many constrained and infeasible samples
    "c2": {"variant": "c2", "k_v": 0.9, "k_w": 0.97},
}
_FAST_ROBOTS = {
    "kinematic": {"model": "kinematic"},
    "kinematic-foh": {"model": "kinematic", "hold": "foh"},
    "pioneer3at-noisy-delayed": {
        "model": "pioneer3at",
        "delay_samples": 2,
        "noise": {"position_std": 0.01, "heading_std": 0.02},
    },
}


@pytest.mark.parametrize("scenario", ["circle-r1.5", "square", "eight"])
@pytest.mark.parametrize("controller", list(_FAST_CONTROLLERS))
@pytest.mark.parametrize("robot", list(_FAST_ROBOTS))
def test_the_fast_path_gives_the_bits_of_the_controllers_step(
    scenario: str, controller: str, robot: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """C1 (exact) and C2 run through the closed loop's fast path: every array of the trace,
    bit for bit, is what the controller object's ``step`` gives sample by sample."""
    r = dict(_FAST_ROBOTS[robot])
    exp = paper_experiment(scenario, controller=_FAST_CONTROLLERS[controller], duration=20.0, **r)
    assert fast_path(exp)
    fast = simulate(exp)
    variant = exp.controller.variant
    monkeypatch.setitem(VARIANTS, variant, _ThroughStep)
    assert not fast_path(exp)
    slow = simulate(exp)
    for name, arr in fast.arrays().items():
        if name == "solve_time":  # wall-clock seconds
            assert arr.shape == slow.solve_time.shape and np.all(arr >= 0.0)
            continue
        other = slow.arrays()[name]
        assert arr.dtype == other.dtype and np.array_equal(arr, other), name
    if controller == "c1-wide":
        assert (~fast.feasible).any() and (fast.iterations > 1).any()  # the solver's other paths ran


def test_the_fast_path_is_for_the_built_in_trapezoidal_law_with_the_exact_solver() -> None:
    assert fast_path(paper_experiment("eight", controller={"variant": "c1"}))
    assert fast_path(paper_experiment("eight", controller={"variant": "c2"}))
    assert not fast_path(paper_experiment("eight", controller={"variant": "c1", "solver": "slsqp"}))
    assert not fast_path(paper_experiment("eight", controller={"variant": "c3"}))
