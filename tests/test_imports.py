"""Importing the CLI and the package stays light (CONVENTIONS habit 1, issue 5).

Heavy imports belong inside the commands that need them, so that ``trapctl --help`` is instant.
Each check runs a fresh interpreter and inspects ``sys.modules``: a module imported by an
earlier test in this process must not hide a regression. No timing here; the start-up times
are measured by bench/bench_startup.py.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# Issue 5: importing the CLI must not import these.
NOT_FROM_CLI = ("scipy.optimize", "matplotlib", "mcap", "foxglove", "websockets")
# trapctl/cli/app.py's docstring also promises no numpy, scipy or pydantic at import time.
ALSO_NOT_FROM_CLI = ("numpy", "scipy", "pydantic", "zstandard")
# trapctl/__init__.py is lazy: `import trapctl` loads none of the dependencies.
NOT_FROM_PACKAGE = NOT_FROM_CLI + ALSO_NOT_FROM_CLI + ("typer", "rich", "yaml")


def modules_after(statement: str) -> set[str]:
    """sys.modules of a fresh interpreter after ``statement``."""
    code = f"{statement}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


def imported(modules: set[str], names: tuple[str, ...]) -> list[str]:
    """The names (packages count with their submodules) found in ``modules``."""
    return sorted(n for n in names if any(m == n or m.startswith(n + ".") for m in modules))


@pytest.fixture(scope="module")
def cli_modules() -> set[str]:
    return modules_after("import trapctl.cli")


def test_cli_import_skips_the_heavy_modules(cli_modules: set[str]) -> None:
    assert "trapctl.cli" in cli_modules
    assert imported(cli_modules, NOT_FROM_CLI) == []


def test_cli_import_skips_numpy_scipy_pydantic(cli_modules: set[str]) -> None:
    assert imported(cli_modules, ALSO_NOT_FROM_CLI) == []


def test_package_import_is_light() -> None:
    modules = modules_after("import trapctl")
    assert "trapctl" in modules
    assert imported(modules, NOT_FROM_PACKAGE) == []


def test_the_check_sees_imports() -> None:
    # The helper itself works: a module that does import numpy is caught.
    assert imported(modules_after("import trapctl.trace"), ("numpy",)) == ["numpy"]


def test_api_module_is_light_and_loads_what_a_call_needs() -> None:
    # The public API (issue 9) is re-exported lazily: naming a function loads only its module.
    modules = modules_after("import trapctl.api\nfrom trapctl import simulate, load_spec, read_trace")
    assert imported(modules, NOT_FROM_PACKAGE) == []


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"]])
def test_help_is_printed_without_rich_or_numpy(args: list[str]) -> None:
    # Typer's rich help costs more than the rest of `trapctl --help` together: the help is
    # Click's plain one, so printing it loads none of these. (A command's help loads pydantic:
    # Typer checks the command's parameters through it; the top-level help does not.)
    code = (
        "import atexit, json, sys\n"
        "atexit.register(lambda: print(json.dumps(sorted(sys.modules)), file=sys.stderr))\n"
        f"sys.argv = ['trapctl', *{args!r}]\n"
        "from trapctl.cli import main\n"
        "main()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and "Usage: trapctl" in out.stdout, (out.returncode, out.stderr[-500:])
    modules = set(json.loads(out.stderr.splitlines()[-1]))
    heavy = ("rich", "numpy", "yaml", *NOT_FROM_CLI) + (("pydantic",) if args == ["--help"] else ())
    assert imported(modules, heavy) == []


def test_help_builds_no_command_and_reads_no_distribution_metadata() -> None:
    # `trapctl --help` lists the commands from their names and docstrings: Typer builds none of
    # them (that was most of its time), and the installed plugins, read from the distributions'
    # entry points, are `trapctl schema`'s to list, not the help's.
    code = (
        "import atexit, json, sys, typer.main\n"
        "built = []\n"
        "build = typer.main.get_command_from_info\n"
        "typer.main.get_command_from_info = lambda info, **kw: built.append(info.name) or build(info, **kw)\n"
        "atexit.register(lambda: print(json.dumps([built, sorted(sys.modules)]), file=sys.stderr))\n"
        "sys.argv = ['trapctl', '--help']\n"
        "from trapctl.cli import main\n"
        "main()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and "Usage: trapctl" in out.stdout, (out.returncode, out.stderr[-500:])
    built, modules = json.loads(out.stderr.splitlines()[-1])
    assert built == []
    assert imported(set(modules), ("importlib.metadata",)) == []


def test_a_run_loads_only_what_it_needs(tmp_path) -> None:
    # `trapctl run` builds its own command alone, and loads neither what only other commands
    # need (plots are drawn by `trapctl plot`) nor numpy.ma (np.median imports it on first use).
    (tmp_path / "one.yaml").write_text("duration: 1.0\nrobot: {model: kinematic}\n")
    code = (
        "import atexit, json, sys, typer.main\n"
        "built = []\n"
        "build = typer.main.get_command_from_info\n"
        "typer.main.get_command_from_info = lambda info, **kw: built.append(info.name) or build(info, **kw)\n"
        "atexit.register(lambda: print(json.dumps([built, sorted(sys.modules)]), file=sys.stderr))\n"
        f"sys.argv = ['trapctl', 'run', {str(tmp_path / 'one.yaml')!r}, '--quiet', '--out', {str(tmp_path / 'o')!r}]\n"
        "from trapctl.cli import main\n"
        "main()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and (tmp_path / "o" / "run.mcap").is_file(), out.stderr[-500:]
    built, modules = json.loads(out.stderr.splitlines()[-1])
    assert built == ["run"]
    assert imported(set(modules), ("numpy.ma", "scipy", "matplotlib", "mcap", "rich", "websockets")) == []
