"""The comparison baselines c3 (Kanayama), c4 (fuzzy), euler (Scaglia) and tanh (control point).

Checked on the paper's five scenarios with both plants: the limits after clipping, finiteness,
convergence on the circles against bounds reasoned from each law (not read off a run), c4's
limits before clipping by construction, tanh's own bound, and the euler θez convention.
"""

from __future__ import annotations

import cmath
import functools
import json
import math

import numpy as np
import pytest

from trapctl.controllers.fuzzy import TURN_TABLE, infer, memberships
from trapctl.controllers.tanh_sat import command_bound
from trapctl.errors import SpecError
from trapctl.closedloop import simulate
from trapctl.spec import C4Controller, TanhController, parse_spec
from trapctl.trace import Trace

from conftest import PAPER_SCENARIOS, paper_experiment

BASELINES = ["c3", "c4", "euler", "tanh"]
CIRCLES = {"circle-r1.5": 1.5, "circle-r2": 2.0, "circle-r2.5": 2.5}
MODELS = ["kinematic", "pioneer3at"]
V_R, T0, W_MAX = 0.3, 0.1, 0.5  # the paper scenarios' reference speed, sample time, W limit


@functools.lru_cache(maxsize=None)
def _run(scenario: str, controller_json: str, model: str) -> Trace:
    return simulate(paper_experiment(scenario, controller=json.loads(controller_json), model=model))


def run(scenario: str, controller: dict, model: str = "kinematic") -> Trace:  # type: ignore[type-arg]
    """90 s of a paper scenario (cached: several tests read the same runs)."""
    return _run(scenario, json.dumps(controller, sort_keys=True), model)


def steady_max(tr: Trace) -> float:
    """max ‖e‖ over the last 30 s of the run, m."""
    return float(np.max(tr.e_norm[tr.t >= tr.t[-1] - 30.0 + 1e-9]))


# --- limits --------------------------------------------------------------------------------


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
@pytest.mark.parametrize("variant", BASELINES)
def test_applied_command_within_limits_and_finite(variant: str, scenario: str, model: str) -> None:
    tr = run(scenario, {"variant": variant}, model)
    lim = tr.experiment.limits
    assert len(tr) == 901
    # exact: the saturator returns ±limit itself, never a rounding above it
    assert np.all(np.abs(tr.v) <= lim.v_max)
    assert np.all(np.abs(tr.w) <= lim.w_max)
    for name, arr in tr.arrays().items():
        if arr.dtype.kind == "f":
            assert np.all(np.isfinite(arr)), name
    assert np.array_equal((tr.v != tr.v_cmd) | (tr.w != tr.w_cmd), tr.clipped)
    assert tr.feasible.all()  # no NLP: every sample counts as feasible


def test_c3_and_euler_do_need_the_saturator() -> None:
    # So the test above is not vacuous for them: the unbounded laws ask for more than the limits
    # when the paper's 1.1 m initial error is fed to them (c3 asks v = 0.3 + 1.2·1.0 = 1.5 m/s).
    for variant in ("c3", "euler"):
        tr = run("circle-r1.5", {"variant": variant})
        assert tr.clipped[0] and np.max(np.abs(tr.v_cmd)) > tr.experiment.limits.v_max


# --- convergence on the circles --------------------------------------------------------------

# c3, c4 and tanh give exactly (V_r, W_r) at zero error, and the kinematic ZOH unicycle holding
# that command moves exactly along the reference arc: e = 0 is an exact fixed point of the
# sampled loop, with no discretisation floor. Each law is locally exponentially stable there at
# a slowest rate σ (1/s) that follows from its gains (see each module's docstring):
#   c3:   eigenvalues −K_x and −ζω_n ± iω_r of the linearisation → σ = ζω_n = 0.6 (any circle)
#   c4:   lateral loop ë_y + G_θ ė_y + V_r G_y e_y = 0 with G_θ = W_max (1 − |ŵ|) 0.3/E_θ →
#         σ = G_θ/2 when underdamped (it is on every paper circle), speed loop faster
#   tanh: control point at K1 K2 = 0.6, heading zero dynamics at V_r/a → σ = min of the two
# The saturated catch-up is over well before T_LINEAR = 20 s: the slowest surplus speed is
# tanh's K1 = 0.12 m/s per axis against a control-point error of about 1 m (≈ 8 s); c3 and c4
# have V_max − V_r = 0.25 m/s for 1.1 m. From then on the error, at most E_LINEAR = 1.5 m (more
# than the initial 1.12 m), decays at least like (1 + σt) e^(−σt) (allowing for a double
# pole, as c3's critical damping has), so over the last 30 s of 90 s (t ≥ 60 s)
#   ‖e‖ ≤ E_LINEAR (1 + σ Δ) e^(−σ Δ),  Δ = 60 s − T_LINEAR,
# plus a rounding floor of 1e-12 m.
T_LINEAR, E_LINEAR, FLOOR = 20.0, 1.5, 1e-12


