"""Effects of readings on the claims, from hand-made verdict tables whose answer is known."""

from __future__ import annotations

import itertools

import pandas as pd

from truss_des.report.claims import NOT_REPRODUCED, PARTLY, REPRODUCED
from truss_des.report.effects import NOT_TESTED, interactions, main_effects, value_order

READINGS = ("x", "y", "z")
VALUES = {"x": ("a", "b"), "y": ("c", "d"), "z": ("uniform", "stay")}


def factorial(**outcomes) -> pd.DataFrame:
    """All 8 configurations; each outcome column is a function of the row's reading values."""
    rows = []
    for x, y, z in itertools.product(*(VALUES[r] for r in READINGS)):
        row = {"x": x, "y": y, "z": z}
        row.update({name: rule(row) for name, rule in outcomes.items()})
        rows.append(row)
    return pd.DataFrame(rows)


def effect(table: pd.DataFrame, reading: str, outcome: str) -> dict:
    found = table[(table["reading"] == reading) & (table["outcome"] == outcome)]
    return found.iloc[0].to_dict()


def pair(table: pd.DataFrame, reading: str, other: str, outcome: str) -> dict:
    found = table[(table["reading"] == reading) & (table["other"] == other) & (table["outcome"] == outcome)]
    return found.iloc[0].to_dict()


def has(row: dict, **expected) -> bool:
    return {k: row[k] for k in expected} == expected


def test_a_claim_decided_by_one_reading_flips_in_every_pair_of_that_reading_and_no_other():
    frame = factorial(c1=lambda r: REPRODUCED if r["z"] == "stay" else NOT_REPRODUCED)
    table = main_effects(frame, READINGS, ["c1"], VALUES)
    assert effect(table, "z", "c1") == {"reading": "z", "values": "uniform / stay", "outcome": "c1", "pairs": 4,
                                         "flips": 4, "up": 4, "down": 0}
    assert effect(table, "x", "c1")["flips"] == 0 and effect(table, "y", "c1")["flips"] == 0
    pairs = interactions(frame, READINGS, ["c1"], VALUES)
    assert pairs["interacting"].sum() == 0 and pairs["joint_only"].sum() == 0
    assert set(pairs["squares"]) == {2}


def test_a_claim_that_needs_two_readings_at_once_is_a_joint_only_interaction():
    frame = factorial(c2=lambda r: REPRODUCED if (r["x"], r["y"]) == ("b", "d") else NOT_REPRODUCED)
    main = main_effects(frame, READINGS, ["c2"], VALUES)
    assert effect(main, "x", "c2")["flips"] == 2 and effect(main, "x", "c2")["pairs"] == 4  # only where y = d
    pairs = interactions(frame, READINGS, ["c2"], VALUES)
    xy = pair(pairs, "x", "y", "c2")
    assert (xy["squares"], xy["interacting"], xy["joint_only"], xy["joint_at"]) == (2, 2, 2, "x=b, y=d")
    assert pair(pairs, "x", "z", "c2")["joint_only"] == 0 and pair(pairs, "y", "z", "c2")["joint_only"] == 0


def test_additive_effects_do_not_interact_and_opposite_ones_do_not_count_as_joint_only():
    rank = (NOT_REPRODUCED, PARTLY, REPRODUCED)
    additive = factorial(c3=lambda r: rank[(r["x"] == "b") + (r["y"] == "d")])
    pairs = interactions(additive, READINGS, ["c3"], VALUES)
    assert pair(pairs, "x", "y", "c3")["interacting"] == 0
    # x helps only where y = c, and y hurts only where x = b: two corners each way, contrast -2, not joint-only
    crossed = factorial(c4=lambda r: REPRODUCED if (r["x"] == "b") != (r["y"] == "d") else NOT_REPRODUCED)
    xy = pair(interactions(crossed, READINGS, ["c4"], VALUES), "x", "y", "c4")
    assert (xy["interacting"], xy["joint_only"]) == (2, 0)
    main = main_effects(crossed, READINGS, ["c4"], VALUES)
    assert has(effect(main, "x", "c4"), flips=4, up=2, down=2)


def test_not_tested_configurations_take_part_in_no_pair_and_no_square():
    frame = factorial(c1=lambda r: NOT_TESTED if r["x"] == "a" else REPRODUCED if r["z"] == "stay" else PARTLY)
    main = main_effects(frame, READINGS, ["c1"], VALUES)
    assert effect(main, "x", "c1")["pairs"] == 0
    assert has(effect(main, "z", "c1"), pairs=2, flips=2, up=2)
    pairs = interactions(frame, READINGS, ["c1"], VALUES)
    assert pair(pairs, "x", "y", "c1")["squares"] == 0 and pair(pairs, "y", "z", "c1")["squares"] == 1


def test_a_missing_configuration_leaves_its_pairs_out_and_values_keep_the_sweep_order():
    frame = factorial(c1=lambda r: REPRODUCED).iloc[1:]
    assert effect(main_effects(frame, READINGS, ["c1"], VALUES), "z", "c1")["pairs"] == 3
    assert value_order(frame, ["z"], {"z": ["stay", "uniform"]}) == {"z": ["stay", "uniform"]}
    assert value_order(frame, ["z"]) == {"z": ["stay", "uniform"]}  # unlisted: sorted
    assert value_order(frame, ["z"], {"z": ["uniform", "never"]}) == {"z": ["uniform", "stay"]}
