"""The learning run: iterations from the JEM until the steps converge or the budget runs out.

An iteration (section 3.3) starts with every HOSV and every beam at the JEM and ends at completion,
at the first deadlock, or at the step cap. Afterwards each HOSV reinforces its own fired sequence:
Eq. 1 on completion, the configured method of Fig. 3 on deadlock (or a reading of issue 12:
``learning.positive_on``, ``learning.learner``; docs/model.md). The next iteration starts again
from the JEM with the learned strengths, unless the run froze (:meth:`LearningRun._may_freeze`).

A run is a function of its configuration: every HOSV's generator is spawned from the run's seed
through ``numpy.random.SeedSequence``, SimPy orders simultaneous events by (time, priority, id),
and nothing reads global random state.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache, partial

import numpy as np
import simpy

from truss_des.config import Config, ConfigError
from truss_des.sim import deadlock as deadlocks
from truss_des.sim import events, faults, reference
from truss_des.sim.agent import Agent, QAgent
from truss_des.sim.hosv import FIRING_FIELDS, Hosv
from truss_des.sim.learning import (
    apply_updates,
    completion_deltas,
    deadlock_deltas,
    first_sighting,
    stock_empty_deltas,
)
from truss_des.sim.qlearning import epsilon_at, replay
from truss_des.sim.records import STATES, TRACE_FIELDS, IterationRecord, Outcome, RuleRecord, RunSummary
from truss_des.sim.rules import RuleSet, load_rule_set
from truss_des.sim.truss import Truss
from truss_des.sim.world import World

# the sensed states "at the JEM, no beams remain" (learning.positive_on = "stock_empty")
_EMPTY_AT_JEM = frozenset(k for k, (_, loc, rem, _) in enumerate(STATES) if loc == 0 and rem == 0)


def make_agents(config: Config, rule_sets: dict[int, RuleSet] | None = None) -> list[Agent]:
    """One agent per HOSV, each with its own rule set copy and its own generator from the seed."""
    default = load_rule_set(config.rules.rule_set)
    overrides = {i: load_rule_set(spec) for i, spec in config.rules.per_hosv.items()}
    overrides.update(rule_sets or {})
    learning = config.learning
    sets = [overrides.get(i, default) for i in range(config.hosv)]
    for i, rule_set in enumerate(sets if learning.learner != "q-learning" else ()):  # a strength below the floor
        low = min(rule_set.initial_strengths(learning.initial_strength))
        if low < learning.strength_floor:
            raise ConfigError(f"rule set {rule_set.name} of HOSV {i} starts a rule at strength {low}, below "
                              f"learning.floor = {learning.strength_floor}: no strength may start below the floor")
    streams = np.random.SeedSequence(config.seed).spawn(config.hosv)
    if learning.learner == "q-learning":
        return [QAgent(i, sets[i], learning.q_initial, np.random.Generator(np.random.PCG64(streams[i])),
                       q_epsilon(config, 1))
                for i in range(config.hosv)]
    return [
        Agent(i, sets[i], learning.initial_strength, np.random.Generator(np.random.PCG64(streams[i])),
              learning.zero_strength)
        for i in range(config.hosv)
    ]


def q_epsilon(config: Config, iteration: int) -> float:
    """Q-learning's exploration rate in ``iteration`` (1-based), from the configured schedule."""
    learning = config.learning
    return epsilon_at(iteration, learning.q_epsilon, learning.q_epsilon_decay, learning.q_epsilon_min)


@dataclass
class Episode:
    """What one iteration left behind before reinforcement."""

    outcome: Outcome
    steps: int
    hosvs: list[Hosv]
    deadlock: deadlocks.DeadlockRecord | None
    beams_placed: int
    vertices_connected: int
    events: int


class CountingEnvironment(simpy.Environment):
    """A SimPy environment that counts the events it processes (the benchmarks' events per fired rule)."""

    def __init__(self) -> None:
        super().__init__()
        self.processed = 0

    def step(self) -> None:
        self.processed += 1
        super().step()


