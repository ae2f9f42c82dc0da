"""The built wheel carries the migrations: install it into a fresh virtual environment and run
``truss-des db upgrade`` there (catches ``versions/*.py`` or ``script.py.mako`` missing from the wheel,
or a subpackage missing from ``packages``).

The wheel is built from a copy of the source tree (so the shared working tree gets no ``build/``
directory) with ``python -m build``, whose isolated build environment fetches setuptools from the
package index. The fresh venv gets the dependencies by a ``.pth`` line pointing at the test
interpreter's site-packages — a path entry is not a site directory, so the development (editable)
install there stays invisible and ``truss_des`` can only come from the wheel, which is checked.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from truss_des.db import migrate

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "truss_des", "cli", "migrations")


def _run(*command: str, cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, f"{' '.join(command)} failed:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.mark.slow
def test_wheel_installed_in_a_fresh_venv_runs_db_upgrade(tmp_path):
    """From the wheel alone, `truss-des db upgrade` creates a database at head in a temp directory."""
    source = tmp_path / "src"
    source.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        elif path.exists():
            shutil.copy(path, source / name)
    _run(sys.executable, "-m", "build", "--wheel", "--outdir", str(tmp_path / "dist"), str(source), cwd=tmp_path)
    wheel = next((tmp_path / "dist").glob("truss_des-*.whl"))
    with zipfile.ZipFile(wheel) as archive:  # every package of the tree is in the wheel, with all its modules
        shipped = set(archive.namelist())
    for folder, package in (("truss_des", "truss_des"), ("cli", "truss_des/cli"), ("migrations", "truss_des/migrations")):
        for module in (ROOT / folder).rglob("*.py"):
            if "__pycache__" in module.parts or not (module.parent / "__init__.py").exists():
                continue
            name = f"{package}/{module.relative_to(ROOT / folder).as_posix()}"
            assert name in shipped, f"{name} is not in the wheel: add its package to [tool.setuptools] packages"

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    purelib = Path(_run(str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])",
                        cwd=tmp_path).stdout.strip())
    (purelib / "_truss_des_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", str(wheel),
         cwd=tmp_path)

    work = tmp_path / "work"
    work.mkdir()
    located = _run(str(python), "-c", "import truss_des, truss_des.migrations as m; print(truss_des.__file__);"
                   " print(m.__file__)", cwd=work).stdout.split()
    assert all(Path(p).is_relative_to(env_dir) for p in located), located
    db = work / "fresh.db"
    done = _run(str(env_dir / "bin" / "truss-des"), "db", "upgrade", "--db", str(db), cwd=work)
    assert f"to {migrate.head()}" in done.stdout  # the newest revision, shipped inside the wheel
    current = _run(str(env_dir / "bin" / "truss-des"), "db", "current", "--db", str(db), cwd=work)
    assert "current" in current.stdout
