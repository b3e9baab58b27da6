"""What every controller is: built from the experiment and the sampled reference, called once
per sample with the measured pose, returning a :class:`Command` before clipping
(docs/architecture.md, "Control law"). The variants that implement it are listed in
:data:`trapctl.controllers.VARIANTS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from trapctl.reference import ReferenceSamples
    from trapctl.spec import Experiment

__all__ = ["Command", "Controller", "Factory"]


@dataclass(frozen=True, slots=True)
class Command:
    """One sample's controller output, before clipping.

    ``k_v``, ``k_w``: gains used (0.0 where the law has none); ``theta_ez``: the heading the
    law steers to (θez,n+1 for the trapezoidal family), rad; ``feasible``: the gain NLP had a
    feasible point; ``iterations``: solver iterations; ``solve_time``: wall seconds choosing gains;
    ``solver_failure``: the solver found no feasible point although the NLP has one (certified by
    the exact solver), so the sample is not counted as infeasible.
    """

    v: float
    w: float
    k_v: float = 0.0
    k_w: float = 0.0
    theta_ez: float = 0.0
    feasible: bool = True
    iterations: int = 0
    solve_time: float = 0.0
    solver_failure: bool = False


class Controller(Protocol):
    def step(self, n: int, x: float, y: float, theta: float) -> Command:
        """Command for sample n from the measured pose (m, m, rad; θ continuous)."""
        ...


Factory = Callable[["Experiment", "ReferenceSamples"], Controller]