def _sigma(variant: str, radius: float) -> float:
    if variant == "c3":
        return 0.6
    if variant == "c4":
        d = C4Controller()
        w_hat = min((V_R / radius) / W_MAX, 1.0 - d.reserve)
        g_theta = W_MAX * (1.0 - w_hat) * 0.3 / d.e_theta_scale
        g_y = W_MAX * (1.0 - w_hat) * 0.3 / d.e_y_scale
        assert g_theta**2 < 4 * V_R * g_y  # underdamped, so the decay rate is G_θ/2
        return g_theta / 2.0
    d = TanhController()
    return min(d.k1 * d.k2, V_R / d.a)


@pytest.mark.parametrize("scenario", list(CIRCLES))
@pytest.mark.parametrize("variant", ["c3", "c4", "tanh"])
def test_exact_fixed_point_laws_converge_on_circles(variant: str, scenario: str) -> None:
    sigma = _sigma(variant, CIRCLES[scenario])
    span = 60.0 - T_LINEAR
    bound = E_LINEAR * (1.0 + sigma * span) * math.exp(-sigma * span) + FLOOR
    tr = run(scenario, {"variant": variant})
    assert tr.e_norm[0] > 1.0  # the paper's initial error, so convergence is not trivial
    ss = steady_max(tr)
    assert ss < bound, f"steady-state max error {ss:.3g} m, bound {bound:.3g} m (sigma {sigma:g} 1/s)"
    # and it is the heading too, not only the position
    settled = tr.t >= 60.0
    assert np.max(np.abs(tr.e_theta[settled])) < 1e-2


def euler_floor(radius: float, k: float = 0.94) -> float:
    """The euler law's steady error on a circle (its module docstring): the ZOH unicycle moves
    along θ_n + W T0/2 where the Euler model assumes θ_n, missing by δ = V_r T0 · ω_r T0/2 per
    sample; the position error contracts by k per sample in a frame turning by ω_r T0, so
    e_ss = δ / |1 − k e^{iω_r T0}|."""
    w_r = V_R / radius
    return (V_R * T0 * w_r * T0 / 2.0) / abs(1.0 - k * cmath.exp(1j * w_r * T0))


@pytest.mark.parametrize("scenario", list(CIRCLES))
def test_euler_converges_to_its_discretisation_floor(scenario: str) -> None:
    # The floor formula is first order in ω_r T0 (≤ 0.02) and in e/r (≤ 0.005): 5 % covers it.
    # Both sides are checked: the law converges (upper), and what remains is the Euler model's
    # mismatch, not some other defect hiding under a loose bound (lower).
    floor = euler_floor(CIRCLES[scenario])
    tr = run(scenario, {"variant": "euler"})
    ss = steady_max(tr)
    assert 0.95 * floor < ss < 1.05 * floor, f"steady-state max error {ss:.4g} m, floor {floor:.4g} m"
    # e_θ,n+1 = k_θ e_θ,n: the heading reaches the target θez within rounding
    assert np.max(np.abs(tr.theta_ez[-301:-1] - tr.theta[-300:])) < 1e-9


@pytest.mark.parametrize("scenario", list(CIRCLES))
def test_euler_with_theta_ez_n_leaves_decimetres(scenario: str) -> None:
    # Documented comparison (issue 4): steering to θez,n drops the feed-forward θez,n+1 − θez,n,
    # so the heading lags its target by ω_r T0/(1 − k_θ) = 0.2–0.33 rad on the paper circles and
    # the robot drives each 3 cm step that far off Δ: a lateral miss of ≳ 0.03 · 0.2 m per sample,
    # amplified ≈ 16× by the position recursion — about 0.1 m, i.e. decimetres.
    good = steady_max(run(scenario, {"variant": "euler"}))
    bad = steady_max(run(scenario, {"variant": "euler", "theta_ez_step": "n"}))
    assert bad > 0.08, f"theta_ez_step n: steady-state max error {bad:.3g} m"
    assert bad > 10 * good, f"n: {bad:.3g} m against n+1: {good:.3g} m"


