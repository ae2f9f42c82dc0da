"""Sweep specifications: expansion, seeds, keys and validation — no database involved."""

from __future__ import annotations

import numpy as np
import pytest

from truss_des.config import ConfigError
from truss_des.sweep.grid import build_spec, expand, load_preset, parse_grid_option, parse_values
from truss_des.sweep.keys import run_key
from truss_des.sweep.seeds import replicate_seed


def spec(**grid):
    return build_spec({"seeds": 2, "grid": grid})


def test_the_grid_expands_to_the_product_times_the_replicates():
    runs = expand(spec(**{"learning.method": ["c", "e"], "hosv": [3, 4, 5]}))
    assert len(runs) == 2 * 3 * 2
    assert {(r.config.method, r.config.hosv, r.replicate) for r in runs} == {
        (m, h, s) for m in "ce" for h in (3, 4, 5) for s in (0, 1)}


def test_nested_and_dotted_grid_keys_are_the_same_entry():
    dotted = build_spec({"grid": {"learning.G": [0.25, 0.5]}})
    nested = build_spec({"grid": {"learning": {"G": [0.25, 0.5]}}})
    assert [r.key for r in expand(dotted)] == [r.key for r in expand(nested)]


def test_any_field_can_be_swept_and_the_base_configuration_applies_to_every_run():
    runs = expand(build_spec({"convergence": {"max_iterations": 7},
                              "grid": {"iteration.deadlock_period": [10, 30], "space.bay_capacity": [2, 3]}}))
    assert {(r.config.iteration.deadlock_period, r.config.space.bay_capacity) for r in runs} == {
        (10, 2), (10, 3), (30, 2), (30, 3)}
    assert all(r.config.convergence.max_iterations == 7 for r in runs)


def test_a_replicate_shares_its_seed_across_methods_and_team_sizes():
    runs = expand(build_spec({"seeds": 3, "grid": {"learning.method": ["a", "e"], "hosv": [5, 10]}}))
    by_replicate: dict[int, set[int]] = {}
    for run in runs:
        by_replicate.setdefault(run.replicate, set()).add(run.config.seed)
    assert all(len(seeds) == 1 for seeds in by_replicate.values())
    assert len({next(iter(s)) for s in by_replicate.values()}) == 3


def test_replicate_seeds_come_from_seedsequence_spawn_of_the_root_seed():
    children = np.random.SeedSequence(42).spawn(4)
    for index, child in enumerate(children):
        assert replicate_seed(42, index) == int(child.generate_state(1, dtype=np.uint64)[0]) >> 1
    assert replicate_seed(42, 0) != replicate_seed(43, 0)
    assert 0 <= replicate_seed(2**63 - 1, 99_999) <= 2**63 - 1


def test_the_run_key_is_the_fingerprint_of_the_resolved_configuration():
    runs = expand(spec(hosv=[3, 4]))
    assert all(run.key == run.config.fingerprint() == run_key(run.config) for run in runs)
    assert len({run.key for run in runs}) == len(runs)


def test_changing_the_grid_adds_runs_and_keeps_the_keys_of_the_old_points():
    small = {r.key for r in expand(spec(hosv=[3, 4]))}
    large = {r.key for r in expand(spec(hosv=[3, 4, 5]))}
    assert small < large and len(large - small) == 2


def test_expansion_is_the_same_every_time():
    assert [r.key for r in expand(load_preset_spec("paper"))] == [r.key for r in expand(load_preset_spec("paper"))]


def load_preset_spec(name):
    return build_spec(load_preset(name))


def test_the_paper_preset_is_five_methods_by_six_team_sizes_by_five_seeds_with_r1_g05():
    runs = expand(load_preset_spec("paper"))
    assert len(runs) == 150
    assert {r.config.method for r in runs} == set("abcde")
    assert {r.config.hosv for r in runs} == set(range(5, 11))
    assert {r.replicate for r in runs} == set(range(5))
    assert all(r.config.learning.R == 1 and r.config.learning.G == 0.5 and r.config.truss.triangles == 6
               for r in runs)


def test_the_smoke_preset_is_tiny():
    """At most 10 runs of at most 60 iterations on a 5-beam truss: seconds on one core."""
    runs = expand(load_preset_spec("smoke"))
    assert len(runs) <= 10
    assert all(r.config.convergence.max_iterations <= 60 and r.config.truss.triangles <= 2 for r in runs)


def test_command_line_additions_win_over_the_file():
    data = {"seeds": 5, "grid": {"hosv": [5, 6]}}
    built = build_spec(data, grid={"hosv": [3]}, sets=["learning.G=0.25"], seeds=1, root_seed=9, name="x")
    assert built.grid == {"hosv": (3,)} and built.seeds == 1 and built.root_seed == 9 and built.name == "x"
    assert built.base["learning"]["G"] == 0.25


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"grid": {"hosv": []}}, "hosv is an empty list"),
        ({"grid": {"learning.methd": ["a"]}}, "unknown parameter 'learning.methd' — did you mean 'learning.method'"),
        ({"grid": {"colour": ["red"]}}, "unknown parameter 'colour'"),
        ({"grid": {"learning.method": ["a", "z"]}}, "learning.method"),
        ({"grid": {"learning": ["x"]}}, "is a section, not a field"),
        ({"grid": {"hosv": 5}}, "must be a list"),
        ({"grid": {"hosv": [5, 5]}}, "lists 5 twice"),
        ({"grid": {"learning.G": [0.5, 1.5]}}, "learning.G"),
        ({"grid": {"seed": [1, 2]}}, "'seed' cannot be varied"),
        ({"grid": {"hosv": [0]}}, "hosv"),
        ({"seeds": 0}, "seeds"),
        ({"seeds": 1.5}, "seeds"),
        ({"root_seed": -1}, "root_seed"),
        ({"seed": 3}, "seed"),
        ({"colour": "red"}, "colour: unknown key"),
        ({"grid": "hosv"}, "grid: must be a table"),
    ],
)
def test_bad_sweeps_are_refused_with_a_message_naming_the_field(data, message):
    with pytest.raises(ConfigError, match=None) as caught:
        build_spec(data)
    assert message in str(caught.value)


def test_an_unknown_method_names_the_allowed_methods():
    with pytest.raises(ConfigError) as caught:
        build_spec({"grid": {"learning.method": ["q"]}})
    text = str(caught.value)
    assert "learning.method" in text and "'q'" in text and "'e'" in text


def test_a_section_is_not_a_parameter():
    with pytest.raises(ConfigError, match="is a section"):
        build_spec({"grid": {"learning": {"G": [0.5]}, "space": []}})


def test_value_lists_on_the_command_line():
    assert parse_values("5-10") == [5, 6, 7, 8, 9, 10]
    assert parse_values("5-7,9") == [5, 6, 7, 9]
    assert parse_values("a,b,c") == ["a", "b", "c"]
    assert parse_values("0.25, 0.5") == [0.25, 0.5]
    assert parse_grid_option("learning.G=0.25,0.5") == ("learning.G", [0.25, 0.5])
    with pytest.raises(ConfigError):
        parse_values("5,,6")
    with pytest.raises(ConfigError, match="backwards"):
        parse_values("10-5")
    with pytest.raises(ConfigError):
        parse_grid_option("hosv")
