"""The sweep folder (DESIGN §8): written as the sweep goes, by the driver alone.

``sweeps/<UTC YYYYmmdd-HHMMSS>-<name>/`` (or ``--out``) holds

- ``sweep.yaml``: the resolved sweep (the sweep file with its base spec inlined and resolved,
  and every point's values) — what ``--resume`` compares against;
- ``runs/<run id>.json``: each finished run's record (point, controller, replica, seed,
  status, error, summary), written atomically (temporary file, fsync, rename) as it arrives,
  so a sweep killed at any moment loses at most the runs in flight;
- ``results.csv``: one row per finished run, rebuilt from ``runs/`` and sorted by run id. No
  wall-clock figure enters it, so it is byte-identical whatever the executor, the number of
  workers or the interruptions (also ``results.parquet`` when pyarrow is installed);
- ``timing.jsonl``: the wall-clock figures, one JSON line per run, in completion order;
- ``logs/<run id>.mcap`` with ``--log``;
- ``optima/<optimum id>.json`` with ``--bound``: each scenario's whole-run optimum, stored like a
  run record (:mod:`trapctl.sweep.bound`).

The statistics, figures and report (:mod:`trapctl.sweep.stats`) are written beside them.
"""

from __future__ import annotations

import csv
import io
import json
import os
import secrets
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.errors import OutputError, SpecError

if TYPE_CHECKING:
    from trapctl.sweep.expand import Expansion, Run

__all__ = [
    "SWEEP_FILE", "RESULTS_FILE", "PARQUET_FILE", "TIMING_FILE", "RUNS_DIR", "LOGS_DIR", "DEFAULT_ROOT",
    "default_folder", "SweepStore", "table_text", "format_cell", "BASE_COLUMNS",
]

SWEEP_FILE = "sweep.yaml"
RESULTS_FILE = "results.csv"
PARQUET_FILE = "results.parquet"
TIMING_FILE = "timing.jsonl"
RUNS_DIR = "runs"
LOGS_DIR = "logs"
OPTIMA_DIR = "optima"  # --bound: one record per scenario's whole-run optimum (trapctl.sweep.bound)
DEFAULT_ROOT = Path("sweeps")
BASE_COLUMNS = ("run_id", "point")  # then the axes, then RUN_COLUMNS, then the summary figures
RUN_COLUMNS = ("controller", "replica", "seed", "status", "error")
# Summary keys that the run columns already hold.
_SUMMARY_SKIP = {"controller", "seed"}


