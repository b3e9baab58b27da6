"""The built wheel installs into a clean virtual environment and gives a working ``trapctl``.

In the default run, the built wheel is read: it holds every module and data file of the
package, the ``trapctl`` command, and matplotlib as a plain dependency. The slow set installs
it twice: with ``--no-deps`` in a fresh venv that borrows the test environment's dependencies
through a ``.pth`` file (only the wheel's own contents are tested), and with its dependencies
from the package index as a user would.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from trapctl import __version__

ROOT = Path(__file__).resolve().parents[1]
_IGNORE = shutil.ignore_patterns(
    ".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis"
)


def _run(cmd: list[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
    p = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600, **kwargs)  # type: ignore[call-overload]
    assert p.returncode == 0, f"{cmd}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Build from a copy, so the build leaves nothing (build/, *.egg-info) in the work tree.
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    shutil.copytree(ROOT, src, ignore=_IGNORE)
    _run([sys.executable, "-m", "build", "--wheel", "--outdir", str(base / "dist"), str(src)])
    (whl,) = (base / "dist").glob("trapctl-*.whl")
    return whl


def _check_installed(env: Path, tmp_path: Path) -> None:
    bindir = env / ("Scripts" if sys.platform == "win32" else "bin")
    p = _run([str(bindir / "trapctl"), "--version"], cwd=tmp_path)
    assert p.stdout.strip() == f"trapctl {__version__}"
    # The installed copy, not the work tree, is what runs: with its schema files (package data).
    p = _run([str(bindir / "python"), "-c", "import trapctl; print(trapctl.__file__)"], cwd=tmp_path)
    assert Path(p.stdout.strip()).resolve().is_relative_to(env.resolve())
    spec = ROOT / "configs" / "circle.yaml"
    _run([str(bindir / "trapctl"), "run", str(spec), "--set", "duration=2", "--out", "r", "-q"], cwd=tmp_path)
    assert sorted(f.name for f in (tmp_path / "r").iterdir()) == ["run.mcap", "spec.yaml", "summary.json", "timing.json"]
    _run([str(bindir / "trapctl"), "inspect", "r"], cwd=tmp_path)
    # The Foxglove layout ships as package data and equals what `trapctl layout` builds.
    shipped = _run([str(bindir / "python"), "-c", "from trapctl.viewers.layout import shipped_layout_text as s; "
                    "print(s(), end='')"], cwd=tmp_path).stdout
    assert shipped == _run([str(bindir / "trapctl"), "layout"], cwd=tmp_path).stdout and '"3D!' in shipped


def _check_figures(env: Path, tmp_path: Path) -> None:
    """The README's figure commands work after a plain install (issue 9: matplotlib was an
    extra that the README never installed, so `plot` and `compare` exited 1)."""
    bindir = env / ("Scripts" if sys.platform == "win32" else "bin")
    _run([str(bindir / "trapctl"), "plot", "r"], cwd=tmp_path)
    assert (tmp_path / "r" / "velocities.png").read_bytes()[:4] == b"\x89PNG"
    _run([str(bindir / "trapctl"), "compare", "r", "--out", "cmp", "-q"], cwd=tmp_path)
    assert (tmp_path / "cmp" / "ise.png").is_file()


@pytest.mark.slow  # building the wheel costs ~5 s; the slow set installs it too
def test_wheel_requires_matplotlib_unconditionally(wheel: Path) -> None:
    import zipfile

    with zipfile.ZipFile(wheel) as z:
        (meta,) = [n for n in z.namelist() if n.endswith(".dist-info/METADATA")]
        lines = z.read(meta).decode("utf-8").splitlines()
    requires = [ln for ln in lines if ln.startswith("Requires-Dist: matplotlib")]
    assert requires and not any("extra ==" in ln for ln in requires), requires


@pytest.mark.slow
def test_wheel_holds_every_file_of_the_package_and_the_command(wheel: Path) -> None:
    """The fast form of the install tests below: a module or data file left out of the wheel
    (the Foxglove layout, py.typed) or a lost entry point shows here without installing."""
    import zipfile

    package = ROOT / "trapctl"
    expected = {f"trapctl/{p.relative_to(package).as_posix()}" for p in package.rglob("*")
                if p.is_file() and "__pycache__" not in p.parts}
    assert "trapctl/viewers/foxglove-layout.json" in expected and "trapctl/cli/__init__.py" in expected
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        (entry,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        entry_points = z.read(entry).decode("utf-8")
    assert expected - names == set()
    assert {n for n in names if n.startswith("trapctl/")} - expected == set()  # nothing stray
    assert "[console_scripts]\ntrapctl = trapctl.cli:main" in entry_points, entry_points


@pytest.mark.slow
def test_wheel_installs_without_deps_and_runs(wheel: Path, tmp_path: Path) -> None:
    env = tmp_path / "env"
    venv.EnvBuilder(with_pip=False).create(env)
    py = env / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q", str(wheel)])
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    # Borrow the dependencies; paths from a .pth come after the venv's own site-packages, so
    # the wheel's trapctl wins over any editable install in the test environment.
    paths = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "_test_deps.pth").write_text("\n".join(paths) + "\n")
    work = tmp_path / "work"
    work.mkdir()
    _check_installed(env, work)


@pytest.mark.slow
def test_wheel_installs_with_deps_in_a_clean_venv(wheel: Path, tmp_path: Path) -> None:
    env = tmp_path / "env"
    venv.EnvBuilder(with_pip=True).create(env)
    _run([str(env / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)])
    work = tmp_path / "work"
    work.mkdir()
    _check_installed(env, work)
    _check_figures(env, work)
