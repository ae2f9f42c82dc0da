"""Every Python example of README.md's "Python API" section runs as written, in an empty directory, and
does what the text says (real SQLite files, real worker processes for the sweep)."""

from __future__ import annotations

import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def examples() -> list[str]:
    section = README.read_text(encoding="utf-8").split("## Python API", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_section_has_the_four_examples():
    """One run, its iterations, a database into pandas, a sweep from a script (with the __main__ guard)."""
    blocks = examples()
    assert len(blocks) == 4
    assert "truss_des.execute(" in blocks[0] and "for record in run" in blocks[1]
    assert "load_runs" in blocks[2] and 'if __name__ == "__main__":' in blocks[3]


@pytest.mark.parametrize("number", range(4))
def test_each_example_runs_in_an_empty_directory(tmp_path, number):
    """The example exits 0 without a traceback; the database ones leave the runs they describe."""
    script = tmp_path / f"example_{number}.py"
    script.write_text(examples()[number], encoding="utf-8")
    done = subprocess.run([sys.executable, script.name], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    if number == 2:
        with sqlite3.connect(tmp_path / "runs.db") as connection:
            assert connection.execute("SELECT count(*), count(DISTINCT seed) FROM runs WHERE status = 'complete'"
                                      ).fetchone() == (2, 2)
    if number == 3:
        with sqlite3.connect(tmp_path / "sweep.db") as connection:
            assert sorted(connection.execute("SELECT method FROM runs WHERE status = 'complete'")) == [("c",), ("e",)]
        assert "2 computed, 0 reused" in done.stdout


def test_a_sweep_script_without_the_main_guard_raises_a_clear_error_and_stores_nothing(tmp_path):
    """Workers that cannot start (spawn re-imports the unguarded script): WorkersCannotStart naming the guard,
    not a report with every run 'failed'; no database file is created."""
    script = tmp_path / "unguarded.py"
    script.write_text("import truss_des\n"
                      "spec = truss_des.build_spec({'convergence': {'max_iterations': 2}}, grid={'hosv': [3]})\n"
                      "report = truss_des.run_sweep(spec, 'out.db', workers=1)\n"
                      "print('returned', [o.status for o in report.outcomes.values()])\n")
    done = subprocess.run([sys.executable, script.name], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode != 0 and "returned" not in done.stdout
    assert "WorkersCannotStart" in done.stderr and 'if __name__ == "__main__":' in done.stderr
    assert "unguarded.py" in done.stderr
    assert not (tmp_path / "out.db").exists()


def test_the_version_is_the_installed_one():
    import importlib.metadata

    import truss_des

    assert truss_des.__version__ == importlib.metadata.version("truss-des")
