"""The rough edges of issue 16, each as behaviour a user sees: --version, help defaults that can be typed
back, 'not tested' claims, validation before anything is created, syntax errors, the smoke table, figure
titles, output outside a terminal and --format json, error wording, reusing a stored run, `truss-des runs`."""

from __future__ import annotations

import json
import re
import sqlite3
from importlib.metadata import version

import pandas as pd
import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import Config, build_config, load_config
from truss_des.db.database import Database
from truss_des.db.store import open_store
from truss_des.report import claims as claim_checks
from truss_des.report import figures
from truss_des.runner import execute
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec

TINY = ["--set", "convergence.max_iterations=3", "--hosv", "3"]


def invoke(*args: str, columns: str | None = "200"):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": columns})


# 1 ------------------------------------------------------------------------------------------------

def test_version_prints_the_installed_version_and_exits_0():
    result = invoke("--version")
    assert result.exit_code == 0, result.output
    assert result.output.strip() == f"truss-des {version('truss-des')}"


# 2 ------------------------------------------------------------------------------------------------

def help_defaults() -> dict[str, str]:
    """Every `FIELD = DEFAULT:` line of `run --help`, as printed."""
    output = invoke("run", "--help", columns="2000").output
    return dict(re.findall(r"^\s*│?\s*([a-z_]+(?:\.[A-Za-z_]+)*) = (\S+?): ", output, re.M))


def leaf_fields(model, prefix: str = "") -> list[str]:
    """Every leaf field of the configuration model, dotted: what `run --help` must list."""
    names = []
    for name, info in model.model_fields.items():
        if hasattr(info.annotation, "model_fields"):
            names += leaf_fields(info.annotation, f"{prefix}{name}.")
        else:
            names.append(prefix + name)
    return names


def test_run_help_lists_every_field_with_a_default():
    defaults = help_defaults()
    assert set(defaults) == set(leaf_fields(Config))
    assert defaults["learning.clip"] == "true" and defaults["iteration.deadlock_period"] == "none"
    assert defaults["learning.method"] == '"e"' and defaults["rules.per_hosv"] == "{}"


def test_every_default_printed_by_run_help_is_accepted_by_set_unchanged():
    """Each printed default, fed back through --set, gives exactly the default configuration; all of
    them at once through the command line run (exit 0)."""
    defaults = help_defaults()
    sets = [f"{name}={value}" for name, value in defaults.items()]
    for text in sets:
        assert load_config(None, None, [text]) == Config(), text
    argv = ["run", "--no-store", "-q"]
    for text in sets:
        argv += ["--set", text]
    result = invoke(*argv, "--set", "convergence.max_iterations=1")
    assert result.exit_code == 0, result.output


def test_none_unsets_an_optional_field_but_stays_a_string_elsewhere():
    config = load_config(None, None, ["iteration.deadlock_period=40", "iteration.deadlock_period=none"])
    assert config.iteration.deadlock_period is None
    assert load_config(None, None, ["learning.learner=none"]).learning.learner == "none"


# 3 ------------------------------------------------------------------------------------------------

def summary(methods: list[str]) -> pd.DataFrame:
    rows = [{"method": m, "hosv": 5, "runs": 2, "converged": 0, "completion_rate": 0.5, "iterations_mean": None,
             "iterations_bound": 10.0, "steps_mean": None} for m in methods]
    return pd.DataFrame(rows)


def test_a_claim_whose_methods_were_never_run_is_not_tested_and_says_what_is_missing():
    results = claim_checks.evaluate(summary(["c", "e"]))
    assert [r.verdict for r in results] == ["not tested"] * 4
    assert "no run of (a) or (b)" in results[0].reason and "no run of (d)" in results[1].reason
    full = claim_checks.evaluate(summary(["a", "b", "c", "d", "e"]))
    assert full[0].verdict == "reproduced" and full[1].verdict == "not reproduced"
    frame = claim_checks.claims_frame(results)
    assert list(frame["verdict"]) == ["not tested"] * 4
    assert "**not tested** — a method the claim is about was never run" in claim_checks.claims_markdown(results)
    assert "not tested" not in claim_checks.claims_markdown(full)


