"""The sweep folder (docs/architecture.md#sweeps): written as the sweep goes, by the driver alone.

``sweeps/<UTC YYYYmmdd-HHMMSS>-<name>/`` (or ``--out``) holds

- ``sweep.yaml``: the resolved sweep (the sweep file with its base spec inlined and resolved)
  — what ``--resume`` compares against;
- ``points.csv``: every point's index and axis values, one row per point;
- ``runs/<run id>.json``: each finished run's record (point, controller, replica, seed, the
  SHA-256 of the resolved spec it ran, status, error, summary, and a ``digest``: the SHA-256 of
  the rest as canonical JSON), written atomically (temporary file, fsync, rename) as it
  arrives, so a sweep killed at any moment loses at most the runs in flight. A record is used
  only if it is one of the sweep's runs exactly (file name = run id = the spec hash's first 16
  digits; same point, controller, replica and seed) and its digest matches: anything else is
  refused, naming the file (an edited ``sweep.yaml`` or record, a copy, a damaged file);
- ``results.csv``: one row per finished run, rebuilt from ``runs/`` and sorted by run id. No
  wall-clock figure enters it, so it is byte-identical whatever the executor, the number of
  workers or the interruptions (also ``results.parquet`` when pyarrow is installed);
- ``timing.jsonl``: the wall-clock figures, one JSON line per run, in completion order;
- ``logs/<run id>.mcap`` with ``--log``;
- ``optima/<optimum id>.json`` with ``--bound``: each scenario's whole-run optimum, stored like a
  run record (:mod:`trapctl.sweep.bound`).

The statistics, figures and report (:mod:`trapctl.sweep.stats`) are written beside them.

While a sweep runs, its driver holds an exclusive ``flock`` on the folder: a second
``--resume`` of it is refused instead of redoing the same runs.
"""

from __future__ import annotations

import csv
import errno
import hashlib
import io
import json
import os
import secrets
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.errors import OutputError, SpecError
from trapctl.folders import atomic_write

if TYPE_CHECKING:
    from trapctl.sweep.expand import Expansion, Run

__all__ = [
    "SWEEP_FILE",
    "POINTS_FILE",
    "RESULTS_FILE",
    "PARQUET_FILE",
    "TIMING_FILE",
    "RUNS_DIR",
    "LOGS_DIR",
    "DEFAULT_ROOT",
    "default_folder",
    "SweepStore",
    "table_text",
    "format_cell",
    "BASE_COLUMNS",
]

SWEEP_FILE = "sweep.yaml"
POINTS_FILE = "points.csv"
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
RECORD_KEYS = (
    "run_id",
    "point",
    "controller",
    "replica",
    "seed",
    "spec_sha256",
    "status",
    "error",
    "summary",
    "digest",
)
MAX_RECORD_BYTES = 10_000_000  # a record is a few kB: anything far larger is not one of ours


def default_folder(name: str, started: datetime | None = None, root: Path = DEFAULT_ROOT) -> Path:
    stamp = (started or datetime.now(UTC)).astimezone(UTC).strftime("%Y%m%d-%H%M%S")
    return root / f"{stamp}-{name}"


def _fsync_fd(fd: int) -> None:
    try:
        os.fsync(fd)
    except OSError:
        pass  # folders cannot be fsynced everywhere; the data files were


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


def record_digest(record: dict[str, Any]) -> str:
    """The ``digest`` of a run record: SHA-256 of every other field as canonical JSON."""
    from trapctl.sweep.expand import canonical_json

    body = {k: v for k, v in record.items() if k != "digest"}
    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()


def _read_json_file(path: Path, what: str) -> Any:
    """The JSON in ``path``, a regular file trapctl wrote (never a FIFO, device, link or folder:
    each is refused, naming the file, before anything waits on it)."""
    from trapctl.folders import SpecialFileError, open_regular

    fix = "delete it and --resume"
    try:
        with open_regular(path, follow_links=False) as f:
            raw = f.read(MAX_RECORD_BYTES + 1)
    except SpecialFileError as exc:
        raise SpecError(f"{path}: {exc.kind}, not a {what}; {fix}") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: a folder, not a {what}; {fix}") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise SpecError(f"{path}: a symbolic link, not a {what}; {fix}") from None
        raise OutputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_RECORD_BYTES:
        raise SpecError(f"{path}: more than {MAX_RECORD_BYTES} bytes, not a {what}; {fix}")
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise SpecError(f"{path}: damaged {what} (not JSON: {exc}); {fix}") from None


