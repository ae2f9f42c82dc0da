"""``[[grid.cases]]``: grid axes whose values are combinations of fields — expansion, keys, validation."""

from __future__ import annotations

from truss_des.config import tomllib  # tomli on Python 3.10

import pytest

from truss_des.config import ConfigError
from truss_des.sweep.grid import build_spec, expand
from truss_des.sweep.sweep import Plan, summary_rows

CASES_TOML = """
name = "cases"
seeds = 2
[grid]
hosv = [3, 4]
[[grid.cases]]
"learning.method" = ["c", "e"]
"learning.sequence" = ["all", "choices"]
[[grid.cases]]
"learning.method" = ["a"]
[grid.cases.learning]
G = [0.25]
"""


def cases_spec(**changes):
    data = tomllib.loads(CASES_TOML)
    data.update(changes)
    return build_spec(data)


def test_cases_are_one_axis_whose_values_are_the_union_of_each_cases_product():
    spec = cases_spec()
    runs = expand(spec)
    assert spec.size == len(runs) == (2 * 2 + 1) * 2 * 2
    combos = {(r.config.method, r.config.learning.sequence, r.config.learning.G) for r in runs}
    assert combos == {("c", "all", 0.5), ("c", "choices", 0.5), ("e", "all", 0.5), ("e", "choices", 0.5),
                      ("a", "all", 0.25)}  # a field a case does not name keeps its base value
    assert {r.config.hosv for r in runs} == {3, 4}
    assert spec.fields == ("learning.method", "learning.sequence", "learning.G", "hosv")


def test_a_case_point_names_only_its_own_fields_and_values_fills_the_others():
    runs = expand(cases_spec())
    last = runs[-1]
    assert last.point == {"learning.method": "a", "learning.G": 0.25, "hosv": 4}
    assert last.values(("learning.method", "learning.sequence", "hosv")) == ("a", "—", 4)
    assert "learning.G=0.25" in last.label()


def test_cases_give_the_same_runs_and_keys_as_the_equivalent_plain_grid():
    plain = build_spec({"seeds": 2, "grid": {"learning.method": ["c", "e"], "learning.sequence": ["all", "choices"],
                                             "hosv": [3, 4]}})
    cased = build_spec({"seeds": 2, "grid": {"hosv": [3, 4], "cases": [
        {"learning.method": ["c", "e"], "learning.sequence": ["all", "choices"]}]}})
    assert sorted(r.key for r in expand(plain)) == sorted(r.key for r in expand(cased))
    assert {r.key: r.config.seed for r in expand(plain)} == {r.key: r.config.seed for r in expand(cased)}


def test_a_sweep_without_cases_keeps_its_stored_form():
    spec = build_spec({"seeds": 2, "grid": {"hosv": [3, 4]}})
    assert spec.cases == () and "cases" not in spec.to_dict() and spec.fields == ("hosv",)
    assert cases_spec().to_dict()["cases"] == [
        {"learning.method": ["c", "e"], "learning.sequence": ["all", "choices"]},
        {"learning.method": ["a"], "learning.G": [0.25]}]


def test_the_summary_rows_have_one_column_per_field_with_a_dash_where_a_case_leaves_the_base():
    spec = cases_spec(seeds=1)
    rows = summary_rows(Plan(spec, expand(spec), frozenset()), {})
    assert len(rows) == 10 and all(len(row) == len(spec.fields) + 5 for row in rows)
    assert rows[-1][:4] == ("a", "—", 0.25, 4)


@pytest.mark.parametrize(
    ("cases", "message"),
    [
        ({"hosv": [3]}, "grid.cases: must be a non-empty array of tables"),
        ([], "grid.cases: must be a non-empty array of tables"),
        ([{}], "[[grid.cases]] #1: an empty case"),
        ([{"learning.method": ["a"]}, {"learning.methd": ["e"]}],
         "[[grid.cases]] #2: unknown parameter 'learning.methd' — did you mean 'learning.method'"),
        ([{"learning.method": "a"}], "[[grid.cases]] #1: learning.method must be a list of values (got 'a'); "
                                     "write ['a'] for a single value"),
        ([{"learning.method": []}], "[[grid.cases]] #1: learning.method is an empty list"),
        ([{"learning.method": ["a", "a"]}], "[[grid.cases]] #1: learning.method lists 'a' twice"),
        ([{"learning.method": ["z"]}], "grid point learning.method='z'"),
        ([{"hosv": [5]}], "[[grid.cases]] #1: hosv is also varied in [grid]"),
        ([{"learning.method": ["a", "e"]}, {"learning.method": ["e"]}],
         "[[grid.cases]] #2: the point learning.method='e' is already given by [[grid.cases]] #1"),
        ([{"learning": ["x"]}], "[[grid.cases]] #1: 'learning' is a section"),
        ([{"seed": [1]}], "'seed' cannot be varied"),
    ],
)
def test_bad_cases_are_refused_with_a_message_naming_the_case_and_the_field(cases, message):
    with pytest.raises(ConfigError) as caught:
        build_spec({"grid": {"hosv": [3], "cases": cases}})
    assert message in str(caught.value)


def test_a_command_line_grid_entry_for_a_field_a_case_varies_is_refused():
    with pytest.raises(ConfigError, match="learning.method is also varied in"):
        build_spec(tomllib.loads(CASES_TOML), grid={"learning.method": ["b"]})


def test_too_many_runs_counts_the_cases():
    cases = [{"hosv": list(range(1, 101)), "learning.G": [i / 1000 for i in range(1, 101)]}]
    with pytest.raises(ConfigError, match="more than the limit"):
        build_spec({"seeds": 101, "grid": {"cases": cases}})
