"""Sweeps (docs/architecture.md#sweeps): many runs from one sweep file, with statistics over seeds.

- :mod:`~trapctl.sweep.model`: the sweep file's pydantic model (a document of its own, so it
  lives here rather than in :mod:`trapctl.spec`, which holds the experiment spec);
- :mod:`~trapctl.sweep.expand`: sweep file → validated runs (grid, random axes, seeds);
- :mod:`~trapctl.sweep.executors`: the summary-only run and the local / Ray executors;
- :mod:`~trapctl.sweep.store`: the sweep folder: per-run summaries, results.csv, resume;
- :mod:`~trapctl.sweep.stats`: means and CIs over seeds, paired comparisons, figures, report.

Nothing here is imported by ``import trapctl.cli``.
"""

from __future__ import annotations
