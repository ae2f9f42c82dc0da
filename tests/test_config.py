"""Configuration validation: every invalid input is a ConfigError whose message names the field."""

from __future__ import annotations

import pytest

from truss_des.config import ConfigError, Config, build_config, load_config, parse_override
from truss_des.sim.rules import load_rule_set


def error_of(data: dict) -> str:
    with pytest.raises(ConfigError) as caught:
        build_config(data)
    return str(caught.value)


def test_defaults_are_the_papers_parameters():
    """The default configuration is valid and uses R = 1, G = 0.5, 13 beams and initial strength 0.5."""
    config = build_config({})
    assert (config.learning.R, config.learning.G, config.learning.initial_strength) == (1.0, 0.5, 0.5)
    assert 2 * config.truss.triangles + 1 == 13
    assert 5 <= config.hosv <= 10


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"hosv": 0}, "hosv"),
        ({"hosv": -3}, "hosv"),
        ({"learning": {"G": 0}}, "learning.G"),
        ({"learning": {"G": 1}}, "learning.G"),
        ({"learning": {"G": 1.5}}, "learning.G"),
        ({"learning": {"G": -0.5}}, "learning.G"),
        ({"learning": {"R": 0}}, "learning.R"),
        ({"learning": {"R": -1}}, "learning.R"),
        ({"learning": {"method": "f"}}, "learning.method"),
        ({"learning": {"initial_strength": 1.5}}, "learning.initial_strength"),
        ({"learning": {"half": "round"}}, "learning.half"),
        ({"learning": {"zero_strength": "random"}}, "learning.zero_strength"),
        ({"rules": {"firing": "sometimes"}}, "rules.firing"),
        ({"truss": {"triangles": 0}}, "truss.triangles"),
        ({"space": {"bay_capacity": 0}}, "space.bay_capacity"),
        ({"iteration": {"deadlock_period": 0}}, "iteration.deadlock_period"),
        ({"convergence": {"max_iterations": 0}}, "convergence.max_iterations"),
        ({"convergence": {"tolerance": 2}}, "convergence.tolerance"),
        ({"seed": -1}, "seed"),
    ],
)
def test_out_of_range_values_name_the_field_and_the_allowed_range(data, field):
    """A value outside its allowed range is rejected with the dotted field name in the message."""
    message = error_of(data)
    assert f"{field}:" in message
    assert "Allowed" in message or "allowed" in message or "must be" in message


def test_g_and_r_errors_state_the_allowed_range():
    """The G and R messages spell out the open interval 0 < G < 1 and R > 0."""
    assert "0 < G < 1" in error_of({"learning": {"G": 1}})
    assert "0 < R" in error_of({"learning": {"R": 0}})


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"bogus": 1}, "bogus"),
        ({"learning": {"Gamma": 0.1}}, "learning.Gamma"),
        ({"space": {"speed": 2}}, "space.speed"),
    ],
)
def test_unknown_keys_are_rejected_by_name(data, field):
    """A key the configuration does not know is an error naming it, with the allowed keys listed."""
    message = error_of(data)
    assert f"{field}: unknown key" in message
    assert "allowed keys here" in message


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"hosv": "five"}, "hosv"),
        ({"hosv": 5.5}, "hosv"),
        ({"hosv": True}, "hosv"),
        ({"seed": 1.25}, "seed"),
        ({"learning": {"G": "half"}}, "learning.G"),
        ({"learning": {"R": [1]}}, "learning.R"),
        ({"learning": {"method": 3}}, "learning.method"),
        ({"learning": {"clip": 2}}, "learning.clip"),
        ({"truss": {"triangles": 2.5}}, "truss.triangles"),
        ({"truss": 6}, "truss"),
        ({"rules": {"per_hosv": {"zero": "paper"}}}, "rules.per_hosv"),
    ],
)
def test_wrong_types_name_the_field(data, field):
    """A value of the wrong type is an error naming the field."""
    assert f"{field}" in error_of(data)


