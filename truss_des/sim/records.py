"""Typed records the simulation produces: the one interface between the model and storage.

The simulation never talks to a database. It yields an :class:`IterationRecord` per learning
iteration (and a :class:`RunSummary` at the end); a storage layer, a progress bar or a test consumes
them. Everything a user may later want to query — the fired-rule trace with every strength update,
the outcome, and the wait-for snapshot of a deadlock — is here, as plain frozen dataclasses.

Codes follow the paper (section 3.4) and are spelled once, in :mod:`truss_des.vocabulary`
(:class:`~truss_des.vocabulary.Action`, :class:`~truss_des.vocabulary.Location`); records hold them as
plain ints. :class:`Outcome`, :class:`DeadlockKind` and :class:`DeadlockSubkind` live there too and are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import partial
from typing import Any, NamedTuple

from truss_des.vocabulary import (
    CONDITION_FIELDS,
    DEADLOCK_KIND_COLUMNS,
    DEADLOCK_KINDS,
    STATES,
    SUBKIND_KIND,
    SUBKIND_TEXT,
    DeadlockKind,
    DeadlockSubkind,
    Outcome,
)

__all__ = ["DeadlockKind", "DeadlockRecord", "DeadlockSubkind", "SUBKIND_KIND", "SUBKIND_TEXT", "FIRED_COLUMNS", "FIRED_FIELDS", "FiredRule", "HosvWait",
           "STATES", "TRACE_FIELDS", "expand_states",
           "IterationRecord", "LocalState", "Outcome", "RuleRecord", "RunSummary", "SUMMARY_COLUMNS",
           "fired_rules", "summary_columns"]


@dataclass(frozen=True, slots=True)
class LocalState:
    """What an HOSV's detector reports: the condition part a rule is matched against."""

    previous_action: int
    location: int
    beams_remain: int
    connected: int

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.previous_action, self.location, self.beams_remain, self.connected)


class FiredRule(NamedTuple):
    """One rule firing of one HOSV, with the strength update it received at the iteration's end.

    ``order`` is the paper's i: 1 for the HOSV's first fired rule in the iteration. The four state
    fields are the local state the rule was matched against (also as :attr:`state`). ``delta`` is the
    value of the reinforcement formula (Eqs. 1-6) before clipping; ``strength_after`` is the
    strength after adding ``delta`` and clipping. Updates are applied in order i = 1..n, so when a
    rule fires twice its second record's ``strength_before`` is its first record's
    ``strength_after``. ``rule_id`` is ``None`` when no rule matched (the HOSV then stays).

    A named tuple, flat and in the column order of the ``fired_rules`` table. The simulation hands
    its trace over as columns (:attr:`IterationRecord.trace`), because there are millions
    of firings; these records are built from the columns when they are asked for.
    """

    hosv: int
    order: int
    time: int
    previous_action: int
    location: int
    beams_remain: int
    connected: int
    rule_id: int | None
    action: int
    performed: bool  # False when the action could not be carried out (it then acted as a stay)
    position: int  # cell index along the corridor, 0 = JEM
    strength_before: float
    delta: float
    strength_after: float


    @property
    def state(self) -> LocalState:
        return LocalState(self.previous_action, self.location, self.beams_remain, self.connected)


FIRED_FIELDS = FiredRule._fields
# the fired_rules table's column for each field, in the same order (two names differ: ``order`` and
# ``time`` are reserved words in SQL)
FIRED_COLUMNS = tuple({"order": "order_i", "time": "sim_time"}.get(name, name) for name in FIRED_FIELDS)
_new_fired_rule = partial(tuple.__new__, FiredRule)  # FiredRule(*fields) without a Python call per row


def fired_rules(columns: tuple[tuple, ...]) -> tuple[FiredRule, ...]:
    """A trace given as columns (one tuple per :class:`FiredRule` field) as records, row by row."""
    return tuple(map(_new_fired_rule, zip(*columns)))


_STATE_AT = FIRED_FIELDS.index(CONDITION_FIELDS[0])
assert FIRED_FIELDS[_STATE_AT:_STATE_AT + len(CONDITION_FIELDS)] == CONDITION_FIELDS
# the trace as the simulation hands it over (IterationRecord.trace): FiredRule's fields, with the four state
# fields as one ``state``, the index of the local state in STATES
TRACE_FIELDS = (*FIRED_FIELDS[:_STATE_AT], "state", *FIRED_FIELDS[_STATE_AT + len(CONDITION_FIELDS):])


def expand_states(trace: tuple[tuple, ...]) -> tuple[tuple, ...]:
    """A trace in :data:`TRACE_FIELDS` columns as :class:`FiredRule` columns (the state split in four)."""
    if not trace or not trace[0]:
        return tuple(() for _ in FIRED_FIELDS)
    index = trace[_STATE_AT]
    if min(index) < 0 or max(index) >= len(STATES):  # a negative one would silently name another state
        raise ValueError(f"a trace's state index must be in 0..{len(STATES) - 1} (got {min(index)}..{max(index)})")
    states = tuple(zip(*map(STATES.__getitem__, index)))
    return (*trace[:_STATE_AT], *states, *trace[_STATE_AT + 1:])


