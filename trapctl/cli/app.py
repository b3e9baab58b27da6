"""The ``trapctl`` command line: the Typer app, the one error handler, the stream policy.

Each command (a module of this package) parses its arguments, calls the library, prints and
exits. One handler, :func:`handled`, maps every :class:`~trapctl.errors.TrapctlError` to one
line on stderr and its exit code (2 bad spec or argument, 1 failed run or write, 130
interrupted, 143 terminated by SIGTERM, 141 stdout closed); anything unexpected is a bug, still
reported in one line (exit 1) rather than a traceback. :func:`main` is the console script: it
says Click's usage errors in one line too, and holds the standard streams to one policy (a
closed one reads and writes as /dev/null, an unencodable character is replaced, a reader that
leaves early is quiet).

Importing this module stays cheap (no numpy, scipy, pydantic, mcap, matplotlib): the commands
import what they need, so ``trapctl --help`` is instant.
"""

from __future__ import annotations

import errno
import functools
import importlib
import inspect
import io
import os
import sys
from collections.abc import Callable, Iterator, MutableMapping
from typing import Annotated, Any, NoReturn, TypeVar

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

from trapctl.cli.render import stderr_line
from trapctl.errors import TrapctlError
from trapctl.signals import (
    Terminated,
    catch_sigterm,
    ignore_signals,
    keep_signals_raised_in_finalisers,
    restore_sigterm,
    settled,
)
from trapctl.version import __version__

__all__ = [
    "app",
    "main",
    "handled",
    "completed",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "EXIT_FAILED",
    "EXIT_MISMATCH",
    "EXIT_PIPE",
]

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM
EXIT_FAILED = 1
EXIT_MISMATCH = 1
EXIT_PIPE = 141  # 128 + SIGPIPE: stdout was closed early (`| head`), as for other Unix tools


class _Argument(TyperArgument):
    """An argument shown by its metavar alone (``SPEC``), not with a type (``<path>``)."""

    def display_type_rich(self, ctx: Any) -> str | None:  # Typer's name; its plain help uses it too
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
        if self._listing and isinstance(self.commands, _LazyCommands):
            return self.commands.stand_in(cmd_name)
        command = super().get_command(ctx, cmd_name)
        if type(command) is TyperCommand:
            command.__class__ = _Command
        return command

    _listing = False

    def list_commands(self, ctx: Any) -> list[str]:
        return list(self.commands)  # the names, in the order registered (Typer's reads the values too)

    def format_commands(self, ctx: Any, formatter: Any) -> None:
        # The list of commands needs each one's name and first line of help only: not the
        # commands themselves, which Typer builds from their signatures (most of --help's time).
        self._listing = True
        try:
            super().format_commands(ctx, formatter)
        finally:
            self._listing = False

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for param in params:
            _tidy(param, ctx)
        return params

    def get_help(self, ctx: Any) -> str:
        self.epilog = _controllers_epilog()
        return super().get_help(ctx)


class _LazyCommands(MutableMapping[str, Any]):
    """The group's commands by name, in the order registered, each built from its function by
    Typer when first looked up (``trapctl run`` builds ``run`` alone)."""

    def __init__(self, infos: list[Any]) -> None:
        self._infos = {info.name: info for info in infos}
        self._built: dict[str, Any] = {}

    def __getitem__(self, name: str) -> Any:
        if name not in self._built:
            info = self._infos[name]  # KeyError for an unknown name, as a dict
            self._built[name] = typer.main.get_command_from_info(
                info, pretty_exceptions_short=app.pretty_exceptions_short, rich_markup_mode=app.rich_markup_mode
            )
        return self._built[name]

    def __setitem__(self, name: str, command: Any) -> None:  # Click's add_command
        self._infos.setdefault(name, None)
        self._built[name] = command

    def __delitem__(self, name: str) -> None:
        del self._infos[name]
        self._built.pop(name, None)

    def __iter__(self) -> Iterator[str]:
        return iter(self._infos)

    def __len__(self) -> int:
        return len(self._infos)

    def stand_in(self, name: str) -> Any:
        """A command with ``name``'s help and flags but no parameters, for the list of commands."""
        if name in self._built:
            return self._built[name]
        info = self._infos.get(name)
        if info is None:  # unknown (or added built, and so found above)
            return None
        return TyperCommand(  # its help as typer.main.get_command_from_info gives it
            name=name,
            help=inspect.getdoc(info.callback) if info.help is None else inspect.cleandoc(info.help),
            short_help=info.short_help,
            hidden=info.hidden,
            deprecated=info.deprecated,
            rich_markup_mode=app.rich_markup_mode,
        )


