"""The closed loop: limits never exceeded, finite traces of the expected length, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from trapctl.closedloop import simulate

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