# --- c4: the limits by construction ------------------------------------------------------------


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_c4_commands_within_limits_before_clipping(scenario: str, model: str) -> None:
    tr = run(scenario, {"variant": "c4"}, model)
    lim = tr.experiment.limits
    assert np.all(np.abs(tr.v_cmd) <= lim.v_max)
    assert np.all(np.abs(tr.w_cmd) <= lim.w_max)
    assert not tr.clipped.any()


def test_c4_rule_base_is_bounded_everywhere() -> None:
    # Far beyond the paper's scenarios: any errors, feed-forwards up to the cap, exact bound.
    rng = np.random.default_rng(4)
    for _ in range(5000):
        e_x, e_y = rng.uniform(-5, 5, 2) * rng.choice([1e-3, 1.0, 10.0])
        e_th = rng.uniform(-math.pi, math.pi)
        v_hat = rng.uniform(0.0, 0.8)
        w_hat = rng.uniform(-0.8, 0.8)
        psi_v, psi_w = infer(e_x, e_y, e_th, v_hat, w_hat, 0.2, 0.1, 0.15)
        assert -1.0 <= psi_v <= 1.0 and -1.0 <= psi_w <= 1.0
        for lim in (0.55, 0.5, 0.1, 3.0):
            assert abs(lim * psi_v) <= lim and abs(lim * psi_w) <= lim
    # the partition of unity the bound relies on
    for u in np.linspace(-1.0, 1.0, 401):
        mu = memberships(float(u), 0.2)
        assert min(mu) >= 0.0 and abs(sum(mu) - 1.0) < 1e-15
    assert all(abs(c) <= 1.0 for row in TURN_TABLE for c in row)


def test_c4_within_limits_even_for_a_reference_beyond_them() -> None:
    # A circle asking V_r = 0.8 > V_max and W_r = 0.8 > W_max: the feed-forward is capped at
    # (1 − reserve) of each limit, the commands stay within the limits, nothing is clipped.
    exp = parse_spec({
        "duration": 30.0, "limits": {"v_max": 0.55, "w_max": 0.5},
        "trajectory": {"type": "circle", "radius": 1.0, "speed": 0.8},
        "controller": {"variant": "c4"}, "robot": {"model": "kinematic"},
    })
    tr = simulate(exp)
    assert np.all(np.abs(tr.v_cmd) <= 0.55) and np.all(np.abs(tr.w_cmd) <= 0.5)
    assert not tr.clipped.any()


def test_c4_zero_error_gives_the_reference_velocities() -> None:
    # The inverse-kinematics feed-forward: on the reference, V = V_r and W = W_r exactly enough
    # to make e = 0 a fixed point (the premise of the convergence bound above).
    psi_v, psi_w = infer(0.0, 0.0, 0.0, 0.3 / 0.55, 0.2 / 0.5, 0.2, 0.1, 0.15)
    assert 0.55 * psi_v == pytest.approx(0.3, abs=1e-15)
    assert 0.5 * psi_w == pytest.approx(0.2, abs=1e-15)


# --- tanh: its own bound ---------------------------------------------------------------------


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("scenario", list(PAPER_SCENARIOS))
def test_tanh_commands_within_its_bound_and_the_limits(scenario: str, model: str) -> None:
    tr = run(scenario, {"variant": "tanh"}, model)
    d = TanhController()
    for n in range(len(tr)):
        bv, bw = command_bound(float(tr.v_ref[n]), float(tr.w_ref[n]), d.a, d.k1)
        assert abs(tr.v_cmd[n]) <= bv * (1 + 1e-12)
        assert abs(tr.w_cmd[n]) <= bw * (1 + 1e-12)
    # with the default a, K1 the paper's scenarios need no clipping (module docstring)
    assert not tr.clipped.any()


# --- spec ------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", BASELINES)
def test_spec_rejects_unknown_keys_and_bad_gains(variant: str) -> None:
    base = {"trajectory": {"type": "circle"}, "robot": {"model": "kinematic"}}
    exp = parse_spec({**base, "controller": {"variant": variant}})
    assert exp.controller.variant == variant
    with pytest.raises(SpecError, match="unknown key"):
        parse_spec({**base, "controller": {"variant": variant, "gain": 1.0}})
    field = {"c3": "k_x", "c4": "e_x_scale", "euler": "k_x", "tanh": "a"}[variant]
    with pytest.raises(SpecError, match=f"controller.{field}"):
        parse_spec({**base, "controller": {"variant": variant, field: -1.0}})
