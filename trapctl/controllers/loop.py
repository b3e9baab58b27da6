"""The velocity loop a model-based law plans through, and the state it plans from.

A real robot does not move at the commanded speed: its velocity loop lags (Martins et al.:
u̇ = (θ3 ω² − θ4 u + u_ref)/θ1, ω̇ = (−θ5 u ω − θ6 ω + ω_ref)/θ2). :class:`VelocityLoop` is the
laws' linear model of it, one first-order lag per channel; :class:`LoopPredictor` keeps the
model's state from the commands applied (``observer: none``) or from the measured poses through
the :mod:`~trapctl.controllers.observer` filter (``ekf``, ``adaptive``: then the model's rates
and gains follow the filter's, and the command delay is estimated too, from the told one up,
by :class:`DelayBank`), and carries pose and state through the command delay. Used by
``preview-gn`` (:mod:`~trapctl.controllers.preview_gn`, where the equations are derived) and
``ltv-mpc`` (:mod:`~trapctl.controllers.mpc`), so that both plan with the same model.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from trapctl.controllers.base import Sent, Setup, sinc
from trapctl.controllers.observer import EKF
from trapctl.spec import ROBOT_PRESETS

__all__ = ["LoopPredictor", "VelocityLoop"]

#: Relative change of the adaptive filter's rates or gains that rebuilds the loop model.
REBUILD = 0.02


class LoopPredictor:
    """The loop model of a law's block (``velocity_loop`` resolved to a preset name,
    ``observer``, ``observer_noise``, ``delay_samples``) over a preview of H samples in blocks
    ``sizes``, and the state the law plans from: :meth:`predicted`. ``lag`` is the model now
    (rebuilt when the adaptive filter's parameters move by :data:`REBUILD`)."""

    def __init__(self, spec: Any, setup: Setup, H: int, sizes: np.ndarray) -> None:
        self._T0 = setup.sample_time
        self._H = H
        self._sizes = sizes
        self._sent = setup.sent
        self._delay = int(getattr(spec, "delay_samples", 0))
        self.lag = VelocityLoop.of(ROBOT_PRESETS[spec.velocity_loop].theta, self._T0, H, sizes)
        self._state = np.zeros(2)  # the model's (u, ω) at sample self._n
        self._n = 0
        self.observer = "adaptive" if spec.observer == "auto" else spec.observer
        noise = spec.observer_noise
        self._noise = (float(noise.position_std), float(noise.heading_std))
        self._ekf: EKF | None = None
        # With the adaptive observer, the command delay is estimated too (:class:`DelayBank`),
        # from the told one up: the filter and the prediction use the estimate.
        self._bank = DelayBank(self._T0, self.lag, self._delay, self._sent) if self.observer == "adaptive" else None

    @property
    def delay(self) -> int:
        """The command delay the law plans for now, samples (the told one, or the estimate)."""
        return self._delay

    def _rolled(self, n: int) -> np.ndarray:
        """The loop model's (u, ω) at sample n: its state rolled through the commands applied
        to the robot before n (those sent d samples earlier: zero before the run)."""
        lag = self.lag
        d = self._delay
        (au, aw), (bu, bw) = lag.alpha.tolist(), lag.beta.tolist()
        u, w = self._state.tolist()
        while self._n < n:  # one sample per call but the first: scalars
            j = self._n - d
            if j >= 0:
                u = au * u + bu * float(self._sent.v[j])
                w = aw * w + bw * float(self._sent.w[j])
            else:
                u *= au
                w *= aw
            self._n += 1
        self._state = np.array([u, w])
        return self._state

    def _observed(self, n: int, s0: tuple[float, float, float]) -> tuple[tuple[float, float, float], np.ndarray]:
        """The filter's pose and loop state at n from the measured pose ``s0`` (the
        :mod:`~trapctl.controllers.observer` EKF), the command applied over [n − 1, n) first;
        with ``adaptive``, the loop model follows the filter's rates and gains."""
        lag = self.lag
        if self._bank is not None:
            self._delay = self._bank.update(n, s0[2])
        ekf = self._ekf
        if ekf is None:
            ekf = self._ekf = EKF(self._T0, lag.rates, lag.gains, self._noise, self.observer == "adaptive", s0)
        else:
            j = n - 1 - self._delay
            ekf.predict(float(self._sent.v[j]), float(self._sent.w[j])) if j >= 0 else ekf.predict(0.0, 0.0)
        ekf.update(*s0)
        if ekf.adapt:
            au, gu, aw, gw = ekf.parameters()
            ra, ga = lag.rates, lag.gains
            if max(abs(au / ra[0] - 1), abs(aw / ra[1] - 1), abs(gu / ga[0] - 1), abs(gw / ga[1] - 1)) > REBUILD:
                self.lag = lag = VelocityLoop((au, aw), (gu, gw), self._T0, self._H, self._sizes)
        s = ekf.s
        return (float(s[0]), float(s[1]), float(s[2])), np.array([s[3], s[4]])

    def predicted(self, n: int, s0: tuple[float, float, float]) -> tuple[tuple[float, float, float], np.ndarray]:
        """:func:`~trapctl.controllers.base.predicted_pose` through the velocity loop: the pose
        and the loop's state at n + d."""
        if self.observer != "none":
            s0, x0 = self._observed(n, s0)
        else:
            x0 = self._rolled(n)
        lag = self.lag
        if self._delay == 0:
            return s0, x0
        T0 = self._T0
        (au, aw), (bu, bw) = lag.alpha.tolist(), lag.beta.tolist()
        (pu, pw), (ku, kw) = lag.phi.tolist(), lag.kappa.tolist()
        u, w = x0.tolist()
        x, y, th = s0
        lo = n - self._delay
        for j in range(lo, n):  # the commands applied at n … n + d − 1: sent at n − d … n − 1
            cu, cw = (float(self._sent.v[j]), float(self._sent.w[j])) if j >= 0 else (0.0, 0.0)
            ub = pu * u + ku * cu  # the sample averages
            wb = pw * w + kw * cw
            u = au * u + bu * cu
            w = aw * w + bw * cw
            half = 0.5 * T0 * wb
            chord = ub * T0 * sinc(half)
            x += chord * math.cos(th + half)
            y += chord * math.sin(th + half)
            th += T0 * wb
        return (x, y, th), np.array([u, w])


#: Delay hypotheses beyond the told one, the forgetting factor of their scores, and how much
#: lower a score must be to switch.
DELAY_SPAN = 5
DELAY_FORGET = 0.98
DELAY_SWITCH = 0.7


class DelayBank:
    """The command delay, estimated: for each d from the told delay to ``DELAY_SPAN`` more, the
    heading rate of the nominal loop's W channel rolled through the commands sent d samples
    earlier, scored by the exponentially forgotten squared miss of the measured heading
    increments T0·ω̄; the estimate is the best-scoring d (switched only to a score
    ``DELAY_SWITCH`` times the current one's: the estimate is sticky, so a velocity loop
    slower than the model is not taken for a delay). With noisy odometry the heading noise sets
    a floor under every score, and the estimate may stay on a delay near the true one; in
    closed loop it finds an untold delay (tests/test_observer.py)."""

    def __init__(self, T0: float, lag: VelocityLoop, told: int, sent: Sent) -> None:
        self._T0 = T0
        self._alpha, self._beta = float(lag.alpha[1]), float(lag.beta[1])
        self._phi, self._kappa = float(lag.phi[1]), float(lag.kappa[1])
        self._d = list(range(told, told + DELAY_SPAN + 1))
        self._w = [0.0] * len(self._d)
        self._score = [0.0] * len(self._d)
        self._best = 0
        self._sent = sent
        self._theta: float | None = None

    def update(self, n: int, theta: float) -> int:
        """The estimate at sample n, given the measured heading."""
        if self._theta is not None:
            step = theta - self._theta
            w_sent = self._sent.w
            for i, d in enumerate(self._d):
                j = n - 1 - d
                c = float(w_sent[j]) if j >= 0 else 0.0
                w = self._w[i]
                miss = step - self._T0 * (self._phi * w + self._kappa * c)
                self._w[i] = self._alpha * w + self._beta * c
                self._score[i] = DELAY_FORGET * self._score[i] + miss * miss
            i = min(range(len(self._d)), key=self._score.__getitem__)
            if self._score[i] < DELAY_SWITCH * self._score[self._best]:
                self._best = i
        self._theta = theta
        return self._d[self._best]


class VelocityLoop:
    """The law's linear model of a velocity loop, one first-order lag per channel (the module
    docstring of :mod:`~trapctl.controllers.preview_gn`, "Through the velocity loop"): for a
    command c held over a sample,

        u_{j+1} = α u_j + β c_j,    ū_j = φ u_j + κ c_j   (ū_j: the velocity's sample average),
        α = e^{−aT0}, β = (1 − α) b/a, φ = (1 − α)/(a T0), κ = (1 − φ) b/a,

    with a = θ4/θ1, b = 1/θ1 for V and a = θ6/θ2, b = 1/θ2 for W (Martins et al.'s model
    without its cross terms θ3 ω², θ5 u ω), i.e. rate a and DC gain g = b/a per channel
    (:meth:`of` builds it from θ1..θ6). Over a preview of H samples, ū = F x0 + L c with
    L lower triangular; ``LB`` = L times the move-blocking matrix (H × M per channel) and
    ``SB`` its running sum over j, which the block sensitivities need.
    """

    @classmethod
    def of(cls, theta: tuple[float, ...], T0: float, H: int, sizes: np.ndarray) -> VelocityLoop:
        """The lag model of a parameter set θ1..θ6: a = θ4/θ1, g = 1/θ4 for V; a = θ6/θ2,
        g = 1/θ6 for W."""
        th1, th2, _th3, th4, _th5, th6 = theta
        return cls((th4 / th1, th6 / th2), (1.0 / th4, 1.0 / th6), T0, H, sizes)

    def __init__(
        self, rates: tuple[float, float], gains: tuple[float, float], T0: float, H: int, sizes: np.ndarray
    ) -> None:
        self.rates = (float(rates[0]), float(rates[1]))
        self.gains = (float(gains[0]), float(gains[1]))
        al, be, ph, ka = [], [], [], []
        for a, g in zip(self.rates, self.gains, strict=True):
            aT = a * T0
            al.append(math.exp(-aT))
            be.append((1.0 - al[-1]) * g)
            ph.append(1.0 if abs(aT) < 1e-9 else -math.expm1(-aT) / aT)
            ka.append((1.0 - ph[-1]) * g)
        self.alpha = alpha = np.array(al)
        self.beta = np.array(be)
        self.phi = phi = np.array(ph)
        self.kappa = np.array(ka)
        lagidx, B = _loop_tables(H, sizes)
        # L[c][j, i] = φβ α^(j−1−i) below the diagonal, κ on it: one gather of the powers
        # (index H holds the zero above the diagonal; the diagonal's index H + 1 holds κ).
        powers = np.empty((2, H + 2))
        powers[:, :H] = (phi * self.beta)[:, None] * alpha[:, None] ** np.arange(H)[None, :]
        powers[:, H] = 0.0
        powers[:, H + 1] = self.kappa
        self.L = L = powers[:, lagidx]
        self.F = phi[:, None] * alpha[:, None] ** np.arange(H)[None, :]  # 2 × H: ū's response to x0
        self.LB = L @ B  # 2 × H × M
        self.SB = np.cumsum(self.LB[1], axis=0)

    def averages(self, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """The sample averages ū (2 × H) of the commands U (2 × H) from the state x0."""
        out = self.F * x0[:, None]
        out[0] += self.L[0] @ U[0]
        out[1] += self.L[1] @ U[1]
        return out


_LOOP_TABLES: dict[tuple[int, bytes], tuple[np.ndarray, np.ndarray]] = {}


def _loop_tables(H: int, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For :class:`VelocityLoop`: the gather index of its L (j − 1 − i below the diagonal, H
    above it, H + 1 on it) and the move-blocking matrix B (H × M), kept per (H, blocks)."""
    key = (H, sizes.tobytes())
    tables = _LOOP_TABLES.get(key)
    if tables is None:
        j = np.arange(H)
        lag = j[:, None] - 1 - j[None, :]
        idx = np.where(lag >= 0, lag, H)
        idx[j, j] = H + 1
        B = np.zeros((H, sizes.size))
        B[np.arange(H), np.repeat(np.arange(sizes.size), sizes)] = 1.0
        tables = _LOOP_TABLES[key] = (idx, B)
    return tables