def simulate(config: Config, truss: Truss, agents: list[Agent], count_events: bool = False,
             form: str = "fast", plans: dict[int, faults.FaultPlan] | None = None, iteration: int = 0) -> Episode:
    """Run one iteration of the SimPy world with the agents' current strengths.

    ``form`` is ``"fast"`` (:meth:`Hosv.life` and the lean events) or ``"reference"`` (the plain form
    of :mod:`truss_des.sim.reference`): two implementations of one model, giving the same episode.
    ``plans``: the faults of this iteration (:class:`truss_des.sim.faults.FaultSchedule`), by HOSV; those
    HOSVs run the process of :mod:`truss_des.sim.faults` in both forms.
    """
    if form not in reference.FORMS:
        raise ValueError(f"form {form!r}: expected one of {', '.join(reference.FORMS)}")
    env = CountingEnvironment() if count_events else simpy.Environment()
    world = World(env, config, truss)
    every_step = config.rules.firing == "every_step"
    plain = form == "reference"
    if plans:
        hosvs = faults.build_hosvs(agents, world, every_step, config.deadlock_period, plain, plans)
    else:
        hosvs = [Hosv(agent, world, every_step, config.deadlock_period, plain_events=plain) for agent in agents]
    world.hosvs = hosvs
    faulty = faults.prepare(hosvs, iteration) if plans else {}
    if not every_step:
        lives = [faulty[h.id] if h.id in faulty else h.life_at_decision_points() for h in hosvs]
    elif plain:
        lives = [faulty[h.id] if h.id in faulty else reference.life(h) for h in hosvs]
    else:
        lives = [faulty[h.id] if h.id in faulty else h.life() for h in hosvs]
    processes = [env.process(life) for life in lives if life is not None]
    cap = env.timeout(config.iteration.max_steps)
    cap.callbacks.append(lambda _: world.finish(Outcome.STEP_CAP))
    env.run(until=world.end)
    outcome = world.outcome
    record = deadlocks.record(world, hosvs) if outcome is Outcome.DEADLOCK else None
    episode = Episode(
        outcome=outcome, steps=int(env.now), hosvs=hosvs, deadlock=record,
        beams_placed=sum(world.beam_placed), vertices_connected=world.connected_count,
        events=getattr(env, "processed", 0),
    )
    _untangle(env, world, processes)
    return episode


def _untangle(env: simpy.Environment, world: World, processes: list[simpy.Process]) -> None:
    """Break the reference cycles an ended iteration leaves, so that it is freed at once.

    A SimPy environment and its resources refer to themselves (their event constructors are bound
    methods stored on them), a waiting process and the event it waits for refer to each other, a
    process's generator holds requests that name the process, and the world and its HOSVs refer to
    each other. Left alone, each iteration's world would wait for the garbage
    collector, which would also walk every object still alive each time it runs. The HOSVs keep
    what reinforcement needs (their firings and agents) and their final state, not their world.
    """
    for process in processes:
        events.close_process(process)  # its frame (and the requests it holds, which name the process) goes
    for bay in world.bays:
        events.clear(bay)
    for hosv in world.hosvs:
        hosv.world = hosv.env = hosv.bay_request = hosv.signal = None
    world.hosvs = []
    events.clear(env)


def _deltas(config: Config, episode: Episode, hosv: Hosv) -> list[float]:
    """One delta per fired rule of ``hosv``: the reinforced sequence, spread back over all firings.

    With ``learning.positive_on = "stock_empty"`` an HOSV that sensed the JEM empty has two sequences:
    the firings before that moment (Eq. 1) and the firings from it on (how the iteration ended, with no
    second positive reward); see :func:`stock_empty_deltas`.
    """
    learning = config.learning
    if learning.learner == "none":  # untrained play: every firing is stored with delta 0
        return [0.0] * hosv.fired_count
    moment = None
    if learning.positive_on == "stock_empty":
        moment = first_sighting(hosv.trace[1::FIRING_FIELDS], _EMPTY_AT_JEM)
    if moment is None:
        if learning.sequence == "all":
            return _sequence_deltas(config, episode, hosv, hosv.fired_count)
        return _over_choices(hosv, 0, hosv.fired_count, partial(_sequence_deltas, config, episode, hosv))
    rest = partial(_sequence_deltas, config, episode, hosv, rewarded=True)
    if learning.sequence == "all":
        return stock_empty_deltas(moment, learning.R, rest(hosv.fired_count - moment))
    before = _over_choices(hosv, 0, moment, lambda n: completion_deltas(n, learning.R))
    return before + _over_choices(hosv, moment, hosv.fired_count, rest)


