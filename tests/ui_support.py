"""Builders for the dashboard tests (no tests here): a small real database, a served dashboard, a browser.

The database holds real runs stored by the real code: a scripted deadlock of kind (c) with 3 HOSVs
(run 1, two iterations: the Gantt must show 3 lanes), a scripted team that completes (run 2), a tiny
sweep made with ``truss-des sweep`` whose name is an injected ``<script>`` (runs 3-6), a
``truss-des run`` whose rule set is a file under a directory named ``<script>...`` (run 7), and the
same run stored again (`--again`) at ``--trace outcomes`` (run 8: no fired rules, no deadlock rows).

The browser is Debian's ``chromium`` driven by Playwright's Python package (never Playwright's own
browser download). Without it the browser tests FAIL with the command that installs it, so CI can
never pass them by not running them.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_audit_support import SCENARIOS, store_run, store_scenario, team
from typer.testing import CliRunner

from truss_des.cli.main import app as cli

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SWEEP_NAME = "<script>window.__pwned = 1</script>smoke"
RULE_DIR = "<script>window.__pwned = 2<"  # the path <script>window.__pwned = 2</script>.toml
RULE_PATH = RULE_DIR + "/script>.toml"
SCENARIO_C = next(s for s in SCENARIOS if s.name == "c")
RUN_DEADLOCK, RUN_COMPLETE, SWEEP_RUNS, RUN_SCRIPT, RUN_OUTCOMES = 1, 2, (3, 4, 5, 6), 7, 8


def invoke(*args: str) -> None:
    result = CliRunner().invoke(cli, list(args), env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output


def build_database(target, workdir: Path) -> None:
    """Store the runs listed in the module docstring into ``target`` (a SQLite path or a URL)."""
    store_scenario(target, SCENARIO_C, iterations=2)
    store_run(target, {"hosv": 3, "truss": {"triangles": 1}}, team("builder", "builder", "connector"))
    invoke("sweep", "--methods", "c,e", "--hosv", "5", "--seeds", "2", "--set", "convergence.max_iterations=8",
           "--name", SWEEP_NAME, "--executor", "local", "--quiet", "--db", str(target))
    rules = workdir / RULE_PATH
    rules.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(Path(__file__).resolve().parents[1] / "truss_des" / "rulesets" / "paper.toml", rules)
    here = os.getcwd()
    os.chdir(workdir)  # the rule set is stored as given: a relative path holding the <script> name
    try:
        for trace in ("full", "outcomes"):
            invoke("run", "--method", "e", "--hosv", "5", "--seed", "4", "--set", f"rules.rule_set={RULE_PATH}",
                   "--set", "convergence.max_iterations=12", "--trace", trace, "--again", "--quiet", "--db", str(target))
    finally:
        os.chdir(here)


@pytest.fixture(scope="session")
def ui_db(tmp_path_factory) -> Path:
    """The dashboard tests' SQLite database (built once per session; the tests only read it)."""
    workdir = tmp_path_factory.mktemp("ui-db")
    path = workdir / "ui.db"
    build_database(path, workdir)
    return path


def clone_runs(path: Path, source_run: int, copies: int) -> None:
    """Add ``copies`` runs to a SQLite database, each a copy of run ``source_run``'s row (not its
    iterations) with its own id, seed and method: many runs in seconds, for paging tests and benchmarks."""
    with sqlite3.connect(path) as connection:
        columns = [row[1] for row in connection.execute("PRAGMA table_info(runs)")]
        start = connection.execute("SELECT MAX(id) FROM runs").fetchone()[0] + 1
        chosen = [c for c in columns if c not in ("id", "run_key", "seed", "method")]
        listed = ", ".join(chosen)
        connection.execute(
            f"WITH RECURSIVE n(k) AS (SELECT 0 UNION ALL SELECT k + 1 FROM n WHERE k + 1 < :copies) "
            f"INSERT INTO runs (id, run_key, seed, method, {listed}) "
            f"SELECT :start + k, NULL, 1000 + k, substr('abcde', 1 + k % 5, 1), {listed} "
            f"FROM n, runs WHERE runs.id = :source", {"copies": copies, "start": start, "source": source_run})


# -- a served dashboard and a browser -------------------------------------------------------------

class Served:
    """The dashboard over ``database`` served by uvicorn in a thread on a free loopback port."""

    def __init__(self, database) -> None:
        import uvicorn

        from truss_des.ui.app import address, bind, create_app

        self.sock = bind("127.0.0.1", 0)
        self.url = address(self.sock)
        app = create_app(database, allowed_hosts=["127.0.0.1", "localhost"])
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the dashboard did not start")
            time.sleep(0.05)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()


def require_chromium() -> str:
    found = shutil.which("chromium") or (CHROMIUM if Path(CHROMIUM).exists() else None)
    if found is None:
        pytest.fail("the browser tests need Debian's Chromium at /usr/bin/chromium: run "
                    "`apt-get install -y chromium` (as .ci/run does); Playwright's own browser download "
                    "(`playwright install`) is not used")
    return found


def browser_context(playwright, viewport: dict | None = None) -> Iterator:
    """A Chromium context with an empty profile, the machine's closed network in mind (no background
    networking, no QUIC, no component updates)."""
    executable = require_chromium()
    profile = tempfile.mkdtemp(prefix="truss-des-ui-chromium-")
    context = playwright.chromium.launch_persistent_context(
        profile, executable_path=executable, args=CHROMIUM_FLAGS, headless=True,
        viewport=viewport or {"width": 1400, "height": 1000})
    try:
        yield context
    finally:
        context.close()
        shutil.rmtree(profile, ignore_errors=True)


def wait_for_figures(tab, timeout: float = 60.0) -> str:
    """Wait until the page's script has drawn its charts (it sets ``data-figures`` on ``<body>``); polled
    from Python, because Playwright's ``wait_for_function`` evaluates a string in the page, which the
    dashboard's Content-Security-Policy (no ``eval``) refuses."""
    deadline = time.monotonic() + timeout
    while True:
        found = tab.evaluate("document.body.dataset.figures")
        if found is not None:
            return found
        if time.monotonic() > deadline:
            raise AssertionError(f"{tab.url}: the charts were not drawn within {timeout:g} s")
        time.sleep(0.05)
