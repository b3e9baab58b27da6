"""The folders trapctl writes: created locked, filled, placed atomically; and what it may replace.

Every command that writes a folder (``run``, ``compare``) writes it under a temporary sibling
name ``.partial-<name>-XXXXXXXX`` that it holds an exclusive ``flock`` on from the moment it
exists (:func:`locked_temp`), so ``trapctl clean`` never removes a live folder, and checks
before placing it that the folder it filled is still the one it created
(:func:`still_there`), so it never reports a folder it did not complete.

:func:`place` moves the finished folder to its final name:

- an automatic name that is taken (two runs in the same second) gets ``-2``, ``-3``, …;
- an explicit name (``--out``) that exists is refused, or with ``force`` replaced, but only when
  it is *provably trapctl's* (:func:`why_not_ours`): an empty folder, a run folder as trapctl
  writes it, or a compare folder as trapctl writes it. Replacement is atomic: the old folder is
  renamed aside (into a locked ``.partial-old-*`` folder), the new one renamed in, and the old
  one deleted last; on any failure or signal in between the old one is put back.

What counts as trapctl's is judged by the contents, never by a name alone:

- a run folder holds ``run.mcap`` (an MCAP file with trapctl's spec metadata) and
  ``summary.json`` (a JSON object written by trapctl: it names the trapctl version, the
  scenario and the controller); besides them only ``spec.yaml`` (a mapping naming the same
  scenario), ``timing.json`` (a JSON object with ``started_utc``) and the figures trapctl
  draws (:data:`trapctl.plots.RUN_FIGURES`, as PNG, SVG or PDF, written by matplotlib);
- a compare folder holds ``comparison.json`` (a JSON object with ``scenario`` and ``rows``) and
  ``compare.mcap`` (MCAP with trapctl's spec metadata); besides them only ``comparison.csv``,
  ``comparison.md``, the comparison figures (``optimum_path`` too), and one run folder per
  controller it lists.

Anything else in the folder (a subfolder, a symbolic link, a file of another name, a file of
the right name that trapctl did not write) makes the folder not replaceable.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
import stat
from pathlib import Path
from typing import Any, BinaryIO, Literal

from trapctl.errors import OutputError

__all__ = [
    "PARTIAL_PREFIX",
    "special_kind",
    "open_regular",
    "SpecialFileError",
    "Kind",
    "locked_temp",
    "still_there",
    "unlock",
    "try_flock",
    "in_use",
    "place",
    "preflight",
    "why_not_ours",
]

PARTIAL_PREFIX = ".partial-"
Kind = Literal["run", "compare"]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
_SMALL = 50_000_000  # bytes: a summary, spec or figure of trapctl's is far smaller


# --- locks ----------------------------------------------------------------------------------


def try_flock(folder: Path) -> tuple[int | None, bool]:
    """Try an exclusive, non-blocking ``flock`` on ``folder``: (descriptor holding it or None,
    whether another live process holds it). No fcntl, or no locking on this file system:
    (None, False), since nothing can be told."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no locks, clean() trusts the user
        return None, False
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return None, False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        return None, isinstance(exc, BlockingIOError)
    return fd, False


