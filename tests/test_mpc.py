"""The MPC baselines ``nmpc`` and ``ltv-mpc`` (issue 14), run for real (CasADi/IPOPT, OSQP)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("osqp")

from conftest import PAPER_SCENARIOS, paper_experiment  # noqa: E402

from trapctl.controllers.mpc import zoh_jacobians, zoh_rollout  # noqa: E402
from trapctl.metrics import ise  # noqa: E402
from trapctl.optimum import whole_run_optimum  # noqa: E402
from trapctl.closedloop import simulate  # noqa: E402


def test_zoh_jacobians_match_finite_differences():
    rng = np.random.default_rng(4)
    T0, H = 0.1, 12
    U = np.vstack([rng.uniform(-0.5, 0.5, H), rng.uniform(-0.5, 0.5, H)])
    U[1, 2] = 0.0
    S = zoh_rollout((0.2, 0.1, -1.0), U, T0)
    A, B = zoh_jacobians(S, U, T0)
    h = 1e-6
    for k in range(H):
        for i in range(3):
            sp, sm = S[:, k].copy(), S[:, k].copy()
            sp[i] += h
            sm[i] -= h
            fd = (zoh_rollout(tuple(sp), U[:, k : k + 1], T0)[:, 1] - zoh_rollout(tuple(sm), U[:, k : k + 1], T0)[:, 1]) / (2 * h)
            assert np.allclose(A[k][:, i], fd, atol=1e-8)
        for i in range(2):
            up, um = U[:, k : k + 1].copy(), U[:, k : k + 1].copy()
            up[i] += h
            um[i] -= h
            fd = (zoh_rollout(tuple(S[:, k]), up, T0)[:, 1] - zoh_rollout(tuple(S[:, k]), um, T0)[:, 1]) / (2 * h)
            assert np.allclose(B[k][:, i], fd, atol=1e-8)


@pytest.mark.parametrize("variant", ["nmpc", "ltv-mpc"])
def test_short_run_within_limits_near_the_optimum_and_reports_solves(variant):
    e = paper_experiment("square", controller={"variant": variant}, duration=12.0)
    tr = simulate(e)
    assert not tr.clipped.any() and tr.feasible.all() and not tr.solver_failure.any()
    assert np.all(np.abs(tr.v_cmd) <= 0.55) and np.all(np.abs(tr.w_cmd) <= 0.5)
    assert (tr.iterations > 0).all() and (tr.solve_time > 0).all()
    opt = whole_run_optimum(e)
    assert opt.ise <= ise(tr) <= 1.01 * opt.ise


@pytest.mark.parametrize("variant", ["nmpc", "ltv-mpc"])
def test_deterministic(variant):
    e = paper_experiment("eight", controller={"variant": variant, "horizon": 15}, duration=5.0)
    a, b = simulate(e), simulate(e)
    for k, arr in a.arrays().items():
        if k != "solve_time":
            assert np.array_equal(arr, getattr(b, k)), k


def test_nmpc_foh_model_on_a_foh_plant():
    e = paper_experiment("circle-r1.5", controller={"variant": "nmpc", "horizon": 20}, duration=10.0, hold="foh")
    tr = simulate(e)
    opt = whole_run_optimum(e)
    assert opt.model == "kinematic-foh"
    assert opt.ise <= ise(tr) <= 1.01 * opt.ise


def test_non_converged_solve_is_a_solver_failure_not_silent():
    e = paper_experiment("square", controller={"variant": "nmpc", "max_iter": 1}, duration=3.0)
    tr = simulate(e)
    assert tr.solver_failure.sum() > 0  # counted (summary: solver_failures), never silent
    assert tr.feasible.all()  # a box-constrained MPC problem always has a feasible point
    assert np.all(np.abs(tr.v_cmd) <= 0.55) and np.all(np.abs(tr.w_cmd) <= 0.5)
    from trapctl.metrics import compute_metrics

    assert compute_metrics(tr)["solver_failures"] == int(tr.solver_failure.sum())


def test_ltv_mpc_qp_not_solved_is_a_solver_failure_and_keeps_the_plan():
    # A tolerance below double precision: OSQP can never declare the QP solved and stops at its
    # iteration limit, every sample. The sample says so; the command comes from the kept
    # (shifted) plan, still within the limits.
    e = paper_experiment("square", controller={"variant": "ltv-mpc", "horizon": 3, "eps": 5e-324,
                                               "first_iterations": 1}, duration=0.5)
    tr = simulate(e)
    assert tr.solver_failure.all()
    assert tr.feasible.all() and np.isfinite(tr.x).all() and np.isfinite(tr.v_cmd).all()
    assert np.all(np.abs(tr.v_cmd) <= 0.55) and np.all(np.abs(tr.w_cmd) <= 0.5)
    from trapctl.metrics import compute_metrics

    assert compute_metrics(tr)["solver_failures"] == len(tr)
    # the same scenario with the default tolerance: every QP solved
    ok = simulate(paper_experiment("square", controller={"variant": "ltv-mpc", "horizon": 3}, duration=0.5))
    assert not ok.solver_failure.any()


def test_ltv_mpc_longer_horizon_is_no_worse_on_the_square():
    short = ise(simulate(paper_experiment("square", controller={"variant": "ltv-mpc", "horizon": 5}, duration=15.0)))
    long_ = ise(simulate(paper_experiment("square", controller={"variant": "ltv-mpc", "horizon": 40}, duration=15.0)))
    assert long_ < short  # the corners need preview


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_nmpc_defaults_within_one_percent_of_the_optimum(scenario):
    e = paper_experiment(scenario, controller={"variant": "nmpc"})
    tr = simulate(e)
    opt = whole_run_optimum(e)
    assert tr.feasible.all() and not tr.solver_failure.any() and not tr.clipped.any()
    assert ise(tr) <= 1.01 * opt.ise, (scenario, ise(tr), opt.ise)