def _record_problem(record: Any, stem: str) -> str | None:
    """Why ``record`` (read from ``runs/<stem>.json``) is not a whole run record, or None."""
    if not isinstance(record, dict):
        return f"a JSON {type(record).__name__}, not an object"
    missing = [k for k in RECORD_KEYS if k not in record]
    extra = [k for k in record if k not in RECORD_KEYS]
    if missing or extra:
        return "; ".join(
            part
            for part in (
                f"missing {', '.join(missing)}" if missing else "",
                f"unexpected {', '.join(extra)}" if extra else "",
            )
            if part
        )
    types = {
        "run_id": str,
        "point": int,
        "controller": str,
        "replica": int,
        "seed": int,
        "spec_sha256": str,
        "status": str,
        "digest": str,
    }
    for key, kind in types.items():
        if not isinstance(record[key], kind) or isinstance(record[key], bool):
            return f"{key} is not a {kind.__name__}"
    if record["status"] not in ("ok", "error") or not isinstance(record["summary"], (dict, type(None))):
        return "status or summary of the wrong kind"
    if record["digest"] != record_digest(record):
        return "its digest does not match its content: edited or damaged after it was written"
    if record["run_id"] != stem:
        return f"it holds run {record['run_id']}, but a record's file name is its run id (a copy?)"
    if record["spec_sha256"][:16] != record["run_id"]:
        return "its run id is not the hash of the spec it ran"
    return None


