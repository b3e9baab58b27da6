"""The package's structure (docs/architecture.md, "Layers"), checked from the source itself.

Every import statement counts: at module level, inside functions, under TYPE_CHECKING. The
layers are the import-linter contract in pyproject.toml (one source of truth); this test
reads them from there, so a layer moved in one place is moved in both.
"""

from __future__ import annotations

import ast
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "trapctl"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(module imported from, names imported, line) for every import of a trapctl module."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] == "trapctl"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "trapctl":
                found.append((target, [a.name for a in node.names], node.lineno))
    return found


def _targets(target: str, names: list[str]) -> list[str]:
    """The modules an import statement loads: ``from pkg import sub`` names the submodule."""
    subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
    rest = [n for n in names if f"{target}.{n}" not in MODULES]
    return subs + ([target] if rest or not names else [])


def _edges() -> dict[str, set[tuple[str, int]]]:
    return {m: {(t, line) for target, names, line in _imports(m, p) for t in _targets(target, names)}
            for m, p in MODULES.items()}


def _layers() -> list[list[str]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    return [[m.strip() for m in line.split("|")] for line in reversed(contract["layers"])]


def _place(module: str, layers: list[list[str]]) -> tuple[int, str] | None:
    """(layer index from the bottom, the layer's module containing ``module``)."""
    for i, line in enumerate(layers):
        for top in line:
            if module == top or module.startswith(top + "."):
                return i, top
    return None


def test_every_module_has_a_layer() -> None:
    layers = _layers()
    loose = [m for m in MODULES if m != "trapctl" and _place(m, layers) is None]
    assert not loose, f"modules in no layer of pyproject's import-linter contract: {loose}"


def test_every_import_points_down_the_layers() -> None:
    layers = _layers()
    wrong = []
    for module, targets in _edges().items():
        here = _place(module, layers)
        if here is None:
            continue
        for target, line in sorted(targets):
            if target == "trapctl":
                wrong.append(f"{module}:{line} imports the package's front (trapctl/__init__.py)")
                continue
            there = _place(target, layers)
            if there is None or there[1] == here[1]:
                continue  # inside one layer module (a package's own modules)
            if there[0] >= here[0]:
                wrong.append(f"{module}:{line} -> {target} (layer {here[1]} may not import {there[1]})")
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def test_no_import_cycle() -> None:
    graph = {m: {t for t, _ in ts if t in MODULES and t != m} for m, ts in _edges().items()}
    graph.pop("trapctl")  # the front's lazy re-exports (TYPE_CHECKING and __getattr__)
    for ts in graph.values():
        ts.discard("trapctl")
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checks_see_imports_inside_functions(tmp_path: Path) -> None:
    """The AST walk counts an import inside a function (what import-linter counts too)."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from trapctl.cli import main\n    return main\n")
    assert _imports("trapctl.errors", probe) == [("trapctl.cli", ["main"], 2)]


def test_no_private_name_crosses_modules() -> None:
    crossing = [f"{m}:{line} takes {n} from {target}"
                for m, p in MODULES.items() for target, names, line in _imports(m, p)
                for n in names if n.startswith("_") and not n.startswith("__") and target != m]
    assert not crossing, "\n".join(crossing)


def test_version_is_the_projects() -> None:
    from trapctl.version import __version__

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert __version__ == config["project"]["version"]


def test_the_variant_table_is_the_specs() -> None:
    """One table of controllers (trapctl.controllers.VARIANTS) for the variants the spec accepts."""
    from trapctl.controllers import VARIANTS
    from trapctl.plugins import BUILTIN_VARIANTS
    from trapctl.spec import builtin_variants, union_tags

    assert set(VARIANTS) == set(builtin_variants())
    assert BUILTIN_VARIANTS == builtin_variants()
    assert union_tags()["controller"][1][: len(VARIANTS)] == builtin_variants()


@pytest.mark.slow
def test_import_linter_keeps_the_contract() -> None:
    import subprocess

    lint = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


@pytest.mark.slow
def test_mypy_passes(tmp_path: Path) -> None:
    """pyproject's [tool.mypy]: the package type-checks, and no `# type: ignore` is stale."""
    import subprocess

    r = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "Success: no issues found" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("args", [["check"], ["format", "--check"]], ids=["lint", "format"])
def test_ruff_is_clean(args: list[str], tmp_path: Path) -> None:
    """pyproject's [tool.ruff]: the package passes the linter and is formatted as ruff formats it."""
    import subprocess

    r = subprocess.run([sys.executable, "-m", "ruff", *args, "--no-cache"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
