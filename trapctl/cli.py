"""The ``trapctl`` command line: a thin Typer shell over the library.

Each command parses its arguments, calls the library, prints (rich) and exits. One handler,
:func:`_handled`, maps every :class:`~trapctl.errors.TrapctlError` to one line on stderr and
its exit code (2 bad spec or argument, 1 failed run or write, 130 interrupted, 143
terminated by SIGTERM); anything unexpected is a bug, still reported in one line (exit 1)
rather than a traceback. Importing this module stays cheap (no numpy, scipy, pydantic, mcap,
matplotlib): the commands import what they need, so ``trapctl --help`` is instant.
"""

from __future__ import annotations

import errno
import functools
import io
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, TypeVar

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

from trapctl import __version__
from trapctl.errors import TrapctlError

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["app", "main"]

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM
EXIT_FAILED = 1
EXIT_MISMATCH = 1
EXIT_PIPE = 141  # 128 + SIGPIPE: stdout was closed early (`| head`), as for other Unix tools

class _Argument(TyperArgument):
    """An argument shown by its metavar alone (``SPEC``), not with a type (``<path>``)."""

    def display_type_rich(self, ctx: Any) -> str | None:
        return None

    def get_usage_pieces(self, ctx: Any) -> list[str]:
        name = str(self.metavar) + ("…" if self.nargs != 1 else "")
        return [name if self.required else f"[{name}]"]


class _Command(TyperCommand):
    """A command whose help reads like a Unix tool's: ``trapctl run [OPTIONS] SPEC``, options
    with plain metavars (``PATH``, ``N``), flags with none, instead of Typer's ``{spec}``,
    ``<bool>`` and ``<list[str]>``."""

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for param in params:
            _tidy(param, ctx)
        return params


def _tidy(param: Any, ctx: Any) -> None:
    import re

    if getattr(param, "help", None):  # rich reads "[default: x]" as markup and drops it: escape
        param.help = re.sub(r"(?<!\\)\[", r"\\[", param.help)
    if isinstance(param, TyperArgument):
        if param.metavar is None:
            param.metavar = str(param.name).upper()
        if type(param) is TyperArgument:
            param.__class__ = _Argument
    elif isinstance(param, TyperOption) and param.metavar is None:
        if param.is_flag or param.count:
            param.metavar = ""  # a flag takes no value: show none
        else:  # Typer's "<list[str]>" → "TEXT", "<int>" → "N", "<path>" → "PATH"
            shown = getattr(param, "display_type", None)
            label = str(shown(ctx) if shown else "value").strip("<>").removeprefix("list[").removesuffix("]")
            param.metavar = {"str": "TEXT", "int": "N", "float": "X"}.get(label, label.upper())


class _Group(TyperGroup):
    """The ``trapctl`` group: every command it hands out (ours and any added later) gets the
    help of :class:`_Command`."""

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        command = super().get_command(ctx, cmd_name)
        if type(command) is TyperCommand:
            command.__class__ = _Command
        return command

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for param in params:
            _tidy(param, ctx)
        return params


app = typer.Typer(
    name="trapctl",
    cls=_Group,
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

F = TypeVar("F", bound=Callable[..., Any])


def _err(message: str) -> None:
    # One line, always: a multi-line message would read like a traceback.
    try:
        typer.echo("trapctl: " + " ".join(str(message).split()), err=True)
    except (OSError, ValueError):  # stderr closed or full: nowhere left to say it
        pass


# What the running command has finished on disk (its folder is complete), so that trouble
# with stdout afterwards (a closed pipe, a full disk, a strict encoding) never turns a
# success into a failure: see _output_failed.
_COMPLETED: list[str] = []


def _completed(what: str) -> None:
    """Mark the command's work on disk as complete (e.g. ``"run folder runs/x"``)."""
    _COMPLETED.append(what)


def _stdout_broken() -> bool:
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        return True
    return False


def _stdout_file() -> tuple[int, int] | None:
    """(device, inode) of what stdout is now, or None when it has no file."""
    try:
        st = os.fstat(sys.stdout.fileno())
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        return None
    return st.st_dev, st.st_ino


def _silenced_by_rich(before: tuple[int, int] | None) -> bool:
    """Rich (Typer's help printer) met a closed pipe: it pointed stdout at /dev/null and raised
    SystemExit(1). Told apart from any other exit by stdout having become /dev/null."""
    try:
        null = os.stat(os.devnull)
    except OSError:
        return False
    now = _stdout_file()
    return before is not None and now != before and now == (null.st_dev, null.st_ino)


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so nothing is written (or fails) at exit any more."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass


# A write to stdout failed: the pipe was closed, the disk or quota is full, the device failed.
# (Errors of trapctl's own files are OutputErrors that name the file; these name none.)
_OUTPUT_ERRNOS = {errno.EPIPE, errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EFBIG}


def _output_failed(exc: OSError) -> int:
    """Stdout could not be written (closed pipe, full disk, I/O error): the exit code.

    A closed pipe is quiet, like other Unix tools; anything else is one line on stderr. If
    the command's folder was complete, the exit code stays 0: the work is done and on disk.
    Otherwise 141 for a closed pipe, 1 for any other output error.
    """
    pipe = isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE
    _silence_stdout()
    if not pipe:
        done = f"; the {_COMPLETED[-1]} is complete" if _COMPLETED else ""
        _err(f"{'warning' if _COMPLETED else 'error'}: cannot write to stdout ({exc.strerror or exc}){done}")
    if _COMPLETED:
        return 0
    return EXIT_PIPE if pipe else EXIT_FAILED


def _path_error(exc: OSError) -> tuple[str, int] | None:
    """A file system error that names a path the user gave: (one line, exit code)."""
    name = exc.filename
    if exc.errno == errno.ENAMETOOLONG:
        return f"error: {name or 'a path'}: a name in this path is longer than the file system allows", 2
    if exc.errno == errno.ELOOP:
        return f"error: {name or 'a path'}: too many levels of symbolic links", 2
    if name is not None:
        return f"error: {name}: {exc.strerror or exc}", EXIT_FAILED
    return None


class _Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's time limit, ``kill``, ``timeout``) raised as an exception, so that
    the clean-up of Ctrl-C runs too: no temporary run folder is left behind."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated


def _keep_signals_raised_in_finalisers() -> None:
    """A Ctrl-C or SIGTERM whose handler raises while a finaliser (``__del__``, a weakref
    callback) runs cannot propagate: Python prints "Exception ignored in …" and drops it, and
    the run would go on as if nothing happened. Send it again as the signal it was, from a
    helper thread once the finaliser has returned (a handler run inside this hook would be
    dropped the same way), so that it arrives at an ordinary line of the main thread."""
    import signal
    import threading
    import time

    previous = sys.unraisablehook

    def resend(sig: int) -> None:
        time.sleep(0.01)  # let the hook and the finaliser return first
        os.kill(os.getpid(), sig)

    def hook(args: Any) -> None:
        exc_type = args.exc_type
        if isinstance(exc_type, type) and issubclass(exc_type, KeyboardInterrupt):
            sig = getattr(signal, "SIGTERM", signal.SIGINT) if issubclass(exc_type, _Terminated) else signal.SIGINT
            if callable(signal.getsignal(sig)):  # a Python handler: it raises again, outside the finaliser
                threading.Thread(target=resend, args=(sig,), daemon=True).start()
            return  # ignored or default: the command has ended; nothing to print
        previous(args)

    sys.unraisablehook = hook


def _catch_sigterm() -> Any:
    import signal

    try:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            return signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, AttributeError, OSError):  # not the main thread, or no SIGTERM here
        pass
    return None


