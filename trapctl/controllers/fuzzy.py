"""C4: a fuzzy tracking controller with velocity limitation by construction.

Source
------
The paper's C4 is the controller of its reference [3], described only as "fuzzy rules ...
combining the heuristic knowledge of the problem, the sector non linearity approach and the
inverse kinematic of the mobile platform" (§I); the paper gives neither its rules nor its
memberships, and our copy has no reference list. This module is a controller built from those
three ingredients, not a reproduction of [3]:

- **inverse kinematics**: the feed-forward is the reference's own (V_r, W_r), the velocities a
  unicycle on the reference needs;
- **sector nonlinearity**: the nonlinearity cos e_θ in the speed law is written exactly as a
  convex combination of its bounds ±1, with memberships (1 ± cos e_θ)/2;
- **heuristic knowledge**: rule tables on the body-frame errors ("reference ahead → speed up",
  "reference to the left or heading behind → turn left", bigger error → stronger action).

Errors (as in :mod:`trapctl.controllers.kanayama`), the reference seen from the robot:
e_x = cos θ (x_r − x) + sin θ (y_r − y), e_y = −sin θ (x_r − x) + cos θ (y_r − y),
e_θ = wrap(θ_r − θ) ∈ (−π, π].

Memberships
-----------
Each of e_x, e_y, e_θ has five sets NB, NS, ZE, PS, PB: triangles of half-width E centred at
−2E, −E, 0, E, 2E, the outer two saturating as shoulders (NB = 1 below −2E, PB = 1 above 2E),
with E = ``e_x_scale``, ``e_y_scale``, ``e_theta_scale``. They form a partition of unity (at
most two sets active, memberships summing to 1). For cos e_θ the sector sets are
ALIGNED: (1 + cos e_θ)/2 and OPPOSED: (1 − cos e_θ)/2.

Feed-forward with a reserve ρ (``reserve``): v̂ = min(V_r, (1 − ρ) V_max)/V_max ∈ [0, 1 − ρ],
ŵ = clip(W_r, ±(1 − ρ) W_max)/W_max ∈ [−(1 − ρ), 1 − ρ]. The feedback authority left is
1 − v̂ ≥ ρ and 1 − |ŵ| ≥ ρ of each limit, so a reference at a limit still leaves room to correct.

Rule base (consequents are singletons, normalised by the limit)
--------------------------------------------------------------
Speed, 2 × 5 rules: IF e_θ is S AND e_x is X THEN V/V_max = s_S v̂ + (1 − v̂) c_X, with
s_ALIGNED = +1, s_OPPOSED = −1 and

    e_x:   NB    NS    ZE    PS    PB
    c_X:  −1   −0.6    0    0.6    1

(heuristic: the reference ahead → faster, behind → slower or back up; small errors get the
larger slope 0.6/E, large ones saturate at the authority left).

Turn rate, 5 × 5 rules: IF e_y is Y AND e_θ is H THEN W/W_max = ŵ + (1 − |ŵ|) c_YH with

               e_θ:  NB     NS     ZE     PS     PB
    e_y  NB         −1     −0.9   −0.6   −0.3    0
         NS         −0.9   −0.6   −0.3    0      0.3
         ZE         −0.6   −0.3    0      0.3    0.6
         PS         −0.3    0      0.3    0.6    0.9
         PB          0      0.3    0.6    0.9    1

(c = 0.3 (i + j) on the set indices i, j ∈ {−2 … 2}, capped at ±1: turn toward the reference
when it lies to the left (e_y > 0) or the robot heads right of it (e_θ > 0); both together
turn harder; they cancel when the robot already converges).

Inference: product AND, weighted average of the singletons (zero-order Takagi–Sugeno):
out = Σ_r μ_r c_r / Σ_r μ_r. Since Σ_r μ_r = 1 here, near zero error this is
V ≈ V_r cos e_θ + (1 − v̂) V_max · 0.6 e_x/E_x and W ≈ W_r + (1 − |ŵ|) W_max · 0.3 (e_y/E_y + e_θ/E_θ):
the same structure as Kanayama's law, with the gains shrinking where the feed-forward already
uses the limit.

The limits by construction
--------------------------
Every consequent satisfies |s v̂ + (1 − v̂) c| ≤ v̂ + (1 − v̂) = 1 and
|ŵ + (1 − |ŵ|) c| ≤ |ŵ| + (1 − |ŵ|) = 1 because |s|, |c| ≤ 1. A weighted average with
non-negative weights lies between the smallest and the largest consequent, so the normalised
outputs ψ_v, ψ_w lie in [−1, 1], and V = V_max ψ_v, W = W_max ψ_w give |V| ≤ V_max,
|W| ≤ W_max. In floating point the average could round one ulp past ±1; ψ is clamped to
[−1, 1] (a change of at most one ulp, never a saturation of the law), and then
fl(V_max ψ) ≤ V_max exactly, since rounding is monotone and V_max · 1 is exact. The closed
loop's clipping is a counted guard that never fires (tests/test_baselines.py checks the commands
before clipping on the five paper scenarios).

Default tuning
--------------
E_x = 0.2 m, E_y = 0.1 m, E_θ = 0.15 rad, ρ = 0.2. Linearised about zero error, with
G_y = W_max (1 − |ŵ|) 0.3/E_y and G_θ = W_max (1 − |ŵ|) 0.3/E_θ the lateral loop is
ë_y + G_θ ė_y + V_r G_y e_y = 0 and the speed loop ė_x = −0.6 V_max (1 − v̂)/E_x · e_x. At the
paper's V_r = 0.3 m/s and limits this gives, on straight sides (ŵ = 0), ω_n = 0.67 rad/s and
ζ = 0.75; on the tightest paper circle (r = 1.5 m, ŵ = 0.4) ω_n = 0.52 rad/s and ζ = 0.58 —
about the speed of response of C3 (ω_n = 0.6 rad/s); the speed loop's rate is 0.75 1/s. The
scales were chosen from a sweep over E_x ∈ {0.1, 0.2, 0.3}, E_y ∈ {0.1 … 0.3},
E_θ ∈ {0.1 … 0.5} on the five paper scenarios with both plants: the ISE on the circles and the
eight varies by at most about 15 % over the whole grid, the square's by a factor of four, so
the square decides. E_θ = 0.1 would damp the tight circle better (ζ = 0.87) but raises the
square's ISE by half (23 against 15 m²·s, kinematic plant); E_θ ≥ 0.3 slows the convergence
on the circles (E_θ = 0.5: a steady error of about 5e-4 m over 60–90 s instead of 4e-9 m);
E_x = 0.1 raises the square's ISE by a quarter; E_x = 0.3 lowers it by 5 % but costs 3–4 % on
the circles. ρ = 0.2 keeps at least 20 % of each limit for feedback even for a reference at
the limits.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Setup
from trapctl.controllers.kanayama import body_errors

if TYPE_CHECKING:
    pass

__all__ = ["FuzzyController", "memberships", "SPEED_SINGLETONS", "TURN_TABLE", "infer"]

#: Consequent singletons of the speed feedback for e_x in NB, NS, ZE, PS, PB.
SPEED_SINGLETONS: tuple[float, ...] = (-1.0, -0.6, 0.0, 0.6, 1.0)

#: Consequent singletons of the turn feedback, rows e_y NB..PB, columns e_θ NB..PB.
TURN_TABLE: tuple[tuple[float, ...], ...] = tuple(
    tuple(max(-1.0, min(1.0, 0.3 * (i + j))) for j in range(-2, 3)) for i in range(-2, 3)
)


def memberships(u: float, scale: float) -> tuple[float, float, float, float, float]:
    """Degrees of NB, NS, ZE, PS, PB for input u: triangles of half-width ``scale`` centred at
    −2, −1, 0, 1, 2 times ``scale``, shoulders outside; they sum to 1."""
    z = u / scale
    if z <= -2.0:
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    if z >= 2.0:
        return (0.0, 0.0, 0.0, 0.0, 1.0)
    k = math.floor(z)  # -2 .. 1: z lies between centres k and k + 1
    frac = z - k
    mu = [0.0] * 5
    mu[k + 2] = 1.0 - frac
    mu[k + 3] = frac
    return (mu[0], mu[1], mu[2], mu[3], mu[4])


def _clamp_unit(x: float) -> float:
    # Rounding guard only: a weighted average of values in [−1, 1] is in [−1, 1] exactly,
    # in floating point it may land one ulp outside.
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def infer(
    e_x: float,
    e_y: float,
    e_th: float,
    v_hat: float,
    w_hat: float,
    e_x_scale: float,
    e_y_scale: float,
    e_th_scale: float,
) -> tuple[float, float]:
    """The normalised outputs (ψ_v, ψ_w) ∈ [−1, 1]² of the two rule bases.

    ``v_hat`` ∈ [0, 1) and ``w_hat`` ∈ (−1, 1) are the normalised feed-forwards v̂, ŵ.
    """
    # Speed: sector sets of cos e_θ × five sets of e_x.
    c = math.cos(e_th)
    sector = ((0.5 * (1.0 + c), 1.0), (0.5 * (1.0 - c), -1.0))  # (membership, sign s)
    mx = memberships(e_x, e_x_scale)
    num = den = 0.0
    for mu_s, sign in sector:
        for mu_x, cx in zip(mx, SPEED_SINGLETONS):
            mu = mu_s * mu_x
            if mu:
                num += mu * (sign * v_hat + (1.0 - v_hat) * cx)
                den += mu
    psi_v = _clamp_unit(num / den)
    # Turn: five sets of e_y × five sets of e_θ.
    my = memberships(e_y, e_y_scale)
    mt = memberships(e_th, e_th_scale)
    auth = 1.0 - abs(w_hat)
    num = den = 0.0
    for mu_y, row in zip(my, TURN_TABLE):
        if not mu_y:
            continue
        for mu_t, cyt in zip(mt, row):
            mu = mu_y * mu_t
            if mu:
                num += mu * (w_hat + auth * cyt)
                den += mu
    psi_w = _clamp_unit(num / den)
    return psi_v, psi_w


class FuzzyController:
    """The fuzzy tracking controller with velocity limitation (spec: ``variant: c4``)."""

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant == "c4"  # the registry builds this law for its variant only
        self._ref = reference
        self._v_max = float(setup.v_max)
        self._w_max = float(setup.w_max)
        self._ex = float(spec.e_x_scale)
        self._ey = float(spec.e_y_scale)
        self._et = float(spec.e_theta_scale)
        self._cap = 1.0 - float(spec.reserve)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        ref = self._ref
        th_r = float(ref.theta[n])
        e_x, e_y, e_th = body_errors(x, y, theta, float(ref.x[n]), float(ref.y[n]), th_r)
        cap = self._cap
        v_hat = min(max(float(ref.v[n]) / self._v_max, 0.0), cap)
        w_hat = max(-cap, min(cap, float(ref.w[n]) / self._w_max))
        psi_v, psi_w = infer(e_x, e_y, e_th, v_hat, w_hat, self._ex, self._ey, self._et)
        return Command(self._v_max * psi_v, self._w_max * psi_w, 0.0, 0.0, th_r)
