"""The tune folder: what a study writes, and reading it back.

``tunes/<UTC YYYYmmdd-HHMMSS>-<variant>/`` (or ``--out``), placed whole by
:func:`trapctl.folders.placed_folder` (locked temporary sibling, fsync, rename):

- ``study.yaml``: the study as it was started: controller, objective, sampler, seed, budget,
  batch, the space, the default block, every training and held-out spec resolved; what
  ``--resume`` continues from;
- ``trials.csv``: one row per finished trial, by trial number: ``trial``, ``status`` (``ok`` /
  ``fail``), each parameter (``controller.k_v``), each training spec's ISE (``ise:<spec>``)
  and, with ``--objective gap``, its gap to the spec's optimum (``gap:<spec>``), ``objective``,
  ``error``; floats exactly (repr), no wall-clock figure, so it is byte-identical for any
  executor, worker count or interruption;
- ``optima.json`` (``--objective gap``): each spec's whole-run optimum;
- ``best.yaml``: the tuned controller block; ``specs/<name>.yaml``: each training and held-out
  spec with it, runnable by ``trapctl run``;
- ``results.json``: the best trial, default vs tuned on every spec; ``report.md`` and
  ``history.png`` drawn from it and the trials; ``timing.json``: the wall clock.

An interrupted study (Ctrl-C, SIGTERM) is placed too, with ``study.yaml``, the finished
trials and nothing of the end (no ``best.yaml``): ``trapctl tune --resume DIR`` finishes it.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trapctl.errors import SpecError
from trapctl.folders import FolderKind, entries_of, json_object, read_small, regular_stat, yaml_object
from trapctl.sweep.store import format_cell
from trapctl.tune.space import CHOICE, Dim, Space

__all__ = [
    "STUDY_FILE",
    "TRIALS_FILE",
    "OPTIMA_FILE",
    "BEST_FILE",
    "RESULTS_FILE",
    "REPORT_FILE",
    "HISTORY_FILE",
    "TIMING_FILE",
    "SPECS_DIR",
    "DEFAULT_ROOT",
    "OK",
    "FAIL",
    "Trial",
    "TUNE_FOLDER",
    "tune_folder_problem",
    "trial_columns",
    "trials_text",
    "read_trials",
    "read_study_document",
    "best_text",
    "tuned_label",
    "load_tuned",
    "tuned_budget",
    "dumps_json",
]

STUDY_FILE = "study.yaml"
TRIALS_FILE = "trials.csv"
OPTIMA_FILE = "optima.json"
BEST_FILE = "best.yaml"
RESULTS_FILE = "results.json"
REPORT_FILE = "report.md"
HISTORY_FILE = "history.png"
TIMING_FILE = "timing.json"
SPECS_DIR = "specs"
DEFAULT_ROOT = Path("tunes")
OK, FAIL = "ok", "fail"
#: What marks a study document as trapctl's (and its format).
FORMAT_KEY, FORMAT = "trapctl_tune", 1


@dataclass
class Trial:
    """One finished trial: its parameters (field path → value), each training spec's ISE and
    gap (spec name → value, None where the run failed or there is no gap), the objective
    (None unless ``status`` is ``ok``) and the first error."""

    number: int
    params: dict[str, Any]
    status: str
    ise: dict[str, float | None] = field(default_factory=dict)
    gap: dict[str, float | None] = field(default_factory=dict)
    objective: float | None = None
    error: str | None = None


def trial_columns(space: Space, names: Sequence[str], gap: bool) -> list[str]:
    """The header of trials.csv."""
    metrics = [f"ise:{n}" for n in names] + ([f"gap:{n}" for n in names] if gap else [])
    return ["trial", "status", *(d.column for d in space), *metrics, "objective", "error"]


def trials_text(trials: Sequence[Trial], space: Space, names: Sequence[str], gap: bool) -> str:
    """trials.csv: every trial in number order (cells as :func:`trapctl.sweep.store.format_cell`)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(trial_columns(space, names, gap))
    for t in sorted(trials, key=lambda t: t.number):
        row: list[Any] = [t.number, t.status, *(t.params.get(d.path) for d in space)]
        row += [t.ise.get(n) for n in names] + ([t.gap.get(n) for n in names] if gap else [])
        row += [t.objective, t.error]
        writer.writerow([format_cell(v) for v in row])
    return buf.getvalue()