def _restore_sigterm(previous: Any) -> None:
    if previous is not None:
        import signal

        signal.signal(signal.SIGTERM, previous)


def _handled(fn: F) -> F:
    """The one error handler: expected errors become one stderr line and an exit code.

    Anything else is a bug, and still one line (exit code 1) rather than a traceback; set
    ``TRAPCTL_DEBUG=1`` to see the traceback.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        previous = _catch_sigterm()
        _COMPLETED.clear()
        try:
            result = fn(*args, **kwargs)
            sys.stdout.flush()  # here, not at exit: a closed or full stdout is handled below
            return result
        except TrapctlError as exc:
            _err(f"error: {exc}")
            raise typer.Exit(exc.exit_code) from None
        except _Terminated:
            _err("terminated")
            raise typer.Exit(EXIT_TERMINATED) from None
        except KeyboardInterrupt:
            _err("interrupted")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        except typer.Exit:
            try:  # the command chose its exit code; a stdout that cannot take the output still counts
                sys.stdout.flush()
            except OSError as exc:
                raise typer.Exit(_output_failed(exc)) from None
            except ValueError:  # stdout closed by the caller
                pass
            raise
        except (typer.Abort, typer.TyperException):
            raise
        except MemoryError:
            _err("error: out of memory; shorten the run (duration / sample_time) or free memory")
            raise typer.Exit(EXIT_FAILED) from None
        except OSError as exc:
            if isinstance(exc, BrokenPipeError) or (
                exc.filename is None and (exc.errno in _OUTPUT_ERRNOS or _stdout_broken())
            ):
                raise typer.Exit(_output_failed(exc)) from None
            found = _path_error(exc)
            if found is None or os.environ.get("TRAPCTL_DEBUG"):
                _internal(exc)
            _err(found[0])
            raise typer.Exit(found[1]) from None
        except Exception as exc:
            _internal(exc)
        finally:
            _restore_sigterm(previous)

    return wrapper  # type: ignore[return-value]


def _internal(exc: Exception) -> NoReturn:
    """An unexpected error: a bug, still one line (exit 1) unless TRAPCTL_DEBUG asks for it."""
    if os.environ.get("TRAPCTL_DEBUG"):
        raise exc
    text = " ".join(str(exc).split())
    text = text if len(text) <= 300 else text[:300] + " …"
    _err(f"internal error: {type(exc).__name__}: {text} "
         f"(a bug in trapctl, please report it; TRAPCTL_DEBUG=1 shows the traceback)")
    raise typer.Exit(EXIT_FAILED) from None


def _console(stderr: bool = False) -> Console:
    from rich.console import Console

    # markup=False: paths, names and any user text print literally (rich would read
    # `--out 'm[b]c'` as markup, and `x[/]` as an error after a complete run).
    console = Console(stderr=stderr, highlight=False, markup=False)
    # rich turns a closed pipe into SystemExit(1); the one handler decides instead (_handled).
    console.on_broken_pipe = _raise_broken_pipe  # type: ignore[method-assign]
    return console


def _raise_broken_pipe() -> None:
    raise BrokenPipeError(errno.EPIPE, "Broken pipe")


#: ``--allow-large`` of run, validate, compare and sweep: one option, one help text.
AllowLarge = Annotated[
    bool, typer.Option("--allow-large", help="Allow runs above the size limits of one run (README, Limits).")
]


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"trapctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version_callback, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Experiments with the velocity-limited trapezoidal trajectory-tracking controller
    (Serrano, Godoy, Rómoli, Scaglia).

    Example: trapctl run configs/circle.yaml
    """


# --- run ------------------------------------------------------------------------------------

_UNITS = {
    "ise": "m²·s",
    "iae": "m·s",
    "rmse": "m",
    "final_error": "m",
    "steady_state_max_error": "m",
    "max_abs_v": "m/s",
    "max_abs_v_cmd": "m/s",
    "max_abs_w": "rad/s",
    "max_abs_w_cmd": "rad/s",
    "max_abs_v_robot": "m/s",
    "max_abs_w_robot": "rad/s",
    "reference_max_v": "m/s",
    "reference_max_abs_w": "rad/s",
}


def _unit(key: str) -> str:
    return _UNITS.get(key, "s" if key.endswith("_s") else "")


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _overrides(controller: str | None, seed: int | None, sets: list[str] | None) -> list[Any]:
    """--controller and --seed as --set overrides, so they are validated exactly like the file,
    each labelled with its option so that an error names it. --controller comes first:
    ``--controller c2 --set controller.k_v=0.9`` works."""
    out: list[Any] = []
    if controller is not None:  # JSON is YAML, safely quoted
        out.append((f"--controller {controller}", "controller.variant=" + json.dumps(controller)))
    if seed is not None:
        out.append((f"--seed {seed}", f"seed={seed}"))
    return out + [(f"--set {s}", s) for s in sets or []]