@dataclass(frozen=True, slots=True)
class HosvWait:
    """An HOSV at the moment a deadlock was detected: where it was, what it held, what it waited for.

    ``waiting_for`` is one of ``None`` (not waiting), ``"connection"`` (holds a placed beam and waits
    for it to be connected), ``"beams"`` (at a connecting location, waits for beams to arrive),
    ``"passage"`` (blocked entering a narrow bay). ``target`` names the thing waited for (a beam,
    a vertex or a bay label); ``blocked_by`` lists the HOSVs holding what it waits for.
    """

    hosv: int
    position: int
    location: int
    place: str  # human-readable: "JEM", "beam 3 (1-3)", "vertex 2", "space near bay 2"
    holding: int | None  # beam id held or being brought; -1: a beam being taken back to the JEM; None: no beam
    task: str | None  # "build beam 3", "connect vertex 2", "return", or None
    waiting_for: str | None
    target: str | None
    since: int | None
    blocked_by: tuple[int, ...] = ()
    # the HOSV's fault in force ("stop", "leave", "slow", "sensor"), issue 15; left out of the repr, so a
    # fault-free snapshot reads (and hashes, benchmarks/trace_digest.py) exactly as before
    fault: str | None = field(default=None, repr=False)


@dataclass(frozen=True, slots=True)
class DeadlockRecord:
    """The snapshot taken when the first wait exceeded the deadlock period."""

    time: int
    kind: DeadlockKind
    detected_by: int  # the HOSV whose wait expired
    reason: str  # one sentence with the evidence
    waits: tuple[HosvWait, ...]
    # the finer pattern (deadlock.subclassify); added after kind and reason, which it leaves unchanged.
    # benchmarks/trace_digest.py hashes the fields above only, so the digest of older traces holds.
    subkind: DeadlockSubkind | None = None


@dataclass(frozen=True, slots=True)
class IterationRecord:
    """Everything about one learning iteration (one attempt from the JEM)."""

    number: int  # 1-based
    outcome: Outcome
    steps: int  # simulated time at the end of the iteration
    # the fired rules as columns, one tuple per TRACE_FIELDS field: the state as one index, which the trace
    # writer packs into its code as it is (splitting it in four and packing the four again was ~15 ms of a
    # default run's storing); ``fired_columns`` and ``fired`` give FiredRule's fields
    trace: tuple[tuple, ...]
    deadlock: DeadlockRecord | None = None
    beams_placed: int = 0
    vertices_connected: int = 0
    simpy_events: int = 0
    faults: tuple = ()  # truss_des.sim.faults.FaultRecord: what struck, went on or recovered in this iteration

    @property
    def fired_columns(self) -> tuple[tuple, ...]:
        """The fired rules as columns, one tuple per :class:`FiredRule` field, in its order (built from
        :attr:`trace` on each access)."""
        return expand_states(self.trace)

    @property
    def fired(self) -> tuple[FiredRule, ...]:
        """The fired rules in trace order (by HOSV, then order), built from the columns on each access."""
        return fired_rules(self.fired_columns)

    @property
    def fired_count(self) -> int:
        return len(self.trace[0]) if self.trace else 0


@dataclass(frozen=True, slots=True)
class RuleRecord:
    """One rule of one HOSV's rule set, with its strength at the start and at the end of the run."""

    hosv: int
    rule_id: int
    condition: str  # e.g. "0 0 1 #"
    action: int
    initial_strength: float
    final_strength: float


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What a learning run ended with."""

    converged: bool
    iterations: int  # iterations performed
    convergence_iteration: int | None  # the paper's computational cost, when converged
    learned_steps: float | None  # the paper's solution: steps of the converged plan
    best_steps: int | None  # fewest steps of any completed iteration
    completed_iterations: int
    deadlocks_by_kind: dict[str, int] = field(default_factory=dict)
    step_caps: int = 0
    rules: tuple[RuleRecord, ...] = ()
    # the iteration after which the run could only repeat itself (no random draw, no strength change,
    # not completed): the learning loop stopped there; None when it never froze
    frozen_at: int | None = None
    # issue 15: the iteration after which the faults in force for good made the truss impossible to build
    # (the run stopped there), and why; None when it never happened
    impossible_at: int | None = None
    impossible_reason: str | None = None

    def __repr__(self) -> str:
        """The dataclass repr, naming ``frozen_at`` and the fault fields only when they are set: a run that
        never froze reads (and hashes, in ``benchmarks/trace_digest.py``) exactly as it did before they existed."""
        optional = ("frozen_at", "impossible_at", "impossible_reason")
        shown = ", ".join(f"{f.name}={getattr(self, f.name)!r}" for f in fields(self)
                          if f.name not in optional or getattr(self, f.name) is not None)
        return f"{type(self).__qualname__}({shown})"


# the summary a finished run stores in its own columns of the ``runs`` table, in this order
SUMMARY_COLUMNS: tuple[str, ...] = ("converged", "iterations", "convergence_iteration", "learned_steps",
                                    "best_steps", "completed_iterations", "deadlocks", *DEADLOCK_KIND_COLUMNS,
                                    "step_caps", "frozen_at", "impossible_at", "impossible_reason")


def summary_columns(summary: RunSummary) -> dict[str, Any]:
    """A :class:`RunSummary` as the values of :data:`SUMMARY_COLUMNS` (a kind that never occurred counts 0)."""
    kinds = summary.deadlocks_by_kind
    values = {
        "converged": summary.converged, "iterations": summary.iterations,
        "convergence_iteration": summary.convergence_iteration, "learned_steps": summary.learned_steps,
        "best_steps": summary.best_steps, "completed_iterations": summary.completed_iterations,
        "deadlocks": sum(kinds.values()),
    }
    values.update((column, kinds.get(kind, 0)) for column, kind in zip(DEADLOCK_KIND_COLUMNS, DEADLOCK_KINDS))
    values["step_caps"] = summary.step_caps
    values["frozen_at"] = summary.frozen_at
    values["impossible_at"] = summary.impossible_at
    values["impossible_reason"] = summary.impossible_reason
    return values