@pytest.mark.parametrize(
    "data",
    [
        {"truss": {"triangles": True}},
        {"space": {"bay_capacity": True}},
        {"iteration": {"deadlock_period": True}},
        {"iteration": {"max_steps": True}},
        {"convergence": {"max_iterations": True}},
        {"convergence": {"tolerance": True}},
        {"learning": {"R": True}},
        {"learning": {"initial_strength": False}},
    ],
    ids=lambda data: ".".join([*data, *next(iter(data.values()))]),
)
def test_booleans_are_not_accepted_as_numbers(data):
    """`true`/`false` for a numeric field is a type error, not silently 1 or 0.

    Every value here is in range once coerced (one triangle, a deadlock period of 1 step, R = 1.0,
    initial strength 0), so only a type check can reject it.
    """
    section, values = next(iter(data.items()))
    field = f"{section}.{next(iter(values))}"
    assert field in error_of(data)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("field", ["G", "R", "initial_strength"])
def test_non_finite_numbers_are_rejected(field, value):
    """NaN and infinities are rejected for every float field, by name."""
    assert f"learning.{field}:" in error_of({"learning": {field: value}})


def test_non_finite_tolerance_is_rejected_from_toml(tmp_path):
    """TOML's nan and inf literals reach validation and are rejected by name."""
    path = tmp_path / "run.toml"
    path.write_text("[convergence]\ntolerance = nan\n[learning]\nG = inf\n", encoding="utf-8")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert "convergence.tolerance:" in str(caught.value) and "learning.G:" in str(caught.value)


def test_every_bad_field_is_reported_at_once():
    """Several invalid fields are all named in one error."""
    message = error_of({"hosv": 0, "learning": {"G": 2, "R": -1}})
    assert all(name in message for name in ("hosv:", "learning.G:", "learning.R:"))


# --- files -----------------------------------------------------------------------------------------


def test_toml_file_is_loaded_and_flags_override_it(tmp_path):
    """Values come from the TOML file, and a dotted override or --set wins over the file."""
    path = tmp_path / "run.toml"
    path.write_text('hosv = 7\nseed = 3\n[learning]\nmethod = "c"\nG = 0.25\n', encoding="utf-8")
    config = load_config(path, {"hosv": 9, "seed": None}, ["learning.G=0.75"])
    assert (config.hosv, config.seed, config.learning.method, config.learning.G) == (9, 3, "c", 0.75)


