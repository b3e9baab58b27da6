"""``euler``: the Euler-approximation linear-algebra controller, the trapezoidal law's ancestor.

Source
------
G. Scaglia et al., Control Engineering Practice, 2010: the paper's [11], cited as
"Linear algebra based controller design applied to a mobile robot". (Our copy of the paper has
no reference list, so the exact title, authors and pages are unverified.) The paper under
study (Serrano et al.) replaces this law's Euler model by the trapezoidal one and tunes its
gains per sample; here the gains are fixed, as in [11].

Law
---
The unicycle discretised by Euler, x_n+1 = x_n + T0 V_n cos θ_n, y_n+1 = y_n + T0 V_n sin θ_n,
θ_n+1 = θ_n + T0 W_n. Asking the position error to shrink by k per sample,
p_n+1 = p_ref,n+1 − k (p_ref,n − p_n), gives the linear system

    T0 V_n (cos θ_n, sin θ_n) = (Δx_n, Δy_n),
    Δx_n = x_ref,n+1 − k_x (x_ref,n − x_n) − x_n,   Δy_n = y_ref,n+1 − k_y (y_ref,n − y_n) − y_n,

which has an exact solution only if the heading points along Δ_n. That heading is the target,
indexed as in the trapezoidal law (docs/architecture.md#control-law) by the reference sample it reaches:
θez,n+1 = atan2(Δy_n, Δx_n), computed at sample n from p_ref,n+1, unwrapped to the branch
nearest θez,n (at n = 0 nearest θ_0; the robot heading is never wrapped). The least-squares
speed and the heading law θ_n+1 − θez,n+1 = k_θ (θ_n − θez,n) give

    V_n = (Δx_n cos θez,n+1 + Δy_n sin θez,n+1) / T0          (= |Δ_n| / T0 ≥ 0)
    W_n = (θez,n+1 − k_θ (θez,n − θ_n) − θ_n) / T0              (``theta_ez_step: n+1``)

with θez,n the target computed at the previous sample and θez,0 := θez,1 (as in docs/architecture.md#control-law: no
fictitious turn at rest). The increment θez,n+1 − θez,n is the law's feed-forward of the turn.

``theta_ez_step: n`` steers to θez,n instead, W_n = (θez,n − k_θ (θez,n − θ_n) − θ_n)/T0
= (1 − k_θ)(θez,n − θ_n)/T0: the feed-forward is gone, and on a reference turning at ω_r the
heading can follow only with the lag θez − θ = ω_r T0 / (1 − k_θ) (0.33 rad on the r = 1.5 m
circle at k_θ = 0.94), so the robot keeps a steady error of decimetres (0.18 m there). Kept
only as a documented comparison.

Steady state of the default law on a circle (kinematic ZOH plant). The heading error obeys
d_n+1 = k_θ d_n exactly (d_n = θez,n − θ_n), so θ_n → θez,n. But the ZOH unicycle moves over
the sample along its mid-sample heading θ_n + W_n T0/2 ≈ θez,n+1 − ω_r T0/2, not along θ_n as
the Euler model assumes: every step misses the intended point by δ ≈ v_r T0 · ω_r T0/2
sideways. In the frame turning with the reference (by ω_r T0 per sample) the error recursion
is e ← k e^{iω_r T0} e + δ, whose fixed point is

    |e_ss| ≈ (v_r T0 · ω_r T0 / 2) / |1 − k e^{iω_r T0}|      (4.8 mm on the r = 1.5 m circle)

— the discretisation floor of the Euler model, absent from the trapezoidal law (C2 converges to
rounding level with the same gains). Verified in ``tests/test_baselines.py``: on the three paper
circles the measured error over the last 30 s of 90 s matches this formula to a few per cent,
and the ``n`` variant's error is more than ten times larger.

Default gains
-------------
k_x = k_y = k_θ = 0.94, the paper's fixed value for C2 (§V.C), so ``euler`` and C2 differ only
in the discretisation (Euler vs trapezoidal). Any 0 < k < 1 contracts the Euler-model errors
by k per sample; k = 0.94 is a time constant T0/(1 − k) ≈ 1.7 s, so correcting a 0.1 m error
asks about 0.06 m/s on top of V_ref, well inside V_max − V_ref = 0.25 m/s. Closer to 1 raises
the steady floor above (∝ 1/(1 − k)); smaller k asks V = |Δ|/T0 ≈ (1 − k)|e|/T0 and saturates
longer after the start. The command is not bounded by the law: ``simulate`` clips it (the
paper's initial 1.1 m error for about the first 3 s) and counts the clipped samples.

``Command.k_v`` reports k_x (``k_y`` is in the spec; equal by default) and ``Command.k_w`` k_θ;
``Command.theta_ez`` is the heading the W law steers to (θez,n+1, or θez,n for ``n``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Setup

if TYPE_CHECKING:
    pass

__all__ = ["EulerController"]

# Below this |Δ| (m) the heading target is undefined (the robot already sits where the law
# wants it next sample): keep the previous θez.
_DELTA_EPS = 1e-12


def _unwrap_near(angle: float, near: float) -> float:
    """``angle`` plus the multiple of 2π that brings it nearest ``near``, rad."""
    return angle + 2.0 * math.pi * round((near - angle) / (2.0 * math.pi))


class EulerController:
    """Scaglia et al.'s Euler-model law with fixed gains (spec: ``variant: euler``)."""

    def __init__(self, setup: Setup) -> None:
        reference = setup.reference
        spec = setup.params
        assert spec.variant == "euler"  # the registry builds this law for its variant only
        self._ref = reference
        self._T0 = float(setup.sample_time)
        self._k_x = float(spec.k_x)
        self._k_y = float(spec.k_y)
        self._k_th = float(spec.k_theta)
        self._next = spec.theta_ez_step == "n+1"
        self._theta_ez_prev: float | None = None  # θez,n: computed at the previous sample

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        ref, T0 = self._ref, self._T0
        dx = float(ref.x[n + 1]) - self._k_x * (float(ref.x[n]) - x) - x
        dy = float(ref.y[n + 1]) - self._k_y * (float(ref.y[n]) - y) - y
        near = theta if self._theta_ez_prev is None else self._theta_ez_prev
        if math.hypot(dx, dy) <= _DELTA_EPS:
            th_next = near
        else:
            th_next = _unwrap_near(math.atan2(dy, dx), near)  # θez,n+1
        th_now = th_next if self._theta_ez_prev is None else self._theta_ez_prev  # θez,0 := θez,1
        v = (dx * math.cos(th_next) + dy * math.sin(th_next)) / T0
        target = th_next if self._next else th_now
        w = (target - self._k_th * (th_now - theta) - theta) / T0
        self._theta_ez_prev = th_next
        return Command(v, w, self._k_x, self._k_th, target)
