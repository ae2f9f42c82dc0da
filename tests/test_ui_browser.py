"""The dashboard in a real headless Chromium (Debian's ``chromium``, driven by Playwright's Python package).

What only a browser can show: every page loads and draws its charts with no console error (the
Content-Security-Policy included: a refused script would be one), the learning curve has its three
traces, the filter form changes the table, the Gantt of a known deadlock draws one lane of bars per
HOSV, and a ``<script>`` stored as a sweep or rule-set name is shown and never run. A screenshot of
each page is saved under the test's temporary directory (its path is printed with ``-s``), or in
``$TRUSS_DES_UI_SHOTS`` when that is set.

Without /usr/bin/chromium these tests fail with the command that installs it; they are never skipped.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ui_support import (  # noqa: F401 - ui_db is a fixture
    RULE_PATH,
    RUN_COMPLETE,
    RUN_DEADLOCK,
    RUN_SCRIPT,
    SCENARIO_C,
    SWEEP_NAME,
    SWEEP_RUNS,
    Served,
    browser_context,
    ui_db,
)

from truss_des.db import loaders

PAGES = {
    "runs": "runs",
    "runs-filtered": "runs?method=e&sort=seed&order=desc",
    "run": f"run/{SWEEP_RUNS[0]}",
    "run-script-rule-set": f"run/{RUN_SCRIPT}",
    "iteration": f"run/{RUN_DEADLOCK}/iteration/2",
    "sweeps": "sweeps",
    "sweep": "sweep/1",
    "compare": f"compare?run={SWEEP_RUNS[0]}&run={SWEEP_RUNS[2]}&run={RUN_SCRIPT}",
    "query": "query?sql=SELECT+method%2C+hosv%2C+COUNT(*)+AS+runs+FROM+runs+GROUP+BY+method%2C+hosv",
    "not-found": "run/999",
}


@pytest.fixture(scope="module")
def server(ui_db):  # noqa: F811
    served = Served(ui_db)
    yield served
    served.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        yield from browser_context(playwright)


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    """Where the screenshots go: the test's temporary directory, or TRUSS_DES_UI_SHOTS when set (to keep them)."""
    folder = Path(os.environ["TRUSS_DES_UI_SHOTS"]) if os.environ.get("TRUSS_DES_UI_SHOTS") else \
        tmp_path_factory.mktemp("ui-screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    print(f"\nscreenshots of the dashboard: {folder}")
    return folder


class Page:
    """A browser tab that records console errors and uncaught exceptions."""

    def __init__(self, context) -> None:
        self.tab = context.new_page()
        self.errors: list[str] = []
        self.tab.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.tab.on("pageerror", lambda e: self.errors.append(f"uncaught: {e}"))

    def open(self, url: str):
        response = self.tab.goto(url)
        self.tab.wait_for_function("document.body.dataset.figures !== undefined", timeout=30_000)
        return response

    def close(self) -> None:
        self.tab.close()


@pytest.fixture
def page(browser):
    tab = Page(browser)
    yield tab
    tab.close()


@pytest.mark.parametrize("name", list(PAGES))
def test_each_page_loads_and_draws_without_console_errors(server, page, shots, name):
    response = page.open(server.url + PAGES[name])
    page.tab.screenshot(path=str(shots / f"{name}.png"), full_page=True)
    if name == "not-found":
        assert response.status == 404
        assert page.tab.text_content("#message") == "no run 999 in this database"
        page.errors = [e for e in page.errors if "404" not in e]  # the browser logs the page's own 404
    else:
        assert response.status == 200
    figures = page.tab.eval_on_selector_all("script.figure-spec, .figure[data-src]", "specs => specs.length")
    assert page.tab.evaluate("document.body.dataset.figures") == str(figures)
    drawn = page.tab.eval_on_selector_all(".figure .main-svg", "svgs => svgs.length")
    assert drawn >= figures
    assert page.errors == []


def test_the_learning_curve_has_three_traces(server, page):
    """Steps of completed iterations, their moving average, the deadlock rate (a run that completed)."""
    page.open(server.url + f"run/{RUN_COMPLETE}")
    assert page.tab.evaluate("document.getElementById('learning-curve').data.length") == 3
    assert page.tab.eval_on_selector_all("#learning-curve .scatterlayer .trace", "t => t.length") == 3
    names = page.tab.evaluate("document.getElementById('learning-curve').data.map(t => t.name)")
    assert names == ["steps (completed iteration)", "steps, moving average of 25",
                     "deadlock rate, moving average of 25"]


def test_the_filter_form_changes_the_table(server, page, ui_db):  # noqa: F811
    runs = loaders.load_runs(ui_db)
    page.open(server.url + "runs")
    shown = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.length")
    assert shown == len(runs)
    page.tab.check("input[name=method][value=e]")
    page.tab.fill("input[name=hosv]", "5")
    page.tab.click("#apply")
    page.tab.wait_for_url("**/runs?*method=e*")
    page.tab.wait_for_function("document.body.dataset.figures !== undefined")
    wanted = runs[(runs["method"] == "e") & (runs["hosv"] == 5)]["id"].tolist()
    ids = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.map(r => +r.dataset.run)")
    assert ids == wanted and len(wanted) < len(runs)
    assert page.tab.text_content("#total") == f"{len(wanted)} matching"
    page.tab.click("a.sort[data-column=seed]")  # sort the filtered table by seed
    page.tab.wait_for_url("**sort=seed**")
    ids = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.map(r => +r.dataset.run)")
    assert ids == runs[runs["id"].isin(wanted)].sort_values(["seed", "id"])["id"].tolist()


def test_compare_button_counts_the_ticked_runs(server, page):
    page.open(server.url + "sweep/1")
    button = page.tab.locator("form.compare button[type=submit]")
    assert button.is_disabled()
    for run_id in SWEEP_RUNS[:2]:
        page.tab.check(f"form.compare input[name=run][value='{run_id}']")
    assert button.text_content() == "compare 2 selected"
    button.click()
    page.tab.wait_for_url("**/compare?run=*")
    page.tab.wait_for_function("document.body.dataset.figures === '1'")
    assert page.tab.evaluate("document.getElementById('compare').data.length") == 2


def test_the_gantt_of_a_known_deadlock_shows_one_lane_of_bars_per_hosv(server, page):
    """Scenario (c): 3 HOSVs, so 3 bar traces, lane k holding HOSV k's spans, the deadlock line drawn."""
    page.open(server.url + PAGES["iteration"])
    lanes = page.tab.evaluate("document.getElementById('gantt').data.map(t => [...new Set(t.y)])")
    assert lanes == [[f"HOSV {k}"] for k in range(SCENARIO_C.hosv)]
    assert page.tab.eval_on_selector_all("#gantt .barlayer .trace", "t => t.length") == SCENARIO_C.hosv
    bars = page.tab.eval_on_selector_all("#gantt .barlayer .trace", "t => t.map(x => x.querySelectorAll('.point').length)")
    spans = page.tab.evaluate("document.getElementById('gantt').data.map(t => t.base.length)")
    assert bars == spans and all(bars)
    ticks = page.tab.eval_on_selector_all("#gantt .ytick text", "t => t.map(x => x.textContent)")
    assert ticks == [f"HOSV {k}" for k in range(SCENARIO_C.hosv)]
    assert page.tab.text_content("#verdict h2").startswith("verdict: (c)")


def test_an_injected_script_name_is_shown_and_never_run(server, page):
    for url, selector, text in (("sweep/1", "#sweep-name", SWEEP_NAME), ("sweeps", ".sweep-name", SWEEP_NAME),
                                (f"run/{RUN_SCRIPT}", "#rule-set", RULE_PATH)):
        page.open(server.url + url)
        assert page.tab.evaluate("typeof window.__pwned") == "undefined", url
        assert page.tab.text_content(selector) == text
    page.open(server.url + "runs")
    assert page.tab.evaluate("typeof window.__pwned") == "undefined"
    assert SWEEP_NAME in page.tab.inner_text("select[name=sweep]")
    assert page.errors == []