def test_malformed_toml_is_a_config_error_naming_the_file(tmp_path):
    """A file that is not valid TOML gives a ConfigError naming the file, not a TOMLDecodeError."""
    path = tmp_path / "broken.toml"
    path.write_text("hosv = = 3\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="broken.toml is not valid TOML"):
        load_config(path)


def test_non_utf8_toml_is_a_config_error(tmp_path):
    """A file in another encoding is rejected with a message saying TOML must be UTF-8."""
    path = tmp_path / "latin1.toml"
    path.write_bytes('[learning]\nmethod = "é"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(path)


def test_missing_file_is_a_config_error(tmp_path):
    """A configuration path that does not exist gives a ConfigError naming it."""
    path = tmp_path / "absent.toml"
    with pytest.raises(ConfigError, match="not found.*absent.toml"):
        load_config(path)


def test_directory_instead_of_file_is_a_config_error(tmp_path):
    """A directory given as configuration file is a ConfigError, not an IsADirectoryError."""
    with pytest.raises(ConfigError, match="directory"):
        load_config(tmp_path)


def test_invalid_value_in_file_names_the_field(tmp_path):
    """A TOML file with G outside (0, 1) is rejected naming learning.G."""
    path = tmp_path / "run.toml"
    path.write_text("[learning]\nG = 1.0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="learning.G"):
        load_config(path)


# --- --set parsing ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "path", "value"),
    [
        ("learning.G=0.25", ["learning", "G"], 0.25),
        ("hosv=7", ["hosv"], 7),
        ("learning.method=e", ["learning", "method"], "e"),
        ('learning.method="c"', ["learning", "method"], "c"),
        ("learning.clip=false", ["learning", "clip"], False),
        (" convergence.window = 3 ", ["convergence", "window"], 3),
        ("rules.rule_set=my rules.toml", ["rules", "rule_set"], "my rules.toml"),
    ],
)
def test_set_values_parse_as_toml_with_bare_words_as_strings(text, path, value):
    """KEY=VALUE splits on the first '=', the key on dots, and the value parses as TOML (else a string)."""
    assert parse_override(text) == (path, value)


@pytest.mark.parametrize(("text", "match"), [("hosv", "KEY=VALUE"), ("=3", "empty key"),
                                             ("learning..G=1", "empty key")])
def test_malformed_set_is_a_config_error(text, match):
    """A --set without '=' or with an empty key part is a ConfigError."""
    with pytest.raises(ConfigError, match=match):
        parse_override(text)


@pytest.mark.parametrize(
    ("sets", "field"),
    [
        (["learning.G=1.5"], "learning.G"),
        (["learning.R=0"], "learning.R"),
        (["hosv=0"], "hosv"),
        (["learning.Gamma=0.1"], "learning.Gamma"),
        (["learning.G=nan"], "learning.G"),
        (["learning.R=inf"], "learning.R"),
        (["hosv=many"], "hosv"),
    ],
)
def test_invalid_set_values_name_the_field(sets, field):
    """An invalid value or unknown key given with --set is rejected by its dotted name."""
    with pytest.raises(ConfigError) as caught:
        load_config(None, None, sets)
    assert f"{field}:" in str(caught.value)


def test_set_into_a_value_instead_of_a_section_is_a_config_error():
    """--set hosv.x=1 (hosv is a value, not a section) is a ConfigError naming hosv."""
    with pytest.raises(ConfigError, match="hosv is a value"):
        load_config(None, None, ["hosv=5", "hosv.x=1"])


# --- fingerprint -----------------------------------------------------------------------------------


def test_fingerprint_identifies_the_configuration():
    """Equal configurations share a fingerprint; changing any field changes it."""
    base = build_config({"hosv": 6})
    assert base.fingerprint() == Config.model_validate(base.to_dict()).fingerprint()
    assert base.fingerprint() != build_config({"hosv": 6, "learning": {"G": 0.25}}).fingerprint()
    assert base.fingerprint() != build_config({"hosv": 6, "seed": 1}).fingerprint()


# --- rule files ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[[rules]]\ncondition = "0 0 1 #"\naction = 4\n', "rule 1: action 4"),
        ('[[rules]]\ncondition = "0 0 1"\naction = 1\n', "needs 4 fields"),
        ('[[rules]]\ncondition = "0 5 1 #"\naction = 1\n', "location '5'"),
        ('[[rules]]\ncondition = "0 0 1 #"\naction = 1\nstrength = 1.5\n', "strength 1.5"),
        ('[[rules]]\ncondition = "0 0 1 #"\naction = 1\nweight = 1\n', "rule 1"),
        ('name = "x"\n', "non-empty \\[\\[rules\\]\\]"),
        ('color = "red"\n[[rules]]\ncondition = "# # # #"\naction = 0\n', "unknown keys"),
    ],
)
def test_bad_rule_files_are_config_errors_naming_the_rule(tmp_path, text, match):
    """A rule file with a bad rule is rejected naming the rule number and the bad field."""
    path = tmp_path / "rules.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=match):
        load_rule_set(str(path))


def test_unknown_rule_set_name_is_a_config_error():
    """A rule set that is neither built in nor a file names rules.rule_set and the built-ins."""
    with pytest.raises(ConfigError, match="rules.rule_set.*paper"):
        load_rule_set("no-such-rules")


def test_unset_deadlock_period_is_two_round_trips_to_the_farthest_bay():
    """Without iteration.deadlock_period the period is 4 x the farthest bay's distance; a set value wins."""
    # 6 triangles: 8 bays, the last at cell jem_distance + 7 * bay_spacing = 2 + 7 = 9 -> 36 steps
    assert build_config({}).deadlock_period == 36
    assert build_config({"truss": {"triangles": 1}, "space": {"jem_distance": 3, "bay_spacing": 2}}
                        ).deadlock_period == 4 * (3 + 2 * 2)
    assert build_config({"iteration": {"deadlock_period": 7}}).deadlock_period == 7