class SweepStore:
    """The files of one sweep folder. Only the driver process uses it, holding the folder's
    lock from :meth:`create` or :meth:`resume` until :meth:`close`."""

    def __init__(self, path: Path, lock: int | None = None) -> None:
        self.path = Path(path)
        self.runs_dir = self.path / RUNS_DIR
        self._lock = lock

    def close(self) -> None:
        """Release the folder's lock (a new ``--resume`` may then continue it)."""
        from trapctl.folders import unlock

        lock, self._lock = self._lock, None
        unlock(lock)

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _locked(path: Path) -> int | None:
        from trapctl.folders import try_flock

        fd, busy = try_flock(path)
        if busy:
            raise OutputError(
                f"{path}: another trapctl sweep is running in this folder; wait for it to end, "
                f"then --resume it if runs are left"
            )
        return fd

    # --- opening --------------------------------------------------------------------------

    @classmethod
    def create(
        cls, path: str | Path, document: dict[str, Any], points: list[dict[str, Any]] | None = None
    ) -> SweepStore:
        """A new sweep folder; an existing non-empty ``path`` is refused (use --resume), and so
        is a symbolic link (as ``trapctl run --out`` refuses one: nothing is written through it).
        ``points``: the rows of ``points.csv`` (:meth:`Expansion.point_rows`)."""
        path = Path(path)
        if path.is_symlink():
            raise OutputError(f"{path}: is a symbolic link; choose another --out")
        if path.exists():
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
        store = cls(path, cls._locked(path))
        try:
            atomic_write(path / SWEEP_FILE, _document_text(document).encode("utf-8"))
            if points is not None:
                atomic_write(path / POINTS_FILE, table_text(points).encode("utf-8"))
        except BaseException:
            store.close()
            raise
        return store

    @classmethod
    def resume(cls, path: str | Path, document: dict[str, Any]) -> SweepStore:
        """An existing sweep folder whose resolved sweep equals ``document['sweep']``, locked."""
        path = Path(path)
        stored = cls.stored_document(path)
        changes = _diff(stored["sweep"], document["sweep"])
        if changes:
            more = f" (and {len(changes) - 3} more)" if len(changes) > 3 else ""
            raise SpecError(
                f"--resume {path}: the sweep changed since it started: {'; '.join(changes[:3])}{more}; "
                f"undo the change, or start a new sweep (without --resume)"
            )
        runs = path / RUNS_DIR
        if runs.is_symlink() or (runs.exists() and not runs.is_dir()):
            kind = "a symbolic link" if runs.is_symlink() else "a file"
            raise SpecError(f"--resume {path}: {runs} is {kind}, not the folder of run records; move it away")
        lock = cls._locked(path)  # before the clean-up below: a live sweep's temporary files are its own
        try:
            runs.mkdir(exist_ok=True)
            for junk in runs.glob(".*.tmp-*"):  # a write killed outright (SIGKILL)
                junk.unlink(missing_ok=True)
        except OSError as exc:
            from trapctl.folders import unlock

            unlock(lock)
            raise OutputError(f"{runs}: cannot write ({exc.strerror or exc})") from None
        return cls(path, lock)

    @staticmethod
    def stored_document(path: str | Path) -> dict[str, Any]:
        """The resolved sweep of an existing sweep folder (for ``--resume DIR`` alone)."""
        import yaml

        from trapctl.folders import SpecialFileError, open_regular
        from trapctl.spec import parse_yaml

        p = Path(path) / SWEEP_FILE
        try:
            with open_regular(p) as f:
                text = f.read().decode("utf-8")
            # The spec reader's parser: aliases bounded before anything is built.
            doc, _ = parse_yaml(text, str(p))
        except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
            raise SpecError(f"--resume {path}: no {SWEEP_FILE} there; not a sweep folder") from None
        except SpecialFileError as exc:
            raise SpecError(f"{p}: {exc.kind}, not a resolved sweep; start a new sweep") from None
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise SpecError(f"{p}: unreadable ({exc}); start a new sweep") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("sweep"), dict):
            raise SpecError(f"{p}: not a resolved sweep; start a new sweep")
        return doc

    # --- runs -----------------------------------------------------------------------------

    def _record_paths(self) -> Iterator[Path]:
        """The record files in run id order; the names alone are held (sorted), not Paths."""
        if not self.runs_dir.is_dir():
            return
        # Temporary files of runs in flight (and of writes killed outright) start with a dot.
        with os.scandir(self.runs_dir) as it:
            names = sorted(e.name for e in it if e.name.endswith(".json") and not e.name.startswith("."))
        for name in names:
            yield self.runs_dir / name

    def done_ids(self, expansion: Expansion) -> set[str]:
        """Run ids of ``expansion`` with a whole record (see :meth:`records`; only the ids are kept)."""
        return {rec["run_id"] for rec in self.iter_records(expansion)}

    def write_results(self, expansion: Expansion, runs: dict[str, Run], results: list[dict[str, Any]]) -> None:
        """Write each result's record atomically, its MCAP with --log, its timing line."""
        lines = []
        for result in results:
            run = runs[result["run_id"]]
            mcap = result.get("mcap")
            if mcap is not None:
                logs = self.path / LOGS_DIR
                logs.mkdir(exist_ok=True)
                atomic_write(logs / f"{run.run_id}.mcap", mcap)
            record = {
                "run_id": run.run_id,
                "point": run.point,
                "controller": run.controller,
                "replica": run.replica,
                "seed": run.seed,
                # Of the spec text the worker was given: what the record vouches for.
                "spec_sha256": hashlib.sha256(expansion.spec_json(run).encode("utf-8")).hexdigest(),
                "status": result["status"],
                "error": result.get("error"),
                "summary": result.get("summary"),
            }
            record["digest"] = record_digest(record)
            # Key order fixed by the code (the summary's own order: ISE first), not sorted, so
            # that results.csv lists the figures as summary.json does.
            text = json.dumps(record, allow_nan=False) + "\n"
            atomic_write(self.runs_dir / f"{run.run_id}.json", text.encode("utf-8"))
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
            record = {
                "optimum_id": oid,
                "status": result["status"],
                "error": result.get("error"),
                "scenario": result.get("scenario"),
                "optimum": result.get("optimum"),
            }
            atomic_write(d / f"{oid}.json", (json.dumps(record, allow_nan=False) + "\n").encode("utf-8"))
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
            out[p.stem] = _read_json_file(p, "optimum record")
        return out

    def records(self, expansion: Expansion) -> list[dict[str, Any]]:
        """Every finished run's record, sorted by run id; each checked to be whole
        (:func:`_record_problem`) and one of ``expansion``'s runs exactly.

        Raises
        ------
        SpecError
            A record that is damaged, edited, misnamed or not a run of this sweep (its
            ``sweep.yaml`` was edited after it ran): the message names the file and the fix.
        """
        return list(self.iter_records(expansion))

    def iter_records(self, expansion: Expansion) -> Iterator[dict[str, Any]]:
        """:meth:`records` one at a time, in run id order (the file names'), each checked as it
        is read; the stale ones are counted to the end and then raised, as :meth:`records` does."""
        stale: list[str] = []
        n_stale = 0
        for p in self._record_paths():
            rec = _read_json_file(p, "run record")
            problem = _record_problem(rec, p.stem)
            if problem is not None:
                raise SpecError(f"{p}: damaged run record ({problem}); delete it and --resume")
            # The run the sweep has at the record's (point, controller, replica), with its id.
            point, controller, replica = rec["point"], rec["controller"], rec["replica"]
            run = expansion.runs.at(point, controller, replica)
            if run is None or (run.run_id, run.seed) != (rec["run_id"], rec["seed"]):
                n_stale += 1
                if not stale:
                    stale.append(f"{p.name}, point {point} controller {controller} replica {replica}")
                continue
            if not n_stale:
                yield rec
        if n_stale:
            raise SpecError(
                f"{self.runs_dir}: {n_stale} run record{'s are' if n_stale > 1 else ' is'} not of this sweep "
                f"(first: {stale[0]}): they ran another spec, so {self.path / SWEEP_FILE} was changed after they "
                f"ran; restore it, or start a new sweep"
            )

    # --- tables ---------------------------------------------------------------------------

    def write_table(
        self, expansion: Expansion, optima: dict[str, str] | None = None
    ) -> tuple[Path, list[dict[str, Any]]]:
        """Rebuild results.csv (and results.parquet with pyarrow) from the run records; with
        ``optima`` (run id → optimum id, ``--bound``), the optimum columns from ``optima/``."""
        records = self.records(expansion)
        rows = table_rows(expansion, records)
        if optima is not None:
            from trapctl.sweep.bound import add_optimum_columns

            add_optimum_columns(rows, optima, self.optimum_records())
        path = self.path / RESULTS_FILE
        atomic_write(path, table_text(rows).encode("utf-8"))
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
