"""The dashboard's pages through an HTTP client (Starlette's TestClient), on a small real database.

Every page and every error: the runs table's filters, sorting and paging against the rows SQL gives;
a run's charts against the stored iterations and fired rules; an iteration's audit exactly as
``truss-des audit`` builds it; a sweep's claims as ``truss-des report`` decides them; the SQL box's
refusals; 404 pages for ids that are not there; escaping of injected names; and that nothing a page
does changes the database file.
"""

from __future__ import annotations

import hashlib
import html
import json
import re
import shutil
import sqlite3

import pytest
from starlette.testclient import TestClient
from ui_support import (  # noqa: F401 - ui_db is a fixture
    RULE_PATH,
    RUN_COMPLETE,
    RUN_DEADLOCK,
    RUN_OUTCOMES,
    RUN_SCRIPT,
    SCENARIO_C,
    SWEEP_NAME,
    SWEEP_RUNS,
    clone_runs,
    ui_db,
)

from truss_des.audit import audit_iteration
from truss_des.db import loaders
from truss_des.report import claims as claim_checks
from truss_des.report.report import select
from truss_des.report.summary import summarize
from truss_des.ui import create_app
from truss_des.ui.app import plotly_js
from truss_des.vocabulary import KIND_TITLES

FIGURE = re.compile(r'<script type="application/json" class="figure-spec" data-target="([^"]+)">(.*?)</script>', re.S)


@pytest.fixture(scope="module")
def client(ui_db):  # noqa: F811
    with TestClient(create_app(ui_db)) as test_client:
        yield test_client


def figures(page: str) -> dict[str, dict]:
    return {name: json.loads(body) for name, body in FIGURE.findall(page)}


def run_ids(page: str) -> list[int]:
    return [int(i) for i in re.findall(r'<tr data-run="(\d+)">', page)]


def sql(db, query: str, *params) -> list[tuple]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as connection:
        return connection.execute(query, params).fetchall()


# -- the runs table --------------------------------------------------------------------------------

def test_runs_page_lists_every_run_and_the_home_page_leads_there(client, ui_db):  # noqa: F811
    response = client.get("/")
    assert response.status_code == 200 and response.url.path == "/runs"
    assert run_ids(response.text) == [row[0] for row in sql(ui_db, "SELECT id FROM runs ORDER BY id")]
    assert '<span class="muted" id="total">8 matching</span>' in response.text


@pytest.mark.parametrize("query, where", [
    ("method=e", "method = 'e'"),
    ("method=c&method=e", "method IN ('c', 'e')"),
    ("hosv=3", "hosv = 3"),
    ("hosv=3,5", "hosv IN (3, 5)"),
    ("seed=4", "seed = 4"),
    ("status=complete", "status = 'complete'"),
    ("converged=no", "converged = 0"),
    ("sweep=1", "sweep_id = 1"),
    ("where=learning.method%3Dc", "method = 'c'"),
    ("where=truss.triangles%3D1", "triangles = 1"),
    ("where=learning.G%3D0.5", "g = 0.5"),
    ("where=learning.clip%3Dtrue", "1 = 1"),
    ("where=iteration.deadlock_period%3Dnull", "json_extract(config, '$.iteration.deadlock_period') IS NULL"),
    ("where=rules.rule_set%3D" + RULE_PATH.replace("<", "%3C").replace(">", "%3E").replace(" ", "%20")
     .replace("=", "%3D").replace("/", "%2F"), f"rule_set = '{RULE_PATH}'"),
    ("method=e&where=rules.firing%3Devery_step&hosv=5", "method = 'e' AND firing = 'every_step' AND hosv = 5"),
])
def test_each_filter_selects_the_runs_sql_selects(client, ui_db, query, where):  # noqa: F811
    """Filters by method, HOSVs, seed, status, converged, sweep and any configuration field."""
    expected = [row[0] for row in sql(ui_db, f"SELECT id FROM runs WHERE {where} ORDER BY id")]
    response = client.get(f"/runs?{query}")
    assert response.status_code == 200
    assert run_ids(response.text) == expected
    assert f'id="total">{len(expected)} matching<' in response.text


def test_filters_that_match_nothing_say_so(client):
    response = client.get("/runs?seed=123456789")
    assert response.status_code == 200 and run_ids(response.text) == []
    assert "no run matches these filters" in response.text


@pytest.mark.parametrize("column", ["seed", "learned_steps", "deadlocks", "method", "started_at"])
@pytest.mark.parametrize("order", ["asc", "desc"])
def test_sorting_by_a_column_orders_as_sql_does(client, ui_db, column, order):  # noqa: F811
    expected = [row[0] for row in sql(ui_db, f"SELECT id FROM runs ORDER BY {column} {order}, id {order}")]
    response = client.get(f"/runs?sort={column}&order={order}")
    assert run_ids(response.text) == expected


