"""An extended Kalman filter on the pose and the velocity loop, for a model-based law.

A real robot's odometry is noisy, its velocity loop's state (u, ω) is not measured, and its
loop's parameters are not those of the law's nominal model. The filter estimates, from the
measured poses and the commands applied, the state

    s = (x, y, θ, u, ω)                          (``adapt=False``)
    s = (x, y, θ, u, ω, a_u, g_u, a_ω, g_ω)      (``adapt=True``)

of the model that :class:`~trapctl.controllers.preview_gn.VelocityLoop` plans through: per
channel a first-order lag u̇ = −a u + a g c (rate a, 1/s; DC gain g), the command c held over
each sample, so that with α = e^{−aT0} and φ = (1 − α)/(a T0)

    u⁺ = α u + (1 − α) g c,        ū = φ u + (1 − φ) g c        (ū: the sample average),

and the pose moved by the exact chord of the averages (the unicycle held over the sample):

    x⁺ = x + ū T0 sinc(h) cos(θ + h),  y⁺ = y + ū T0 sinc(h) sin(θ + h),  θ⁺ = θ + ω̄ T0,
    h = ω̄ T0 / 2.

With ``adapt`` the rates and gains are states too (random walks): joint state and parameter
estimation, which lets the law's preview follow a robot whose loop is slower or faster, or
whose gain differs, from its nominal set. The Jacobian of the transition is in closed form
(derivatives of α, φ, the chord and its heading; :meth:`EKF.transition` returns both), the
measurement is the pose (H = [I₃ 0]), the heading innovation is wrapped to (−π, π].

Noise model (the law's own, never the plant's): the measurement covariance is
diag(σ_p², σ_p², σ_θ²) from ``noise`` (position m, heading rad); the process noise is
q_pose² on x, y, θ, q_vel² T0 on (u, ω) per sample (what the first-order model misses: the
cross terms of Martins et al.'s loop, unmodelled dynamics) and q_par² T0 on the parameters,
relative to their nominal values. Rates and gains are kept inside [¼, 4]× nominal.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EKF"]

#: Process noise: on the pose per sample (m, rad), on the velocities per second ((m/s)², (rad/s)²
#: per s, as a standard deviation), and on the parameters per second relative to nominal.
Q_POSE = 1e-4
Q_VEL = (0.03, 0.05)
Q_PAR = 0.05
#: The prior's standard deviation of the velocities (the robot starts at rest: small) and of
#: the parameters relative to nominal (a ±20 % model error is 1 σ).
P0_VEL = 0.01
P0_PAR = 0.2
#: Where the estimated rates and gains may go, relative to nominal.
PAR_RANGE = (0.25, 4.0)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class EKF:
    """The filter (see the module docstring). ``rates``/``gains``: the nominal a and g of the
    (V, W) channels; ``noise``: (σ_p, σ_θ) of the odometry the law assumes."""

    def __init__(
        self,
        T0: float,
        rates: tuple[float, float],
        gains: tuple[float, float],
        noise: tuple[float, float],
        adapt: bool,
        pose: tuple[float, float, float],
    ) -> None:
        self.T0 = T0
        self.adapt = adapt
        n = 9 if adapt else 5
        self.s = np.zeros(n)
        self.s[:3] = pose
        self.nominal = np.array([rates[0], gains[0], rates[1], gains[1]])
        if adapt:
            self.s[5:] = self.nominal
        p0 = [1e-8, 1e-8, 1e-8, P0_VEL**2, P0_VEL**2]
        if adapt:
            p0 += list((P0_PAR * self.nominal) ** 2)
        self.P = np.diag(p0)
        q = [Q_POSE**2] * 3 + [Q_VEL[0] ** 2 * T0, Q_VEL[1] ** 2 * T0]
        if adapt:
            q += list((Q_PAR * self.nominal) ** 2 * T0)
        self.Q = np.diag(q)
        sp, st = noise
        self.R = np.diag([sp * sp, sp * sp, st * st]) + 1e-12 * np.eye(3)
        self._lo = (PAR_RANGE[0] * self.nominal).tolist()
        self._hi = (PAR_RANGE[1] * self.nominal).tolist()
        # Where :meth:`transition` writes the Jacobian's entries other than the identity's
        # (flat indices, in the order it lists the values).
        if adapt:
            cells = [(0, 2), (1, 2)] + [(r, c) for r in (0, 1, 3) for c in (3, 5, 6)]
            cells += [(r, c) for r in (0, 1, 2, 4) for c in (4, 7, 8)]
        else:
            cells = [(0, 2), (1, 2), (0, 3), (1, 3), (3, 3), (0, 4), (1, 4), (2, 4), (4, 4)]
        self._fidx = np.array([r * n + c for r, c in cells])

    def parameters(self) -> tuple[float, float, float, float]:
        """The loop's (a_u, g_u, a_ω, g_ω) the filter holds now."""
        p = self.s[5:] if self.adapt else self.nominal
        return float(p[0]), float(p[1]), float(p[2]), float(p[3])

    def transition(self, s: np.ndarray, cu: float, cw: float) -> tuple[np.ndarray, np.ndarray]:
        """The state one sample on under the held command (cu, cw), and the Jacobian ∂s⁺/∂s."""
        T = self.T0
        sl = s.tolist()
        x, y, th, u, w = sl[:5]
        au, gu, aw, gw = sl[5:9] if self.adapt else self.nominal.tolist()
        (un, ub, dun, dub), (wn, wb, dwn, dwb) = _lag(au, gu, u, cu, T), _lag(aw, gw, w, cw, T)
        h = 0.5 * T * wb
        if abs(h) < 1e-4:
            sc, dsc = 1.0 - h * h / 6.0, -h / 3.0
        else:
            sc, dsc = math.sin(h) / h, (h * math.cos(h) - math.sin(h)) / (h * h)
        m = th + h
        cm, sm = math.cos(m), math.sin(m)
        chord = ub * T * sc
        out = np.array([x + chord * cm, y + chord * sm, th + T * wb, un, wn, *sl[5:]])
        # pose⁺ with respect to θ, ū and ω̄; ū depends on (u, a_u, g_u), ω̄ on (ω, a_ω, g_ω)
        xu, yu = T * sc * cm, T * sc * sm
        dch = ub * T * dsc * 0.5 * T
        xw = dch * cm - chord * sm * 0.5 * T
        yw = dch * sm + chord * cm * 0.5 * T
        F = np.eye(s.size)
        vals = [-chord * sm, chord * cm]
        if self.adapt:
            vals += [xu * dub[0], xu * dub[1], xu * dub[2], yu * dub[0], yu * dub[1], yu * dub[2]]
            vals += [dun[0], dun[1], dun[2]]
            vals += [xw * dwb[0], xw * dwb[1], xw * dwb[2], yw * dwb[0], yw * dwb[1], yw * dwb[2]]
            vals += [T * dwb[0], T * dwb[1], T * dwb[2], dwn[0], dwn[1], dwn[2]]
        else:
            vals += [xu * dub[0], yu * dub[0], dun[0], xw * dwb[0], yw * dwb[0], T * dwb[0], dwn[0]]
        F.flat[self._fidx] = vals
        return out, F

    def predict(self, cu: float, cw: float) -> None:
        """One sample on under the command (cu, cw) applied over it."""
        self.s, F = self.transition(self.s, cu, cw)
        self.P = F @ self.P @ F.T + self.Q

    def update(self, x: float, y: float, theta: float) -> None:
        """Correct with a measured pose (θ continuous; the innovation is wrapped)."""
        s, P = self.s, self.P
        s0, s1, s2 = s[:3].tolist()
        e = np.array([x - s0, y - s1, _wrap(theta - s2)])
        Sinv = _inv3((P[:3, :3] + self.R).tolist())
        PH = P[:, :3]
        K = PH @ Sinv  # P Hᵀ S⁻¹
        self.s = s + K @ e
        P = P - K @ PH.T
        self.P = 0.5 * (P + P.T)
        if self.adapt:
            lo, hi = self._lo, self._hi
            par = self.s[5:].tolist()
            for i in range(4):
                if not lo[i] <= par[i] <= hi[i]:
                    self.s[5 + i] = min(max(par[i], lo[i]), hi[i])


def _lag(
    a: float, g: float, v: float, c: float, T: float
) -> tuple[float, float, tuple[float, float, float], tuple[float, float, float]]:
    """One channel of the loop over a sample: v⁺, v̄ and their derivatives by (v, a, g)."""
    aT = a * T
    al = math.exp(-aT)
    ph = -math.expm1(-aT) / aT
    dph = (aT * al - (1.0 - al)) / (a * aT)  # ∂φ/∂a
    gc = g * c
    vn = al * v + (1.0 - al) * gc
    vb = ph * v + (1.0 - ph) * gc
    return vn, vb, (al, T * al * (gc - v), (1.0 - al) * c), (ph, dph * (v - gc), (1.0 - ph) * c)


def _inv3(S: list[list[float]]) -> np.ndarray:
    """The inverse of a symmetric positive definite 3 × 3 matrix, by cofactors."""
    (a, b, c), (_, d, e), (_, _, f) = S
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    D = a * f - c * c
    E = b * c - a * e
    G = a * d - b * b
    det = a * A + b * B + c * C
    return np.array([[A, B, C], [B, D, E], [C, E, G]]) / det
