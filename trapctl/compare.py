"""Controller comparisons (paper §V.C): several controllers, one scenario, one table.

Two ways in, one table out:

- :func:`run_comparison` runs each controller on the same scenario, plant and seed and writes a
  compare folder: one run folder per controller, ``compare.mcap`` (every controller under its
  own topic prefix, so Foxglove replays them side by side), ``comparison.csv``, ``.json``,
  ``.md`` and the figures;
- :func:`compare_runs` rebuilds the same table and figures from finished run folders, from
  their MCAP logs alone.

The table is ranked by ISE (eq. 28). Its numbers are :func:`trapctl.metrics.compute_metrics`
of each Trace, so both ways give identical figures for the same runs.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.errors import LogError, OutputError, SpecError
from trapctl.folders import FolderKind, Placement, entries_of, json_object, placed_folder, regular_stat
from trapctl.mcaplog import is_trapctl_log
from trapctl.plots import COMPARISON_FIGURE_FILES, drawn_by_trapctl
from trapctl.runs import run_folder_problem
from trapctl.units import format_value, unit

if TYPE_CHECKING:
    from trapctl.spec import Experiment
    from trapctl.trace import Trace

__all__ = [
    "COMPARE_FOLDER",
    "compare_folder_problem",
    "PAPER_CONTROLLERS",
    "COLUMNS",
    "DEFAULT_COLUMNS",
    "Comparison",
    "select_columns",
    "figure_names",
    "comparison_rows",
    "run_comparison",
    "compare_runs",
    "load_runs",
    "REAL_LABEL",
    "scenario_key",
    "with_controller",
    "label_name",
    "TUNED_MARK",
    "REPORT_HTML",
    "write_report_html",
]

PAPER_CONTROLLERS = ("c1", "c2", "c3", "c4")

# (key in compute_metrics, column header, unit): the units are trapctl.units's.
COLUMNS: tuple[tuple[str, str, str], ...] = tuple(
    (key, head, unit(key))
    for key, head in (
        ("ise", "ISE"),
        ("iae", "IAE"),
        ("rmse", "RMSE"),
        ("settle_50mm_s", "settle 5 cm"),
        ("settle_10mm_s", "settle 1 cm"),
        ("steady_state_max_error", "steady max ‖e‖"),
        ("max_abs_v", "max |V|"),
        ("max_abs_w", "max |W|"),
        ("clipped_samples", "clipped"),
        ("infeasible_samples", "infeasible"),
    )
)

# What the terminal shows by default: the figures that rank and qualify a controller, narrow
# enough for an 80-column terminal with every number whole (``--wide``: all of COLUMNS).
DEFAULT_COLUMNS: tuple[str, ...] = (
    "ise",
    "iae",
    "settle_50mm_s",
    "steady_state_max_error",
    "clipped_samples",
    "infeasible_samples",
)
# Short names accepted by ``--columns`` besides the metric keys themselves.
COLUMN_ALIASES: dict[str, str] = {
    "settle": "settle_50mm_s",
    "settle5": "settle_50mm_s",
    "settle1": "settle_10mm_s",
    "steady": "steady_state_max_error",
    "max_v": "max_abs_v",
    "max_w": "max_abs_w",
    "clipped": "clipped_samples",
    "infeasible": "infeasible_samples",
    "gap": "gap_to_optimum",
}
# Columns a comparison with --bound adds: the gap to the best known optimum (the true gap is
# at least this), the gap to the certified lower bound (at most this), and the two figures.
BOUND_COLUMNS: tuple[tuple[str, str, str], ...] = tuple(
    (key, head, unit(key, short=True))
    for key, head in (
        ("gap_to_optimum", "gap to best known"),
        ("gap_bound", "gap at most"),
        ("optimum_ise", "best known optimum"),
        ("optimum_lower_bound", "optimum lower bound"),
    )
)

COMPARE_LOG = "compare.mcap"
#: The interactive report of a compare folder (``--html``; :func:`write_report_html`).
REPORT_HTML = "report.html"
#: The label of a run imported from a robot's recording in a comparison of finished runs.
REAL_LABEL = "real"

#: A tuned controller's label is its variant and this mark (``c2*``, from ``trapctl tune``);
#: file and topic names, which cannot hold it, write it ``-tuned`` (``c2-tuned``).
TUNED_MARK, _TUNED_NAME = "*", "-tuned"


def label_name(label: str) -> str:
    """A row's label as a run folder and a topic prefix name it: ``c2*`` is ``c2-tuned``."""
    return label.replace(TUNED_MARK, _TUNED_NAME)


