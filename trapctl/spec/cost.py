"""The cost of a run, estimated before it starts (docs/architecture.md#experiment-spec): its
samples, integration steps and log size, and the limits above which a run is refused without
``--allow-large``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from trapctl.errors import SpecError

if TYPE_CHECKING:
    from trapctl.spec.models import Experiment

__all__ = ["MAX_LOG_BYTES", "MAX_STEPS", "LOG_BYTES_PER_SAMPLE", "run_cost", "check_cost"]

# Limits of a run that trapctl starts without --allow-large (docs/safety.md, "Limits"). Measured on the
# reference machine: ~120 µs per sample and ~2 µs per RK4 substep of the Pioneer model, and
# ~1.9 kB of run.mcap per sample; the limits are about 2 minutes and 1 GB of log. The log is now
# ~0.5 kB per sample at any run length (its trail costs O(1) per sample): 1.9 kB is kept as an
# upper bound, because the same sample count bounds what a sweep worker holds in memory without
# a log (5.3e5 samples), and that limit should not move with the log's encoding.
MAX_LOG_BYTES = 1_000_000_000
MAX_STEPS = 50_000_000
LOG_BYTES_PER_SAMPLE = 1_900


def run_cost(experiment: Experiment) -> dict[str, int]:
    """What a run of ``experiment`` costs, estimated before it starts.

    Returns ``samples`` (duration / sample_time + 1), ``substeps`` (RK4 steps per sample of
    the Pioneer model, 1 for the kinematic one), ``steps`` (samples × substeps) and
    ``log_bytes`` (samples × LOG_BYTES_PER_SAMPLE, the size of run.mcap).
    """
    samples = experiment.n_samples + 1
    substeps = int(getattr(experiment.robot, "substeps", 1))
    return {
        "samples": samples,
        "substeps": substeps,
        "steps": samples * substeps,
        "log_bytes": samples * LOG_BYTES_PER_SAMPLE,
    }


def _si(value: float, unit: str) -> str:
    for factor, prefix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if value >= factor:
            return f"{value / factor:.3g} {prefix}{unit}"
    return f"{value:.3g} {unit}"


def check_cost(experiment: Experiment, source: str) -> None:
    """Refuse a run above the limits (MAX_STEPS integration steps, MAX_LOG_BYTES of log), in
    one line naming the fields and the estimate; ``--allow-large`` skips this check."""
    cost = run_cost(experiment)
    if cost["steps"] <= MAX_STEPS and cost["log_bytes"] <= MAX_LOG_BYTES:
        return
    steps = (
        f" × {cost['substeps']} robot.substeps = {cost['steps']:.3g} integration steps" if cost["substeps"] > 1 else ""
    )
    raise SpecError(
        f"{source}: a very large run: {cost['samples']} samples (duration {experiment.duration:g} s "
        f"/ sample_time {experiment.sample_time:g} s){steps}, ≈ {_si(cost['log_bytes'], 'B')} of log; "
        f"the limits are {MAX_STEPS:.3g} integration steps and {_si(MAX_LOG_BYTES, 'B')} of log: "
        f"shorten duration, raise sample_time or lower robot.substeps, or pass --allow-large"
    )