def _number(cell: str, where: str) -> float | None:
    if cell == "":
        return None
    try:
        return float(cell)
    except ValueError:
        raise SpecError(f"{where}: {cell!r} is not a number") from None


def _param(dim: Dim, cell: str, where: str) -> Any:
    if dim.scale == CHOICE:
        for c in dim.choices:
            if format_cell(c) == cell:
                return c
        raise SpecError(f"{where}: {cell!r} is not one of the choices of {dim.path}")
    try:
        return int(cell) if dim.scale == "int" else float(cell)
    except ValueError:
        raise SpecError(f"{where}: {cell!r} is not a value of {dim.path}") from None


def read_trials(path: Path, space: Space, names: Sequence[str], gap: bool, budget: int) -> dict[int, Trial]:
    """The finished trials recorded in a study's trials.csv, by number (for ``--resume``).

    Anything that is not a trials.csv of this study is refused, naming the file and the line."""
    raw = read_small(path)
    if raw is None:
        raise SpecError(f"{path}: missing or not a regular file; this is not a study folder trapctl wrote")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not a text file") from None
    rows = list(csv.reader(io.StringIO(text)))
    expected = trial_columns(space, names, gap)
    if not rows or rows[0] != expected:
        raise SpecError(f"{path}: its columns are not those of the study in {path.parent / STUDY_FILE}")
    out: dict[int, Trial] = {}
    for line, row in enumerate(rows[1:], start=2):
        where = f"{path}:{line}"
        if len(row) != len(expected):
            raise SpecError(f"{where}: {len(row)} cells, expected {len(expected)}")
        cells = dict(zip(expected, row))
        try:
            number = int(cells["trial"])
        except ValueError:
            raise SpecError(f"{where}: trial {cells['trial']!r} is not a number") from None
        if not 0 <= number < budget or number in out:
            raise SpecError(f"{where}: trial {number} is not one of the study's {budget} trials, or is listed twice")
        status = cells["status"]
        if status not in (OK, FAIL):
            raise SpecError(f"{where}: status {status!r}: expected {OK} or {FAIL}")
        params = {d.path: _param(d, cells[d.column], where) for d in space}
        objective = _number(cells["objective"], where)
        if (status == OK) != (objective is not None):
            raise SpecError(f"{where}: an ok trial has an objective, a failed one has none")
        out[number] = Trial(
            number,
            params,
            status,
            ise={n: _number(cells[f"ise:{n}"], where) for n in names},
            gap={n: _number(cells[f"gap:{n}"], where) for n in names} if gap else {},
            objective=objective,
            error=cells["error"] or None,
        )
    return out


def read_study_document(folder: Path) -> dict[str, Any]:
    """The study a folder records (its study.yaml), refused unless a tune folder wrote it."""
    from trapctl.spec import read_yaml

    path = folder / STUDY_FILE
    if not folder.is_dir():
        raise SpecError(f"--resume {folder}: not a folder; give a tune folder (it holds {STUDY_FILE})")
    if regular_stat(path) is None:
        raise SpecError(f"--resume {folder}: no {STUDY_FILE} here; this is not a tune folder")
    data, _ = read_yaml(path)
    if not isinstance(data, dict) or data.get(FORMAT_KEY) != FORMAT:
        raise SpecError(f"{path}: not a study trapctl tune wrote")
    return data


def best_text(block: dict[str, Any], comment: str) -> str:
    """best.yaml: a comment line on where it comes from, then the tuned controller block."""
    import yaml

    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + yaml.safe_dump(block, sort_keys=False, allow_unicode=True)


def tuned_label(variant: str) -> str:
    """How tables name a tuned controller: ``c2*``."""
    return f"{variant}*"