def test_pages_split_the_runs_without_overlap(tmp_path, ui_db):  # noqa: F811
    """60 runs at 25 a page: three pages of 25, 25 and 10 in order; a page past the end shows the last."""
    copy = tmp_path / "many.db"
    shutil.copy(ui_db, copy)
    clone_runs(copy, SWEEP_RUNS[0], 52)
    with TestClient(create_app(copy)) as many:
        pages = [run_ids(many.get(f"/runs?per=25&page={n}").text) for n in (1, 2, 3)]
        assert [len(p) for p in pages] == [25, 25, 10]
        assert sum(pages, []) == [row[0] for row in sql(copy, "SELECT id FROM runs ORDER BY id")]
        assert run_ids(many.get("/runs?per=25&page=99").text) == pages[2]
        third = many.get("/runs?per=25&page=2").text
        assert 'rel="next" href="?sort=id&amp;order=asc&amp;page=3&amp;per=25"' in third


@pytest.mark.parametrize("query, message", [
    ("method=z", "method must be one of a, b, c, d, e, not 'z'"),
    ("hosv=five", "hosv must be a whole number, not 'five'"),
    ("seed=1.5", "seed must be a whole number"),
    ("status=gone", "status must be one of running, complete, interrupted, failed"),
    ("converged=maybe", "converged must be yes, no or unknown"),
    ("sort=config", "sort must be one of id, sweep_id"),
    ("sort=id%3B+DROP+TABLE+runs", "sort must be one of"),
    ("order=sideways", "order must be asc or desc"),
    ("per=7", "per must be one of 25, 50, 100, 200, 500"),
    ("page=0", "page must be at least 1"),
    ("where=learning.nope%3D1", "'learning.nope' is not a configuration field; fields: convergence.max_iterations"),
    ("where=learning.G", "a configuration filter is FIELD=VALUE"),
    ("where=learning.G%3Dnan", "learning.G: 'nan' is not a usable number"),
    ("seed=1&seed=2", "seed given 2 times"),
])
def test_a_bad_filter_is_a_400_page_that_says_what_is_allowed(client, query, message):
    response = client.get(f"/runs?{query}")
    assert response.status_code == 400
    assert message in html.unescape(response.text)


# -- one run ---------------------------------------------------------------------------------------

def test_run_page_shows_configuration_summary_and_the_three_charts(client, ui_db):  # noqa: F811
    run_id = SWEEP_RUNS[1]
    page = client.get(f"/run/{run_id}").text
    charts = figures(page)
    assert set(charts) == {"learning-curve", "deadlock-kinds"}
    assert f'<div id="strengths" class="figure" data-src="/run/{run_id}/strengths.json">' in page
    iterations = loaders.load_iterations(ui_db, run_id=run_id)
    curve = charts["learning-curve"]["data"]
    assert [t["name"] for t in curve] == ["steps (completed iteration)", "steps, moving average of 25",
                                         "deadlock rate, moving average of 25"]
    done = iterations[iterations["outcome"] == "complete"]
    assert curve[0]["x"] == done["number"].tolist() and curve[0]["y"] == done["steps"].tolist()
    rate = (iterations["outcome"] == "deadlock").astype(float).expanding().mean().tolist()
    assert curve[2]["y"] == pytest.approx(rate)
    kinds = charts["deadlock-kinds"]["data"]
    stored = iterations["deadlock_kind"].dropna().value_counts().to_dict()
    assert {t["name"]: sum(t["y"]) for t in kinds} == {KIND_TITLES[k]: v for k, v in stored.items()}
    method = sql(ui_db, "SELECT method FROM runs WHERE id = ?", run_id)[0][0]
    assert f'<th>learning.method</th><td class="mono">{method}</td>' in page
    assert f"<tr><th>iterations</th><td>{len(iterations)}</td></tr>" in page


