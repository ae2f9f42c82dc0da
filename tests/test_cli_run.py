"""`truss-des run` through Typer's CliRunner: a run prints its summary; bad input exits 2 cleanly."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import Config, load_config
from truss_des.sim.learner import learn

SMALL = ["--set", "convergence.max_iterations=8"]


def invoke(*args: str):
    return CliRunner().invoke(app, ["run", "--no-store", "--quiet", *args], env={"COLUMNS": "200"})


def cell(output: str, label: str) -> str:
    """The value next to ``label`` in the printed summary table."""
    for line in output.splitlines():
        parts = [part.strip() for part in line.replace("|", "│").split("│")]
        if label in parts:
            return parts[parts.index(label) + 1]
    raise AssertionError(f"no row {label!r} in:\n{output}")


def test_run_without_storage_prints_the_summary_of_the_library_run():
    """`run --no-store` exits 0 and prints the same iterations, deadlock kinds and fired rules as learn()."""
    result = invoke("--method", "c", "--hosv", "6", "--seed", "2", *SMALL)
    assert result.exit_code == 0, result.output
    records, summary = learn(load_config(None, {"learning.method": "c", "hosv": 6, "seed": 2},
                                         ["convergence.max_iterations=8"]))
    assert cell(result.output, "iterations") == str(summary.iterations)
    assert cell(result.output, "converged").startswith("yes" if summary.converged else "no")
    assert cell(result.output, "fired rules") == str(sum(r.fired_count for r in records))
    kinds = ", ".join(f"({k}) {v}" for k, v in summary.deadlocks_by_kind.items()) or "none"
    assert cell(result.output, "deadlocks by kind") == kinds
    assert cell(result.output, "completed iterations") == str(summary.completed_iterations)
    assert "wall time" in result.output


def test_run_reports_convergence_and_the_learned_steps(tmp_path, roles):
    """A run that converges prints 'yes', the convergence iteration count and the learned plan's steps."""
    rules = tmp_path / "builder.toml"
    connector = tmp_path / "connector.toml"
    for path, role in ((rules, roles["builder"]), (connector, roles["connector"])):
        path.write_text("".join(f'[[rules]]\ncondition = "{r.condition_text}"\naction = {r.action}\n\n'
                                for r in role.rules), encoding="utf-8")
    config = tmp_path / "run.toml"
    config.write_text(f"hosv = 3\n[truss]\ntriangles = 1\n[convergence]\nwindow = 3\n"
                      f"[rules]\nrule_set = '{rules.as_posix()}'\nper_hosv = {{ 2 = '{connector.as_posix()}' }}\n",
                      encoding="utf-8")
    result = invoke("--config", str(config))
    assert result.exit_code == 0, result.output
    assert cell(result.output, "converged") == "yes"
    assert cell(result.output, "iterations") == "3"
    assert cell(result.output, "steps of the learned plan") == "8"  # the hand timeline of test_sim_scripted


def test_progress_mode_also_succeeds():
    """Without --quiet the run shows progress and still ends with the summary."""
    result = CliRunner().invoke(app, ["run", "--no-store", "--hosv", "5", *SMALL])
    assert result.exit_code == 0, result.output
    assert "learning run" in result.output


def test_help_lists_every_configuration_field_with_its_default():
    """`run --help` names every configuration field with its default value."""
    result = CliRunner().invoke(app, ["run", "--help"], env={"COLUMNS": "250"})
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for section, info in Config.model_fields.items():
        annotation = info.annotation
        fields = getattr(annotation, "model_fields", None)
        names = [f"{section}.{name}" for name in fields] if fields else [section]
        for name in names:
            assert f"{name} = " in text, name
    assert "learning.G = 0.5" in text and "Allowed: 0 < G < 1" in text


BAD_INPUTS = [
    (["--method", "z"], "learning.method"),
    (["--method", "E"], "learning.method"),
    (["--hosv", "0"], "hosv"),
    (["--hosv", "-3"], "hosv"),
    (["--set", "hosv=-1"], "hosv"),
    (["--set", "learning.G=1"], "learning.G"),
    (["--set", "learning.G=0"], "learning.G"),
    (["--set", "learning.G=1.5"], "learning.G"),
    (["--set", "learning.R=0"], "learning.R"),
    (["--set", "learning.R=-2"], "learning.R"),
    (["--set", "learning.R=nan"], "learning.R"),
    (["--set", "learning.Gamma=0.3"], "learning.Gamma"),
    (["--set", "no_equals_sign"], "KEY=VALUE"),
]


@pytest.mark.parametrize(("args", "field"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_flags_exit_2_naming_the_field_without_traceback(args, field):
    """An invalid flag value exits with code 2 and an error naming the field, and no traceback."""
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)
    assert "error:" in result.output and field in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"hosv = 5\ncolour = 'red'\n", "colour: unknown key"),
        (b"[learning]\nG = 2.0\n", "learning.G"),
        (b"[learning]\nmethod = 'q'\n", "learning.method"),
        (b"hosv = = 5\n", "not valid TOML"),
        (b"[learning\nG = 0.5\n", "not valid TOML"),
        ('[learning]\nmethod = "é"\n'.encode("latin-1"), "not UTF-8"),
    ],
    ids=["unknown key", "G out of range", "unknown method", "malformed", "unclosed table", "latin-1"],
)
def test_bad_config_files_exit_2_with_a_clear_message(tmp_path, content, expected):
    """A config file with an unknown key, a bad value, bad TOML or bad encoding exits 2 with a clear message."""
    path = tmp_path / "run.toml"
    path.write_bytes(content)
    result = invoke("--config", str(path))
    assert result.exit_code == 2, result.output
    assert expected in result.output
    assert "Traceback" not in result.output


def test_missing_config_file_exits_2_naming_the_file(tmp_path):
    """A --config path that does not exist exits 2 and says which file is missing."""
    result = invoke("--config", str(tmp_path / "nowhere.toml"))
    assert result.exit_code == 2
    assert "not found" in result.output and "nowhere.toml" in result.output
    assert "Traceback" not in result.output


def test_flags_override_the_config_file(tmp_path):
    """--hosv given on the command line wins over hosv in the file (the invalid file value is never used)."""
    path = tmp_path / "run.toml"
    path.write_text("hosv = 0\n", encoding="utf-8")
    result = invoke("--config", str(path), "--hosv", "5", *SMALL)
    assert result.exit_code == 0, result.output