@pytest.fixture(scope="module")
def partial_db(tmp_path_factory):
    """A sweep of methods c and e only, 3 HOSVs, 3 iterations."""
    db = tmp_path_factory.mktemp("partial") / "part.db"
    spec = build_spec({"convergence": {"max_iterations": 3}}, grid={"learning.method": ["c", "e"], "hosv": [3]})
    run_sweep(spec, str(db), executor="local")
    return db


def test_report_of_a_partial_sweep_says_not_tested_in_files_terminal_and_json(partial_db, tmp_path):
    out = tmp_path / "r"
    result = invoke("report", "--db", str(partial_db), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "claim 1: not tested — (a) and (b) never get out of deadlock" in result.output
    assert "no run of (a) or (b)" in result.output
    assert set(pd.read_csv(out / "claims.csv")["verdict"]) == {"not tested"}
    assert "**not tested**" in (out / "claims.md").read_text()
    data = json.loads(invoke("report", "--db", str(partial_db), "--out", str(out), "--format", "json").stdout)
    assert [c["verdict"] for c in data["claims"]] == ["not tested"] * 4
    assert data["claims"][1]["missing_methods"] == ["d"] and "claims.csv" in data["files"]


# 4 ------------------------------------------------------------------------------------------------

def test_report_of_a_missing_database_creates_no_output_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("report", "--db", "missing.db", "--out", "r")
    assert result.exit_code == 3 and "no database at missing.db" in result.output
    assert list(tmp_path.iterdir()) == []


def test_dask_without_scheduler_fails_at_once_even_on_a_dry_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("sweep", "--executor", "dask", "--dry-run")
    assert result.exit_code == 2 and "--executor dask needs --scheduler" in result.output
    assert list(tmp_path.iterdir()) == []


# 5 ------------------------------------------------------------------------------------------------

def test_a_misspelt_select_is_a_syntax_error_and_a_write_stays_a_refusal(partial_db):
    result = invoke("query", "--db", str(partial_db), "SELEC 1")
    assert result.exit_code == 3
    assert "syntax error: SELEC is not an SQL statement; did you mean SELECT?" in result.output
    assert "refused" not in result.output
    assert "refused: DELETE" in invoke("query", "--db", str(partial_db), "DELETE FROM runs").output


# 6 ------------------------------------------------------------------------------------------------

def test_the_smoke_preset_prints_real_numbers_and_the_caption_says_what_each_mean_is_over(tmp_path):
    result = invoke("sweep", "--db", str(tmp_path / "s.db"), "--executor", "local", "--quiet")
    assert result.exit_code == 0, result.output
    rows = [line.split("│")[1:-1] for line in result.output.splitlines() if re.match(r"^│\s+[ce] ", line)]
    assert len(rows) == 4
    converged = [int(row[3].split("/")[0]) for row in rows]
    assert sum(converged) >= 4  # most smoke runs converge: the means are numbers, not dashes
    for row, count in zip(rows, converged):
        assert (row[4].strip() == "—") == (count == 0)  # a mean over converged runs only
    assert "means over the converged runs only" in result.output


# 7 ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sizes", [[3], [3, 4], [5, 6, 7, 8, 9, 10]])
def test_the_learning_curves_title_fits_inside_the_figure(sizes):
    data = pd.DataFrame([{"method": "e", "hosv": h, "number": n, "steps_ma": 10.0, "deadlock_rate_ma": 0.5}
                         for h in sizes for n in (1, 2)])
    fig = figures.learning_curves(data)
    fig.draw_without_rendering()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig.bbox.x1 and box.y1 <= fig.bbox.y1


# 8 ------------------------------------------------------------------------------------------------

def test_dry_run_outside_a_terminal_is_not_cut_at_80_columns(tmp_path):
    result = invoke("sweep", "--methods", "a,b,c,d,e", "--hosv", "5-10", "--seeds", "2", "--dry-run",
                    "--db", str(tmp_path / "x.db"), columns=None)
    assert result.exit_code == 0, result.output
    data = json.loads(invoke("sweep", "--methods", "a,b,c,d,e", "--hosv", "5-10", "--seeds", "2", "--dry-run",
                             "--db", str(tmp_path / "x.db"), "--format", "json").stdout)
    assert data["runs"] == 60 and data["to_compute"] == 60
    for planned in data["planned"]:
        assert planned["run_key"] in result.output and str(planned["seed"]) in result.output
    assert max(len(line) for line in result.output.splitlines()) > 80
    assert "…" not in result.output


def test_run_and_sweep_print_json_for_scripts(tmp_path):
    db = str(tmp_path / "j.db")
    run = json.loads(invoke("run", "--db", db, *TINY, "--format", "json").stdout)
    assert run["run_id"] == 1 and run["reused"] is False and run["iterations"] == 3 and run["hosv"] == 3
    sweep = invoke("sweep", "--methods", "c", "--hosv", "3", "--set", "convergence.max_iterations=2", "--db", db,
                   "--executor", "local", "--format", "json")
    data = json.loads(sweep.stdout)
    assert data["computed"] == 1 and data["points"][0]["values"] == {"learning.method": "c", "hosv": 3}
    assert data["points"][0]["runs"] == 1 and data["failed"] == []


# 9 ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv,expected", [
    (["run", "--no-store", "--set", "learning.methd=e"], "learning.methd: unknown key — did you mean 'learning.method'?"),
    (["run", "--no-store", "--set", "learning.clip=3"], "learning.clip: must be true or false, not 3"),
    (["run", "--no-store", "--set", "learning.clip=false"], "learning.clip = false needs learning.floor"),
    (["run", "--no-store", "--hosv", "five"], "error: --hosv: must be a whole number (see truss-des run --help)"),
    (["run", "--no-store", "--bogus"], "error: No such option: --bogus"),
])
def test_errors_have_no_pydantic_or_click_wording(argv, expected):
    result = invoke(*argv)
    assert result.exit_code == 2
    assert expected in result.output
    for wording in ("Value error", "Input should be", "Invalid value for", "╭", "Usage:"):
        assert wording not in result.output