def test_the_strengths_chart_is_each_chosen_rule_s_mean_strength_at_the_start_of_each_iteration(client, ui_db):  # noqa: F811
    """Checked against the trace read forwards: a rule's strength at the start of iteration k is the
    strength_after of its last firing before k (else its initial strength), averaged over the HOSVs."""
    run_id = SWEEP_RUNS[0]
    chart = client.get(f"/run/{run_id}/strengths.json").json()["data"]
    fired = loaders.load_fired_rules(ui_db, run_id=run_id)  # ordered by iteration, hosv, order_i
    rules = loaders.load_rules(ui_db, run_id=run_id)
    count = len(loaders.load_iterations(ui_db, run_id=run_id))
    # the strength each (hosv, rule) ends each iteration with, read forwards from the trace
    after = {(h, r, i): s for h, r, i, s in zip(fired["hosv"], fired["rule_id"], fired["iteration"],
                                                 fired["strength_after"])}
    assert len(chart) >= 2
    for trace in chart:
        rule_id = int(trace["name"].split(":")[0].split()[1])
        strength = {int(h): float(s) for h, r, s in zip(rules["hosv"], rules["rule_id"], rules["initial_strength"])
                    if r == rule_id}
        expected = []
        for k in range(1, count + 1):
            expected.append(sum(strength.values()) / len(strength))
            for hosv in strength:
                strength[hosv] = after.get((hosv, rule_id, k), strength[hosv])
        assert trace["y"] == pytest.approx(expected, abs=1e-12), trace["name"]
        assert trace["x"] == list(range(1, count + 1))


def test_iterations_table_filters_by_outcome_and_links_deadlocks_to_their_audit(client, ui_db):  # noqa: F811
    page = client.get(f"/run/{RUN_DEADLOCK}?outcome=deadlock").text
    assert f'href="/run/{RUN_DEADLOCK}/iteration/1">audit</a>' in page
    assert f'href="/run/{RUN_DEADLOCK}/iteration/2">audit</a>' in page
    complete = client.get(f"/run/{RUN_COMPLETE}?outcome=deadlock").text
    assert "no iterations stored" in complete
    assert client.get(f"/run/{RUN_DEADLOCK}?outcome=won").status_code == 400


def test_a_run_stored_without_its_trace_says_why_it_has_no_strengths(client):
    page = client.get(f"/run/{RUN_OUTCOMES}").text
    assert 'id="strengths"' not in page
    assert "stored without its fired-rule trace (trace level outcomes)" in page


# -- one iteration ---------------------------------------------------------------------------------

def test_iteration_page_is_the_audit_of_truss_des_audit(client, ui_db):  # noqa: F811
    """Verdict, wait-for graph, timeline (one lane per HOSV) and fired rules, from audit_iteration."""
    audit = audit_iteration(ui_db, RUN_DEADLOCK, 2).to_json()
    page = client.get(f"/run/{RUN_DEADLOCK}/iteration/2").text
    assert f"verdict: {audit['verdict']['title']}" in html.unescape(page)
    assert audit["verdict"]["reason"] in html.unescape(page)
    assert "cycles: HOSV 0 → HOSV 2 → HOSV 0; HOSV 1 → HOSV 2 → HOSV 1" in page
    charts = figures(page)
    gantt = charts["gantt"]["data"]
    assert len(gantt) == SCENARIO_C.hosv == 3
    for k, lane in enumerate(gantt):
        assert set(lane["y"]) == {f"HOSV {k}"}
        assert lane["base"] == [s["start"] for s in audit["timeline"][k]["spans"]]
    assert len(charts["wait-graph"]["layout"]["annotations"]) == len(audit["wait_for"]["edges"]) == 4
    fired_rows = re.findall(r'<table class="fired" data-hosv="(\d+)">(.*?)</table>', page, re.S)
    assert sum(body.count("<tr>") - 1 for _, body in fired_rows) == len(audit["fired_rules"])
    assert client.get(f"/run/{RUN_DEADLOCK}/iteration/2/audit.json").json() == json.loads(json.dumps(audit))


def test_an_iteration_that_did_not_deadlock_says_there_is_nothing_to_audit(client):
    response = client.get(f"/run/{RUN_COMPLETE}/iteration/1")
    assert response.status_code == 200
    assert "did not deadlock (outcome complete" in response.text
    assert client.get(f"/run/{RUN_COMPLETE}/iteration/1/audit.json").status_code == 409


def test_an_iteration_of_a_run_stored_without_its_trace_is_replayed_into_the_same_audit(client, ui_db, monkeypatch):  # noqa: F811
    """Run 8 is run 7 stored at --trace outcomes: its audit is replayed, says so, and shows run 7's content."""
    number = sql(ui_db, "SELECT MIN(number) FROM iterations WHERE run_id = ? AND outcome = 'deadlock'",
                 RUN_OUTCOMES)[0][0]
    monkeypatch.chdir(ui_db.parent)  # the runs' rule set is a relative path, read from where they were made
    replayed = client.get(f"/run/{RUN_OUTCOMES}/iteration/{number}").text
    assert "trace not stored; replayed from the configuration and seed" in html.unescape(replayed)
    stored = client.get(f"/run/{RUN_SCRIPT}/iteration/{number}").text
    assert figures(replayed)["gantt"] == figures(stored)["gantt"]
    assert client.get(f"/run/{RUN_OUTCOMES}/iteration/{number}/audit.json").json()["fired_rules"] == \
        client.get(f"/run/{RUN_SCRIPT}/iteration/{number}/audit.json").json()["fired_rules"]