def _over_choices(hosv: Hosv, start: int, stop: int, formula) -> list[float]:
    """``learning.sequence = "choices"``: firings start..stop-1 where several rules matched form the
    sequence i = 1..n that ``formula(n)`` reinforces; the other firings get 0."""
    table = hosv.agent.table
    states = hosv.trace[1 + start * FIRING_FIELDS:stop * FIRING_FIELDS:FIRING_FIELDS]
    chosen = [k for k, state in enumerate(states) if len(table[state]) > 1]
    deltas = [0.0] * (stop - start)
    for k, delta in zip(chosen, formula(len(chosen))):
        deltas[k] = delta
    return deltas


def _sequence_deltas(config: Config, episode: Episode, hosv: Hosv, n: int, rewarded: bool = False) -> list[float]:
    """The deltas of a sequence of ``n`` firings by how the iteration ended; ``rewarded``: the HOSV got its
    positive reward already (``positive_on = "stock_empty"``), so a completion adds nothing."""
    learning = config.learning
    outcome = episode.outcome
    if outcome is Outcome.STEP_CAP:
        if learning.step_cap_reinforcement == "none":
            return [0.0] * n
        outcome = Outcome.DEADLOCK
    if outcome is Outcome.COMPLETE:
        return [0.0] * n if rewarded else completion_deltas(n, learning.R)
    if learning.deadlock_scope == "waiting" and episode.deadlock is not None:
        wait = episode.deadlock.waits[hosv.id]
        if wait.waiting_for is None:
            return [0.0] * n
    return _deadlock_deltas(learning.method, n, learning.R, learning.G, learning.half)


def _q_final_reward(config: Config, episode: Episode) -> float | None:
    """Q-learning's reward for each HOSV's last firing: +R at completion, -R at a deadlock; at the step cap
    -R if ``learning.step_cap_reinforcement = "deadlock"``, else None (truncated: the last firing is not updated)."""
    learning = config.learning
    if episode.outcome is Outcome.COMPLETE:
        return learning.R
    if episode.outcome is Outcome.DEADLOCK or learning.step_cap_reinforcement == "deadlock":
        return -learning.R
    return None


@lru_cache(maxsize=4096)
def _deadlock_deltas(method: str, n: int, R: float, G: float, half: str) -> tuple[float, ...]:
    """Eqs. 2-6 depend on the sequence length alone within a run: each length is computed once."""
    return tuple(deadlock_deltas(method, n, R, G, half))


