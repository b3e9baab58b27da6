"""Code from outside trapctl: installed plugins and ``module:Class`` targets (docs/architecture.md#plugins).

Two doors, the ecosystem's conventions:

- an installed distribution declares an entry point in the group ``trapctl.controllers``
  (``mine = "mypkg.control:MyController"``); ``mine`` is then a controller variant like ``c1``
  (``trapctl.trajectories`` likewise for reference trajectories);
- a target string, ``package.module:Class`` (imported from ``sys.path``) or
  ``path/to/file.py:Class`` (a path relative to the spec that names it), for quick work
  without packaging. A file target is recorded with the SHA-256 of its content.

Loading is lazy and cached: a plugin is imported when a spec names it, never when trapctl
starts, so a broken plugin only breaks the specs that use it. A failure to load is a
:class:`PluginError` (exit 1) that names the plugin and what went wrong.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trapctl.errors import RunError

__all__ = [
    "CONTROLLER_GROUP",
    "TRAJECTORY_GROUP",
    "BUILTIN_VARIANTS",
    "PluginError",
    "TargetNotFound",
    "Loaded",
    "installed",
    "load_entry_point",
    "load_target",
    "is_file_target",
    "file_sha256",
]

#: The entry-point group of controller plugins.
CONTROLLER_GROUP = "trapctl.controllers"
#: The entry-point group of trajectory plugins.
TRAJECTORY_GROUP = "trapctl.trajectories"

#: The built-in controller variants, which no plugin can take (a plugin of one of these names
#: is ignored: the spec routes the name to the built-in). The spec's models are the source;
#: this copy lets ``trapctl --help`` name them without importing the spec (tests/test_structure.py
#: checks that the two agree).
BUILTIN_VARIANTS = ("c1", "c2", "c3", "c4", "euler", "tanh", "nmpc", "ltv-mpc", "preview-gn")
#: The built-in trajectory types, likewise.
BUILTIN_TRAJECTORIES = ("circle", "square", "eight", "line", "waypoints", "csv")


class PluginError(RunError):
    """A plugin could not be loaded, or misbehaved while it ran (exit code 1)."""


class TargetNotFound(PluginError):
    """A target names no file, or is not of the form ``module:Class`` (a spec problem)."""


@dataclass(frozen=True)
class Loaded:
    """A loaded plugin: the object the entry point or target names, and where it came from.

    ``origin``: ``module:attr`` for an entry point or a module target, the file's absolute
    path and ``:attr`` for a file target; ``sha256``: the file target's content hash (None
    otherwise)."""

    obj: Any
    origin: str
    sha256: str | None = None


@functools.cache
def installed(group: str = CONTROLLER_GROUP) -> dict[str, str]:
    """The plugins installed in ``group``: name -> ``module:attr`` (sorted by name).

    Read from the installed distributions' metadata (``importlib.metadata``), once per process."""
    found: dict[str, str] = {}
    for ep in _entry_points().select(group=group):
        if ep.name not in (BUILTIN_VARIANTS if group == CONTROLLER_GROUP else BUILTIN_TRAJECTORIES):
            found.setdefault(ep.name, ep.value)
    return dict(sorted(found.items()))


@functools.cache
def _entry_points() -> Any:
    """Every installed entry point, read once (one pass over the distributions' metadata
    serves both groups: a pass is ~20 ms in an environment of ~150 distributions)."""
    from importlib.metadata import entry_points

    return entry_points()


def load_entry_point(name: str, group: str = CONTROLLER_GROUP) -> Loaded:
    """Import the object the installed plugin ``name`` names (cached)."""
    value = installed(group).get(name)
    if value is None:
        raise PluginError(f"no plugin {name!r} is installed in the entry-point group {group}")
    return _load_module_attr(value, f"plugin {name!r} ({value})")


def is_file_target(target: str) -> bool:
    """Whether ``target`` names a file (``path/to/file.py:Class``) rather than a module."""
    path = target.rpartition(":")[0]
    return path.endswith(".py") or "/" in path or "\\" in path


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_target(target: str, base: Path | None = None) -> Loaded:
    """Import what ``module:attr`` or ``path/to/file.py:attr`` names.

    A file path is relative to ``base`` (the directory of the spec that names it; the current
    directory when None). Raises :class:`PluginError` naming the target."""
    where, sep, attr = target.rpartition(":")
    if not sep or not where or not attr:
        raise TargetNotFound(f"expected module:Class or path/to/file.py:Class, got {target!r}")
    if not is_file_target(target):
        return _load_module_attr(target, f"target {target!r}")
    path = Path(where).expanduser()
    if not path.is_absolute():
        path = (base or Path.cwd()) / path
    label = f"target {target!r}"
    try:
        sha = file_sha256(path)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise TargetNotFound(f"no such file {path} (a file target is relative to the spec's folder)") from None
    except OSError as exc:
        raise PluginError(f"{label}: cannot read {path}: {exc.strerror or exc}") from None
    return _load_file_attr(str(path.resolve()), sha, attr, label)


@functools.cache
def _load_module_attr(value: str, label: str) -> Loaded:
    module_name, _, attr = value.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # an import error, or anything the module raised while importing
        raise PluginError(f"{label}: cannot import {module_name}: {type(exc).__name__}: {exc}") from None
    return Loaded(_attr(module, attr, label), value)


@functools.cache  # by content: a file edited in one process is loaded again
def _load_file_attr(path: str, sha: str, attr: str, label: str) -> Loaded:
    file = Path(path)
    # A module name unique to the file's content: two files of one name do not collide, and a
    # sweep's worker process that unpickles nothing of it loads it again from the same path.
    name = f"trapctl_target_{file.stem}_{sha[:12]}"
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, file)
        if spec is None or spec.loader is None:
            raise PluginError(f"{label}: {path} is not a Python file")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[name]
            raise PluginError(f"{label}: {path} failed to import: {type(exc).__name__}: {exc}") from None
    return Loaded(_attr(module, attr, label), f"{path}:{attr}", sha)


def _attr(module: Any, attr: str, label: str) -> Any:
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(f"{label}: {module.__name__} has no attribute {attr!r}") from None
    return obj