def test_a_run_that_cannot_be_replayed_here_says_why_on_its_iteration_page(client, ui_db):  # noqa: F811
    """From another directory the relative rule file is not found: the page names it and what to do."""
    number = sql(ui_db, "SELECT MIN(number) FROM iterations WHERE run_id = ? AND outcome = 'deadlock'",
                 RUN_OUTCOMES)[0][0]
    response = client.get(f"/run/{RUN_OUTCOMES}/iteration/{number}")
    text = html.unescape(response.text)
    assert response.status_code == 200 and "cannot be replayed: its rule file" in text
    assert "run this command from the directory the run was made in" in text and "gantt" not in figures(response.text)


# -- sweeps, comparison, query ---------------------------------------------------------------------

def test_sweep_page_has_fig9_and_the_report_s_claims(client, ui_db):  # noqa: F811
    table = summarize(select(ui_db, 1))
    results = claim_checks.evaluate(table)
    page = client.get("/sweep/1").text
    rows = re.findall(r"<tr><td>(\d)</td>.*?<td><b>([^<]+)</b></td><td class=\"num\">(\d+)/(\d+)</td>",
                      page, re.S)
    assert rows == [(str(r.number), r.verdict, str(r.holding), str(len(r.cells))) for r in results]
    fig9 = figures(page)["fig9"]["data"]
    assert {t["name"] for t in fig9 if t["type"] == "bar"} == {"(c)", "(e)"}
    assert len(re.findall(r'<input type="checkbox" name="run" value="(\d+)"', page)) == len(SWEEP_RUNS)


def test_sweeps_page_lists_each_sweep_with_its_runs(client):
    page = client.get("/sweeps").text
    assert f'<td class="sweep-name">{html.escape(SWEEP_NAME)}</td><td class="num">4</td>' in page


def test_compare_puts_runs_side_by_side_with_the_fields_that_differ(client):
    ids = SWEEP_RUNS[:2] + (RUN_SCRIPT,)
    page = client.get("/compare?" + "&".join(f"run={i}" for i in ids)).text
    differing = re.findall(r'<tr class="differs"><th>([^<]+)</th>', page)
    assert differing == ["convergence.max_iterations", "learning.method", "rules.rule_set", "seed"]
    assert len(figures(page)["compare"]["data"]) == 3


@pytest.mark.parametrize("url, status, message", [
    ("/run/999", 404, "no run 999 in this database"),
    ("/run/abc", 404, "no page at /run/abc"),
    ("/run/1/iteration/99", 404, "run 1 has no iteration 99"),
    ("/run/999/iteration/1", 404, "no run 999 in this database"),
    ("/run/999/iteration/1/audit.json", 404, "no run 999"),
    ("/run/999/strengths.json", 404, "no run 999"),
    ("/sweep/7", 404, "no sweep 7 in this database"),
    ("/compare?run=1&run=999", 404, "no run 999 in this database"),
    ("/compare", 400, "select between 1 and 12 runs to compare (got 0)"),
    ("/compare?run=x", 400, "run ids are whole numbers"),
    ("/static/../../etc/passwd", 404, ""),
    ("/static/%2e%2e/app.py", 404, ""),
    ("/nothing/here", 404, "no page at /nothing/here"),
])
def test_bad_ids_and_paths_give_an_error_page_not_a_traceback(client, url, status, message):
    response = client.get(url)
    assert response.status_code == status
    assert message in response.text and "Traceback" not in response.text


def test_the_query_box_answers_through_the_read_only_guard(client, ui_db):  # noqa: F811
    response = client.get("/query", params={"sql": "SELECT method, COUNT(*) AS n FROM runs GROUP BY method"})
    assert response.status_code == 200
    rows = re.findall(r"<tr><td class=\"\">(\w)</td><td class=\"num\">(\d+)</td></tr>", response.text)
    assert rows == [(m, str(n)) for m, n in sql(ui_db, "SELECT method, COUNT(*) FROM runs GROUP BY method")]
    assert client.get("/query", params={"sql": "SELECT 1 FROM fired_rules LIMIT 1"}).status_code == 200