def test_a_misspelt_key_in_a_config_file_gets_the_same_suggestion(tmp_path):
    (tmp_path / "c.toml").write_text("[convergence]\nmax_iteration = 3\n")
    result = invoke("run", "--no-store", "--config", str(tmp_path / "c.toml"))
    assert result.exit_code == 2 and "did you mean 'convergence.max_iterations'?" in result.output


def test_postgres_scheme_is_read_as_postgresql():
    assert Database.of("postgres://u@localhost/db").url.drivername == "postgresql+psycopg"
    assert Database.of("postgres+psycopg://u@localhost/db").url.drivername == "postgresql+psycopg"


# 10 -----------------------------------------------------------------------------------------------

def test_the_same_run_twice_reuses_the_stored_one_and_again_stores_a_second(tmp_path):
    db = str(tmp_path / "r.db")
    first = invoke("run", "--db", db, "-q", *TINY)
    second = invoke("run", "--db", db, "-q", *TINY)
    assert first.exit_code == second.exit_code == 0
    assert "is this run already" in second.output and "not computed again" in second.output
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM runs").fetchone() == (1,)
    again = json.loads(invoke("run", "--db", db, *TINY, "--again", "--format", "json").stdout)
    assert again["run_id"] == 2 and again["reused"] is False
    reused = json.loads(invoke("run", "--db", db, *TINY, "--format", "json").stdout)
    assert reused["reused"] is True and reused["run_id"] == 2
    assert {k: reused[k] for k in ("iterations", "fired_rules", "deadlocks_by_kind")} == \
        {k: again[k] for k in ("iterations", "fired_rules", "deadlocks_by_kind")}
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*), count(DISTINCT config_fingerprint) FROM runs").fetchone() == (2, 1)


