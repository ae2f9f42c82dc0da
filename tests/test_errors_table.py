"""Every bad input listed in docs/errors.md gets its documented exit code and message, no traceback,
and leaves every file where it ran exactly as it was (no database created, none changed).

The table is parsed from the markdown itself, so the documentation and the test cannot drift apart.
Each row runs through ``typer.testing.CliRunner`` in a fresh directory holding the fixture files the
documentation describes.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import signal
import sqlite3
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.runner import execute

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "errors.md"
SECRET = "s3cret-pw"
IMMUTABLE: list[Path] = []


def table_rows() -> list[tuple[int, str, int, list[str]]]:
    """(number, command, exit code, key parts of the message) for every row of the bad-input table."""
    rows = []
    for line in DOC.read_text(encoding="utf-8").splitlines():
        match = re.match(r"^\|\s*(\d+)\s*\|\s*`(truss-des .+)`\s*\|\s*(\d+)\s*\|(.+)\|\s*$", line)
        if match:
            number, command, code, message = match.groups()
            rows.append((int(number), command, int(code), re.findall(r"`([^`]+)`", message)))
    return rows


ROWS = table_rows()


def test_the_table_has_at_least_25_numbered_rows_each_with_a_message():
    """docs/errors.md lists at least 25 bad inputs, numbered 1..n, each with a key message part."""
    assert len(ROWS) >= 25
    assert [row[0] for row in ROWS] == list(range(1, len(ROWS) + 1))
    assert all(row[3] for row in ROWS)


def _small_db(path: Path, sweep: bool = False, trace: str = "full") -> None:
    config = build_config({"hosv": 3, "convergence": {"max_iterations": 3}})
    with open_store(str(path), trace=trace) as store:
        sweep_id = store.begin_sweep("tiny", {"grid": {}}, 0) if sweep else None
        execute(config, store, sweep_id=sweep_id, run_key="k1" if sweep else None)
    with sqlite3.connect(path) as connection:  # rollback journal: opening it creates no -wal/-shm files
        connection.execute("PRAGMA journal_mode = DELETE")


@pytest.fixture(scope="module")
def templates(tmp_path_factory) -> Path:
    """The databases of the fixture set, made once."""
    folder = tmp_path_factory.mktemp("templates")
    _small_db(folder / "stored.db")
    _small_db(folder / "outcomes.db", trace="outcomes")
    from truss_des.sweep import run_sweep
    from truss_des.sweep.grid import build_spec

    spec = build_spec({"name": "tiny", "convergence": {"max_iterations": 3}}, grid={"learning.method": ["c", "e"],
                                                                                  "hosv": [3]})
    run_sweep(spec, str(folder / "sweep.db"), executor="local")
    with sqlite3.connect(folder / "sweep.db") as connection:
        connection.execute("PRAGMA journal_mode = DELETE")
    return folder


def _make_immutable(path: Path, mode: int) -> None:
    """Make ``path`` unwritable; as root (who ignores modes) also mark it immutable with chattr +i."""
    path.chmod(mode)
    if os.geteuid() != 0:
        return
    done = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        message = f"cannot make {path.name} read-only as root (chattr +i: {done.stderr.strip()})"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    IMMUTABLE.append(path)


def populate(folder: Path, templates: Path) -> None:
    """Write every fixture file docs/errors.md describes into ``folder``."""
    for name in ("stored.db", "sweep.db", "outcomes.db"):
        shutil.copyfile(templates / name, folder / name)
    (folder / "malformed.toml").write_text("hosv = [\n")
    (folder / "latin1.toml").write_bytes('name = "Hosv-Größe"\n'.encode("latin-1"))
    (folder / "unknown-key.toml").write_text('[learning]\nmethd = "e"\n')
    (folder / "wrong-type.toml").write_text('hosv = "five"\n')
    (folder / "nan.toml").write_text("[learning]\nR = nan\n")
    (folder / "notes.txt").write_text("shopping list: beams, bolts\n")
    (folder / "a-directory").mkdir()
    corrupt = folder / "corrupt.db"
    shutil.copyfile(templates / "stored.db", corrupt)
    with corrupt.open("r+b") as handle:
        handle.seek(4096)
        handle.write(bytes(range(256)) * 32)
    newer = folder / "newer.db"
    shutil.copyfile(templates / "stored.db", newer)
    with sqlite3.connect(newer) as connection:
        connection.execute("UPDATE alembic_version SET version_num = 'ffffffffffff'")
    for name, change in (("tampered.db", "UPDATE iterations SET steps = steps + 1 WHERE number = 2"),
                         ("running.db", "UPDATE runs SET status = 'running'")):
        shutil.copyfile(templates / "outcomes.db", folder / name)
        connection = sqlite3.connect(folder / name)
        with connection:
            connection.execute(change)
        connection.close()
    shutil.copyfile(ROOT / "tests" / "data" / "schema_0001.db", folder / "older.db")
    shutil.copyfile(templates / "stored.db", folder / "readonly.db")
    _make_immutable(folder / "readonly.db", 0o444)
    (folder / "readonly-dir").mkdir()
    _make_immutable(folder / "readonly-dir", 0o555)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (relative path) with the SHA-256 of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def workdir(tmp_path, templates, monkeypatch):
    """A fresh directory with the fixture files, as the working directory; read-only marks undone after."""
    populate(tmp_path, templates)
    monkeypatch.chdir(tmp_path)
    sigterm = signal.getsignal(signal.SIGTERM)
    yield tmp_path
    signal.signal(signal.SIGTERM, sigterm)  # `run` and `sweep` install a SIGTERM handler
    while IMMUTABLE:
        subprocess.run(["chattr", "-i", str(IMMUTABLE.pop())], check=False)


def _plain(text: str) -> str:
    """Output without rich's box drawing and line wrapping."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize("number,command,code,parts", ROWS, ids=[f"{r[0]}-{r[1][10:40]}" for r in ROWS])
def test_bad_input_gets_its_exit_code_and_message_and_changes_nothing(workdir, number, command, code, parts):
    """The documented command exits with the documented code, names what was wrong, shows no traceback
    and writes nothing."""
    before = snapshot(workdir)
    argv = shlex.split(command)[1:]
    result = CliRunner().invoke(app, argv)
    output = result.output  # stdout and stderr, as a terminal shows them
    assert result.exit_code == code, f"row {number}: exit {result.exit_code}\n{output}\n{result.exception!r}"
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in output
    plain = _plain(output)
    for part in parts:
        assert _plain(part) in plain, f"row {number}: {part!r} not in\n{output}"
    assert SECRET not in output
    assert snapshot(workdir) == before, f"row {number} changed or created files"