@pytest.mark.parametrize("statement, message", [
    ("DELETE FROM runs", "refused: DELETE statements are not allowed"),
    ("SELECT 1; DROP TABLE runs", "only one SQL statement is allowed"),
    ("WITH x AS (SELECT 1) INSERT INTO sweeps SELECT * FROM sweeps", "refused"),
    ("PRAGMA journal_mode = DELETE", "refused"),
    ("ATTACH DATABASE 'other.db' AS o", "refused: ATTACH statements are not allowed"),
    ("SELECT * FROM no_such_table", "query failed: no such table: no_such_table"),
])
def test_the_query_box_refuses_what_truss_des_query_refuses(client, statement, message):
    response = client.get("/query", params={"sql": statement})
    assert response.status_code == 400
    assert message in html.unescape(response.text)


# -- security --------------------------------------------------------------------------------------

def test_injected_names_are_shown_as_text(client):
    """A sweep and a rule set named <script>...: escaped wherever they appear, never raw HTML."""
    for url in ("/runs", "/sweeps", "/sweep/1", f"/run/{SWEEP_RUNS[0]}", f"/run/{RUN_SCRIPT}",
                f"/compare?run={RUN_SCRIPT}&run={SWEEP_RUNS[0]}", "/query?sql=SELECT+name+FROM+sweeps"):
        page = client.get(url).text
        assert "<script>window" not in page, url
    assert html.escape(SWEEP_NAME) in client.get("/sweep/1").text
    assert html.escape(RULE_PATH) in client.get(f"/run/{RUN_SCRIPT}").text


def test_every_response_forbids_inline_scripts_and_nothing_comes_from_a_cdn(client):
    for url in ("/runs", f"/run/{RUN_DEADLOCK}", f"/run/{RUN_DEADLOCK}/iteration/1", "/sweep/1", "/query", "/nope"):
        response = client.get(url)
        policy = response.headers["content-security-policy"]
        assert "script-src 'self';" in policy and "default-src 'none'" in policy
        assert response.headers["x-content-type-options"] == "nosniff"
        sources = re.findall(r'<(?:script|link)[^>]+(?:src|href)="([^"]*)"', response.text)
        assert sources and all(s.startswith("/static/") or s == "data:," for s in sources), (url, sources)
        assert not re.search(r"<script(?![^>]*(?:src=|type=\"application/json\"))", response.text), url


def test_plotly_is_served_from_the_installed_package(client):
    response = client.get("/static/plotly.min.js")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/javascript")
    assert response.content == plotly_js().read_bytes()


def test_nothing_but_get_is_answered(client):
    for method in ("post", "put", "delete", "patch"):
        assert getattr(client, method)("/runs").status_code == 405
    assert client.post("/query", data={"sql": "SELECT 1"}).status_code == 405


def test_pages_never_change_the_database(tmp_path, ui_db):  # noqa: F811
    """Every page read from a copy: the file is byte for byte the same after, and no journal appeared."""
    copy = tmp_path / "copy.db"
    shutil.copy(ui_db, copy)
    before = hashlib.sha256(copy.read_bytes()).hexdigest()
    with TestClient(create_app(copy)) as reader:
        for url in ("/runs?sort=seed", f"/run/{RUN_DEADLOCK}", f"/run/{RUN_DEADLOCK}/iteration/1", "/sweeps",
                    "/sweep/1", f"/compare?run=1&run={RUN_SCRIPT}", "/query?sql=DELETE+FROM+runs",
                    "/query?sql=SELECT+COUNT(*)+FROM+fired_rules"):
            assert reader.get(url).status_code in (200, 400)
    assert hashlib.sha256(copy.read_bytes()).hexdigest() == before
    # a WAL database read through SQLite's read-only mode gets its shared-memory index; nothing is logged
    wal = tmp_path / "copy.db-wal"
    assert not wal.exists() or wal.stat().st_size == 0


def test_requests_for_another_host_are_refused(ui_db):  # noqa: F811
    """The server answers only its own address (no DNS rebinding from a web page elsewhere)."""
    with TestClient(create_app(ui_db, allowed_hosts=["127.0.0.1"]), base_url="http://127.0.0.1") as local:
        assert local.get("/runs").status_code == 200
        assert local.get("/runs", headers={"host": "attacker.example"}).status_code == 400


def test_a_database_that_disappears_gives_a_503_page(tmp_path, ui_db):  # noqa: F811
    copy = tmp_path / "gone.db"
    shutil.copy(ui_db, copy)
    with TestClient(create_app(copy)) as reader:
        assert reader.get("/runs").status_code == 200
        copy.unlink()
        response = reader.get("/runs")
    assert response.status_code == 503
    assert "no database at" in response.text and "Traceback" not in response.text
