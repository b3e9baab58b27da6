"""Controllers by variant name, behind one small per-sample interface
(:mod:`trapctl.controllers.base`).

A controller is built from the experiment and called once per sample with the measured pose
and the reference; it returns a :class:`Command` before clipping. Clipping to the limits
happens in the closed loop (``simulate``), the same for every controller, so the applied
command never exceeds them. :data:`VARIANTS` is the one table of the built-in variants; the
MPC controllers import CasADi / OSQP only when one is built.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from trapctl.controllers.base import Command, Controller, Factory
from trapctl.controllers.euler import EulerController
from trapctl.controllers.fuzzy import FuzzyController
from trapctl.controllers.kanayama import KanayamaController
from trapctl.controllers.mpc import LTVMPC, NMPC
from trapctl.controllers.preview_gn import PreviewGN
from trapctl.controllers.tanh_sat import TanhController
from trapctl.controllers.trapezoidal import TrapezoidalController

if TYPE_CHECKING:
    from trapctl.reference import ReferenceSamples
    from trapctl.spec import Experiment

__all__ = ["Command", "Controller", "Factory", "make_controller", "register", "VARIANTS"]

#: variant name (``controller.variant``) -> the factory that builds it.
VARIANTS: dict[str, Factory] = {
    "c1": TrapezoidalController,
    "c2": TrapezoidalController,
    "c3": KanayamaController,
    "c4": FuzzyController,
    "euler": EulerController,
    "tanh": TanhController,
    "preview-gn": PreviewGN,
    "nmpc": NMPC,
    "ltv-mpc": LTVMPC,
}


def register(variant: str) -> Callable[[Factory], Factory]:
    """Class decorator: build ``controller.variant == variant`` with the decorated factory
    (it replaces a built-in of that name)."""

    def deco(factory: Factory) -> Factory:
        VARIANTS[variant] = factory
        return factory

    return deco


def make_controller(experiment: Experiment, reference: ReferenceSamples) -> Controller:
    """The controller named by ``experiment.controller.variant``."""
    variant = experiment.controller.variant
    try:
        factory = VARIANTS[variant]
    except KeyError:  # the spec validates variants, so this is a programming error
        raise ValueError(f"no controller registered for variant {variant!r}") from None
    return factory(experiment, reference)