def unlock(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the last descriptor releases the flock


def in_use(folder: Path) -> bool:
    """True if a live process holds the lock of :func:`locked_temp` on ``folder``."""
    fd, busy = try_flock(folder)
    unlock(fd)
    return busy


def _same_inode(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.lstat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino) and a.st_nlink > 0


def locked_temp(parent: Path, name: str, what: str, made: dict[str, Any] | None = None) -> tuple[Path, int | None]:
    """Create ``parent/.partial-<name>-XXXXXXXX`` and lock it; return it and the lock.

    ``parent`` must exist. Between ``mkdir`` and ``flock`` a ``trapctl clean`` could remove
    the folder (it is not locked yet): the lock is taken on the descriptor, and the folder is
    checked to still be the one locked, else a new one is made. ``what`` names the folder
    the user asked for, in errors. ``made`` learns ``"tmp"`` before the ``mkdir`` and
    ``"lock"`` as soon as it is held, so a Ctrl-C at any moment leaves the caller able to
    remove the folder and release the lock.
    """
    made = {} if made is None else made
    # Not tempfile.mkdtemp: its 0o700 mode would stick to the finished folder; mkdir honours
    # the user's umask like any folder they create.
    for _ in range(100):
        tmp = parent / f"{PARTIAL_PREFIX}{name}-{secrets.token_hex(4)}"
        made["tmp"] = tmp
        try:
            tmp.mkdir()
        except FileExistsError:  # another process's folder: not ours to remove
            made["tmp"] = None
            continue
        except FileNotFoundError:  # the parent was just removed (a failed run next door)
            parent.mkdir(parents=True, exist_ok=True)
            continue
        except OSError as exc:
            made["tmp"] = None
            raise OutputError(f"{what}: {parent} is not writable ({exc.strerror or exc})") from None
        fd, _busy = try_flock(tmp)
        made["lock"] = fd
        if fd is None or _same_inode(fd, tmp):
            return tmp, fd
        made["lock"] = None
        unlock(fd)  # removed (and perhaps re-created by someone else) before we locked it
        made["tmp"] = None  # whatever is there now is not ours
    raise OutputError(f"{what}: cannot create a temporary folder in {parent}")


def still_there(tmp: Path, fd: int | None, what: str) -> None:
    """Refuse to place ``tmp`` if it is no longer the folder locked by ``fd`` (removed or
    replaced while it was written): never report a folder as complete that is not."""
    if fd is not None and not _same_inode(fd, tmp):
        raise OutputError(f"{what}: its temporary {PARTIAL_PREFIX}* folder was removed while it was being written")


# --- what is ours ---------------------------------------------------------------------------


class SpecialFileError(Exception):
    """A path that is not a regular file nor a folder: ``kind`` is :func:`special_kind`'s name."""

    def __init__(self, path: str | Path, kind: str) -> None:
        super().__init__(f"{path}: {kind}")
        self.kind = kind


def open_regular(path: str | Path, *, follow_links: bool = True) -> BinaryIO:
    """Open a regular file for binary reading, without ever waiting on a FIFO.

    Opening a FIFO for reading waits for a writer; with O_NONBLOCK it returns, and the type
    check refuses it. Raises what :func:`os.open` raises (FileNotFoundError, PermissionError,
    ELOOP for a link with ``follow_links=False``, …), IsADirectoryError for a folder and
    :class:`SpecialFileError` for a FIFO, socket or device; the caller words the message."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | (0 if follow_links else getattr(os, "O_NOFOLLOW", 0))
    fd = os.open(path, flags)
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        kind = special_kind(mode)
        if kind is not None:
            raise SpecialFileError(path, kind)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def special_kind(mode: int) -> str | None:
    """What a file of this ``st_mode`` is when it is not a regular file ("a FIFO", "a socket",
    "a device", "a special file"), or None for a regular one: opening or reading the others can
    block forever or never end, so every reader refuses them by this one rule. A folder is the
    caller's own case (its message says what to give instead)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a special file"


def _regular(path: Path) -> os.stat_result | None:
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st if stat.S_ISREG(st.st_mode) else None


def _read(path: Path, limit: int = _SMALL) -> bytes | None:
    """The bytes of a regular file (never a FIFO, device or link) of at most ``limit`` bytes."""
    st = _regular(path)
    if st is None or st.st_size > limit:
        return None
    try:
        with open_regular(path, follow_links=False) as f:
            return f.read(limit + 1)
    except (OSError, SpecialFileError):
        return None


def _json_object(path: Path) -> dict[str, Any] | None:
    raw = _read(path)
    if raw is None:
        return None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _trapctl_log(path: Path) -> bool:
    """An MCAP file holding trapctl's spec metadata."""
    if _regular(path) is None:
        return False
    try:
        with open(path, "rb") as f:
            if f.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
                return False
            f.seek(0)
            from mcap.reader import make_reader

            from trapctl.mcaplog import SPEC_METADATA

            return any(m.name == SPEC_METADATA for m in make_reader(f).iter_metadata())
    except Exception:  # noqa: BLE001 - any damage means: not provably ours
        return False


def _figure_names(kind: Kind) -> set[str]:
    from trapctl.plots import COMPARISON_FIGURES, RUN_FIGURES

    stems = {Path(n).stem for n in (RUN_FIGURES if kind == "run" else COMPARISON_FIGURES)}
    if kind == "compare":
        stems.add("optimum_path")  # compare --bound (trapctl.optimum.plot_optimum_path)
    return {stem + suffix for stem in stems for suffix in _FIGURE_SUFFIXES}


def _our_figure(path: Path, kind: Kind) -> bool:
    """A figure trapctl names, written by matplotlib (its PNG, SVG and PDF writers sign files)."""
    if path.name not in _figure_names(kind):
        return False
    raw = _read(path)
    return raw is not None and b"Matplotlib" in raw


def _listing(folder: Path, entries: list[Path]) -> str:
    names = sorted(e.name + ("/" if e.is_dir() and not e.is_symlink() else "") for e in entries)
    shown = ", ".join(names[:8]) + (f", … ({len(names)} entries)" if len(names) > 8 else "")
    return shown or "nothing"


def _run_problem(folder: Path, entries: list[Path]) -> str | None:
    from trapctl.runs import LOG_FILE, SPEC_FILE, SUMMARY_FILE, TIMING_FILE

    names = {e.name for e in entries}
    for required in (LOG_FILE, SUMMARY_FILE):
        if required not in names:
            return f"no {required}"
    if not _trapctl_log(folder / LOG_FILE):
        return f"its {LOG_FILE} is not a trapctl log"
    summary = _json_object(folder / SUMMARY_FILE)
    if summary is None or not {"trapctl_version", "scenario", "controller"} <= set(summary):
        return f"its {SUMMARY_FILE} is not trapctl's"
    figures = _figure_names("run")
    for e in entries:
        if e.name in (LOG_FILE, SUMMARY_FILE):
            continue
        if e.name == SPEC_FILE:
            if not _spec_of(e, summary.get("scenario")):
                return f"its {SPEC_FILE} is not the run's spec"
        elif e.name == TIMING_FILE:
            timing = _json_object(e)
            if timing is None or "started_utc" not in timing:
                return f"its {TIMING_FILE} is not trapctl's"
        elif e.name in figures:
            if not _our_figure(e, "run"):
                return f"{e.name} was not drawn by trapctl"
        else:
            return f"{e.name} is not a file trapctl writes"
    return None


def _spec_of(path: Path, scenario: Any) -> bool:
    raw = _read(path, 1_000_000)
    if raw is None:
        return False
    import yaml

    try:
        data = yaml.safe_load(raw.decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError):
        return False
    return isinstance(data, dict) and data.get("name") == scenario


def _compare_problem(folder: Path, entries: list[Path]) -> str | None:
    from trapctl.compare import COMPARE_LOG

    names = {e.name for e in entries}
    for required in ("comparison.json", COMPARE_LOG):
        if required not in names:
            return f"no {required}"
    table = _json_object(folder / "comparison.json")
    if table is None or "scenario" not in table or not isinstance(table.get("rows"), list):
        return "its comparison.json is not trapctl's"
    if not _trapctl_log(folder / COMPARE_LOG):
        return f"its {COMPARE_LOG} is not a trapctl log"
    labels = {str(r.get("controller")) for r in table["rows"] if isinstance(r, dict)}
    figures = _figure_names("compare")
    for e in entries:
        if e.name in ("comparison.json", COMPARE_LOG):
            continue
        if e.name in ("comparison.csv", "comparison.md"):
            if _regular(e) is None:
                return f"{e.name} is not a regular file"
        elif e.name in figures:
            if not _our_figure(e, "compare"):
                return f"{e.name} was not drawn by trapctl"
        elif e.name in labels and e.is_dir() and not e.is_symlink():
            sub = _entries(e)
            problem = "unreadable" if sub is None else ("empty" if not sub else _run_problem(e, sub))
            if problem:
                return f"{e.name}/: {problem}"
        else:
            return f"{e.name} is not a file trapctl writes"
    return None


def _entries(folder: Path) -> list[Path] | None:
    try:
        return list(folder.iterdir())
    except OSError:
        return None


def why_not_ours(folder: Path, kind: Kind) -> str | None:
    """None if ``folder`` may be replaced (empty, or a ``kind`` folder as trapctl writes it);
    otherwise why not, listing what is there."""
    if folder.is_symlink():
        return "is a symbolic link"
    if not folder.is_dir():
        return "is a file, not a folder"
    entries = _entries(folder)
    if entries is None:
        return "cannot be read"
    if not entries:
        return None
    if any(e.is_symlink() for e in entries):
        problem = "it holds a symbolic link"
    else:
        problem = (_run_problem if kind == "run" else _compare_problem)(folder, entries)
    if problem is None:
        return None
    return f"is not a trapctl {kind} folder ({problem}; it holds {_listing(folder, entries)})"


# --- placing --------------------------------------------------------------------------------


def _exists_error(final: Path) -> OutputError:
    return OutputError(f"{final}: already exists; choose another --out or pass --force to replace it")


def _taken(exc: OSError) -> bool:
    return exc.errno in (errno.EEXIST, errno.ENOTEMPTY)


def preflight(final: Path, *, force: bool, kind: Kind) -> None:
    """Refuse an explicit ``final`` that could not be placed, before any work is done."""
    try:
        exists = final.exists() or final.is_symlink()
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            from trapctl.errors import SpecError

            raise SpecError(f"--out {final}: a name in this path is longer than the file system allows") from None
        raise OutputError(f"{final}: cannot create the {kind} folder ({exc.strerror or exc})") from None
    if not exists:
        return
    if not force:
        raise _exists_error(final)
    problem = why_not_ours(final, kind)
    if problem is not None:
        raise OutputError(f"{final}: {problem}; refusing to replace it (remove it yourself or choose another --out)")


def place(tmp: Path, final: Path, *, force: bool, numbered: bool, kind: Kind) -> Path:
    """Rename the finished temporary folder ``tmp`` to ``final``; return where it landed.

    ``numbered``: an automatic name that is taken gets ``-2``, ``-3``… Otherwise an existing
    ``final`` is refused, or with ``force`` replaced atomically if :func:`why_not_ours` allows.
    """
    what = f"{final}: cannot create the {kind} folder"
    if numbered:
        for k in range(1, 1000):
            target = final if k == 1 else final.with_name(f"{final.name}-{k}")
            # Check first: os.rename onto an existing *empty* folder would succeed silently.
            if target.exists() or target.is_symlink():
                continue
            try:
                os.rename(tmp, target)
                return target
            except OSError as exc:
                if _taken(exc) or target.exists():  # another one took the name meanwhile
                    continue
                raise OutputError(f"{target}: cannot create the {kind} folder ({exc.strerror or exc})") from None
        raise OutputError(f"{final}: too many {kind} folders with this name in one second")
    for _attempt in range(100):  # concurrent --force onto one --out: each try sees a whole folder
        try:
            exists = final.exists() or final.is_symlink()
        except OSError as exc:
            raise OutputError(f"{what} ({exc.strerror or exc})") from None
        if not exists:
            try:
                os.rename(tmp, final)
                return final
            except OSError as exc:
                if _taken(exc):
                    continue  # another process put its folder there first
                raise OutputError(f"{what} ({exc.strerror or exc})") from None
        preflight(final, force=force, kind=kind)
        if _swap(tmp, final, kind):
            return final
    raise OutputError(f"{final}: cannot replace it: other processes keep replacing it")


def _swap(tmp: Path, final: Path, kind: Kind) -> bool:
    """Move ``final`` aside, ``tmp`` in, delete the old one; False if another process moved
    ``final`` meanwhile (try again). On any failure or signal the old folder is put back."""
    aside, lock = locked_temp(final.parent, f"old-{final.name}"[:80], f"{final}: cannot replace it")
    old = aside / "old"
    try:
        try:
            os.rename(final, old)
        except FileNotFoundError:
            return False  # another process moved it away: look again
        except OSError as exc:
            raise OutputError(f"{final}: cannot replace it ({exc.strerror or exc})") from None
        try:
            os.rename(tmp, final)
        except OSError as exc:
            if _taken(exc):  # another process put its new folder in: ours goes in next round
                return False
            _put_back(old, final)
            raise OutputError(f"{final}: cannot replace it ({exc.strerror or exc}); the old {kind} folder is kept") from None
        except BaseException:  # Ctrl-C, SIGTERM between the renames: the old folder goes back
            _put_back(old, final)
            raise
        return True
    finally:
        unlock(lock)
        shutil.rmtree(aside, ignore_errors=True)


def _put_back(old: Path, final: Path) -> None:
    try:
        os.rename(old, final)
    except OSError:
        pass  # someone else's complete folder is at final now; the old one was replaced anyway