@app.command()
@_handled
def run(
    spec: Annotated[Path, typer.Argument(metavar="SPEC", help="YAML experiment spec.", show_default=False)],
    controller: Annotated[
        str | None,
        typer.Option("--controller", "-c", metavar="VARIANT", help="Switch the controller to variant c1, c2, c3, c4, euler or tanh (= --set controller.variant=V: its defaults, plus the spec's fields it shares)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", metavar="DIR", help="Run folder to create \\[default: runs/<UTC time>-<name>-<controller>]."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", metavar="FIELD=VALUE", help="Override a field: path.to.field=value (value in YAML); repeatable."),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", metavar="N", help="Override the spec's seed.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or table; print only the folder.")] = False,
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace an existing --out, if it is a run folder trapctl wrote.")
    ] = False,
    allow_large: AllowLarge = False,
    live: Annotated[bool, typer.Option("--live", help="Serve the run to Foxglove over its WebSocket protocol while it runs (needs trapctl[live]).")] = False,
    port: Annotated[int, typer.Option("--port", help="--live: TCP port (0 picks a free one).")] = 8765,
    rate: Annotated[float, typer.Option("--rate", help="--live: simulated seconds per real second (0 = as fast as possible).")] = 1.0,
    host: Annotated[str, typer.Option("--host", help="--live: address to bind; anything but loopback exposes the run to the network.")] = "127.0.0.1",
    wait: Annotated[bool, typer.Option("--wait/--no-wait", help="--live: wait for a Foxglove client before streaming.")] = True,
) -> None:
    """Simulate a spec and write its run folder (spec.yaml, summary.json, run.mcap, timing.json).

    With --live, Foxglove can watch the run as it happens: Open connection → Foxglove
    WebSocket → ws://127.0.0.1:8765, then import the layout of `trapctl layout`.

    Example: trapctl run configs/circle.yaml --controller c2 --set duration=30
    """
    from trapctl.runs import DEFAULT_ROOT, override_tag, run_experiment
    from trapctl.spec import load_spec

    if not live and (port, rate, host, wait) != (8765, 1.0, "127.0.0.1", True):
        from trapctl.errors import SpecError

        raise SpecError("--port, --rate, --host and --no-wait set up the live view; add --live")
    overrides = _overrides(controller, seed, set_)
    experiment = load_spec(spec, overrides, allow_large=allow_large)
    tag = override_tag(overrides)  # the folder name says what --set/--seed changed
    if quiet and not live:
        result = run_experiment(experiment, out=out, root=DEFAULT_ROOT, force=force, tag=tag)
        _completed(f"run folder {result.path}")
        typer.echo(str(result.path))
        return
    from rich.table import Table

    errors = _console(stderr=True)
    if live:
        result = _run_live(experiment, out=out, force=force, host=host, port=port, rate=rate, wait=wait,
                           tag=tag)
        _completed(f"run folder {result.path}")
        if quiet:
            typer.echo(str(result.path))
            return
    elif errors.is_terminal:  # a bar is noise in a log file or a pipe
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        with Progress(
            TextColumn(f"simulating {experiment.name}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=errors,
            transient=True,
        ) as bar:
            task = bar.add_task("simulate", total=experiment.n_samples + 1)
            result = run_experiment(
                experiment,
                out=out,
                root=DEFAULT_ROOT,
                force=force,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
                tag=tag,
            )
    else:
        result = run_experiment(experiment, out=out, root=DEFAULT_ROOT, force=force, tag=tag)
    _completed(f"run folder {result.path}")
    table = Table(title=f"{experiment.name} · {experiment.controller.variant}", title_justify="left")
    table.add_column("figure")
    table.add_column("value", justify="right", no_wrap=True)
    table.add_column("unit", no_wrap=True)
    for key, value in result.summary.items():
        table.add_row(key, _fmt(value), _unit(key))
    console = _console()
    _print_table(console, table)
    console.print(f"run folder: {result.path}", soft_wrap=True)


# --- validate, schema -------------------------------------------------------------------


@app.command()
@_handled
def validate(
    specs: Annotated[list[Path], typer.Argument(metavar="SPEC", help="YAML experiment specs.", show_default=False)],
    allow_large: AllowLarge = False,
) -> None:
    """Check specs; print each resolved spec (every default filled in) or its errors.

    Exit code 0 when every spec is valid, 2 otherwise.

    Example: trapctl validate configs/*.yaml
    """
    from trapctl.errors import SpecError
    from trapctl.runs import spec_yaml
    from trapctl.spec import load_spec

    failed = 0
    for path in specs:
        try:
            experiment = load_spec(path, allow_large=allow_large)
        except SpecError as exc:
            _err(f"error: {exc}")
            failed += 1
            continue
        typer.echo(f"# {path}: valid")
        typer.echo(spec_yaml(experiment), nl=False)
    if failed:
        raise typer.Exit(2)


@app.command()
@_handled
def schema(
    sweep: Annotated[bool, typer.Option("--sweep", help="Print the sweep file's schema instead (trapctl sweep).")] = False,
) -> None:
    """Print the JSON Schema of the experiment spec (for editors' YAML language servers).

    Example: trapctl schema > trapctl.schema.json
    Example: trapctl schema --sweep > trapctl-sweep.schema.json
    """
    if sweep:
        from trapctl.sweep.model import SweepFile as Model
    else:
        from trapctl.spec import Experiment as Model

    doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", **Model.model_json_schema()}
    typer.echo(json.dumps(doc, indent=2))


# --- inspect ------------------------------------------------------------------------------

_NOT_COMPARED = {"trapctl_version"}  # a log made by another trapctl version is still valid


def _same(a: Any, b: Any) -> bool:
    """Equal values of the same JSON type: ``false`` is not ``0``, ``0`` is not ``0.0``."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or a == b
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


@app.command()
@_handled
def inspect(
    target: Annotated[
        Path, typer.Argument(metavar="TARGET", help="A run folder or an .mcap log (a folder of runs: list them).", show_default=False)
    ],
    prefix: Annotated[str, typer.Option("--prefix", metavar="PREFIX", help="Topic prefix of the trace to read, e.g. c1 or /c1 (default: every trace in the log).")] = "",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")] = False,
) -> None:
    """Show a log's topics, counts, time range, and its summary recomputed from the log alone.

    The recomputed figures stand beside the stored summary.json (or the log's summary metadata).
    On a folder of runs (e.g. runs/), list its finished run folders; unfinished .partial-*
    folders are ignored.

    Exit code 1 if a recomputed figure differs from the stored one (relative 1e-12).

    Example: trapctl inspect runs/20250101-120000-circle-r1.5-c1
    """
    from trapctl.errors import LogError
    from trapctl.mcaplog import log_info, log_prefixes
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, SUMMARY_FILE

    log_path = target / LOG_FILE if target.is_dir() else target
    if target.is_dir() and not log_path.exists() and (target / "compare.mcap").is_file():
        log_path = target / "compare.mcap"  # a compare folder: its log, trace by trace
    summary_path = target / SUMMARY_FILE if target.is_dir() else target.with_name(SUMMARY_FILE)
    if target.is_dir() and target.name.startswith(PARTIAL_PREFIX):
        raise LogError(f"{target}: an unfinished run folder (the run was killed or is still "
                       f"running); `trapctl clean {target.parent}` removes it")
    if target.is_dir() and not log_path.exists():
        _list_runs(target, as_json)
        return
    info = log_info(log_path)
    held = log_prefixes(log_path)
    if prefix:
        prefix = "/" + prefix.strip("/")  # --prefix c2, /c2 and /c2/ all mean /c2
        if prefix not in held:
            listed = ", ".join(p or "'' (a run's log)" for p in held) or "none"
            raise LogError(f"--prefix {prefix}: {log_path} holds no trace under it; its prefixes: {listed}")
        prefixes = [prefix]
    else:
        # A compare.mcap holds one trace per controller, each under its prefix: inspect each.
        prefixes = [""] if "" in held or not held else held
    reports = {p: _inspect_trace(log_path, summary_path, p) for p in prefixes}
    mismatches = [f"{p} {k}".strip() for p, r in reports.items() for k in r["mismatches"]]
    if as_json:
        if len(reports) == 1:
            doc = {"log": info, **next(iter(reports.values()))}
        else:
            doc = {"log": info, "prefixes": reports, "mismatches": mismatches}
        typer.echo(json.dumps(doc, indent=2, sort_keys=True))
    else:
        console = _console()
        _print_log(console, info)
        if len(reports) > 1:
            console.print(f"{len(reports)} traces, one per topic prefix: {', '.join(reports)} "
                          f"(--prefix {prefixes[0].strip('/')} shows one)", soft_wrap=True)
        for p, r in reports.items():
            _print_figures(console, p, r)
    if mismatches:
        sources = sorted({r["stored_source"] for r in reports.values() if r["mismatches"]})
        _err(f"error: {len(mismatches)} figure(s) differ between the log and {', '.join(sources)}: "
             f"{', '.join(mismatches)}")
        raise typer.Exit(EXIT_MISMATCH)


def _inspect_trace(log_path: Path, summary_path: Path, prefix: str) -> dict[str, Any]:
    """The summary of one trace of a log recomputed from the log alone, beside the stored one
    (a run's summary.json, else the log's summary metadata for ``prefix``)."""
    from trapctl.errors import LogError
    from trapctl.mcaplog import SUMMARY_METADATA, read_metadata, read_trace
    from trapctl.runs import build_summary

    recomputed = build_summary(read_trace(log_path, prefix))
    stored: dict[str, Any] | None
    if summary_path.exists() and not prefix:
        source = str(summary_path)
        stored = _read_summary(summary_path)
        if not isinstance(stored, dict):
            raise LogError(f"{summary_path}: not a JSON object")
    else:
        where = f"{SUMMARY_METADATA} metadata of {prefix}" if prefix else f"{SUMMARY_METADATA} metadata"
        source = f"{log_path} ({where})"
        stored = read_metadata(log_path, SUMMARY_METADATA, prefix)
    keys = list(recomputed) + [k for k in (stored or {}) if k not in recomputed]
    mismatches = [
        k for k in keys
        if k not in _NOT_COMPARED and stored is not None and not _same(recomputed.get(k), stored.get(k))
    ]
    return {"recomputed": recomputed, "stored": stored, "stored_source": source, "mismatches": mismatches}


def _read_summary(path: Path) -> Any:
    """summary.json as JSON: a regular file (never a FIFO), any damage one clear line."""
    from trapctl.errors import LogError
    from trapctl.folders import SpecialFileError, open_regular

    try:
        f = open_regular(path)
    except SpecialFileError as exc:
        raise LogError(f"{path}: {exc.kind}, not a regular file; give a run folder") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with f:
        try:
            text = f.read(50_000_001).decode("utf-8")
            return json.loads(text)
        except OSError as exc:
            raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise LogError(f"{path}: not a readable summary (not JSON: {exc})") from None
        except ValueError:  # e.g. an integer of 5000 digits, past Python's limit
            raise LogError(f"{path}: not a readable summary (a number in it is too long)") from None
        except RecursionError:
            raise LogError(f"{path}: not a readable summary (nested too deeply)") from None


def _list_runs(folder: Path, as_json: bool) -> None:
    """``inspect`` on a folder of runs: list the finished ones; partial folders are ignored."""
    from trapctl.errors import LogError
    from trapctl.runs import LOG_FILE, PARTIAL_PREFIX, list_runs

    found = list_runs(folder)
    partial = sum(1 for p in folder.iterdir() if p.name.startswith(PARTIAL_PREFIX) and p.is_dir())
    note = (f"; {partial} unfinished .partial-* folder(s) ignored (`trapctl clean {folder}` "
            f"removes them)") if partial else ""
    if not found:
        raise LogError(f"{folder}: no {LOG_FILE} here and no finished run folders in it{note}")
    if as_json:
        typer.echo(json.dumps({"runs": [str(p) for p in found], "partial_ignored": partial}, indent=2))
    else:
        for path in found:
            typer.echo(str(path))
    if note:
        _err(note[2:])


@app.command()
@_handled
def clean(
    runs_dir: Annotated[
        Path | None,
        typer.Argument(metavar="RUNS_DIR", help="The folder of run folders \\[default: runs].", show_default=False),
    ] = None,
) -> None:
    """Remove the unfinished .partial-* folders that killed runs left; print each one removed.

    Folders of runs that are still writing are kept. Finished runs are never touched.

    Example: trapctl clean runs
    """
    from trapctl.errors import SpecError
    from trapctl.runs import clean as clean_runs

    if runs_dir is None:  # the default: a project without runs/ yet has nothing to clean
        runs_dir = Path("runs")
        if not runs_dir.exists():
            typer.echo(f"nothing to clean in {runs_dir}")
            return
    if not runs_dir.exists():
        raise SpecError(f"{runs_dir}: no such folder; give the folder that holds the run folders (default: runs)")
    if not runs_dir.is_dir():
        raise SpecError(f"{runs_dir}: not a folder; give the folder that holds the run folders")
    result = clean_runs(runs_dir)
    _completed(f"clean of {runs_dir}")
    for path in result.removed:
        typer.echo(f"removed {path}")
    for path in result.in_use:
        typer.echo(f"kept {path} (a run is still writing it)")
    if not result.removed and not result.in_use:
        typer.echo(f"nothing to clean in {runs_dir}")


def _print_log(console: Console, info: dict[str, Any]) -> None:
    from rich.table import Table

    console.print(f"log: {info['path']}  (log format {info['log_format']}, {info['library']})", soft_wrap=True)
    console.print(
        f"time: {info['start_ns'] / 1e9:g} s … {info['end_ns'] / 1e9:g} s "
        f"({info['duration_s']:g} s), {info['messages']} messages"
    )
    topics = Table(title="topics", title_justify="left")
    topics.add_column("topic")
    topics.add_column("schema")
    topics.add_column("messages", justify="right", no_wrap=True)
    for topic, entry in info["topics"].items():
        topics.add_row(topic, entry["schema"], str(entry["messages"]))
    _print_table(console, topics)


def _print_figures(console: Console, prefix: str, report: dict[str, Any]) -> None:
    from rich.table import Table

    recomputed, stored = report["recomputed"], report["stored"]
    keys = list(recomputed) + [k for k in (stored or {}) if k not in recomputed]
    head = f"{prefix}: summary" if prefix else "summary"
    figures = Table(title=f"{head}: recomputed from the log vs {report['stored_source']}", title_justify="left")
    figures.add_column("figure")
    figures.add_column("from log", justify="right", no_wrap=True)
    figures.add_column("stored", justify="right", no_wrap=True)
    figures.add_column("", no_wrap=True)
    for key in keys:
        mark = "—" if stored is None or key in _NOT_COMPARED else ("DIFFERS" if key in report["mismatches"] else "ok")
        figures.add_row(key, _fmt(recomputed.get(key)), _fmt((stored or {}).get(key)), mark)
    _print_table(console, figures)


# --- compare, plot ---------------------------------------------------------------------


_FORMAT_OPTION = typer.Option(
    "--format", metavar="png|svg|pdf", help="Figure file format.", show_default=True
)
_DPI_OPTION = typer.Option(
    "--dpi", metavar="N", help="Resolution of the figures, dots per inch \\[default: 120].", show_default=False
)


def _figure_options(fig_format: str, dpi: float | None) -> tuple[str, float | None]:
    """--format and --dpi, checked before any work starts."""
    from trapctl.errors import SpecError

    fmt = fig_format.strip().lower().lstrip(".")
    if fmt not in ("png", "svg", "pdf"):
        raise SpecError(f"--format {fig_format}: expected png, svg or pdf")
    if dpi is not None and not (math.isfinite(dpi) and 10 <= dpi <= 2400):
        raise SpecError(f"--dpi {dpi:g}: expected a resolution between 10 and 2400 dots per inch")
    return fmt, dpi


def _whole_width(table: Any) -> None:
    """Make every no-wrap column of ``table`` at least as wide as its widest line (header
    included), so rich can only wrap or fold the text columns, never cut a number to ``2.7…``."""
    from rich.cells import cell_len

    for column in table.columns:
        if column.no_wrap:
            texts = [str(column.header), *(str(c) for c in column.cells)]
            column.min_width = max(cell_len(line) for t in texts for line in (t.splitlines() or [""]))
        else:
            column.overflow = "fold"


def _needed_width(table: Any, console: Console) -> int:
    """The narrowest width at which ``table`` prints with every cell whole (after
    :func:`_whole_width`): the no-wrap columns at full width, text at its longest word."""
    from rich.measure import Measurement

    return Measurement.get(console, console.options.update_width(100_000), table).minimum


def _print_table(console: Console, table: Any) -> None:
    """Print ``table`` with no cell ever cut: where the console is too narrow for even its
    narrowest layout, print it at the width it needs (the terminal wraps the long lines)
    rather than with ``…`` in place of digits."""
    _whole_width(table)
    need = _needed_width(table, console)
    if need > console.width:
        width = console.width
        console.width = need
        try:
            console.print(table)
        finally:
            console.width = width
    else:
        console.print(table)


def _two_line_header(head: str, unit: str) -> str:
    # "steady max ‖e‖" over "m" is 14 columns wide; "steady" / "max ‖e‖" / "m" is 7.
    words = head.split()
    if len(words) > 1:
        cut = min(range(1, len(words)), key=lambda i: max(len(" ".join(words[:i])), len(" ".join(words[i:]))))
        head = " ".join(words[:cut]) + "\n" + " ".join(words[cut:])
    return f"{head}\n{unit}" if unit else head


def _rows_table(rows: list[dict[str, Any]], title: str, columns: list[tuple[str, str, str]]) -> Any:
    from rich import box
    from rich.table import Table

    # No vertical rules: three spaces between columns leave room for every number at 80.
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, show_edge=False,
                  pad_edge=False)
    table.add_column("rank", justify="right", no_wrap=True)
    table.add_column("controller", no_wrap=True)
    for key, head, unit in columns:
        table.add_column(_two_line_header(head, unit or _unit(key)), justify="right", no_wrap=True)
    for r in rows:
        table.add_row(str(r["rank"]), str(r["controller"]),
                      *(f"{r.get(k):.4g}" if isinstance(r.get(k), float) else _fmt(r.get(k)) for k, _, _ in columns))
    return table


def _print_rows(rows: list[dict[str, Any]], title: str, columns: str | None = None, wide: bool = False) -> None:
    """The ranked comparison table. By default the columns of DEFAULT_COLUMNS, dropping the
    last ones (and saying so) where the terminal is too narrow for them whole; ``--wide`` and
    ``--columns`` show what was asked, at the width it needs."""
    from trapctl.compare import select_columns

    chosen = select_columns(rows, columns, wide)
    console = _console()
    table = _rows_table(rows, title, chosen)
    hidden: list[str] = []
    if columns is None and not wide:
        _whole_width(table)
        while len(chosen) > 1 and _needed_width(table, console) > console.width:
            hidden.insert(0, chosen.pop()[1])
            table = _rows_table(rows, title, chosen)
            _whole_width(table)
    _print_table(console, table)
    if hidden:
        console.print(f"not shown at {console.width} columns: {', '.join(hidden)} "
                      f"(--wide or --columns shows them; comparison.md has every column)")


@app.command()
@_handled
def compare(
    targets: Annotated[
        list[Path],
        typer.Argument(metavar="SPEC | RUN_DIR", help="One YAML spec (run every controller on it), or finished run folders.", show_default=False),
    ],
    controllers: Annotated[
        str,
        typer.Option("--controllers", metavar="V,V,…", help="Comma-separated variants to run on the spec (default: the paper's C1-C4)."),
    ] = "c1,c2,c3,c4",
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", metavar="DIR", help="Compare folder to create \\[default: runs/<UTC time>-<name>-compare]."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", metavar="FIELD=VALUE", help="Override a field of the spec: path.to.field=value; repeatable."),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", metavar="N", help="Override the spec's seed.")] = None,
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace an existing --out, if it is a compare folder trapctl wrote.")
    ] = False,
    mixed: Annotated[
        bool, typer.Option("--mixed", help="Compare finished runs even if their scenarios differ.")
    ] = False,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
    allow_large: AllowLarge = False,
    fig_format: Annotated[str, _FORMAT_OPTION] = "png",
    dpi: Annotated[float | None, _DPI_OPTION] = None,
    bound: Annotated[
        bool, typer.Option("--bound", help="Add gap_to_optimum (ISE / whole-run optimum − 1) to the rows; needs trapctl[mpc].")
    ] = False,
    wide: Annotated[bool, typer.Option("--wide", help="Show every column of the table, however wide.")] = False,
    columns: Annotated[
        str | None,
        typer.Option("--columns", metavar="A,B,…",
                     help="Columns to show after rank and controller, e.g. ise,iae,rmse,max_v "
                          "(any figure of summary.json) \\[default: ise,iae,settle,steady,clipped,infeasible]."),
    ] = None,
) -> None:
    """Compare controllers on one scenario: ranked table (ISE eq. 28 and the rest) and figures.

    With a spec, runs each controller on the same scenario, plant and seed, and writes a compare
    folder: one run folder per controller, compare.mcap (each controller under its own topic
    prefix), comparison.csv/.json/.md and the paper's figures. With run folders, rebuilds the
    same table and figures from their MCAP logs alone.

    Example: trapctl compare configs/eight.yaml --controllers c1,c2,c3,c4,euler,tanh
    Example: trapctl compare runs/A runs/B
    """
    from trapctl.compare import compare_runs, figure_names, run_comparison, select_columns
    from trapctl.errors import SpecError

    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    fig_format, dpi = _figure_options(fig_format, dpi)
    if columns is not None:  # a bad --columns must fail before anything runs or is written
        from trapctl.compare import BOUND_COLUMNS

        extra = [k for k, _, _ in BOUND_COLUMNS] if bound else []
        select_columns([dict.fromkeys(figure_names() + extra)], columns, wide)

    specs = [t for t in targets if t.suffix in (".yaml", ".yml") or t.is_file() and t.suffix != ".mcap"]
    if specs and len(targets) > 1:
        raise SpecError("compare: give either one spec or run folders, not both")
    if specs:
        if mixed:
            raise SpecError("compare: --mixed applies to finished runs; a spec gives one scenario")
        from trapctl.runs import override_tag
        from trapctl.spec import load_spec

        overrides = _overrides(None, seed, set_)
        experiment = load_spec(specs[0], overrides, allow_large=allow_large)
        tag = override_tag(overrides)
        variants = [v.strip() for v in controllers.split(",") if v.strip()]
        known = set(_variants())
        unknown = [v for v in variants if v not in known]
        if unknown:
            raise SpecError(f"--controllers: unknown variant {unknown[0]!r}; expected some of {', '.join(sorted(known))}")
        errors = _console(stderr=True)
        if errors.is_terminal and not quiet:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                          console=errors, transient=True) as bar:
                tasks = {v: bar.add_task(f"{experiment.name} · {v}", total=experiment.n_samples + 1)
                         for v in variants}
                result = run_comparison(
                    experiment, variants, out=out, force=force, figures=plots,
                    progress=lambda v, d, t: bar.update(tasks[v], completed=d, total=t),
                    fig_format=fig_format, dpi=dpi, tag=tag, bound=bound,
                )
        else:
            result = run_comparison(experiment, variants, out=out, force=force, figures=plots,
                                    fig_format=fig_format, dpi=dpi, tag=tag, bound=bound)
        title = f"{experiment.name}: {len(variants)} controllers, ranked by ISE"
    else:
        if set_ or seed is not None:
            raise SpecError("compare: --set and --seed apply to a spec, not to finished runs")
        result = compare_runs(targets, out=out, force=force, mixed=mixed, figures=plots, fig_format=fig_format,
                              dpi=dpi, bound=bound)
        title = f"{len(result.rows)} runs (from their logs), ranked by ISE"
    _completed(f"compare folder {result.path}")
    if quiet:
        typer.echo(str(result.path))
        return
    _print_rows(result.rows, title, columns, wide)
    _console().print(f"compare folder: {result.path}", soft_wrap=True)


def _variants() -> list[str]:
    from trapctl.spec import union_tags

    return list(union_tags()["controller"][1])


@app.command()
@_handled
def plot(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="A finished run folder.", show_default=False)],
    out: Annotated[Path | None, typer.Option("--out", "-o", metavar="DIR", help="Folder for the figures \\[default: the run folder].")] = None,
    fig_format: Annotated[str, _FORMAT_OPTION] = "png",
    dpi: Annotated[float | None, _DPI_OPTION] = None,
) -> None:
    """Draw a run's figures (paths, errors, V and W, gains) from its log.

    Example: trapctl plot runs/20250101-120000-circle-r1.5-c1 --format pdf
    """
    from trapctl.compare import load_runs
    from trapctl.plots import plot_run

    fig_format, dpi = _figure_options(fig_format, dpi)
    trace = next(iter(load_runs([run_dir]).values()))
    files = plot_run(trace, out or run_dir, fmt=fig_format, dpi=dpi)
    _completed(f"figures in {out or run_dir}")
    for path in files:
        typer.echo(str(path))


# --- sweep ------------------------------------------------------------------------------


@app.command()
@_handled
def sweep(
    sweep_file: Annotated[
        Path | None,
        typer.Argument(help="YAML sweep file (optional with --resume: the folder's own sweep.yaml).", show_default=False),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Sweep folder to create \\[default: sweeps/<UTC time>-<name>]."),
    ] = None,
    executor: Annotated[str, typer.Option("--executor", "-e", help="local (process pool) or ray.")] = "local",
    workers: Annotated[
        int | None, typer.Option("--workers", "-w", help="Worker processes \\[default: the usable cores].")
    ] = None,
    address: Annotated[
        str | None,
        typer.Option("--address", help="Ray cluster to join: auto, or ray://host:port \\[default: a local Ray].")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="Continue the sweep in this folder (done runs are skipped).")
    ] = None,
    log: Annotated[bool, typer.Option("--log", help="Also write each run's MCAP log (logs/<run id>.mcap).")] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the runs, a time estimate and the first points; write nothing.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the folder.")] = False,
    bound: Annotated[
        bool, typer.Option("--bound", help="Also solve each scenario's whole-run optimum once and add gap_to_optimum "
                           "(ISE / optimum − 1) to the tables; needs trapctl[mpc].")
    ] = False,
    allow_large: AllowLarge = False,
) -> None:
    """Run a grid, random or Monte Carlo study: many runs from one sweep file, with statistics.

    Writes a sweep folder as it goes: sweep.yaml, one record per run (runs/), results.csv
    (one row per run, sorted by run id), timing.jsonl, and at the end stats.csv, figures and
    report.md. Exit code 1 if any run failed (its row has status error), 130 on Ctrl-C (every
    finished run is kept: continue with --resume).

    Example: trapctl sweep configs/sweeps/speed-limits.yaml
    Example: trapctl sweep configs/sweeps/noise.yaml --executor ray --address auto
    """
    from trapctl.errors import SpecError
    from trapctl.sweep.executors import EXECUTORS, usable_cores
    from trapctl.sweep.expand import expand, load_sweep
    from trapctl.sweep.runner import calibrate, run_sweep
    from trapctl.sweep.store import SWEEP_FILE, SweepStore, default_folder

    if executor not in EXECUTORS:
        raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise SpecError("--workers: must be at least 1")
    if address is not None and executor != "ray":
        raise SpecError("--address: only with --executor ray")
    if resume is not None and out is not None:
        raise SpecError("--resume DIR continues in DIR; do not also give --out")
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    if sweep_file is not None:
        sweep_def, base = load_sweep(sweep_file)
        expansion = expand(sweep_def, base, str(sweep_file), allow_large=allow_large)
    elif resume is not None:
        from pydantic import ValidationError

        from trapctl.spec import format_validation_error
        from trapctl.sweep.model import SweepFile

        document = SweepStore.stored_document(resume)
        source = str(resume / SWEEP_FILE)
        try:
            sweep_def = SweepFile.model_validate(document["sweep"])
        except ValidationError as err:
            raise SpecError(format_validation_error(err, source)) from None
        base_input = document.get("base_input")
        base_map = base_input if isinstance(base_input, dict) else dict(sweep_def.base)  # type: ignore[arg-type]
        expansion = expand(sweep_def, base_map, source, allow_large=allow_large)
    else:
        raise SpecError("give a sweep file (or --resume DIR)")
    n_workers = workers or usable_cores()
    name = expansion.sweep.name
    if dry_run:
        per_run = calibrate(expansion)
        slots = n_workers
        estimate = per_run * len(expansion.runs) / slots
        typer.echo(f"{name}: {len(expansion.runs)} runs = {len(expansion.points)} points × "
                   f"{len(expansion.controllers)} controllers ({', '.join(expansion.controllers)}) × "
                   f"{expansion.sweep.seeds} {'seed' if expansion.sweep.seeds == 1 else 'seeds'}")
        typer.echo(f"calibration: {per_run * 1e3:.1f} ms per run in a warm process; estimate "
                   f"{_duration(estimate)} on {slots} worker(s) (plus a few seconds of start-up)")
        if bound:
            from trapctl.sweep.bound import plan_optima

            typer.echo(f"--bound: plus {len(plan_optima(expansion)[0])} whole-run optima, one per scenario "
                       f"(0.1-0.5 s each for a 90 s kinematic run, a few s through the pioneer3at velocity loop)")
        for point in expansion.points[:5]:
            typer.echo(f"  point {point.index}: {point.label() or '(the base)'}")
        if len(expansion.points) > 5:
            typer.echo(f"  … {len(expansion.points) - 5} more points")
        return
    target = resume if resume is not None else (out or default_folder(name))
    total = len(expansion.runs)
    errors = _console(stderr=True)
    try:
        if errors.is_terminal and not quiet:
            result = _sweep_with_bar(run_sweep, expansion, target, errors, executor=executor,
                                     workers=n_workers, address=address, resume=resume is not None, log=log,
                                     bound=bound)
        else:
            result = run_sweep(expansion, target, executor=executor, workers=n_workers, address=address,
                               resume=resume is not None, log=log, bound=bound)
    except KeyboardInterrupt as exc:
        if not (target / SWEEP_FILE).is_file():
            raise
        terminated = isinstance(exc, _Terminated)
        _err(f"{'terminated' if terminated else 'interrupted'}: the finished runs are kept in {target}; "
             f"continue with `trapctl sweep --resume {target}`")
        raise typer.Exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED) from None
    if quiet:
        typer.echo(str(result.path))
    else:
        console = _console()
        skipped = f" ({result.skipped} already done)" if result.skipped else ""
        console.print(f"{name}: {result.total} runs{skipped}, {result.ran} run now in "
                      f"{_duration(result.wall_s)}; {result.failed} failed")
        for path in result.files:
            console.print(f"  {path}", soft_wrap=True)
        console.print(f"sweep folder: {result.path}", soft_wrap=True)
    if result.optima_failed:
        _err(f"warning: {result.optima_failed} of {result.optima} whole-run optima failed (optimum_status error "
             f"in results.csv; the message in {result.path / 'optima'})")
    if result.failed:
        _err(f"error: {result.failed} of {total} runs failed (status error in "
             f"{result.path / 'results.csv'})")
        raise typer.Exit(EXIT_FAILED)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _sweep_with_bar(run_sweep: Callable[..., Any], expansion: Any, target: Path, errors: Console,
                    **kwargs: Any) -> Any:
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    state = {"t0": time.perf_counter(), "first": None}

    with Progress(
        TextColumn(f"sweep {expansion.sweep.name}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed[/red]"), TextColumn("{task.fields[rate]}"),
        TextColumn("ETA"), TimeRemainingColumn(), console=errors, transient=True,
    ) as bar:
        task = bar.add_task("sweep", total=len(expansion.runs), failed=0, rate="")

        def progress(done: int, failed: int, total: int) -> None:
            if state["first"] is None:
                state["first"] = done  # runs skipped by --resume do not count in the rate
                state["t0"] = time.perf_counter()
            elapsed = time.perf_counter() - state["t0"]
            ran = done - state["first"]
            rate = f"{ran / elapsed:.1f} runs/s" if ran and elapsed > 0 else ""
            bar.update(task, completed=done, total=total, failed=failed, rate=rate)

        return run_sweep(expansion, target, progress=progress, **kwargs)


# --- live view and layout (issue 13) ------------------------------------------------------


def _run_live(experiment: Any, *, out: Path | None, force: bool, host: str, port: int, rate: float, wait: bool,
              tag: str = "") -> Any:
    """``run --live``: serve the run over the Foxglove WebSocket protocol, then place its folder."""
    from trapctl.runs import DEFAULT_ROOT, LOG_FILE, run_experiment
    from trapctl.viewers.live import LiveView, check_live_options, is_loopback

    check_live_options(host, port, rate)
    if not is_loopback(host):
        _err(f"warning: --host {host} serves the live view beyond this machine, without "
             f"authentication: anyone who can reach the port can watch the run")
    errors = _console(stderr=True)
    bar: Any = None
    task: Any = None

    def on_event(kind: str, info: dict[str, Any]) -> None:
        nonlocal bar, task
        if kind == "serving":
            _err(f"live: serving {info['url']}")
        elif kind == "waiting":
            _err(f"live: waiting for a Foxglove client at {info['url']} (Open connection → "
                 f"Foxglove WebSocket; --no-wait streams at once)")
        elif kind == "streaming":
            pace = "as fast as possible" if rate == 0 else f"at {rate:g}× real time"
            _err(f"live: streaming {info['messages']} messages {pace}")
            if errors.is_terminal:
                from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

                bar = Progress(TextColumn("live"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                               console=errors, transient=True)
                bar.start()
                task = bar.add_task("live", total=info["messages"])
        elif kind == "progress" and bar is not None:
            bar.update(task, completed=info["done"], total=info["total"])

    try:
        with LiveView(host=host, port=port, rate=rate, wait=wait, on_event=on_event) as view:
            view.check_port()
            return run_experiment(experiment, out=out, root=DEFAULT_ROOT, force=force, tag=tag,
                                  before_place=lambda folder: view.serve_log(folder / LOG_FILE))
    finally:
        if bar is not None:
            bar.stop()


# --- layout (issue 13) ----------------------------------------------------------------------


@app.command()
@_handled
def layout(
    prefixes: Annotated[
        str | None,
        typer.Option("--prefixes", "-p", help="Controller prefixes of a comparison log, e.g. c1,c2 (default: a run log)."),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="File to write [default: print to stdout].")] = None,
    from_log: Annotated[
        Path | None,
        typer.Option("--from", help="Take prefixes and limits from this run folder, compare folder or .mcap log."),
    ] = None,
    v_max: Annotated[float | None, typer.Option("--v-max", help="V limit drawn at ±v_max, m/s [default: 0.55].")] = None,
    w_max: Annotated[float | None, typer.Option("--w-max", help="W limit drawn at ±w_max, rad/s [default: 0.5].")] = None,
) -> None:
    """Write the Foxglove layout for trapctl logs (Foxglove: Layouts → Import from file…).

    A 3D panel in frame world, plots of V and W with the limits, the gains, the errors, and
    the log. Without options it is the layout shipped with the package.

    Example: trapctl layout --from runs/20250101-120000-circle-c1 --out circle.layout.json
    """
    from trapctl.errors import SpecError
    from trapctl.viewers.layout import (
        DEFAULT_V_MAX,
        DEFAULT_W_MAX,
        build_layout,
        layout_text,
        log_layout_inputs,
        parse_prefixes,
    )

    for name, value in (("--v-max", v_max), ("--w-max", w_max)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SpecError(f"{name} {value!r}: expected a limit > 0")
    names = parse_prefixes(prefixes)
    v_limits: list[float] = [DEFAULT_V_MAX]
    w_limits: list[float] = [DEFAULT_W_MAX]
    if from_log is not None:
        log_path = from_log
        if from_log.is_dir():
            log_path = next((from_log / n for n in ("run.mcap", "compare.mcap") if (from_log / n).is_file()), from_log / "run.mcap")
        found, v_limits, w_limits = log_layout_inputs(log_path)
        if prefixes is None:
            names = found
    layout_doc = build_layout(names, v_max=[v_max] if v_max else v_limits, w_max=[w_max] if w_max else w_limits)
    text = layout_text(layout_doc)
    if out is None:
        typer.echo(text, nl=False)
        return
    _write_atomic(out, text)
    typer.echo(str(out))


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary sibling: never a half-written file."""
    import os
    import tempfile

    from trapctl.errors import OutputError

    if path.is_dir():
        raise OutputError(f"{path}: is a directory; give a file name such as trapctl.layout.json")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent if str(path.parent) else ".")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


# --- reproduce ----------------------------------------------------------------------------


@app.command()
@_handled
def reproduce(
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Folder to create (refused if it exists) \\[default: reproduce/<UTC time>]."),
    ] = None,
    plant: Annotated[
        str, typer.Option("--plant", help="kinematic, pioneer3at or both.")
    ] = "both",
    format_: Annotated[
        str, typer.Option("--format", help="md (report.md) or html (report.md and a self-contained report.html).")
    ] = "md",
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field of every §V experiment (limits.v_max=0.6) or of one "
                     "controller (c1.fallback=k_max, c3.k_x=2); repeatable."),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only the folder.")] = False,
    bound: Annotated[
        bool, typer.Option("--bound", help="Add gap_to_optimum (ISE / whole-run optimum − 1) to every §V run and "
                           "the optimum's path to Figs. 2, 7, 14; needs trapctl[mpc].")
    ] = False,
) -> None:
    """Rerun the paper's experiments and judge each of its claims: reproduced, partly or not.

    Runs §V.A (circles r = 1.5, 2, 2.5 m), §V.B (square) and §V.C (the eight, C1-C4 plus euler
    and tanh) with C1 and C2 on each plant, and the appendix's convergence check (kinematic,
    ZOH); writes the run folders, the figures named after the paper's (Figs. 2-11, 14-17),
    results.json and report.md (report.html with --format html).

    Example: trapctl reproduce --plant both --format html
    """
    from trapctl.errors import SpecError
    from trapctl.reproduce import PLANTS, reproduce as run_reproduce

    choice = plant.strip().lower()
    if choice not in (*PLANTS, "both"):
        raise SpecError(f"--plant {plant!r}: expected kinematic, pioneer3at or both")
    if format_ not in ("md", "html"):
        raise SpecError(f"--format {format_!r}: expected md or html")
    plants = PLANTS if choice == "both" else (choice,)
    if bound:
        from trapctl.optimum import require_casadi

        require_casadi()
    kwargs: dict[str, Any] = {"out": out, "plants": plants, "fmt": format_, "overrides": list(set_ or []),
                              "bound": bound}
    errors = _console(stderr=True)
    if errors.is_terminal and not quiet:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("reproduce"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TextColumn("{task.description}"), console=errors, transient=True) as bar:
            task = bar.add_task("", total=None)
            result = run_reproduce(
                **kwargs, progress=lambda what, d, t: bar.update(task, description=what, completed=d, total=t)
            )
    else:
        result = run_reproduce(**kwargs)
    if quiet:
        typer.echo(str(result.path))
        return
    from rich.table import Table

    res = result.results
    table = Table(title="The paper's claims in simulation", title_justify="left")
    table.add_column("claim")
    table.add_column("where")
    for p in res["plants"]:
        table.add_column(p)
    table.add_column("overall")
    for c in res["claims"]:
        table.add_row(f"{c['number']}. {c['id']}", c["where"],
                      *(c["results"][p]["verdict"] if p in c["results"] else "—" for p in res["plants"]),
                      c["verdict"])
    console = _console()
    if not console.is_terminal:
        console.width = 160
    console.print(table)
    console.print(f"report: {result.files[-1]}", soft_wrap=True)
    console.print(f"folder: {result.path}", soft_wrap=True)


