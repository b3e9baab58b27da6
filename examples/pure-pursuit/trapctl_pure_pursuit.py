"""Pure pursuit (Coulter, "Implementation of the Pure Pursuit Path Tracking Algorithm",
CMU-RI-TR-92-01, 1992) as a trapctl controller plugin.

Each sample the robot steers on the circular arc through a goal point on the reference,
the first preview sample at least ``lookahead`` metres away: curvature κ = 2 sin α / d, with
α the goal's bearing from the robot's heading and d its distance. The speed is the
reference's, corrected by how far the robot lags the reference's current point along its
heading. trapctl clips V and W to the limits afterwards, as for every controller.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from trapctl.controllers import Command, Setup
from trapctl.controllers.tunable import LOG


class Params(BaseModel):
    """The controller's parameters: ``controller.params`` in a trapctl spec."""

    model_config = ConfigDict(extra="forbid")

    lookahead: float = Field(0.6, gt=0, le=10, description="goal-point distance, m")
    speed_gain: float = Field(0.8, ge=0, le=100, description="along-track error to speed, 1/s")
    horizon: int = Field(100, ge=1, le=10_000, description="preview samples searched for the goal point")


class PurePursuit:
    Params = Params
    # What `trapctl tune --controller pure-pursuit` searches when no --space is given: a field of
    # Params -> (low, high, scale), scale "float", "log" or "int", as trapctl's built-ins declare
    # theirs. Each range holds the default and lies inside the field's bounds.
    TUNABLE = {
        "lookahead": (0.1, 3.0, LOG),  # m
        "speed_gain": (0.05, 10.0, LOG),  # 1/s
    }

    def __init__(self, setup: Setup) -> None:
        self.p: Params = setup.params
        self.ref = setup.reference
        self.last = len(self.ref.t) - 1

    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        ref, p = self.ref, self.p
        goal = min(n + p.horizon, self.last)
        for k in range(n, goal + 1):
            if math.hypot(ref.x[k] - x, ref.y[k] - y) >= p.lookahead:
                goal = k
                break
        dx, dy = ref.x[goal] - x, ref.y[goal] - y
        d = math.hypot(dx, dy)
        alpha = math.atan2(dy, dx) - theta
        kappa = 2.0 * math.sin(alpha) / d if d > 1e-9 else 0.0
        # Along-track error of the reference's current point, in the robot's frame.
        along = (ref.x[n] - x) * math.cos(theta) + (ref.y[n] - y) * math.sin(theta)
        v = max(0.0, float(ref.v[n]) + p.speed_gain * along)
        return Command(v, v * kappa)