def command_group() -> _Group:
    """The Click group that runs ``app``, as Typer makes it (``typer.main.get_command``), but
    with its commands built on first use: the same help, errors and completion."""
    registered = app.registered_commands
    app.registered_commands = []
    try:
        group = typer.main.get_command(app)
    finally:
        app.registered_commands = registered
    assert isinstance(group, _Group)  # the app has a callback: Typer makes it a group of cls
    group.commands = _LazyCommands(registered)
    return group


def _controllers_epilog() -> str:
    """The help's last paragraph: the controllers a spec may name. The installed plugins are
    listed by ``trapctl schema``, not here: reading the installed distributions' entry points
    cost a sixth of ``trapctl --help``."""
    from trapctl.plugins import BUILTIN_VARIANTS

    return (
        f"Controllers: {', '.join(BUILTIN_VARIANTS)}; installed plugins (`trapctl schema` lists them); "
        "custom (a module:Class target)."
    )


app = typer.Typer(
    name="trapctl",
    cls=_Group,
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)

F = TypeVar("F", bound=Callable[..., Any])


# What the running command has finished on disk (its folder is complete), so that trouble
# with stdout afterwards (a closed pipe, a full disk, a strict encoding) never turns a
# success into a failure: see _output_failed.
_COMPLETED: list[str] = []


def completed(what: str) -> None:
    """Mark the command's work on disk as complete (e.g. ``"run folder runs/x"``)."""
    _COMPLETED.append(what)


def _stdout_broken() -> bool:
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        return True
    return False


def _help_met_a_closed_pipe(click_utils: Any) -> bool:
    """Click's help printer met a closed pipe (`trapctl --help | head -1`): it wrapped the
    streams to keep them quiet at exit and raised SystemExit(1)."""
    return isinstance(sys.stdout, click_utils.PacifyFlushWrapper)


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
        stderr_line(f"{'warning' if _COMPLETED else 'error'}: cannot write to stdout ({exc.strerror or exc}){done}")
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


