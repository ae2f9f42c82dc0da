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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    wait_for_figures,
    ui_db,
)

from truss_des.db import loaders

PAGES = {
    "runs": "runs",
    "runs-filtered": "runs?method=e&sort=seed&order=desc",
    "run": f"run/{SWEEP_RUNS[0]}",
    "run-complete": f"run/{RUN_COMPLETE}",
    "run-script-rule-set": f"run/{RUN_SCRIPT}",
    "iteration": f"run/{RUN_DEADLOCK}/iteration/2",
    "sweeps": "sweeps",
    "sweep": "sweep/1",
    "compare": f"compare?run={SWEEP_RUNS[0]}&run={SWEEP_RUNS[2]}&run={RUN_SCRIPT}",
    "query": "query?sql=SELECT+method%2C+hosv%2C+COUNT(*)+AS+runs+FROM+runs+GROUP+BY+method%2C+hosv",
    "not-found": "run/999",
}
# what is read off every page once it has drawn its charts (page.evaluate: not subject to the page's CSP)
FACTS = {
    "pwned": "typeof window.__pwned",
    "figures": "document.body.dataset.figures",
    "specs": "document.querySelectorAll('script.figure-spec, .figure[data-src]').length",
    "drawn": "document.querySelectorAll('.figure .main-svg').length",
    "message": "document.getElementById('message') && document.getElementById('message').textContent",
}
EXTRA = {
    "run-complete": {
        "curve": "document.getElementById('learning-curve').data.map(t => t.name)",
        "curve_drawn": "document.querySelectorAll('#learning-curve .scatterlayer .trace').length",
    },
    "iteration": {
        "lanes": "document.getElementById('gantt').data.map(t => [...new Set(t.y)])",
        "lanes_drawn": "document.querySelectorAll('#gantt .barlayer .trace').length",
        "bars": "[...document.querySelectorAll('#gantt .barlayer .trace')].map(x => x.querySelectorAll('.point').length)",
        "spans": "document.getElementById('gantt').data.map(t => t.base.length)",
        "ticks": "[...document.querySelectorAll('#gantt .ytick text')].map(x => [x.getBoundingClientRect().top, "
                 "x.textContent]).sort((a, b) => a[0] - b[0]).map(x => x[1])",
        "verdict": "document.querySelector('#verdict h2').textContent",
    },
    "sweep": {"name": "document.getElementById('sweep-name').textContent"},
    "sweeps": {"name": "document.querySelector('.sweep-name').textContent"},
    "run-script-rule-set": {"name": "document.getElementById('rule-set').textContent"},
    "runs": {"name": "document.querySelector('select[name=sweep]').innerText"},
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
        wait_for_figures(self.tab)
        return response

    def close(self) -> None:
        self.tab.close()


@dataclass
class Visit:
    status: int
    errors: list[str]
    facts: dict[str, Any]


@pytest.fixture(scope="module")
def visits(server, browser, shots) -> dict[str, Visit]:
    """Every page of PAGES opened once, in one tab each: its status, console errors, facts and screenshot."""
    found = {}
    for name, path in PAGES.items():
        tab = Page(browser)
        response = tab.open(server.url + path)
        tab.tab.screenshot(path=str(shots / f"{name}.png"), full_page=True)
        facts = {key: tab.tab.evaluate(expression) for key, expression in {**FACTS, **EXTRA.get(name, {})}.items()}
        found[name] = Visit(response.status, list(tab.errors), facts)
        tab.close()
    return found


@pytest.fixture
def page(browser):
    tab = Page(browser)
    yield tab
    tab.close()


@pytest.mark.parametrize("name", list(PAGES))
def test_each_page_loads_and_draws_without_console_errors(visits, name):
    visit = visits[name]
    errors = visit.errors
    if name == "not-found":
        assert visit.status == 404
        assert visit.facts["message"] == "no run 999 in this database"
        errors = [e for e in errors if "404" not in e]  # the browser logs the page's own 404
    else:
        assert visit.status == 200
    assert visit.facts["figures"] == str(visit.facts["specs"])
    assert visit.facts["drawn"] >= visit.facts["specs"]
    assert errors == []


def test_the_learning_curve_has_three_traces(visits):
    """Steps of completed iterations, their moving average, the deadlock rate (a run that completed)."""
    facts = visits["run-complete"].facts
    assert facts["curve"] == ["steps (completed iteration)", "steps, moving average of 25",
                              "deadlock rate, moving average of 25"]
    assert facts["curve_drawn"] == 3


def test_the_gantt_of_a_known_deadlock_shows_one_lane_of_bars_per_hosv(visits):
    """Scenario (c): 3 HOSVs, so 3 bar traces drawn, lane k (top to bottom) holding HOSV k's spans."""
    facts = visits["iteration"].facts
    assert facts["lanes"] == [[f"HOSV {k}"] for k in range(SCENARIO_C.hosv)]
    assert facts["lanes_drawn"] == SCENARIO_C.hosv
    assert facts["bars"] == facts["spans"] and all(facts["bars"])
    assert facts["ticks"] == [f"HOSV {k}" for k in range(SCENARIO_C.hosv)]
    assert facts["verdict"].startswith("verdict: (c)")


def test_an_injected_script_name_is_shown_and_never_run(visits):
    for name, text in (("sweep", SWEEP_NAME), ("sweeps", SWEEP_NAME), ("run-script-rule-set", RULE_PATH)):
        assert visits[name].facts["name"] == text, name
    assert SWEEP_NAME in visits["runs"].facts["name"]
    for name, visit in visits.items():
        assert visit.facts["pwned"] == "undefined", name


def test_the_filter_form_changes_the_table(server, page, ui_db):  # noqa: F811
    runs = loaders.load_runs(ui_db)
    page.open(server.url + "runs")
    shown = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.length")
    assert shown == len(runs)
    page.tab.check("input[name=method][value=e]")
    page.tab.fill("input[name=hosv]", "5")
    page.tab.click("#apply")
    page.tab.wait_for_url("**/runs?*method=e*")
    wait_for_figures(page.tab)
    wanted = runs[(runs["method"] == "e") & (runs["hosv"] == 5)]["id"].tolist()
    ids = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.map(r => +r.dataset.run)")
    assert ids == wanted and len(wanted) < len(runs)
    assert page.tab.text_content("#total") == f"{len(wanted)} matching"
    page.tab.click("a.sort[data-column=seed]")  # sort the filtered table by seed
    page.tab.wait_for_url("**sort=seed**")
    wait_for_figures(page.tab)
    ids = page.tab.eval_on_selector_all("#runs tbody tr[data-run]", "rows => rows.map(r => +r.dataset.run)")
    assert ids == runs[runs["id"].isin(wanted)].sort_values(["seed", "id"])["id"].tolist()
    assert page.errors == []


def test_compare_button_counts_the_ticked_runs(server, page):
    page.open(server.url + "sweep/1")
    button = page.tab.locator("form.compare button[type=submit]")
    assert button.is_disabled()
    for run_id in SWEEP_RUNS[:2]:
        page.tab.check(f"form.compare input[name=run][value='{run_id}']")
    assert button.text_content() == "compare 2 selected"
    button.click()
    page.tab.wait_for_url("**/compare?run=*")
    assert wait_for_figures(page.tab) == "1"
    assert page.tab.evaluate("document.getElementById('compare').data.length") == 2
    assert page.errors == []
