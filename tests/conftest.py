"""Shared fixtures: scripted rule sets that make the roulette deterministic, and one-iteration runs.

A scripted rule set has exactly one rule for every local state its HOSV can reach, so roulette
selection has a single candidate and always picks it (under ``zero_strength = "uniform"`` even at
strength 0). Giving each HOSV a role through ``rule_sets={index: RuleSet}`` scripts a whole team.

The simulation exists in two forms, the fast one and the plain reference one
(:mod:`truss_des.sim.reference`); the ``form`` fixture runs each test that simulates on both, and
``run_once`` simulates with it.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

import pytest

from truss_des.config import Config, build_config
from truss_des.sim.learner import Episode, make_agents, simulate
from truss_des.sim.reference import FORMS
from truss_des.sim.rules import RuleSet, rule_set_from_mapping
from truss_des.sim.truss import Truss

# A shell starts a job it runs in the background without job control (`pytest ... &` in a script, a
# tool that runs commands that way) with SIGINT and SIGQUIT ignored, and an ignored signal stays ignored
# through fork and exec: every truss-des process the tests start would then ignore the SIGINT they send
# it (Python installs no KeyboardInterrupt handler for an ignored SIGINT), and a test of Ctrl-C waits
# for a run that goes on and on. Tests of Ctrl-C mean a terminal's Ctrl-C: SIGINT gets Python's usual
# handler here, so the commands they start begin with its default action as in a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# condition "previous-action location beams-remain connected" -> action
# actions: 0 stay, 1 bring a beam to a construction location, 2 go to a connecting location, 3 back to the JEM
ROLES: dict[str, list[tuple[str, int]]] = {
    # bring a beam, hold it until it is connected, go back for another; stay at the JEM when none are left
    "builder": [("# 0 1 #", 1), ("1 3 # #", 1), ("# 1 # 0", 0), ("# 1 # 1", 3), ("3 3 # #", 3), ("# 0 0 #", 0)],
    # go to the leftmost free connecting location, wait for its beams, then go on to the next one
    "connector": [("# 0 1 #", 2), ("# 0 0 #", 2), ("2 3 # #", 2), ("# 2 # 0", 0), ("# 2 # 1", 2)],
    # like builder and connector, but stay where they are once their beam or vertex is connected
    "idle_builder": [("# 0 1 #", 1), ("1 3 # #", 1), ("# 1 # 0", 0), ("# 1 # 1", 0)],
    "idle_connector": [("# 0 1 #", 2), ("2 3 # #", 2), ("# 2 # 0", 0), ("# 2 # 1", 0)],
    # never leave the JEM
    "homebody": [("# 0 # #", 0)],
}


def make_rule_set(name: str, rules: list[tuple[str, int]], strengths: list[float] | None = None) -> RuleSet:
    """A validated rule set from (condition, action) pairs, optionally with explicit strengths."""
    entries: list[dict[str, Any]] = [{"condition": c, "action": a} for c, a in rules]
    for entry, strength in zip(entries, strengths or []):
        entry["strength"] = strength
    return rule_set_from_mapping({"name": name, "rules": entries}, name)


@pytest.fixture
def rule_set() -> Callable[..., RuleSet]:
    """``rule_set(name, [(condition, action), ...], strengths=None)`` -> a validated RuleSet."""
    return make_rule_set


@pytest.fixture
def roles() -> dict[str, RuleSet]:
    """The scripted roles of ``ROLES`` as rule sets, by name."""
    return {name: make_rule_set(name, rules) for name, rules in ROLES.items()}


@pytest.fixture
def team(roles: dict[str, RuleSet]) -> Callable[..., dict[int, RuleSet]]:
    """``team("builder", "builder", "connector")`` -> {0: builder, 1: builder, 2: connector}."""

    def build(*names: str) -> dict[int, RuleSet]:
        return {index: roles[name] for index, name in enumerate(names)}

    return build


@pytest.fixture(params=FORMS)
def form(request: pytest.FixtureRequest) -> str:
    """Each form of the simulation in turn ("fast", "reference"): a test that takes it runs on both."""
    return request.param


@pytest.fixture
def run_once(form: str) -> Callable[[dict[str, Any], dict[int, RuleSet]], Episode]:
    """Validate a configuration mapping and simulate one iteration with the given per-HOSV rule sets
    (on both forms: a test that uses this runs once per form)."""

    def run(data: dict[str, Any], rule_sets: dict[int, RuleSet]) -> Episode:
        config: Config = build_config(data)
        return simulate(config, Truss(config.truss.triangles, config.truss.geometry), make_agents(config, rule_sets), form=form)

    return run


# --- The fast subset: `pytest -m fast` ------------------------------------------------------------------
# The edit-test loop: at most 30 s on a shared 2-core machine, touching every part of the library (the
# simulation on both forms, learning, configuration, the store on SQLite, the query guard, audit, report,
# the sweep grid and the command line). Left out are the tests that kill or signal runs and sweeps, soak,
# fill a disk, write from many processes, sweep on a process pool or Dask, compare the two simulation forms
# run by run, or draw hundreds of hypothesis examples: the whole suite (`pytest`, what CI runs) runs them.
#
# The subset is this explicit list, kept here rather than in marks spread over the test files: a module
# listed with None is fast as a whole (a test added to it is fast too: keep such modules cheap); a module
# listed with names has only those test functions in the subset (every parametrisation of each). A name
# that no longer exists is an error, so a renamed test cannot drop out of the subset unnoticed.
FAST: dict[str, frozenset[str] | None] = {
    "test_config.py": None,
    "test_reliability_locks.py": frozenset({"test_another_process_closing_does_not_delete_the_wal_under_a_connection_of_ours"}),
    "test_vocabulary.py": None,
    "test_records.py": None,
    "test_sim_roulette.py": None,
    "test_sim_learning.py": None,
    "test_sim_scripted.py": None,
    "test_sim_deadlocks.py": None,
    "test_sim_determinism.py": None,
    "test_sim_faults.py": frozenset({  # issue 15: each fault mode in a scripted team (the random ones: whole suite)
        "test_a_stopped_holder_blocks_its_connector",
        "test_a_stopped_connector_connects_nothing",
        "test_a_leaving_hosv_frees_its_slot",
        "test_a_slow_hosv_arrives_k_times_later",
        "test_a_stuck_sensor_fires_the_rule_of_the_wrong_state",
        "test_misread_replaces_exactly_one_field",
        "test_a_stop_persists_and_the_run_says_the_task_is_impossible",
        "test_too_few_hosvs_left_is_impossible",
        "test_a_temporary_fault_recovers",
        "test_a_fault_free_configuration_keeps_its_fingerprint",
        "test_bad_faults_are_refused_naming_the_field",
    }),
    "test_db_faults.py": frozenset({
        "test_the_fault_and_the_waits_naming_it_are_stored",
        "test_the_run_says_the_truss_became_impossible",
        "test_the_audit_verdict_names_the_failed_hosv_and_who_waits_for_it",
        "test_the_audit_json_carries_the_faults",
        "test_a_bad_fault_is_refused_with_exit_2_and_nothing_written",
    }),
    "test_sim_qlearning.py": frozenset({  # the pure functions and validation; whole runs: whole suite only
        "test_the_one_step_target_and_delta",
        "test_two_iterations_of_the_toy_by_hand",
        "test_a_deadlock_a_step_reward_and_the_max_over_the_next_state",
        "test_a_truncated_iteration_leaves_its_last_firing_and_a_firing_without_a_rule_untouched",
        "test_epsilon_greedy_explores_exploits_and_breaks_ties_with_the_hosvs_draws",
        "test_the_epsilon_schedule",
        "test_every_q_value_starts_at_q_initial_whatever_the_rule_file_says",
        "test_epsilon_greedy_probabilities_match_the_choice",
        "test_the_agents_written_out_choice_is_the_pure_function_draw_for_draw",
        "test_bad_values_of_the_q_learning_fields_are_refused_with_what_is_allowed",
        "test_the_q_fields_are_fingerprint_neutral_at_their_defaults",
    }),
    "test_report_baselines.py": frozenset({
        "test_optimum_bounds_combine_the_rows_of_a_team_size",
        "test_who_wins_converged_runs_then_steps_then_completion",
        "test_the_baselines_preset_is_the_paper_world_with_two_baselines",
    }),
    "test_sim_fast_path.py": frozenset({  # the two forms compared run by run: whole suite only (3 s)
        "test_the_reference_form_does_not_run_the_fast_loop",
        "test_an_unknown_form_is_refused",
    }),
    "test_db_database.py": None,
    "test_db_schema.py": None,  # its PostgreSQL test skips without a server (outside CI)
    "test_db_store.py": None,
    "test_db_query.py": None,
    "test_db_docs.py": None,
    "test_db_compact.py": frozenset({  # the encoder and the query plan; the round trips take seconds
        "test_four_consecutive_firings_of_an_hosv_share_a_row_and_ids_follow_first_occurrence",
        "test_a_firing_no_code_holds_ends_its_chain",
        "test_what_no_code_holds_is_stored_wide_and_known_values_keep_their_ids",
        "test_one_iteration_is_fetched_through_the_key_of_both_tables",
    }),
    "test_query_hostile.py": frozenset({
        "test_the_corpus_has_at_least_30_hostile_statements",
        "test_huge_result_is_cut_at_max_rows_and_says_so",
    }),
    "test_audit_kinds.py": None,
    "test_audit_strengths.py": None,
    "test_audit_cli.py": None,
    "test_ui_queries.py": None,  # the dashboard's pure parts (no database, no server)
    "test_report_claims.py": None,
    "test_report_output.py": frozenset({
        "test_report_writes_every_file",
        "test_summary_csv_has_one_row_per_method_and_team_size_with_the_stored_numbers",
        "test_claims_md_gives_a_verdict_for_each_claim",
        "test_post_hoc_convergence_with_the_stored_criterion_gives_the_stored_result",
        "test_first_convergence_restarts_at_a_deadlock_and_allows_the_tolerance",
        "test_cli_missing_database_exits_3_without_a_traceback",
    }),
    "test_report_sensitivity.py": frozenset({
        "test_restrict_keeps_the_team_sizes_and_the_first_replicates",
        "test_a_missing_database_is_exit_3",
    }),
    "test_sweep_grid.py": None,
    "test_sweep_cli.py": None,
    "test_sweep_run.py": frozenset({
        "test_a_second_sweep_reuses_every_complete_run_and_a_larger_grid_adds_only_the_new_ones",
        "test_dry_run_preview_never_creates_the_database",
        "test_zero_workers_is_refused_before_the_database_is_created",
        "test_an_unknown_executor_or_a_dask_sweep_without_scheduler_is_refused_before_writing",
        "test_a_failing_run_is_recorded_as_failed_and_the_others_complete",
    }),
    "test_replay.py": frozenset({  # the pure parts; the replays themselves simulate and store runs
        "test_parse_iterations",
        "test_first_difference_names_the_first_differing_column_and_tolerates_old_nulls",
    }),
    "test_cli_run.py": None,
    "test_stopping.py": None,
    "test_dependencies.py": None,
    "test_cli_edges.py": frozenset({  # issue 16; the sweep, report and run ones stay in the whole suite
        "test_version_prints_the_installed_version_and_exits_0",
        "test_run_help_lists_every_field_with_a_default",
        "test_none_unsets_an_optional_field_but_stays_a_string_elsewhere",
        "test_a_claim_whose_methods_were_never_run_is_not_tested_and_says_what_is_missing",
        "test_dask_without_scheduler_fails_at_once_even_on_a_dry_run",
        "test_the_learning_curves_title_fits_inside_the_figure",
        "test_errors_have_no_pydantic_or_click_wording",
        "test_a_misspelt_key_in_a_config_file_gets_the_same_suggestion",
        "test_postgres_scheme_is_read_as_postgresql",
    }),
    "test_readme_api.py": frozenset({"test_the_section_has_the_four_examples", "test_the_version_is_the_installed_one"}),
    "test_optimum.py": frozenset({  # the brute force and the searches take seconds: whole suite only
        "test_the_model_reads_the_geometry_and_space_of_the_simulation",
        "test_the_world_fingerprint_ignores_what_cannot_change_the_world",
        "test_bad_input_is_exit_2_with_a_clear_message_and_nothing_written",
        "test_a_missing_hosv_is_a_usage_error",
        "test_a_schedule_one_step_short_does_not_complete",
    }),
    "test_optimum_store.py": frozenset({
        "test_a_bound_is_reused_only_by_a_request_with_no_longer_time_limit",
    }),
}


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects anything
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of :data:`FAST` with ``fast``; refuse a listed name that was not collected."""
    seen: dict[str, set[str]] = {}
    for item in items:
        module = item.path.name
        name = getattr(item, "originalname", item.name)
        seen.setdefault(module, set()).add(name)
        chosen = FAST.get(module, frozenset())
        if (chosen is None or name in chosen) and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.fast)
    # only modules collected whole can be checked (`pytest tests/x.py::one_test` collects part of one)
    whole = not any("::" in arg for arg in config.args)
    missing = [f"{module}::{name}" for module, names in FAST.items() if names and module in seen and whole
               for name in sorted(names - seen[module])]
    if missing:
        raise pytest.UsageError(f"tests/conftest.py FAST names tests that do not exist: {', '.join(missing)}")