def handled(fn: F) -> F:
    """The one error handler: expected errors become one stderr line and an exit code.

    Anything else is a bug, and still one line (exit code 1) rather than a traceback; set
    ``TRAPCTL_DEBUG=1`` to see the traceback.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        previous = catch_sigterm()
        _COMPLETED.clear()
        try:
            result = fn(*args, **kwargs)
            sys.stdout.flush()  # here, not at exit: a closed or full stdout is handled below
            return result
        except TrapctlError as exc:
            stderr_line(f"error: {exc}")
            raise typer.Exit(exc.exit_code) from None
        except Terminated:
            settled()
            stderr_line("terminated")
            raise typer.Exit(EXIT_TERMINATED) from None
        except KeyboardInterrupt:
            settled()
            stderr_line("interrupted")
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
            stderr_line("error: out of memory; shorten the run (duration / sample_time) or free memory")
            raise typer.Exit(EXIT_FAILED) from None
        except OSError as exc:
            if isinstance(exc, BrokenPipeError) or (
                exc.filename is None and (exc.errno in _OUTPUT_ERRNOS or _stdout_broken())
            ):
                raise typer.Exit(_output_failed(exc)) from None
            found = _path_error(exc)
            if found is None or os.environ.get("TRAPCTL_DEBUG"):
                _internal(exc)
            stderr_line(found[0])
            raise typer.Exit(found[1]) from None
        except Exception as exc:
            _internal(exc)
        finally:
            restore_sigterm(previous)

    return wrapper  # type: ignore[return-value]


def _internal(exc: Exception) -> NoReturn:
    """An unexpected error: a bug, still one line (exit 1) unless TRAPCTL_DEBUG asks for it."""
    if os.environ.get("TRAPCTL_DEBUG"):
        raise exc
    text = " ".join(str(exc).split())
    text = text if len(text) <= 300 else text[:300] + " …"
    stderr_line(
        f"internal error: {type(exc).__name__}: {text} "
        f"(a bug in trapctl, please report it; TRAPCTL_DEBUG=1 shows the traceback)"
    )
    raise typer.Exit(EXIT_FAILED) from None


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


def _usage_line(exc: Any) -> str:
    """A Click usage error as one line: ``error: trapctl run: No such option: --bogus; see
    trapctl run --help`` (Click and Typer print three lines and a box)."""
    import re

    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path.partition(" ")[2] if ctx is not None else ""
    where = f"{command}: " if command else ""
    see = f"; see `{ctx.command_path} --help`" if ctx is not None else ""
    # Typer checks option values with pydantic: say "expected a whole number", not its wording.
    message = re.sub(
        r"Input should be a valid (integer|number)\b[^;]*",
        lambda m: "expected a whole number" if m[1] == "integer" else "expected a number",
        exc.format_message(),
    )
    return f"error: {where}{message.rstrip('.')}{see}"


def _closed_streams_to_devnull() -> None:
    """A standard stream the caller closed (``>&-``, ``2>&-``, ``<&-``) reads and writes as
    /dev/null: the command does its work and exits as it would with the stream open (0 on
    success), since the caller chose before it started not to read that output. (A pipe
    closed *while* output is written is the reader leaving early: see :func:`_output_failed`.)

    Python leaves ``sys.stdout`` None then, and its descriptor free: the next file opened
    would get it, and a child process would write its output into that file. So the
    descriptor is pointed at /dev/null first, and Python's stream is opened on it."""
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        if getattr(sys, name) is not None:
            continue
        flags, mode = (os.O_RDONLY, "r") if fd == 0 else (os.O_WRONLY, "w")
        try:
            try:
                os.fstat(fd)
            except OSError:  # closed: take it back, on /dev/null
                null = os.open(os.devnull, flags)
                if null != fd:
                    os.dup2(null, fd)
                    os.close(null)
                stream = open(fd, mode, encoding="utf-8", errors="replace", closefd=False)
            else:  # something else holds it now: leave it, give Python its own /dev/null
                stream = open(os.devnull, mode, encoding="utf-8", errors="replace")
        except OSError:
            continue
        setattr(sys, name, stream)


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
    # Click's exceptions, wherever this Typer takes Click from (its own copy since 0.22).
    click_errors = sys.modules[typer.BadParameter.__module__]
    ClickException, UsageError = click_errors.ClickException, click_errors.UsageError
    NoArgsIsHelpError = getattr(click_errors, "NoArgsIsHelpError", ())
    click_utils = importlib.import_module(click_errors.__name__.rpartition(".")[0] + ".utils")

    code: Any = 0
    _closed_streams_to_devnull()
    _forgiving_streams()
    keep_signals_raised_in_finalisers()
    try:
        # Not standalone: Click's usage errors come here, to be said in one line like ours.
        code = command_group()(prog_name="trapctl", standalone_mode=False) or 0
    except NoArgsIsHelpError as exc:  # bare `trapctl`: the help, as before
        typer.echo(exc.ctx.get_help())
        code = 2
    except UsageError as exc:
        stderr_line(_usage_line(exc))
        code = exc.exit_code
    except ClickException as exc:
        stderr_line(f"error: {exc.format_message()}")
        code = exc.exit_code
    except typer.Abort:
        stderr_line("aborted")
        code = EXIT_FAILED
    except SystemExit as exc:
        # `trapctl --help | head -1`: a closed pipe is quiet and exits 141, as for our commands.
        code = EXIT_PIPE if exc.code == 1 and _help_met_a_closed_pipe(click_utils) else exc.code
    except KeyboardInterrupt:  # outside a command (e.g. during start-up)
        stderr_line("interrupted")
        code = EXIT_INTERRUPTED
    finally:
        # The command has its exit code: a Ctrl-C or SIGTERM during interpreter shutdown must
        # not turn it into death by signal (exit -2) after the run folder was written.
        ignore_signals()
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
