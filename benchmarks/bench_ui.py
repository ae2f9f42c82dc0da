"""How fast the dashboard answers: the run page of a 1000-iteration run and the runs page of 10,000 runs.

Targets (issue 17): the run page under 300 ms, the runs page under 1 s, on this project's 2-core machine.
For each page it prints the median (and the slowest) of ``--repeat`` requests of

* time to first byte: from sending the request to the first byte of the response (the server's work:
  queries, charts, template), measured with ``http.client`` against the real uvicorn server on loopback;
* full response: until the last byte of the HTML;
* full render (with ``--browser``, needs Debian's chromium): headless Chromium navigating to the page
  until every Plotly chart is drawn (the page's script sets ``data-figures`` on ``<body>``).

The database is made here, in a temporary directory: one real run of method (e) with 7 HOSVs stored by
``truss-des run`` with a budget of exactly 1000 iterations (it does not converge with the defaults, so it
uses all of them; full trace), and a tiny real sweep whose first run's row is then copied with SQL
(``INSERT ... SELECT``) into 10,000 runs with their own ids, seeds and methods — rows of runs only, not
their iterations, which the runs page never reads. Give ``--db`` to reuse a database made before.

    python benchmarks/bench_ui.py              # server timings
    python benchmarks/bench_ui.py --browser    # and the browser's full render
"""

from __future__ import annotations

import argparse
import http.client
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

RUNS_WANTED = 10_000
ITERATIONS = 1000
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def truss_des(*args: str) -> None:
    command = [str(Path(sys.executable).with_name("truss-des")), *args]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)


def make_database(folder: Path) -> Path:
    path = folder / "bench-ui.db"
    started = time.perf_counter()
    truss_des("run", "--method", "e", "--hosv", "7", "--seed", "3", "--set", f"convergence.max_iterations={ITERATIONS}",
              "--quiet", "--db", str(path))
    print(f"made a {ITERATIONS}-iteration run in {time.perf_counter() - started:.1f} s")
    truss_des("sweep", "--preset", "smoke", "--executor", "local", "--quiet", "--db", str(path))
    with sqlite3.connect(path) as connection:
        have = connection.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        source = connection.execute("SELECT MIN(id) FROM runs WHERE sweep_id IS NOT NULL").fetchone()[0]
        columns = [row[1] for row in connection.execute("PRAGMA table_info(runs)")]
        kept = ", ".join(c for c in columns if c not in ("id", "run_key", "seed", "method"))
        start = connection.execute("SELECT MAX(id) FROM runs").fetchone()[0] + 1
        connection.execute(
            f"WITH RECURSIVE n(k) AS (SELECT 0 UNION ALL SELECT k + 1 FROM n WHERE k + 1 < :copies) "
            f"INSERT INTO runs (id, run_key, seed, method, {kept}) "
            f"SELECT :start + k, NULL, 1000 + k, substr('abcde', 1 + k % 5, 1), {kept} FROM n, runs "
            f"WHERE runs.id = :source", {"copies": RUNS_WANTED - have, "start": start, "source": source})
        total = connection.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    print(f"runs table: {total} runs ({total - have} copied with SQL from run {source})")
    return path


def long_run(path: Path) -> int:
    with sqlite3.connect(path) as connection:
        run_id, iterations = connection.execute(
            "SELECT run_id, COUNT(*) FROM iterations GROUP BY run_id ORDER BY COUNT(*) DESC LIMIT 1").fetchone()
        fired = connection.execute("SELECT COUNT(*) FROM fired_rules WHERE run_id = ?", (run_id,)).fetchone()[0]
    print(f"run {run_id}: {iterations} iterations, {fired} fired rules")
    return run_id


class Server:
    def __init__(self, database: Path) -> None:
        import uvicorn

        from truss_des.ui.app import bind, create_app

        self.sock = bind("127.0.0.1", 0)
        self.port = self.sock.getsockname()[1]
        app = create_app(database, allowed_hosts=["127.0.0.1"])
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        while not self.server.started:
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def fetch(port: int, path: str) -> tuple[float, float, int]:
    """(seconds to the first byte, seconds to the last byte, bytes) of one GET."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    started = time.perf_counter()
    connection.request("GET", path)
    response = connection.getresponse()  # returns once the status line and headers have arrived
    first = time.perf_counter() - started
    body = response.read()
    full = time.perf_counter() - started
    connection.close()
    if response.status != 200:
        raise SystemExit(f"GET {path}: {response.status}")
    return first, full, len(body)


def render_times(port: int, paths: list[str], repeat: int) -> dict[str, list[float]]:
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("--browser needs Debian's chromium: apt-get install -y chromium")
    found: dict[str, list[float]] = {p: [] for p in paths}
    profile = tempfile.mkdtemp(prefix="bench-ui-")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(profile, executable_path=chromium, args=FLAGS,
                                                                headless=True, viewport={"width": 1400, "height": 1000})
        page = context.new_page()
        for path in paths:
            for attempt in range(repeat + 1):
                page.goto("about:blank")
                started = time.perf_counter()
                page.goto(f"http://127.0.0.1:{port}{path}")
                while page.evaluate("document.body.dataset.figures") is None:  # polled: the CSP forbids eval
                    time.sleep(0.005)
                if attempt:  # the first load fills the browser's cache of Plotly's script
                    found[path].append(time.perf_counter() - started)
        context.close()
    shutil.rmtree(profile, ignore_errors=True)
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", type=Path, help="reuse a database made by an earlier run of this script")
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--browser", action="store_true", help="also time the full render in headless Chromium")
    options = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-ui-"))
    database = options.db or make_database(folder)
    run_id = long_run(database)
    pages = {
        f"run page, {ITERATIONS}-iteration run (target < 300 ms)": f"/run/{run_id}",
        "runs page, 10,000 runs, first page (target < 1 s)": "/runs",
        "runs page, 10,000 runs, sorted by seed descending, page 100": "/runs?sort=seed&order=desc&page=100",
        "runs page, 10,000 runs, filtered method e and a configuration field": "/runs?method=e&where=learning.G%3D0.5",
    }
    server = Server(database)
    try:
        path = f"/run/{run_id}/strengths.json"  # the run page's fourth chart, asked for by the page's script
        cold = fetch(server.port, path)
        warm = sorted(fetch(server.port, path)[1] * 1000 for _ in range(options.repeat))
        print(f"strengths chart of the {ITERATIONS}-iteration run: {path}\n  computed (first request) "
              f"{cold[1] * 1000:7.1f} ms, then from memory {statistics.median(warm):7.1f} ms, {cold[2] / 1024:.0f} KiB")
        for label, path in pages.items():
            fetch(server.port, path)  # warm: imports, first connection
            samples = [fetch(server.port, path) for _ in range(options.repeat)]
            first = [s[0] * 1000 for s in samples]
            full = [s[1] * 1000 for s in samples]
            print(f"{label}: {path}\n  time to first byte {statistics.median(first):7.1f} ms (slowest {max(first):.1f}),"
                  f" full response {statistics.median(full):7.1f} ms (slowest {max(full):.1f}), "
                  f"{samples[0][2] / 1024:.0f} KiB")
        if options.browser:
            renders = render_times(server.port, list(pages.values()), max(3, options.repeat // 2))
            for label, path in pages.items():
                times = [t * 1000 for t in renders[path]]
                print(f"{label}: full render in Chromium {statistics.median(times):7.1f} ms (slowest {max(times):.1f})")
    finally:
        server.stop()
        if options.db is None:
            print(f"database kept for --db: {database}")


if __name__ == "__main__":
    main()