def reinforce(config: Config, episode: Episode) -> tuple[tuple, ...]:
    """Apply each HOSV's reinforcement to its own fired sequence; return the annotated trace as columns.

    There is one firing per HOSV and step (millions in a sweep), so the trace is kept column by
    column, in :data:`~truss_des.sim.records.TRACE_FIELDS` order (see :attr:`IterationRecord.trace`): the
    fired entries are transposed, the strengths updated by :func:`apply_updates`, and each HOSV's columns
    appended, all without a Python call per firing.
    """
    columns: tuple[list, ...] = tuple([] for _ in TRACE_FIELDS)
    clip, floor = config.learning.clip, config.learning.strength_floor
    q_learning = config.learning.learner == "q-learning"
    for hosv in episode.hosvs:
        trace = hosv.trace
        if not trace:
            continue
        n = hosv.fired_count
        hosv_times, states, hosv_rules, hosv_actions, hosv_performed, hosv_positions = (
            trace[k::FIRING_FIELDS] for k in range(FIRING_FIELDS))
        if q_learning:  # the Q values, one per rule, take the place of strengths (docs/model.md, open choice 13)
            learning = config.learning
            hosv_before, hosv_deltas, hosv_after = replay(
                hosv.agent.strengths, hosv_rules, states, hosv.agent.table, _q_final_reward(config, episode),
                learning.q_alpha, learning.q_gamma, learning.q_step_reward)
        else:  # an HOSV that stopped or left in this iteration learns nothing from it (faults, issue 15)
            hosv_deltas = [0.0] * n if hosv.halted else _deltas(config, episode, hosv)
            hosv_before, hosv_after = zip(*apply_updates(hosv.agent.strengths, hosv_rules, hosv_deltas, clip, floor))
            if None in hosv_rules:  # a firing without a rule received nothing
                hosv_deltas = [0.0 if rule is None else delta for rule, delta in zip(hosv_rules, hosv_deltas)]
        parts = ([hosv.id] * n, range(1, n + 1), hosv_times, states, hosv_rules, hosv_actions,
                 hosv_performed, hosv_positions, hosv_before, hosv_deltas, hosv_after)  # TRACE_FIELDS' order
        for column, part in zip(columns, parts, strict=True):
            column += part
    return tuple(map(tuple, columns))


@dataclass
class Convergence:
    """'Counted until the values of the steps converge' (section 3.3), made exact.

    Converged at the first iteration that closes a window of ``window`` consecutive completed
    iterations whose steps lie within ``tolerance`` (relative spread). Any deadlock or step cap
    restarts the window.
    """

    window: int
    tolerance: float
    recent: deque = field(default_factory=deque)

    def add(self, outcome: Outcome, steps: int) -> bool:
        if outcome is not Outcome.COMPLETE:
            self.recent.clear()
            return False
        self.recent.append(steps)
        if len(self.recent) > self.window:
            self.recent.popleft()
        if len(self.recent) < self.window:
            return False
        low, high = min(self.recent), max(self.recent)
        return high - low <= self.tolerance * low

    @property
    def steps(self) -> float:
        return sum(self.recent) / len(self.recent)


def first_convergence(outcomes: Sequence[str], steps: Sequence[int], window: int, tolerance: float
                      ) -> tuple[int | None, float | None]:
    """:class:`Convergence` applied to a stored sequence of outcomes and steps: the first iteration
    (1-based) that converges, and the steps of its window (the run's ``learned_steps``); ``(None, None)``
    if none does. The report's post-hoc criterion calls this, so both decide alike."""
    convergence = Convergence(window, tolerance)
    for number, (outcome, value) in enumerate(zip(outcomes, steps), start=1):
        if convergence.add(Outcome(outcome), int(value)):
            return number, convergence.steps
    return None, None


