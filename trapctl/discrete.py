"""The plant's discrete steps as CasADi expressions, shared by the MPC controllers and the
whole-run optimum (docs/architecture.md, "Whole-run optimum").

Each is the exact discrete model of one of trapctl's plants (:mod:`trapctl.robot`), written
in CasADi symbols so an NLP can differentiate it: the unicycle with the command held (ZOH) or
ramped (FOH) over the sample, and the Pioneer 3-AT velocity loop by the plant's own RK4.
CasADi itself is imported by :func:`require_casadi`, never at import time
(``pip install 'trapctl[mpc]'``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from trapctl.errors import SpecError
from trapctl.robot import GAUSS_NODES

__all__ = ["require_casadi", "zoh_step", "foh_step", "pioneer_step"]

#: sinc series switch: below this |u| the series 1 − u²/6 + u⁴/120 − u⁶/5040 is exact to 1e-22.
_SINC_SERIES = 1e-3


def require_casadi() -> Any:
    """Import CasADi or raise a one-line error naming the install command."""
    try:
        import casadi
    except ImportError:
        raise SpecError(
            "the whole-run optimum and the MPC controllers need CasADi: pip install 'trapctl[mpc]'"
        ) from None
    return casadi


def _ca_sinc(ca: Any, u: Any) -> Any:
    """sin(u)/u with its series near 0, smooth for CasADi's AD (if_else keeps 0/0 out)."""
    u2 = u * u
    series = 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0))
    safe = ca.if_else(ca.fabs(u) < _SINC_SERIES, 1.0, u)  # never divide by a vanishing u
    return ca.if_else(ca.fabs(u) < _SINC_SERIES, series, ca.sin(safe) / safe)


def zoh_step(ca: Any, s: Any, u: Any, T0: float) -> Any:
    """Exact unicycle step with the command held over the sample (ZOH), CasADi symbols."""
    half = 0.5 * u[1] * T0
    chord = u[0] * T0 * _ca_sinc(ca, half)
    mid = s[2] + half
    return ca.vertcat(s[0] + chord * ca.cos(mid), s[1] + chord * ca.sin(mid), s[2] + u[1] * T0)


def foh_step(ca: Any, s: Any, u0: Any, u1: Any, T0: float, panels: int) -> Any:
    """Unicycle step with V, W ramping from u0 to u1 (FOH): the plant's Gauss–Legendre rule."""
    xi, wi = np.polynomial.legendre.leggauss(GAUSS_NODES)
    nodes = (xi + 1.0) / 2.0
    weights = wi / 2.0
    dv = u1[0] - u0[0]
    dw = u1[1] - u0[1]
    sx = 0
    sy = 0
    for p in range(panels):
        for node, weight in zip(nodes, weights):
            sf = (p + float(node)) / panels
            th = s[2] + T0 * sf * (u0[1] + 0.5 * dw * sf)
            vw = (u0[0] + dv * sf) * float(weight)
            sx = sx + vw * ca.cos(th)
            sy = sy + vw * ca.sin(th)
    scale = T0 / panels
    return ca.vertcat(s[0] + sx * scale, s[1] + sy * scale, s[2] + T0 * (u0[1] + 0.5 * dw))


def pioneer_step(ca: Any, s: Any, u: Any, T0: float, theta: tuple[float, ...], substeps: int) -> Any:
    """One sample of the Martins et al. velocity loop by the plant's RK4 (no velocity clip)."""
    th1, th2, th3, th4, th5, th6 = theta
    a_ww, a_u, b_u = th3 / th1, th4 / th1, 1.0 / th1
    a_uw, a_w, b_w = th5 / th2, th6 / th2, 1.0 / th2
    cu = b_u * u[0]
    cw = b_w * u[1]
    h = T0 / substeps

    def f(z: Any) -> Any:
        return ca.vertcat(
            z[3] * ca.cos(z[2]),
            z[3] * ca.sin(z[2]),
            z[4],
            a_ww * z[4] * z[4] - a_u * z[3] + cu,
            -a_uw * z[3] * z[4] - a_w * z[4] + cw,
        )

    z = s
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + 0.5 * h * k1)
        k3 = f(z + 0.5 * h * k2)
        k4 = f(z + h * k3)
        z = z + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    return z