def test_a_stored_run_with_less_trace_is_not_reused_for_a_full_one(tmp_path):
    db = str(tmp_path / "t.db")
    assert invoke("run", "--db", db, "-q", *TINY, "--trace", "outcomes").exit_code == 0
    full = invoke("run", "--db", db, "-q", *TINY)
    assert "is this run already" not in full.output
    assert "is this run already" in invoke("run", "--db", db, "-q", *TINY, "--trace", "iterations").output


# 11 -----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def listed_db(tmp_path_factory):
    db = tmp_path_factory.mktemp("runs") / "runs.db"
    with open_store(str(db)) as store:
        for method, hosv in (("c", 3), ("e", 3), ("e", 4)):
            execute(build_config({"hosv": hosv, "learning": {"method": method},
                                  "convergence": {"max_iterations": 2}}), store)
    return db


def test_runs_lists_the_stored_runs_newest_first_with_filters(listed_db):
    rows = json.loads(invoke("runs", "--db", str(listed_db), "--format", "json").stdout)
    assert [(r["id"], r["method"], r["hosv"]) for r in rows] == [(3, "e", 4), (2, "e", 3), (1, "c", 3)]
    assert rows[0]["learner"] == "profit-sharing" and rows[0]["iterations"] == 2 and rows[0]["converged"] is False
    only = json.loads(invoke("runs", "--db", str(listed_db), "--method", "e", "--hosv", "3", "-f", "json").stdout)
    assert [r["id"] for r in only] == [2]
    assert json.loads(invoke("runs", "--db", str(listed_db), "--status", "failed", "-f", "json").stdout) == []
    limited = invoke("runs", "--db", str(listed_db), "--limit", "1", "--format", "csv").output.splitlines()
    assert limited[0].startswith("id,status,method,learner,hosv,seed,converged,iterations") and len(limited) == 2
    table = invoke("runs", "--db", str(listed_db)).output
    assert "(3 runs)" in table and "profit-sharing" in table


def test_runs_filters_by_seed_convergence_and_configuration_fields_as_the_dashboard_does(listed_db):
    """One RunFilter behind both: --where FIELD=VALUE typed as written, --converged, --seed."""
    def ids(*args: str) -> list[int]:
        return [r["id"] for r in json.loads(invoke("runs", "--db", str(listed_db), *args, "-f", "json").stdout)]

    assert ids("--where", "learning.method=e") == [3, 2]
    assert ids("--where", "learning.method=e", "--where", "hosv=4") == [3]
    assert ids("--where", "convergence.max_iterations=2") == [3, 2, 1]
    assert ids("--where", "convergence.max_iterations=3") == []
    assert ids("--converged", "no") == [3, 2, 1] and ids("--converged", "yes") == []
    seed = json.loads(invoke("runs", "--db", str(listed_db), "-f", "json").stdout)[0]["seed"]
    assert 3 in ids("--seed", str(seed))
    from truss_des.db.runs import RunFilter, run_conditions
    from truss_des.ui.queries import RunFilters
    ui = RunFilters(method=("e",), hosv=(4,), converged="no", where=(("learning.G", "0.5"),), sort="seed", page=3)
    assert [str(c) for c in run_conditions(ui)] == [str(c) for c in run_conditions(
        RunFilter(method=("e",), hosv=(4,), converged="no", where=(("learning.G", "0.5"),)))]


def test_runs_refuses_bad_filters_and_a_missing_database(tmp_path, listed_db):
    assert invoke("runs", "--db", str(listed_db), "--status", "done").exit_code == 2
    assert invoke("runs", "--db", str(listed_db), "--limit", "0").exit_code == 2
    for bad, says in ((["--where", "learning.GG=1"], "'learning.GG' is not a configuration field"),
                      (["--where", "learning.G"], "a configuration filter is FIELD=VALUE"),
                      (["--converged", "maybe"], "--converged: must be one of yes, no, unknown")):
        result = invoke("runs", "--db", str(listed_db), *bad)
        assert result.exit_code == 2 and says in result.output and "Traceback" not in result.output
    missing = invoke("runs", "--db", str(tmp_path / "none.db"))
    assert missing.exit_code == 3 and not (tmp_path / "none.db").exists()