def _label_of_name(name: str) -> str:
    return name.replace(_TUNED_NAME, TUNED_MARK)


Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Comparison:
    """The result of a comparison: rows ranked by ISE, the traces, and the folder written."""

    rows: list[dict[str, Any]]
    traces: dict[str, Trace]
    path: Path | None
    files: list[Path]


def compare_folder_problem(folder: Path, entries: list[Path]) -> str | None:
    """Why ``folder`` (its ``entries``) is not a compare folder as trapctl writes it, or None:
    it holds comparison.json (with ``scenario`` and ``rows``) and compare.mcap (a trapctl log);
    besides them only comparison.csv, comparison.md, the comparison figures and one run folder
    per controller it lists (each a run folder as trapctl writes it)."""
    names = {e.name for e in entries}
    for required in ("comparison.json", COMPARE_LOG):
        if required not in names:
            return f"no {required}"
    table = json_object(folder / "comparison.json")
    if table is None or "scenario" not in table or not isinstance(table.get("rows"), list):
        return "its comparison.json is not trapctl's"
    if not is_trapctl_log(folder / COMPARE_LOG):
        return f"its {COMPARE_LOG} is not a trapctl log"
    labels = {label_name(str(r.get("controller"))) for r in table["rows"] if isinstance(r, dict)}
    for e in entries:
        if e.name in ("comparison.json", COMPARE_LOG):
            continue
        if e.name in ("comparison.csv", "comparison.md", REPORT_HTML):
            if regular_stat(e) is None:
                return f"{e.name} is not a regular file"
        elif e.name in COMPARISON_FIGURE_FILES:
            if not drawn_by_trapctl(e):
                return f"{e.name} was not drawn by trapctl"
        elif e.name in labels and e.is_dir() and not e.is_symlink():
            sub = entries_of(e)
            problem = "unreadable" if sub is None else ("empty" if not sub else run_folder_problem(e, sub))
            if problem:
                return f"{e.name}/: {problem}"
        else:
            return f"{e.name} is not a file trapctl writes"
    return None


#: The compare folder, as :func:`trapctl.folders.place` places it.
COMPARE_FOLDER = FolderKind("compare", compare_folder_problem)


def with_controller(experiment: Experiment, variant: str, overrides: Sequence[Any] = ()) -> Experiment:
    """The same experiment with the controller replaced by ``variant`` at its defaults (the
    spec's own block if it is that variant), then ``overrides`` (``--set`` style, paths from
    the spec's root: ``controller.k_v=0.97``) applied to it."""
    from trapctl.spec import apply_overrides, parse_spec

    data = experiment.model_dump(mode="json")
    current = data["controller"]
    data["controller"] = current if current.get("variant") == variant else {"variant": variant}
    if not overrides:
        return parse_spec(data, f"--controllers {variant}")
    data = apply_overrides(data, list(overrides))
    labels = [o[0] if isinstance(o, tuple) else f"--set {o}" for o in overrides]
    return parse_spec(data, ", ".join(labels))


def scenario_key(experiment: Experiment) -> dict[str, Any]:
    """What must match for two runs to be comparable: everything but the controller and name."""
    data = experiment.model_dump(mode="json")
    data.pop("controller")
    data.pop("name")
    if data["trajectory"].get("type") == "csv":
        data["trajectory"].pop("file")  # where the file is (each run folder's copy) does not matter: its sha256 does
    return data


def comparison_rows(traces: dict[str, Trace]) -> list[dict[str, Any]]:
    """One row per controller (label → Trace): every compute_metrics figure, ranked by ISE."""
    from trapctl.metrics import compute_metrics

    rows = []
    for label, tr in traces.items():
        m = compute_metrics(tr)
        rows.append({"controller": label, **m})
    rows.sort(key=lambda r: (r["ise"], r["controller"]))
    for rank, row in enumerate(rows, start=1):
        row["rank"] = rank
    return rows


