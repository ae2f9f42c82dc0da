"""The dashboard's pure parts, without a database: filter parsing, which rules are choices, the strength
series rebuilt from first firings, the sampling of long series, strict-JSON figures."""

from __future__ import annotations

import json
import math

import pytest

from truss_des.ui import charts, queries


def parse(**params) -> queries.RunFilters:
    return queries.parse_filters({k: v if isinstance(v, list) else [v] for k, v in params.items()})


def test_filters_parse_into_typed_values_and_back_into_the_same_url():
    filters = parse(method=["e", "c", "e"], hosv="5, 7", seed="3", status="complete", converged="no", sweep="2",
                    where=["learning.G=0.25", "rules.firing = every_step"], sort="seed", order="desc", page="2",
                    per="100")
    assert filters == queries.RunFilters(method=("e", "c"), hosv=(5, 7), seed=3, status="complete",
                                         converged="no", sweep=2,
                                         where=(("learning.G", "0.25"), ("rules.firing", "every_step")),
                                         sort="seed", order="desc", page=2, per=100)
    assert filters.query(page=3) == [
        ("method", "e"), ("method", "c"), ("hosv", "5,7"), ("seed", "3"), ("status", "complete"),
        ("converged", "no"), ("sweep", "2"), ("sort", "seed"), ("order", "desc"), ("page", "3"), ("per", "100"),
        ("where", "learning.G=0.25"), ("where", "rules.firing=every_step")]
    again = queries.parse_filters({k: [v for key, v in filters.query() if key == k] for k, _ in filters.query()})
    assert again == filters


def test_empty_parameters_are_no_filter():
    assert parse(method="", hosv="", seed=" ", where="") == queries.RunFilters()


def test_every_configuration_field_is_filterable():
    assert {"learning.G", "learning.method", "rules.rule_set", "hosv", "seed", "truss.geometry"} <= set(
        queries.config_fields())


def test_choice_rules_are_those_whose_conditions_overlap_another_action():
    rules = [{"hosv": 0, "rule_id": 0, "condition": "0 0 1 #", "action": 1},
             {"hosv": 0, "rule_id": 1, "condition": "# 0 1 0", "action": 2},  # overlaps rule 0 on "0 0 1 0"
             {"hosv": 0, "rule_id": 2, "condition": "1 1 # #", "action": 0},  # alone in its states
             {"hosv": 0, "rule_id": 3, "condition": "1 1 0 #", "action": 0},  # same action as rule 2: no choice
             {"hosv": 1, "rule_id": 2, "condition": "1 1 # #", "action": 3}]  # another HOSV's rules don't count
    assert queries.choice_rules(rules) == [0, 1]


def test_strength_at_the_start_of_each_iteration_comes_from_the_next_firing_or_the_final_strength():
    # fired in iterations 2 (strength_before 0.5) and 5 (0.8); final strength 0.1; 7 iterations
    series = queries._strength_series([(2, 0.5), (5, 0.8)], 0.1, 0.5, 7)
    assert series == [0.5, 0.5, 0.8, 0.8, 0.8, 0.1, 0.1]
    assert queries._strength_series([], 0.3, 0.5, 3) == [0.3, 0.3, 0.3]  # never fired: its final = initial
    assert queries._strength_series([], None, 0.5, 3) is None  # no rule row, no firing: unknown


def test_long_series_are_sampled_with_the_first_and_last_iteration():
    assert charts.sampled(5) == [1, 2, 3, 4, 5]
    xs = charts.sampled(1000)
    assert xs[:3] == [1, 5, 9] and xs[-1] == 1000 and len(xs) <= charts.MAX_POINTS + 1
    spec = charts.strengths({3: [i / 1000 for i in range(1000)]}, {3: "rule 3"})
    assert spec["data"][0]["x"] == xs and spec["data"][0]["y"] == [(x - 1) / 1000 for x in xs]


def test_figures_are_strict_json():
    spec = charts.clean({"data": [{"y": [1.0, math.nan, math.inf]}], "layout": {}})
    assert json.loads(json.dumps(spec, allow_nan=False)) == {"data": [{"y": [1.0, None, None]}], "layout": {}}


@pytest.mark.parametrize("iterations, width", [(10, 1), (50, 1), (51, 2), (1000, 20)])
def test_deadlock_kinds_are_counted_in_bins(iterations, width):
    rows = [(n, "deadlock" if n % 3 else "complete", 10, "b" if n % 2 else "c") for n in range(1, iterations + 1)]
    spec = charts.deadlock_kinds(rows)
    assert charts.bin_width(iterations) == width
    assert sum(sum(t["y"]) for t in spec["data"]) == sum(1 for n in range(1, iterations + 1) if n % 3)


def test_the_run_page_s_moving_averages_are_the_report_s_curves_for_one_run():
    """charts.moving_curves is the plain form of truss_des.report.figures.curves for a single run."""
    import random

    import pandas as pd

    from truss_des.report.figures import curves

    chance = random.Random(7)
    rows = [(n, chance.choice(["complete", "deadlock", "deadlock", "step_cap"]), chance.randint(30, 90), None)
            for n in range(1, 301)]
    for window in (1, 5, 25):
        numbers, steps_ma, rate_ma = charts.moving_curves(rows, window)
        frame = pd.DataFrame([r[:3] for r in rows], columns=["number", "outcome", "steps"]).assign(run_id=1)
        report = curves(pd.DataFrame([{"id": 1, "method": "e", "hosv": 5}]), frame, window)
        assert numbers == report["number"].tolist()
        assert [None if math.isnan(v) else v for v in report["steps_ma"]] == pytest.approx(steps_ma)
        assert report["deadlock_rate_ma"].tolist() == pytest.approx(rate_ma)
