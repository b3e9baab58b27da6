"""Controllers by variant name, behind one small per-sample interface.

A controller is built from the experiment and called once per sample with the measured pose
and the reference; it returns a :class:`Command` before clipping. Clipping to the limits
happens in the closed loop (``simulate``), the same for every controller, so the applied
command never exceeds them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

if TYPE_CHECKING:
    from trapctl.reference import ReferenceSamples
    from trapctl.spec import Experiment

__all__ = ["Command", "Controller", "make_controller", "register", "VARIANTS"]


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
_REGISTRY: dict[str, Factory] = {}
VARIANTS = _REGISTRY  # read-only view by convention: variant name -> factory


def register(variant: str) -> Callable[[Factory], Factory]:
    """Class decorator: make a controller available under ``controller.variant``."""

    def deco(factory: Factory) -> Factory:
        _REGISTRY[variant] = factory
        return factory

    return deco


def make_controller(experiment: Experiment, reference: ReferenceSamples) -> Controller:
    """The controller named by ``experiment.controller.variant``."""
    _load_builtin()
    variant = experiment.controller.variant
    try:
        factory = _REGISTRY[variant]
    except KeyError:  # the spec validates variants, so this is a programming error
        raise ValueError(f"no controller registered for variant {variant!r}") from None
    return factory(experiment, reference)


def _load_builtin() -> None:
    # Importing a module registers its variants.
    from trapctl.controllers import euler, fuzzy, kanayama, tanh_sat, trapezoidal  # noqa: F401
    from trapctl.controllers import mpc, preview_gn  # noqa: F401  (issue 14; CasADi/OSQP imported when built)
