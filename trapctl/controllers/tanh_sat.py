"""``tanh``: a tanh-saturated kinematic controller on a point ahead of the axle.

Source
------
The paper's [1, 2] limit the commands with explicit saturation functions such as the
hyperbolic tangent. The law here is the kinematic controller of that school (Carelli and
co-workers; e.g. F. N. Martins, W. C. Celeste, R. Carelli, M. Sarcinelli-Filho,
T. F. Bastos-Filho, "An adaptive dynamic controller for autonomous mobile robot trajectory
tracking", Control Engineering Practice 16 (2008) 1354–1363, whose kinematic part it is).
The paper's reference list is not in our copy, so [1, 2] themselves are not identified.

Law
---
A control point at distance a > 0 ahead of the axle and its reference:

    h   = (x + a cos θ,   y + a sin θ)
    h_d = (x_r + a cos θ_r, y_r + a sin θ_r),   ḣ_d = V_r (cos θ_r, sin θ_r) + a W_r (−sin θ_r, cos θ_r)
    h̃   = h_d − h

    ḣ = K(θ) (V, W),   K(θ) = [[cos θ, −a sin θ], [sin θ, a cos θ]],   det K = a > 0
    (V, W) = K(θ)⁻¹ (ḣ_d + K1 tanh(K2 h̃))      (tanh per component)

so that, in continuous time, ḣ̃ = −K1 tanh(K2 h̃): each component of the control-point error
decays, linearly at rate K1 K2 when small and at the constant speed K1 when large. The heading
is not controlled directly; its zero dynamics φ = θ − θ_r obey
φ̇ = −(V_r/a) sin φ − W_r (1 − cos φ), stable at φ = 0 for V_r > 0 (rate V_r/a). At h̃ = 0,
φ = 0 the command is exactly (V_r, W_r), so on a circle with the kinematic ZOH plant the zero
error is an exact fixed point of the sampled loop (no discretisation floor). The reference is
taken at t_n and held over the sample.

Bound and default gains
-----------------------
K(θ)⁻¹ q = (q·(cos θ, sin θ), q·(−sin θ, cos θ)/a), so with q = ḣ_d + K1 tanh(K2 h̃) and
|tanh| < 1 per component:

    |V| ≤ |q| < |ḣ_d| + √2 K1,     |W| ≤ |q|/a < (|ḣ_d| + √2 K1)/a,     |ḣ_d| = √(V_r² + a² W_r²).

The worst case (heading across the reference velocity) needs |q| ≤ V_max and |q| ≤ a W_max.
The paper's limits are V_max = 0.55 m/s, W_max = 0.5 rad/s, and its most demanding reference is
the r = 1.5 m circle (V_r = 0.3 m/s, W_r = 0.2 rad/s). a W_max ≥ V_max needs a ≥ 1.1 m; a
larger a only raises |ḣ_d|, so a = 1.1 m maximises the admissible K1:
|ḣ_d| = √(0.09 + 1.21·0.04) = 0.372 m/s and K1 ≤ (0.55 − 0.372)/√2 = 0.126 m/s. Defaults:

    a = 1.1 m,   K1 = 0.12 m/s,   K2 = 5 1/m   (linear gain K1 K2 = 0.6 1/s)

With these the bound guarantees |V| ≤ 0.55 m/s and |W| ≤ 0.5 rad/s on the three paper circles
and the square's sides (|ḣ_d| ≤ 0.372 m/s; the square has W_r = 0). The eight is trapctl's own
default (``configs/eight.yaml``: A = 1.5 m, B = 1.0 m, period 60 s; the paper gives no numbers
for its eight), and it is tighter at the tips of its lobes (V_r = 0.107 m/s, |W_r| = 0.42 rad/s, |ḣ_d| up to 0.476 m/s):
there the worst-case bound allows 0.65 m/s and 0.59 rad/s, and only K1 ≤ 0.052 m/s would cover
it, at more than twice the ISE on the circles and the square (the catch-up speed of the
control point is K1 per axis). The defaults keep K1 = 0.12 m/s: near the reference the heading is aligned and
W ≈ W_r, far from the worst case, and on that default eight the commands stay within the limits
(max |W| = 0.43 rad/s; ``tests/test_baselines.py`` checks that none of the five paper scenarios
needs the saturator, with either plant) — by margin, not by the bound. K2 = 5 1/m makes the tanh
linear for control-point errors below ~0.1 m; larger K2 changes the ISE by < 10 % (the catch-up
is limited by K1), smaller K2 slows the final approach (K2 = 2: +25 % ISE). K1 K2 T0 = 0.06, far
from the 2/T0 stability edge of a discretised first-order loop.

What remains for ``simulate``'s counted saturator: references with larger |ḣ_d| (faster, or
tighter turns at speed, than the paper's), and transients with the heading across the
reference velocity. At the square's corners θ_r jumps (W_r = 0 there, so ḣ_d stays bounded),
but h_d jumps by a·√2 ≈ 1.56 m and the robot rounds the corner widely: a long lever arm is the
price of the bound; a = 0.2 m (Martins et al.'s scale) tracks corners tighter but asks up to
|W| = 1.1 rad/s in transients and needs the saturator.

``Command.theta_ez`` is θ_r, the heading the zero dynamics converge to (the law steers the
point, not the heading); ``k_v``, ``k_w`` are 0 (the law has no such gains).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Setup

if TYPE_CHECKING:
    pass

__all__ = ["TanhController", "command_bound"]


def command_bound(v_ref: float, w_ref: float, a: float, k1: float) -> tuple[float, float]:
    """The law's own bounds (|V| m/s, |W| rad/s) for a reference moving at (v_ref, w_ref)."""
    q = math.sqrt(v_ref * v_ref + a * a * w_ref * w_ref) + math.sqrt(2.0) * k1
    return q, q / a


class TanhController:
    """The tanh-saturated control-point law (spec: ``variant: tanh``)."""

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant == "tanh"  # the registry builds this law for its variant only
        self._ref = reference
        self._a = float(spec.a)
        self._k1 = float(spec.k1)
        self._k2 = float(spec.k2)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        ref, a, k1, k2 = self._ref, self._a, self._k1, self._k2
        th_r = float(ref.theta[n])
        v_r, w_r = float(ref.v[n]), float(ref.w[n])
        cr, sr = math.cos(th_r), math.sin(th_r)
        c, s = math.cos(theta), math.sin(theta)
        hx_err = (float(ref.x[n]) + a * cr) - (x + a * c)
        hy_err = (float(ref.y[n]) + a * sr) - (y + a * s)
        qx = v_r * cr - a * w_r * sr + k1 * math.tanh(k2 * hx_err)
        qy = v_r * sr + a * w_r * cr + k1 * math.tanh(k2 * hy_err)
        v = c * qx + s * qy
        w = (-s * qx + c * qy) / a
        return Command(v, w, 0.0, 0.0, th_r)