# --- bound (issue 14) -----------------------------------------------------------------------


@app.command()
@_handled
def bound(
    spec: Annotated[Path, typer.Argument(help="YAML experiment spec (its controller is ignored).", show_default=False)],
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="Override a field: path.to.field=value (value in YAML); repeatable."),
    ] = None,
    kinematic: Annotated[
        bool,
        typer.Option("--kinematic", help="pioneer3at specs: the kinematic ZOH optimum (a reference figure, not a bound) instead of the optimum through the velocity loop."),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """The whole-run optimum: the least ISE any command sequence within the limits can reach.

    One NLP over the whole run (CasADi + IPOPT, multiple shooting, the plant's exact discrete
    model), warm-started from a simulated C2 run; the optimal commands are re-simulated through
    the plant and that ISE is reported. Needs pip install 'trapctl[mpc]'.

    Example: trapctl bound configs/square.yaml --set robot.model=kinematic
    """
    from trapctl.optimum import require_casadi, whole_run_optimum
    from trapctl.spec import load_spec

    experiment = load_spec(spec, _overrides(None, None, set_))
    require_casadi()
    errors = _console(stderr=True)
    if errors.is_terminal:
        with errors.status(f"solving the whole-run optimum of {experiment.name} ({experiment.n_samples} samples)"):
            opt = whole_run_optimum(experiment, model="kinematic" if kinematic else "auto")
    else:
        opt = whole_run_optimum(experiment, model="kinematic" if kinematic else "auto")
    data = {"scenario": experiment.name, **opt.summary(), "label": opt.label, "solve_time_s": opt.solve_time}
    if as_json:
        typer.echo(json.dumps(data, indent=2, sort_keys=True, allow_nan=False))
        return
    from rich.table import Table

    table = Table(title=f"{experiment.name} · whole-run optimum ({opt.label})", title_justify="left")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("unit")
    units = {"ise": "m²·s", "ise_nlp": "m²·s", "warm_ise": "m²·s", "max_abs_v": "m/s", "max_abs_w": "rad/s", "solve_time_s": "s"}
    for key, value in data.items():
        if key not in ("scenario", "label"):
            table.add_row(key, _fmt(value), units.get(key, ""))
    _console().print(table)


def _usage_line(exc: Any) -> str:
    """A Click usage error as one line: ``error: trapctl run: No such option: --bogus; see
    trapctl run --help`` (Click and Typer print three lines and a box)."""
    import re

    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path.partition(" ")[2] if ctx is not None else ""
    where = f"{command}: " if command else ""
    see = f"; see `{ctx.command_path} --help`" if ctx is not None else ""
    # Typer checks option values with pydantic: say "expected a whole number", not its wording.
    message = re.sub(r"Input should be a valid (integer|number)\b[^;]*",
                     lambda m: "expected a whole number" if m[1] == "integer" else "expected a number",
                     exc.format_message())
    return f"error: {where}{message.rstrip('.')}{see}"


def _forgiving_streams() -> None:
    """Never fail on a character the terminal's encoding lacks (``PYTHONIOENCODING=ascii``,
    a C locale, a path that is not UTF-8): print a replacement instead of failing a run."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="replace")  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):
            pass


def main() -> None:
    """Console-script entry point (``trapctl``)."""
    import sys

    # Click's exceptions, wherever this Typer takes Click from (its own copy since 0.22).
    click_errors = sys.modules[typer.BadParameter.__module__]
    ClickException, UsageError = click_errors.ClickException, click_errors.UsageError
    NoArgsIsHelpError = getattr(click_errors, "NoArgsIsHelpError", ())

    code: Any = 0
    _forgiving_streams()
    _keep_signals_raised_in_finalisers()
    stdout_was = _stdout_file()
    try:
        # Not standalone: Click's usage errors come here, to be said in one line like ours.
        code = app(prog_name="trapctl", standalone_mode=False) or 0
    except NoArgsIsHelpError as exc:  # bare `trapctl`: the help, as before
        typer.echo(exc.ctx.get_help())
        code = 2
    except UsageError as exc:
        _err(_usage_line(exc))
        code = exc.exit_code
    except ClickException as exc:
        _err(f"error: {exc.format_message()}")
        code = exc.exit_code
    except typer.Abort:
        _err("aborted")
        code = EXIT_FAILED
    except SystemExit as exc:
        # `trapctl --help | head -1`: a closed pipe is quiet and exits 141, as for our commands.
        code = EXIT_PIPE if exc.code == 1 and _silenced_by_rich(stdout_was) else exc.code
    except KeyboardInterrupt:  # outside a command (e.g. during start-up)
        _err("interrupted")
        code = EXIT_INTERRUPTED
    finally:
        # The command has its exit code: a Ctrl-C or SIGTERM during interpreter shutdown must
        # not turn it into death by signal (exit -2) after the run folder was written.
        import signal

        for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
            if sig is not None:
                try:
                    signal.signal(sig, signal.SIG_IGN)
                except (ValueError, OSError):
                    pass
        # CPython marks a KeyboardInterrupt "unhandled" when it escapes code run by exec() of a
        # string (dataclasses build their methods that way, so any lazy import can be the spot),
        # even if we catch it later, and then exits by SIGINT (-2) instead of our 130. Each
        # exec() of a string clears that mark first.
        exec("None")  # noqa: S102 - a constant, to reset the interpreter's flag
        # Whatever is still buffered goes out now, not at interpreter exit, where a closed pipe
        # would print "Exception ignored … BrokenPipeError" and exit 120.
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            _silence_stdout()
    raise SystemExit(code)
