"""``truss-des ui``: the real server in its own process (address printed, pages served, Ctrl-C stops it
cleanly), the options' errors (exit codes of docs/errors.md, nothing served, no traceback), and the
dashboard over PostgreSQL."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from db_support import pg_url  # noqa: F401 - fixture
from starlette.testclient import TestClient
from typer.testing import CliRunner
from ui_support import RUN_DEADLOCK, SCENARIO_C, build_database, ui_db  # noqa: F401 - ui_db is a fixture

from truss_des.cli.main import app
from truss_des.ui import create_app

TRUSS_DES = Path(sys.executable).with_name("truss-des")


def start(*args: str) -> tuple[subprocess.Popen, str]:
    """``truss-des ui ARGS`` in its own process; returns it and the address it printed."""
    process = subprocess.Popen([str(TRUSS_DES), "ui", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env={**os.environ, "COLUMNS": "300"})
    line = process.stdout.readline()
    found = re.search(r"at (http://\S+/)", line)
    if found is None:
        process.kill()
        raise AssertionError(f"no address printed: {line!r} {process.stderr.read()}")
    return process, found.group(1)


def get(url: str, host: str | None = None) -> tuple[int, str]:
    request = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


def test_the_server_prints_its_address_serves_pages_and_stops_cleanly_on_ctrl_c(ui_db):  # noqa: F811
    process, url = start("--db", str(ui_db))
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/", url)
        status, body = get(url + f"run/{RUN_DEADLOCK}/iteration/1")
        assert status == 200 and "verdict: (c)" in body
        assert get(url + "run/999")[0] == 404
        assert get(url + "runs", host="attacker.example")[0] == 400  # only its own address is answered
    finally:
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err


def test_sigterm_stops_it_cleanly_too(ui_db):  # noqa: F811
    process, url = start("--db", str(ui_db), "--port", "0", "--host", "127.0.0.1")
    assert get(url + "runs")[0] == 200
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 0 and "Traceback" not in err


@pytest.mark.parametrize("args, code, message", [
    (["--db", "missing.db"], 3, "no database at missing.db"),
    (["--db", "notes.txt"], 3, "notes.txt is not a SQLite database"),
    (["--db", "empty.db"], 3, "holds no truss-des runs yet"),
    (["--db", "stored.db", "--port", "70000"], 2, "--port: must be less than or equal to 65535"),
    (["--db", "stored.db", "--port", "-1"], 2, "--port: must be greater than or equal to 0"),
    (["--db", "stored.db", "--host", ""], 2, "--host is empty"),
    (["--db", "stored.db", "--host", "no-such-host.invalid"], 2, "cannot listen on no-such-host.invalid:0"),
])
def test_bad_options_exit_with_a_message_and_serve_nothing(tmp_path, ui_db, monkeypatch, args, code, message):  # noqa: F811
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("not a database\n")
    (tmp_path / "stored.db").write_bytes(Path(ui_db).read_bytes())
    import sqlite3

    sqlite3.connect(tmp_path / "empty.db").close()
    result = CliRunner().invoke(app, ["ui", *args], env={"COLUMNS": "300"})
    assert result.exit_code == code, result.output
    assert message in " ".join(re.sub("[│╭╮╰╯─]", " ", result.output).split())
    assert "Traceback" not in result.output


def test_a_port_in_use_is_a_usage_error(ui_db):  # noqa: F811
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        result = CliRunner().invoke(app, ["ui", "--db", str(ui_db), "--port", str(port)], env={"COLUMNS": "300"})
    assert result.exit_code == 2
    assert f"cannot listen on 127.0.0.1:{port}: Address already in use (choose another --port" in \
        " ".join(result.output.split())


def test_the_dashboard_reads_postgresql_too(tmp_path, pg_url):  # noqa: F811
    """The same database built on PostgreSQL: runs filtered by a configuration field (a JSON path there),
    the run page's charts and an iteration's audit."""
    build_database(pg_url, tmp_path)
    with TestClient(create_app(pg_url)) as client:
        page = client.get("/runs?where=learning.method%3Dc&where=convergence.max_iterations%3D8").text
        assert re.findall(r'<tr data-run="(\d+)">', page) == ["3", "4"]
        assert re.findall(r'<tr data-run="(\d+)">', client.get("/runs?converged=no&sort=seed&order=desc&hosv=3").text) \
            == ["2", "1"]
        assert client.get("/run/3").status_code == 200
        strengths = client.get("/run/3/strengths.json").json()["data"]
        assert strengths and all(len(t["y"]) == 8 for t in strengths)
        assert "<td class=\"num\">4</td>" in client.get("/sweeps").text
        audit = client.get(f"/run/{RUN_DEADLOCK}/iteration/2")
        assert audit.status_code == 200 and "verdict: (c)" in audit.text
        assert client.get(f"/run/{RUN_DEADLOCK}/iteration/2/audit.json").json()["timeline"][SCENARIO_C.hosv - 1]
        assert client.get("/sweep/1").status_code == 200
        refused = client.get("/query", params={"sql": "WITH x AS (DELETE FROM runs RETURNING id) SELECT * FROM x"})
        assert refused.status_code == 400 and "read-only" in refused.text
        assert client.get("/run/999").status_code == 404
