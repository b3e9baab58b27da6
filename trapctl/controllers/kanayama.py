"""C3: the nonlinear tracking law of Kanayama, Kimura, Miyazaki and Noguchi.

Source
------
Y. Kanayama, Y. Kimura, F. Miyazaki, T. Noguchi, "A stable tracking control method for an
autonomous mobile robot", Proc. IEEE ICRA 1990, pp. 384–389. The paper's C3 cites a
nonlinear tracking strategy ([18]) that its text does not identify; this classic law stands in
for it.

Law
---
Body-frame errors of the reference pose seen from the robot (θ continuous, e_θ wrapped):

    e_x =  cos θ (x_r − x) + sin θ (y_r − y)
    e_y = −sin θ (x_r − x) + cos θ (y_r − y)
    e_θ = wrap(θ_r − θ)  in (−π, π]

    v = v_r cos e_θ + K_x e_x
    ω = ω_r + v_r (K_y e_y + K_θ sin e_θ)

evaluated at sample n with the reference (x_r, y_r, θ_r, v_r, ω_r) at t_n and held over the
sample. Kanayama et al. prove global asymptotic stability for v_r > 0 with the Lyapunov
function (e_x² + e_y²)/2 + (1 − cos e_θ)/K_y. The law has no bound on its output: the closed
loop (``simulate``) clips it to |V| ≤ V_max, |W| ≤ W_max and counts the clipped samples.

Default gains
-------------
Linearised about e = 0 on a straight reference (ω_r = 0) the errors obey
ė_x = −K_x e_x and ë_y + v_r K_θ ė_y + v_r² K_y e_y = 0, so with natural frequency ω_n and
damping ζ at the design speed v_r:

    K_y = ω_n² / v_r²,   K_θ = 2 ζ ω_n / v_r,   K_x = 2 ζ ω_n.

Design point: v_r = 0.3 m/s (every paper scenario), ζ = 1 (critical damping, Kanayama's own
choice K_θ = 2 √K_y), ω_n = 0.6 rad/s → K_x = 1.2 1/s, K_y = 4 1/m², K_θ = 4 1/m. On a circle
(ω_r ≠ 0) the linearisation (ė_x = ω_r e_y − K_x e_x, ė_y = −ω_r e_x + v_r e_θ,
ė_θ = −v_r K_y e_y − v_r K_θ e_θ) has, with these gains, the eigenvalues −1.2 and −0.6 ± iω_r:
the turn only rotates the modes, every decay rate stays ≥ 0.6 1/s. Why ω_n = 0.6 rad/s:

- The sampled loop: ω_n T0 = 0.06 ≪ 1, so the ZOH at T0 = 0.1 s barely moves the poles.
- The limits near the reference: the lateral feedback in ω is ω_n²/v_r · e_y = 1.2 e_y rad/s,
  and on the tightest paper circle (ω_r = 0.2 rad/s) W_max leaves 0.3 rad/s of authority, so
  lateral errors up to 0.25 m are corrected without saturating W; the speed feedback K_x e_x
  stays within V_max − v_r = 0.25 m/s for e_x up to 0.2 m. The paper's initial error (1.1 m
  on the circles) saturates both at first whatever ω_n (v = 1.5 m/s asked at t = 0); the
  saturated phase ends within 4–5 s for every ω_n from 0.3 to 2 rad/s, after which the loop
  runs linear and converges.
- A sweep over ω_n ∈ {0.3 … 2} on the five paper scenarios (both plants): the circles' ISE is
  flat from 0.6 up (within 2 %); ω_n = 0.3 doubles the square's ISE; ω_n ≥ 1 improves the
  eight's by 20–30 % but narrows the linear band below 0.1 m and clips more samples at the
  square's corners (524 at ω_n = 1 against 418). 0.6 is the knee: the slowest rate that keeps the
  paper's curves near their best, with the widest unsaturated band.

On a circle with the kinematic ZOH plant e = 0 is an exact fixed point of the sampled loop
(the command is then (v_r, ω_r), and a unicycle holding it over T0 moves exactly along the
reference arc), so the error decays to rounding level, not to a discretisation floor.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Setup

if TYPE_CHECKING:
    pass

__all__ = ["KanayamaController", "body_errors", "wrap"]


def wrap(angle: float) -> float:
    """Angle mapped to (−π, π], rad (Python's ``%`` keeps the result in [0, 2π))."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def body_errors(x: float, y: float, theta: float, x_r: float, y_r: float, theta_r: float) -> tuple[float, float, float]:
    """(e_x m, e_y m, e_θ rad): the reference pose in the robot's frame, e_θ wrapped to (−π, π]."""
    dx, dy = x_r - x, y_r - y
    c, s = math.cos(theta), math.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy, wrap(theta_r - theta)


class KanayamaController:
    """Kanayama et al.'s law with fixed gains K_x, K_y, K_θ (spec: ``variant: c3``)."""

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant == "c3"  # the registry builds this law for its variant only
        self._ref = reference
        self._k_x = float(spec.k_x)
        self._k_y = float(spec.k_y)
        self._k_th = float(spec.k_theta)

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        ref = self._ref
        th_r = float(ref.theta[n])
        v_r, w_r = float(ref.v[n]), float(ref.w[n])
        e_x, e_y, e_th = body_errors(x, y, theta, float(ref.x[n]), float(ref.y[n]), th_r)
        v = v_r * math.cos(e_th) + self._k_x * e_x
        w = w_r + v_r * (self._k_y * e_y + self._k_th * math.sin(e_th))
        return Command(v, w, 0.0, 0.0, th_r)
