"""The trapezoidal law against the paper's theorems (Appendix A, eqs. 19 and 22)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapctl.controllers.trapezoidal import gain_problem
from trapctl.gains import evaluate
from trapctl.reference import sample_reference
from trapctl.closedloop import simulate
from trapctl.spec import parse_spec


def experiment(traj, pose, controller, hold="zoh", duration=30.0):  # type: ignore[no-untyped-def]
    return parse_spec({
        "name": "t", "sample_time": 0.1, "duration": duration,
        "limits": {"v_max": 0.55, "w_max": 0.5},
        "trajectory": traj, "controller": controller,
        "robot": {"model": "kinematic", "initial_pose": list(pose), "hold": hold},
    })


def heading_errors(tr) -> np.ndarray:  # type: ignore[no-untyped-def]
    """e_θ,n+1 = θez,n+1 − θ_n+1 for n = 0 .. N−1 (θez,n+1 is computed at sample n)."""
    return tr.theta_ez[:-1] - tr.theta[1:]


@pytest.mark.parametrize("k_w", [0.6, 0.9, 0.94, 0.98])
def test_appendix_heading_error_zoh_is_geometric(k_w: float) -> None:
    # Appendix A (A.6): with the command held over the sample, e_θ,n+1 = (2k_w − 1) e_θ,n exactly
    # (while W is not clipped), whatever the position error does.
    tr = simulate(experiment({"type": "circle", "radius": 2.0}, (1.0, 0.45, 0.15),
                             {"variant": "c2", "k_v": 0.97, "k_w": k_w}))
    e = heading_errors(tr)
    ok = ~tr.clipped[1:-1] & ~tr.clipped[:-2] & (np.abs(e[:-1]) > 1e-5)
    assert ok.sum() >= 4
    ratio = e[1:][ok] / e[:-1][ok]
    assert np.max(np.abs(ratio - (2 * k_w - 1))) < 1e-9


@pytest.mark.parametrize("k_v", [0.7, 0.94, 0.99])
def test_appendix_position_error_zoh_straight_line(k_v: float) -> None:
    # (A.20) with e_θ = 0: a robot on the line, aligned, behind the reference by e_0:
    # e_n+1 = (2k_v − 1) e_n exactly.
    tr = simulate(experiment({"type": "line", "start": [0.02, 0.0], "heading": 0.0, "speed": 0.3},
                             (0.0, 0.0, 0.0), {"variant": "c2", "k_v": k_v, "k_w": 0.94}))
    assert not tr.clipped.any()
    assert np.all(tr.y == 0.0) and np.all(tr.theta == 0.0)
    e = tr.e_x
    ok = np.abs(e[:-1]) > 5e-5  # above it, float rounding of x (~1e-15 m) is < 1e-10 relative
    assert ok.sum() >= 5
    assert np.max(np.abs(e[1:][ok] / e[:-1][ok] - (2 * k_v - 1))) < 1e-9


def dominant_root(k: float) -> float:
    # largest |root| of z² − k z + (1 − k) (docs/architecture.md#control-law: the FOH error recursion)
    return float(max(abs(r) for r in np.roots([1.0, -k, 1.0 - k])))


@pytest.mark.parametrize("k", [0.9, 0.94, 0.97])
def test_appendix_foh_rate_is_the_dominant_root(k: float) -> None:
    assert dominant_root(0.94) == pytest.approx(0.8711, abs=1e-4)
    tr = simulate(experiment({"type": "line", "start": [0.05, 0.0], "heading": 0.0, "speed": 0.3},
                             (0.0, 0.0, 0.0), {"variant": "c2", "k_v": k, "k_w": k}, hold="foh"))
    assert not tr.clipped.any()
    e = tr.e_x
    n = np.flatnonzero(np.abs(e) > 1e-8)
    tail = n[len(n) // 2 : -1]  # after the fast mode has died out
    rate = np.abs(e[tail + 1] / e[tail])
    assert np.max(np.abs(rate - dominant_root(k))) < 1e-3
    # (The heading error under FOH couples with the lateral error through θez, so its decay is
    # not this clean second-order recursion; the ZOH test above checks the heading law exactly.)


def test_gains_to_one_recover_reference_velocities() -> None:
    # Eqs. (19), (22): k_v, k_w → 1⁻ gives V → V_ref and W → W_ref (up to the trapezoidal
    # approximation of the reference itself, O((W T0)²) relative).
    T0, r, vr = 0.1, 1.5, 0.3
    traj = parse_spec({"trajectory": {"type": "circle", "radius": r, "speed": vr}}).trajectory
    ref = sample_reference(traj, T0, 60)
    n = 40
    x, y = float(ref.x[n]) + 0.2, float(ref.y[n]) - 0.1  # well off the reference
    theta = float(ref.theta[n]) + 0.3
    prev = float(ref.theta[n])  # θez,n on the reference heading
    p = gain_problem(n, x, y, theta, ref, prev, T0, 0.55, 0.5, 0.5, 0.999)
    w_ref = vr / r
    last = None
    for j in range(2, 9):
        k = 1.0 - 10.0**-j
        v, w, _ = evaluate(p, k, k)
        if last is not None:  # converges linearly in (1 − k)
            assert abs(v - last[0]) <= 20 * 10.0**-j + 1e-12
        last = (v, w)
    v1, w1, _ = evaluate(p, 1.0 - 1e-12, 1.0 - 1e-12)
    assert v1 == pytest.approx(vr, rel=(w_ref * T0) ** 2)
    assert w1 == pytest.approx(w_ref, rel=(w_ref * T0) ** 2)
    # and far from 1 they do not: the law really corrects the error
    v9, w9, _ = evaluate(p, 0.9, 0.9)
    assert abs(v9 - vr) > 0.05 and abs(w9 - w_ref) > 0.05


def test_ten_laps_no_wrap_glitch() -> None:
    # θ passes ±π twenty times; the heading is integrated and θez unwrapped, so nothing jumps.
    lap = 2 * math.pi * 1.5 / 0.3
    tr = simulate(experiment({"type": "circle", "radius": 1.5}, (0.0, 0.0, 0.0),
                             {"variant": "c1"}, duration=10 * lap))
    assert tr.theta[-1] > 10 * 2 * math.pi - 1.0
    settled = tr.t > 30.0
    assert np.max(tr.e_norm[settled]) < 1e-3
    assert np.max(np.abs(tr.w[settled] - tr.w_ref[settled])) < 1e-3
    assert np.max(np.abs(np.diff(tr.theta_ez))) < 0.5 * 0.1 + 1e-9  # |W_ez| never above the limit's step


def test_robot_facing_away_turns_around() -> None:
    # heading π at the start: θez unwraps against θ_0, no 2π turn, converges.
    tr = simulate(experiment({"type": "circle", "radius": 1.5}, (0.0, 0.0, math.pi), {"variant": "c1"},
                             duration=60.0))
    assert tr.e_norm[-1] < 1e-3
    assert abs(tr.theta[-1] - tr.theta_ref[-1]) < 1e-2


def test_tanh_docstring_describes_trapctls_eight_truthfully() -> None:
    # Issue 9, item 14: the tuning is on trapctl's default eight, not "the paper's eight"; and
    # the numbers it quotes for that eight hold (recomputed here from the reference).
    import numpy as np

    from trapctl.controllers import tanh_sat
    from trapctl.reference import sample_reference
    from trapctl.spec import EightTrajectory, TanhController

    doc = " ".join((tanh_sat.__doc__ or "").split())
    assert "paper's eight" not in doc
    assert "B = 1.0 m" in doc and "period 60 s" in doc and "configs/eight.yaml" in doc
    eight = EightTrajectory()
    assert (eight.amplitude_x, eight.amplitude_y, eight.period) == (1.5, 1.0, 60.0)
    ref = sample_reference(eight, 0.01, 6001)
    a = TanhController().a
    assert round(float(np.min(ref.v)), 3) == 0.107 and round(float(np.max(np.abs(ref.w))), 2) == 0.42
    assert round(float(np.max(np.hypot(ref.v, a * ref.w))), 3) == 0.476
