"""Committed results name the model revision they were computed at, and it is the current one.

Every directory under ``results/`` is the output of a sweep plus a report; its README says at which model
revision its runs were made ("model revision N"). When a change to the simulation bumps
``truss_des.config.MODEL_REVISION``, these results describe a model that no longer exists: this test fails
until they are regenerated (or the README says plainly that they are stale and why that is acceptable,
which then has to be written as "stale at model revision N", and this test is changed on purpose).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from truss_des.config import MODEL_REVISION

RESULTS = Path(__file__).resolve().parents[1] / "results"
DIRECTORIES = sorted(p for p in RESULTS.iterdir() if p.is_dir())


def test_there_are_committed_results():
    assert {p.name for p in DIRECTORIES} >= {"paper", "sensitivity"}


@pytest.mark.parametrize("directory", DIRECTORIES, ids=lambda p: p.name)
def test_each_results_directory_names_the_current_model_revision(directory):
    readme = directory / "README.md"
    assert readme.is_file(), f"{directory.name}/ has no README.md saying how and at which revision it was made"
    revisions = {int(n) for n in re.findall(r"model revision (\d+)", readme.read_text(encoding="utf-8"))}
    assert revisions, f"{directory.name}/README.md names no model revision"
    assert revisions == {MODEL_REVISION}, (
        f"{directory.name}/ was computed at model revision {sorted(revisions)}, the model is at {MODEL_REVISION}: "
        "regenerate it (its README gives the commands)")
