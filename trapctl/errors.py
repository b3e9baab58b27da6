"""One error root for trapctl; the CLI maps each class to a one-line message and an exit code."""

from __future__ import annotations

__all__ = ["TrapctlError", "SpecError", "RunError", "OutputError", "LogError", "one_line"]


class TrapctlError(Exception):
    """Root of every error trapctl raises on purpose. ``exit_code`` is what the CLI returns."""

    exit_code = 1


class SpecError(TrapctlError, ValueError):
    """A spec file or a command-line argument is invalid (exit code 2)."""

    exit_code = 2


class RunError(TrapctlError, RuntimeError):
    """A run failed after the spec was accepted (exit code 1)."""

    exit_code = 1


class OutputError(TrapctlError, OSError):
    """An output location cannot be written (exit code 1)."""

    exit_code = 1


class LogError(TrapctlError, ValueError):
    """A run folder or MCAP log cannot be read as a trapctl log (exit code 2)."""

    exit_code = 2


def one_line(exc: BaseException) -> str:
    """``exc`` as one line of at most 500 characters, for a record or a table cell: its text,
    prefixed by its type unless it is one of trapctl's own spec or run errors."""
    text = " ".join(str(exc).split())
    if not text:
        text = type(exc).__name__
    elif not isinstance(exc, (SpecError, RunError)):
        text = f"{type(exc).__name__}: {text}"
    return text if len(text) <= 500 else text[:500] + " …"