def load_tuned(folder: str | Path) -> tuple[str, dict[str, Any]]:
    """(label, controller block) of a finished tune folder: ``("c2*", {variant: c2, …})``.

    Refused (one :class:`SpecError` naming ``--tuned`` and the folder) unless it is a tune
    folder as trapctl writes it, finished, whose best.yaml is a block of the study's controller."""
    from trapctl.spec import read_yaml

    folder = Path(folder)
    path = folder / BEST_FILE
    if not folder.is_dir():
        raise SpecError(f"--tuned {folder}: not a folder; give a folder that `trapctl tune` wrote")
    if regular_stat(path) is None:
        why = (
            f"an unfinished study (no {BEST_FILE}): finish it with `trapctl tune --resume {folder}`"
            if regular_stat(folder / STUDY_FILE) is not None
            else f"no {BEST_FILE} here; give a folder that `trapctl tune` wrote"
        )
        raise SpecError(f"--tuned {folder}: {why}")
    entries = entries_of(folder)
    problem = "unreadable" if entries is None else tune_folder_problem(folder, entries)
    if problem:
        raise SpecError(f"--tuned {folder}: not a tune folder ({problem}); give a folder that `trapctl tune` wrote")
    data, _ = read_yaml(path)
    if not isinstance(data, dict) or not isinstance(data.get("variant"), str):
        raise SpecError(f"{path}: not a controller block (a mapping with a variant)")
    study = yaml_object(folder / STUDY_FILE) or {}
    if study.get("controller") != data["variant"]:
        raise SpecError(
            f"{path}: a block of {data['variant']}, but the study in {folder / STUDY_FILE} tunes "
            f"{study.get('controller')}; this is not a tune folder as trapctl wrote it"
        )
    return tuned_label(data["variant"]), data


def tuned_budget(folder: str | Path) -> dict[str, Any]:
    """What a finished tune folder was tuned with: trials, batch, sampler, seed, objective and
    the training specs' names (from its study.yaml); two studies with equal budgets had the
    same rule."""
    study = yaml_object(Path(folder) / STUDY_FILE) or {}
    budget = {k: study.get(k) for k in ("trials", "batch", "sampler", "seed", "objective")}
    train = study.get("train")
    budget["train"] = (
        [str(s.get("name")) if isinstance(s, dict) else "?" for s in train or ()] if isinstance(train, list) else []
    )
    return budget


_FILES = (TRIALS_FILE, OPTIMA_FILE, BEST_FILE, RESULTS_FILE, REPORT_FILE, TIMING_FILE)


def tune_folder_problem(folder: Path, entries: list[Path]) -> str | None:
    """Why ``folder`` is not a tune folder as trapctl writes it, or None: its study.yaml is a
    study's; besides it only the files above, history.png drawn by matplotlib, and specs/
    holding YAML files."""
    from trapctl.plots import drawn_by_trapctl

    study = yaml_object(folder / STUDY_FILE)
    if study is None or study.get(FORMAT_KEY) != FORMAT:
        return f"no {STUDY_FILE} of a study"
    for e in entries:
        if e.name == STUDY_FILE:
            continue
        if e.name in _FILES:
            if regular_stat(e) is None:
                return f"{e.name} is not a regular file"
            if e.suffix == ".json" and json_object(e) is None:
                return f"{e.name} is not trapctl's"
        elif e.name == HISTORY_FILE:
            if not drawn_by_trapctl(e):
                return f"{e.name} was not drawn by trapctl"
        elif e.name == SPECS_DIR and e.is_dir() and not e.is_symlink():
            inside = entries_of(e)
            if inside is None:
                return f"{SPECS_DIR}/ is unreadable"
            for spec in inside:
                if spec.suffix != ".yaml" or yaml_object(spec) is None:
                    return f"{SPECS_DIR}/{spec.name} is not a spec trapctl wrote"
        else:
            return f"{e.name} is not a file trapctl tune writes"
    return None


#: The tune folder, as :func:`trapctl.folders.placed_folder` places it (``--force`` and
#: ``--resume`` replace one).
TUNE_FOLDER = FolderKind("tune", tune_folder_problem)


def dumps_json(data: Any) -> str:
    """JSON as the folder's files hold it: sorted keys, indented, no NaN."""
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"