class LearningRun:
    """Iterate, reinforce, and watch for convergence; iterate over it to get each iteration's record."""

    def __init__(self, config: Config, rule_sets: dict[int, RuleSet] | None = None,
                 count_events: bool = False, form: str = "fast") -> None:
        """``form``: which implementation of the HOSVs' process :func:`simulate` runs (same results)."""
        if form not in reference.FORMS:
            raise ValueError(f"form {form!r}: expected one of {', '.join(reference.FORMS)}")
        self.config = config
        self.form = form
        self.truss = Truss(config.truss.triangles, config.truss.geometry)
        self.agents = make_agents(config, rule_sets)
        self.count_events = count_events
        self.convergence = Convergence(config.convergence.window, config.convergence.tolerance)
        self.kinds: Counter[str] = Counter()
        self.step_caps = 0
        self.completed = 0
        self.best_steps: int | None = None
        self.iterations = 0
        self.converged_at: int | None = None
        self.frozen_at: int | None = None
        # fault injection (issue 15): None for a fault-free configuration, which then runs exactly as before
        self.faults = faults.FaultSchedule(config) if config.faults.active else None
        self.impossible_at: int | None = None
        self.impossible_reason: str | None = None
        self.started = time.perf_counter()

    def __iter__(self) -> Iterator[IterationRecord]:
        budget = self.config.convergence.max_iterations
        while (self.converged_at is None and self.frozen_at is None and self.impossible_at is None
               and self.iterations < budget):
            yield self.step()

    def step(self) -> IterationRecord:
        """Run and reinforce one iteration; note the run as frozen when it can only repeat it (:meth:`_may_freeze`)."""
        self.iterations += 1
        agents = self.agents
        if self.config.learning.learner == "q-learning":
            epsilon = q_epsilon(self.config, self.iterations)
            for agent in agents:
                agent.epsilon = epsilon
        draws = [agent.draws for agent in agents]
        schedule = self.faults
        plans = schedule.plan(self.iterations) if schedule is not None else None
        episode = simulate(self.config, self.truss, agents, self.count_events, self.form, plans, self.iterations)
        fault_records = schedule.settle(self.iterations, plans) if schedule is not None else ()
        settled = schedule is None or schedule.settled(self.iterations)
        # strengths change only in reinforce(): snapshot them only when the iteration may be a frozen one
        candidate = self.frozen_at is None and settled and self._may_freeze(episode.outcome, draws)
        strengths = [agent.strengths[:] for agent in agents] if candidate else None
        trace = reinforce(self.config, episode)
        if candidate and all(agent.strengths == before for agent, before in zip(agents, strengths)):
            self.frozen_at = self.iterations
        if episode.outcome is Outcome.COMPLETE:
            self.completed += 1
            self.best_steps = episode.steps if self.best_steps is None else min(self.best_steps, episode.steps)
        elif episode.outcome is Outcome.DEADLOCK:
            self.kinds[episode.deadlock.kind.value] += 1
        else:
            self.step_caps += 1
        if schedule is not None and schedule.resets_convergence(self.iterations, fault_records):
            self.convergence.recent.clear()  # steps converge "again": counted from the fault on
        if self.convergence.add(episode.outcome, episode.steps) and settled:
            self.converged_at = self.iterations
        if schedule is not None and self.converged_at is None:
            reason = schedule.impossible()
            if reason is not None:
                self.impossible_at, self.impossible_reason = self.iterations, reason
        return IterationRecord(
            number=self.iterations, outcome=episode.outcome, steps=episode.steps, trace=trace,
            deadlock=episode.deadlock, beams_placed=episode.beams_placed,
            vertices_connected=episode.vertices_connected, simpy_events=episode.events, faults=fault_records,
        )

    def _may_freeze(self, outcome: Outcome, draws: list[int]) -> bool:
        """Whether the iteration just simulated can be a frozen one, if reinforcement changes no strength.

        An iteration is a function of the agents' strengths and generator states alone (the world is
        rebuilt from the JEM). One that drew no random number from any HOSV's generator (every firing
        had a single candidate or was absorbed) and left every strength as it was leaves both
        unchanged, so the next iteration is this one again, and so on: the run is frozen. A completed
        one is left to the convergence test (identical completions converge).
        """
        return (outcome is not Outcome.COMPLETE
                and all(agent.draws == before for agent, before in zip(self.agents, draws)))

    def rules(self) -> tuple[RuleRecord, ...]:
        return tuple(
            RuleRecord(agent.id, rule_id, rule.condition_text, rule.action, agent.initial[rule_id],
                       agent.strengths[rule_id])
            for agent in self.agents for rule_id, rule in enumerate(agent.rule_set.rules)
        )

    def summary(self) -> RunSummary:
        converged = self.converged_at is not None
        return RunSummary(
            converged=converged, iterations=self.iterations, convergence_iteration=self.converged_at,
            learned_steps=self.convergence.steps if converged else None, best_steps=self.best_steps,
            completed_iterations=self.completed, deadlocks_by_kind=dict(sorted(self.kinds.items())),
            step_caps=self.step_caps, rules=self.rules(), frozen_at=self.frozen_at,
            impossible_at=self.impossible_at, impossible_reason=self.impossible_reason,
        )


def learn(config: Config, form: str = "fast") -> tuple[list[IterationRecord], RunSummary]:
    """Run a whole learning run in memory (convenient for tests and notebooks)."""
    run = LearningRun(config, form=form)
    records = list(run)
    return records, run.summary()