def default_folder(name: str, started: datetime | None = None, root: Path = DEFAULT_ROOT) -> Path:
    stamp = (started or datetime.now(timezone.utc)).astimezone(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return root / f"{stamp}-{name}"


def _fsync_fd(fd: int) -> None:
    try:
        os.fsync(fd)
    except OSError:
        pass  # folders cannot be fsynced everywhere; the data files were


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{secrets.token_hex(4)}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:  # Ctrl-C mid-write included: no temporary file is left
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
        raise


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        _fsync_fd(fd)
    finally:
        os.close(fd)


def format_cell(value: Any) -> str:
    """A CSV cell that pandas and polars type without hints: empty for None, ``true``/``false``,
    integers as digits, floats exactly (repr), blocks as one-line YAML."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    from trapctl.sweep.expand import value_text

    return value_text(value)


def _document_text(document: dict[str, Any]) -> str:
    import yaml

    return yaml.safe_dump(document, sort_keys=False, allow_unicode=True, width=120)


def _diff(old: Any, new: Any, path: str = "") -> list[str]:
    """The paths where two resolved sweeps differ, with both values (briefly)."""
    def short(v: Any) -> str:
        text = json.dumps(v, sort_keys=True) if not isinstance(v, str) else repr(v)
        return text if len(text) <= 60 else text[:57] + "…"

    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in list(old) + [k for k in new if k not in old]:
            sub = f"{path}.{key}" if path else str(key)
            if key not in new:
                out.append(f"{sub} removed (was {short(old[key])})")
            elif key not in old:
                out.append(f"{sub} added ({short(new[key])})")
            else:
                out.extend(_diff(old[key], new[key], sub))
        return out
    if old != new:
        return [f"{path or '(top level)'}: {short(old)} → {short(new)}"]
    return []


class SweepStore:
    """The files of one sweep folder. Only the driver process uses it."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.runs_dir = self.path / RUNS_DIR

    # --- opening --------------------------------------------------------------------------

    @classmethod
    def create(cls, path: str | Path, document: dict[str, Any]) -> SweepStore:
        """A new sweep folder; an existing non-empty ``path`` is refused (use --resume)."""
        path = Path(path)
        if path.exists() or path.is_symlink():
            if not path.is_dir() or any(path.iterdir()):
                hint = "--resume it" if (path / SWEEP_FILE).is_file() else "choose another --out"
                raise OutputError(f"{path}: already exists; {hint}")
        try:
            path.mkdir(parents=True, exist_ok=True)
            (path / RUNS_DIR).mkdir(exist_ok=True)
        except FileExistsError:
            raise OutputError(f"{path}: a parent is a file, not a folder") from None
        except OSError as exc:
            raise OutputError(f"{path}: cannot create the sweep folder ({exc.strerror or exc})") from None
        store = cls(path)
        _atomic_write(path / SWEEP_FILE, _document_text(document).encode("utf-8"))
        return store

    @classmethod
    def resume(cls, path: str | Path, document: dict[str, Any]) -> SweepStore:
        """An existing sweep folder whose resolved sweep equals ``document['sweep']``."""
        import yaml

        path = Path(path)
        stored_path = path / SWEEP_FILE
        if not stored_path.is_file():
            raise SpecError(f"--resume {path}: no {SWEEP_FILE} there; not a sweep folder")
        try:
            stored = yaml.safe_load(stored_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise SpecError(f"{stored_path}: unreadable ({exc}); start a new sweep") from None
        if not isinstance(stored, dict) or "sweep" not in stored:
            raise SpecError(f"{stored_path}: not a resolved sweep; start a new sweep")
        changes = _diff(stored["sweep"], document["sweep"])
        if changes:
            more = f" (and {len(changes) - 3} more)" if len(changes) > 3 else ""
            raise SpecError(
                f"--resume {path}: the sweep changed since it started: {'; '.join(changes[:3])}{more}; "
                f"undo the change, or start a new sweep (without --resume)"
            )
        (path / RUNS_DIR).mkdir(exist_ok=True)
        for junk in (path / RUNS_DIR).glob(".*.tmp-*"):  # a write killed outright (SIGKILL)
            junk.unlink(missing_ok=True)
        return cls(path)

    @staticmethod
    def stored_document(path: str | Path) -> dict[str, Any]:
        """The resolved sweep of an existing sweep folder (for ``--resume DIR`` alone)."""
        import yaml

        p = Path(path) / SWEEP_FILE
        try:
            doc = yaml.safe_load(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise SpecError(f"--resume {path}: no {SWEEP_FILE} there; not a sweep folder") from None
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise SpecError(f"{p}: unreadable ({exc})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("sweep"), dict):
            raise SpecError(f"{p}: not a resolved sweep")
        return doc

    # --- runs -----------------------------------------------------------------------------

    def done_ids(self) -> set[str]:
        """Run ids with a complete record (temporary files of runs in flight are ignored)."""
        if not self.runs_dir.is_dir():
            return set()
        return {p.stem for p in self.runs_dir.glob("*.json") if not p.name.startswith(".")}

    def write_results(self, runs: dict[str, Run], results: list[dict[str, Any]]) -> None:
        """Write each result's record atomically, its MCAP with --log, its timing line."""
        lines = []
        for result in results:
            run = runs[result["run_id"]]
            mcap = result.get("mcap")
            if mcap is not None:
                logs = self.path / LOGS_DIR
                logs.mkdir(exist_ok=True)
                _atomic_write(logs / f"{run.run_id}.mcap", mcap)
            record = {
                "run_id": run.run_id,
                "point": run.point,
                "controller": run.controller,
                "replica": run.replica,
                "seed": run.seed,
                "status": result["status"],
                "error": result.get("error"),
                "summary": result.get("summary"),
            }
            # Key order fixed by the code (the summary's own order: ISE first), not sorted, so
            # that results.csv lists the figures as summary.json does.
            text = json.dumps(record, allow_nan=False) + "\n"
            _atomic_write(self.runs_dir / f"{run.run_id}.json", text.encode("utf-8"))
            lines.append(json.dumps({"run_id": run.run_id, **result.get("timing", {})}, sort_keys=True))
        _fsync_dir(self.runs_dir)
        try:
            with open(self.path / TIMING_FILE, "a", encoding="utf-8") as f:
                f.write("".join(line + "\n" for line in lines))
        except OSError as exc:
            raise OutputError(f"{self.path / TIMING_FILE}: cannot write ({exc.strerror or exc})") from None

    # --- optima (--bound) -------------------------------------------------------------------

    def done_optima(self) -> set[str]:
        """Optimum ids with a complete record in ``optima/``."""
        d = self.path / OPTIMA_DIR
        return {p.stem for p in d.glob("*.json") if not p.name.startswith(".")} if d.is_dir() else set()

    def write_optima(self, results: list[dict[str, Any]]) -> None:
        """Write each optimum's record atomically (as :meth:`write_results` writes runs)."""
        d = self.path / OPTIMA_DIR
        d.mkdir(exist_ok=True)
        lines = []
        for result in results:
            oid = result["run_id"]
            record = {"optimum_id": oid, "status": result["status"], "error": result.get("error"),
                      "scenario": result.get("scenario"), "optimum": result.get("optimum")}
            _atomic_write(d / f"{oid}.json", (json.dumps(record, allow_nan=False) + "\n").encode("utf-8"))
            lines.append(json.dumps({"run_id": oid, **result.get("timing", {})}, sort_keys=True))
        _fsync_dir(d)
        try:
            with open(self.path / TIMING_FILE, "a", encoding="utf-8") as f:
                f.write("".join(line + "\n" for line in lines))
        except OSError as exc:
            raise OutputError(f"{self.path / TIMING_FILE}: cannot write ({exc.strerror or exc})") from None

    def optimum_records(self) -> dict[str, dict[str, Any]]:
        """Every optimum record, by optimum id."""
        d = self.path / OPTIMA_DIR
        out: dict[str, dict[str, Any]] = {}
        for p in sorted(d.glob("*.json")) if d.is_dir() else []:
            if p.name.startswith("."):
                continue
            try:
                out[p.stem] = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise OutputError(f"{p}: unreadable optimum record ({exc}); delete it and --resume") from None
        return out

    def records(self) -> list[dict[str, Any]]:
        """Every finished run's record, sorted by run id."""
        out = []
        for p in sorted(self.runs_dir.glob("*.json")):
            if p.name.startswith("."):
                continue
            try:
                out.append(json.loads(p.read_text(encoding="utf-8")))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise OutputError(f"{p}: unreadable run record ({exc}); delete it and --resume") from None
        out.sort(key=lambda r: r["run_id"])
        return out

    # --- tables ---------------------------------------------------------------------------

    def write_table(self, expansion: Expansion, optima: dict[str, str] | None = None) -> tuple[Path, list[dict[str, Any]]]:
        """Rebuild results.csv (and results.parquet with pyarrow) from the run records; with
        ``optima`` (run id → optimum id, ``--bound``), the optimum columns from ``optima/``."""
        records = self.records()
        rows = table_rows(expansion, records)
        if optima is not None:
            from trapctl.sweep.bound import add_optimum_columns

            add_optimum_columns(rows, optima, self.optimum_records())
        path = self.path / RESULTS_FILE
        _atomic_write(path, table_text(rows).encode("utf-8"))
        try:
            import pyarrow.csv as pacsv
            import pyarrow.parquet as pq
        except ImportError:
            pass
        else:
            if rows:
                _write_parquet(pacsv, pq, path, self.path / PARQUET_FILE)
        return path, rows


def _write_parquet(pacsv: Any, pq: Any, csv_path: Path, out: Path) -> None:
    tmp = out.with_name(f".{out.name}.tmp-{secrets.token_hex(4)}")
    try:
        pq.write_table(pacsv.read_csv(csv_path), tmp)
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{out}: cannot write ({exc})") from None


def table_rows(expansion: Expansion, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per record: run id, point, every axis, the run columns, every figure."""
    points = {p.index: p.values for p in expansion.points}
    axes = expansion.sweep.axes
    rows = []
    for rec in records:
        row: dict[str, Any] = {"run_id": rec["run_id"], "point": rec["point"]}
        values = points.get(rec["point"], {})
        for axis in axes:
            row[axis] = values.get(axis)
        for key in RUN_COLUMNS:
            row[key] = rec.get(key)
        for key, value in (rec.get("summary") or {}).items():
            if key not in _SUMMARY_SKIP and key not in row:
                row[key] = value
        rows.append(row)
    return rows


def table_text(rows: list[dict[str, Any]]) -> str:
    """The CSV text of rows; columns in first-appearance order (fixed by the sorted rows)."""
    columns: list[str] = []
    seen: set[str] = set()
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                columns.append(key)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([format_cell(row.get(c)) for c in columns])
    return buf.getvalue()