def figure_names() -> list[str]:
    """Every figure a comparison row holds (the keys of compute_metrics), in order; taken from
    a one-sample run, so the list can never drift from the metrics."""
    from trapctl.closedloop import simulate
    from trapctl.metrics import compute_metrics
    from trapctl.spec import parse_spec

    return list(compute_metrics(simulate(parse_spec({"duration": 0.1, "robot": {"model": "kinematic"}}))))


def select_columns(
    rows: Sequence[dict[str, Any]], columns: str | None = None, wide: bool = False
) -> list[tuple[str, str, str]]:
    """The (key, header, unit) columns of the table after rank and controller.

    ``columns``: a comma-separated list of metric keys or short names (``ise,iae,settle``);
    ``wide``: every column of :data:`COLUMNS`; neither: :data:`DEFAULT_COLUMNS`.
    Unknown names raise a :class:`SpecError` naming ``--columns`` with the closest name.
    """
    known = {k: (k, h, u) for k, h, u in COLUMNS + BOUND_COLUMNS}
    if columns is None:
        keys = [k for k, _, _ in COLUMNS] if wide else list(DEFAULT_COLUMNS)
        # With --bound the gap to the optimum is the table's point: shown by default too, next
        # to the ISE it is measured on (so a narrow terminal drops other columns first).
        if rows and "gap_to_optimum" in rows[0]:
            keys.insert(keys.index("ise") + 1, "gap_to_optimum")
            keys.insert(keys.index("gap_to_optimum") + 1, "gap_bound")
            if wide:
                keys[keys.index("gap_bound") + 1 : keys.index("gap_bound") + 1] = ["optimum_ise", "optimum_lower_bound"]
        return [known[k] for k in keys]
    available = [k for k in (rows[0] if rows else known) if k not in ("rank", "controller")]
    out = []
    for name in (c.strip() for c in columns.split(",")):
        if not name:
            continue
        key = COLUMN_ALIASES.get(name, name)
        if key not in available:
            import difflib

            names = sorted(set(available) | set(COLUMN_ALIASES))
            close = difflib.get_close_matches(name, names, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise SpecError(
                f"--columns {name}: no such column; {hint}"
                f"choose from {', '.join(sorted(COLUMN_ALIASES))} or a metric of summary.json"
            )
        out.append(known.get(key, (key, key, "")))
    if not out:
        raise SpecError("--columns: give at least one column, e.g. --columns ise,iae,settle")
    return out


def md_cell(text: str) -> str:
    """Text safe inside a Markdown (GFM) table cell: a bare ``|`` would end the cell, so
    ``|V|`` is written ``\\|V\\|``; a line break would end the row."""
    return " ".join(str(text).replace("\\", "\\\\").replace("|", "\\|").split())


def table_markdown(rows: Sequence[dict[str, Any]], title: str) -> str:
    """The comparison as a Markdown table, every column of :data:`COLUMNS`."""
    head = ["rank", "controller"] + [f"{h} ({u})" for _, h, u in COLUMNS]
    lines = [f"# {md_cell(title)}", "", "| " + " | ".join(map(md_cell, head)) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [md_cell(str(r["rank"])), md_cell(str(r["controller"]))] + [
            format_value(r[k], key=k) for k, _, _ in COLUMNS
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Ranked by ISE (eq. 28: T0·Σ over every sample from n = 0 of the squared "
        "position error). Settling: first time after which ‖e‖ stays below the band."
    )
    return "\n".join(lines) + "\n"


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    keys = ["rank", "controller"] + [k for k in rows[0] if k not in ("rank", "controller")]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for r in rows:
        w.writerow(["" if r[k] is None else repr(r[k]) if isinstance(r[k], float) else r[k] for k in keys])
    return buf.getvalue()


def _write_tables(folder: Path, rows: list[dict[str, Any]], title: str, meta: dict[str, Any]) -> list[Path]:
    out = []
    for name, text in (
        ("comparison.md", table_markdown(rows, title)),
        ("comparison.csv", _csv_text(rows)),
        ("comparison.json", json.dumps({**meta, "rows": rows}, indent=2, sort_keys=True, allow_nan=False) + "\n"),
    ):
        path = folder / name
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
        out.append(path)
    return out


def _figures(folder: Path, traces: dict[str, Trace], fmt: str = "png", dpi: float | None = None) -> list[Path]:
    from trapctl.plots import plot_comparison

    return list(plot_comparison(traces, folder, fmt=fmt, dpi=dpi))


def _write_log(folder: Path, traces: dict[str, Trace]) -> Path:
    import dataclasses

    from trapctl.mcaplog import TraceLogWriter
    from trapctl.runs import TRAJECTORY_FILE, build_summary, naming_trajectory

    path = folder / COMPARE_LOG
    # A csv trajectory is named by the copy in the controller's run folder, when there is one
    # (a comparison run from a spec), relative to compare.mcap as read_trace resolves it.
    traces = {
        label: dataclasses.replace(
            tr, experiment=naming_trajectory(tr.experiment, f"{label_name(label)}/{TRAJECTORY_FILE}")
        )
        if (folder / label_name(label) / TRAJECTORY_FILE).is_file()
        else tr
        for label, tr in traces.items()
    }
    with TraceLogWriter(path) as w:
        # Each prefix with its summary, so `inspect compare.mcap --prefix c1` has a stored column.
        w.add_many(
            [(tr, f"/{label_name(label)}") for label, tr in traces.items()],
            summaries=[build_summary(tr) for tr in traces.values()],
        )
    return path


def _final_name(out: str | Path | None, root: str | Path, name: str, tag: str = "") -> tuple[Path, bool]:
    """(final, numbered) of a compare folder: an automatic name is numbered at the end, like a
    run's (two compares in one second); ``tag`` (from :func:`trapctl.runs.override_tag`) ends
    it."""
    if out is None:
        stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        return Path(root) / f"{stamp}-{name}-compare{tag}", True
    return Path(out), False


def run_comparison(
    experiment: Experiment,
    variants: Sequence[str] = PAPER_CONTROLLERS,
    *,
    out: str | Path | None = None,
    root: str | Path = "runs",
    force: bool = False,
    progress: Progress | None = None,
    figures: bool = True,
    fig_format: str = "png",
    dpi: float | None = None,
    tag: str = "",
    bound: bool = False,
    variant_overrides: Mapping[str, Sequence[Any]] | None = None,
    tuned: Mapping[str, Mapping[str, Any]] | None = None,
    html: bool = False,
) -> Comparison:
    """Run every controller in ``variants`` on ``experiment``'s scenario and write the compare folder.

    ``variant_overrides``: variant → overrides of its block (``controller.k_v=0.97``), as
    ``compare --set c2.k_v=0.97`` gives them. ``tuned``: label → a whole controller block, run
    after the variants (``compare --tuned DIR`` gives ``c2*`` → the block ``trapctl tune`` found).

    ``progress(variant, done, total)`` reports each controller's simulation. ``fig_format``
    (png, svg, pdf) and ``dpi`` are the figures'; ``tag`` ends an automatic folder name.
    ``bound``: add the gap to the best known whole-run optimum and to its certified lower bound
    to every row (:func:`trapctl.optimum.add_gap_to_optimum`); every run is one more start of it.
    ``html``: also write the interactive ``report.html`` (needs ``trapctl[html]``, checked
    before anything runs).
    """
    from trapctl.runs import run_experiment

    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()

    tuned = dict(tuned or {})
    if not variants and not tuned:
        raise SpecError("--controllers: give at least one controller variant")
    if len(set(variants)) != len(variants):
        raise SpecError(f"--controllers: each variant once, got {','.join(variants)}")
    labels = [*variants, *tuned]
    if len({label_name(x) for x in labels}) != len(labels):
        raise SpecError(f"--tuned: each label once, got {','.join(labels)}")
    per = variant_overrides or {}
    unknown = sorted(set(per) - set(variants))
    if unknown:
        first = list(per[unknown[0]])[0]
        label = first[0] if isinstance(first, tuple) else f"{unknown[0]}: {first}"
        raise SpecError(f"{label}: {unknown[0]} is not among --controllers {','.join(variants)}")
    exps = {v: with_controller(experiment, v, per.get(v, ())) for v in variants}
    for label, block in tuned.items():  # the whole block, set as `--set controller={...}` sets it
        value = json.dumps(dict(block), allow_nan=False)
        exps[label] = with_controller(
            experiment, str(block.get("variant")), [(f"--tuned {label}", f"controller={value}")]
        )
    final, numbered = _final_name(out, root, experiment.name, tag)
    # locked from creation to placement: `trapctl clean` leaves a live compare alone
    with placed_folder(
        final, kind=COMPARE_FOLDER, temp_name=f"{experiment.name}-compare", numbered=numbered, force=force
    ) as folder:
        traces: dict[str, Trace] = {}
        for v, exp in exps.items():
            cb = None if progress is None else (lambda d, t, v=v: progress(v, d, t))
            res = run_experiment(exp, out=folder.tmp / label_name(v), progress=cb)
            traces[v] = res.trace
        meta = {"scenario": experiment.name, "source": "spec", "controllers": list(exps)}
        rows, files = _fill(
            folder.tmp, traces, f"Comparison: {experiment.name}", meta, figures, fig_format, dpi, bound, progress, html
        )
    return _placed(folder, rows, traces, files)


def _fill(
    tmp: Path,
    traces: dict[str, Trace],
    title: str,
    meta: dict[str, Any],
    figures: bool,
    fig_format: str = "png",
    dpi: float | None = None,
    bound: bool = False,
    progress: Progress | None = None,
    html: bool = False,
) -> tuple[list[dict[str, Any]], list[Path]]:
    """Write the table, compare.mcap and figures (and report.html with ``html``) into ``tmp``;
    return the rows and the files.

    With ``bound``, ``progress("best known optimum", done, total)`` reports the optimum's starts."""
    rows = comparison_rows(traces)
    opt = None
    if bound:  # the gap to the best known whole-run optimum (every run is a start too)
        from trapctl.optimum import add_gap_to_optimum, cached_optimum

        cb = None if progress is None else (lambda _what, d, t: progress("best known optimum", d, t))
        opt = cached_optimum(next(iter(traces.values())).experiment, runs=traces, progress=cb)
        add_gap_to_optimum(rows, opt)
        meta = {**meta, "optimum": opt.summary()}
    files = _write_tables(tmp, rows, title, meta)
    files.append(_write_log(tmp, traces))
    if figures:
        files += _figures(tmp, traces, fig_format, dpi)
        if opt is not None:
            from trapctl.plots import plot_optimum_path

            files.append(plot_optimum_path(traces, opt, tmp / f"optimum_path.{fig_format}", dpi=dpi))
    if html:
        files.append(write_report_html(tmp, rows, traces, title))
    return rows, files


def write_report_html(folder: Path, rows: Sequence[dict[str, Any]], traces: Mapping[str, Trace], title: str) -> Path:
    """Write the compare folder's ``report.html`` (:func:`trapctl.plots.html.compare_report_html`:
    the table of every column, sortable, and the paths, V, W, gains and error with hover) into
    ``folder`` atomically; its path. Needs ``trapctl[html]``."""
    from trapctl.folders import atomic_write
    from trapctl.plots.html import compare_report_html

    columns = list(COLUMNS) + [c for c in BOUND_COLUMNS if rows and c[0] in rows[0]]
    path = Path(folder) / REPORT_HTML
    atomic_write(path, compare_report_html(title, rows, traces, columns).encode("utf-8"))
    return path


def _placed(folder: Placement, rows: list[dict[str, Any]], traces: dict[str, Trace], files: list[Path]) -> Comparison:
    assert folder.path is not None
    return Comparison(
        rows=rows, traces=traces, path=folder.path, files=[folder.path / f.relative_to(folder.tmp) for f in files]
    )


def load_runs(run_dirs: Sequence[str | Path], sources: dict[str, str] | None = None) -> dict[str, Trace]:
    """Traces rebuilt from each run folder's ``run.mcap`` alone, labelled by controller; a run
    imported from a recording :data:`REAL_LABEL` (each by its folder's name when there are
    several).

    ``sources``, when given, is filled with label → where the trace came from (the folder,
    and the topic prefix inside a compare log), for messages that must name the folder."""
    import re

    from trapctl.mcaplog import log_prefixes, read_metadata, read_trace
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, SOURCE_METADATA

    found: list[tuple[Path, str, Trace, bool]] = []  # (folder, prefix, trace, from a recording)
    for d in run_dirs:
        d = Path(d)
        if d.name.startswith(PARTIAL_PREFIX):
            raise LogError(f"{d}: an unfinished (partial) run folder; run `trapctl clean` to remove it")
        log = d / LOG_FILE if d.is_dir() else d
        if d.is_dir() and not log.exists() and (d / COMPARE_LOG).exists():
            log = d / COMPARE_LOG  # a compare folder: its runs, from its compare.mcap
        if not log.exists():  # a FIFO or device exists too: reading refuses it by name
            raise LogError(f"{d}: no {LOG_FILE} or {COMPARE_LOG} here; give finished run or compare folders")
        prefixes = log_prefixes(log)
        if "" in prefixes or not prefixes:
            prefixes = [""]  # a run's log (read_trace says what is wrong with a foreign one)
        for prefix in prefixes:
            tr = read_trace(log, prefix)  # first: it says what is wrong with a foreign log
            found.append((d, prefix, tr, not prefix and read_metadata(log, SOURCE_METADATA) is not None))
    several = sum(real for *_, real in found) > 1
    traces: dict[str, Trace] = {}
    for d, prefix, tr, real in found:
        if real:  # a topic prefix's characters only: the label prefixes its topics in compare.mcap
            name = d.name if d.is_dir() else d.parent.name
            label = (re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or REAL_LABEL) if several else REAL_LABEL
        else:
            label = _label_of_name(prefix.strip("/")) or tr.experiment.controller.variant
        base, k = label, 2
        while label in traces:  # two runs of one variant: keep both, distinctly labelled
            label = f"{base}-{k}"
            k += 1
        traces[label] = tr
        if sources is not None:
            sources[label] = f"{d} ({prefix.strip('/')})" if prefix else str(d)
    return traces


def compare_runs(
    run_dirs: Sequence[str | Path],
    *,
    out: str | Path | None = None,
    root: str | Path = "runs",
    force: bool = False,
    mixed: bool = False,
    figures: bool = True,
    fig_format: str = "png",
    dpi: float | None = None,
    bound: bool = False,
    html: bool = False,
) -> Comparison:
    """The comparison of finished runs, from their logs.

    ``force`` replaces an existing ``out`` (only a compare folder trapctl wrote); ``mixed``
    allows runs of different scenarios (refused otherwise); ``html``: also ``report.html``.
    """
    if html:
        from trapctl.plots.html import require_plotly

        require_plotly()

    if len(run_dirs) < 1:
        raise SpecError("compare: give a spec or at least one run folder")
    where: dict[str, str] = {}
    traces = load_runs(run_dirs, where)
    keys = {label: scenario_key(tr.experiment) for label, tr in traces.items()}
    first_label, first = next(iter(keys.items()))
    for label, key in keys.items():
        if key != first and not mixed:
            diff = sorted(k for k in set(key) | set(first) if key.get(k) != first.get(k))
            raise SpecError(
                f"compare: {where[first_label]} and {where[label]} are different scenarios "
                f"(they differ in {', '.join(diff)}); pass --mixed to compare them anyway"
            )
    name = next(iter(traces.values())).experiment.name
    final, numbered = _final_name(out, root, name)
    with placed_folder(
        final, kind=COMPARE_FOLDER, temp_name=f"{name}-compare", numbered=numbered, force=force
    ) as folder:
        meta = {"scenario": name, "source": "logs", "runs": [str(Path(d)) for d in run_dirs]}
        rows, files = _fill(
            folder.tmp, traces, f"Comparison: {name} (from logs)", meta, figures, fig_format, dpi, bound, html=html
        )
    return _placed(folder, rows, traces, files)
