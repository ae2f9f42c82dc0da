"""Typed records the simulation produces: the one interface between the model and storage.

The simulation never talks to a database. It yields an :class:`IterationRecord` per learning
iteration (and a :class:`RunSummary` at the end); a storage layer, a progress bar or a test consumes
them. Everything a user may later want to query — the fired-rule trace with every strength update,
the outcome, and the wait-for snapshot of a deadlock — is here, as plain frozen dataclasses.

Codes follow the paper (section 3.4):

* actions: 0 stay, 1 go to a construction location bringing a beam, 2 go to a connecting
  location, 3 go back to the JEM;
* locations: 0 JEM, 1 beam construction location, 2 beam connecting location, 3 space.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import partial
from typing import NamedTuple


class Outcome(str, Enum):
    """How an iteration ended."""

    COMPLETE = "complete"
    DEADLOCK = "deadlock"
    STEP_CAP = "step_cap"


class DeadlockKind(str, Enum):
    """The kinds of Fig. 7, plus ``other`` for anything that fits none of them."""

    ALL_HOLD = "a"  # every HOSV holds a beam: nobody is free to connect
    ALL_CONNECT = "b"  # every HOSV waits at (or heads to) a connecting location: nobody brings beams
    BLOCKED = "c"  # an HOSV cannot reach its location past waiting HOSVs in a narrow space
    OTHER = "other"


class DeadlockSubkind(str, Enum):
    """What happened, one step finer than :class:`DeadlockKind`: a short stable code per pattern.

    Each sub-kind belongs to one kind (:data:`SUBKIND_KIND`); ``docs/model.md`` describes each one and
    the measurements behind the list. The codes are stored (``deadlocks.subkind``), so never rename one.
    """

    ALL_HOLD = "all_hold"  # (a) every HOSV holds a beam
    ALL_CONNECT = "all_connect"  # (b) every HOSV is at or heading to a connecting location
    JAM = "jam"  # (c) HOSVs blocked in passage wait for bays full of HOSVs that are blocked themselves
    WAITING_BAY = "waiting_bay"  # (c) blocked by a bay full of HOSVs waiting at their locations (Fig. 7c)
    IDLE_BAY = "idle_bay"  # (c) blocked by a bay full of HOSVs that wait for nothing
    ONE_HOLDER = "b_one_holder"  # other: (b) but for one HOSV holding a beam that cannot be connected
    LATE_ARRIVAL = "late_arrival"  # other: what the expired wait needs is on its way, but not within the period
    NO_BEAM_COMING = "no_beam_coming"  # other: nobody brings the beams a connector waits for
    NO_CONNECTOR = "no_connector"  # other: a holder waits for a vertex no HOSV is at or heading to
    UNEXPLAINED = "unexplained"  # none of the above


SUBKIND_KIND: dict[DeadlockSubkind, DeadlockKind] = {
    DeadlockSubkind.ALL_HOLD: DeadlockKind.ALL_HOLD,
    DeadlockSubkind.ALL_CONNECT: DeadlockKind.ALL_CONNECT,
    DeadlockSubkind.JAM: DeadlockKind.BLOCKED,
    DeadlockSubkind.WAITING_BAY: DeadlockKind.BLOCKED,
    DeadlockSubkind.IDLE_BAY: DeadlockKind.BLOCKED,
    DeadlockSubkind.ONE_HOLDER: DeadlockKind.OTHER,
    DeadlockSubkind.LATE_ARRIVAL: DeadlockKind.OTHER,
    DeadlockSubkind.NO_BEAM_COMING: DeadlockKind.OTHER,
    DeadlockSubkind.NO_CONNECTOR: DeadlockKind.OTHER,
    DeadlockSubkind.UNEXPLAINED: DeadlockKind.OTHER,
}

SUBKIND_TEXT: dict[DeadlockSubkind, str] = {
    DeadlockSubkind.ALL_HOLD: "every HOSV holds a beam, so none is free to connect (Fig. 7a)",
    DeadlockSubkind.ALL_CONNECT: "every HOSV is at or heading to a connecting location, so none brings a beam (Fig. 7b)",
    DeadlockSubkind.JAM: "HOSVs blocked in passage wait for bays full of HOSVs that are blocked themselves "
    "(e.g. HOSVs going home and HOSVs going out, face to face)",
    DeadlockSubkind.WAITING_BAY: "an HOSV cannot pass a bay full of HOSVs waiting at their locations (Fig. 7c)",
    DeadlockSubkind.IDLE_BAY: "an HOSV cannot pass a bay full of HOSVs that wait for nothing",
    DeadlockSubkind.ONE_HOLDER: "all HOSVs but one are at or heading to connecting locations; the remaining one "
    "holds a beam that cannot be connected, because nobody brings the other beams (Fig. 7b with one stranded holder)",
    DeadlockSubkind.LATE_ARRIVAL: "what the expired wait needs (its beams, or its vertex's connector) is on its way, "
    "but did not arrive within the deadlock period",
    DeadlockSubkind.NO_BEAM_COMING: "a connector waits for beams nobody is bringing",
    DeadlockSubkind.NO_CONNECTOR: "a holder waits for a connecting location no HOSV is at or heading to",
    DeadlockSubkind.UNEXPLAINED: "none of the named patterns",
}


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
    its trace over as columns (:attr:`IterationRecord.fired_columns`), because there are millions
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
_new_fired_rule = partial(tuple.__new__, FiredRule)  # FiredRule(*fields) without a Python call per row


def fired_rules(columns: tuple[tuple, ...]) -> tuple[FiredRule, ...]:
    """A trace given as columns (one tuple per :class:`FiredRule` field) as records, row by row."""
    return tuple(map(_new_fired_rule, zip(*columns)))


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
    fired_columns: tuple[tuple, ...]  # the fired rules as columns: one tuple per FiredRule field, in its order
    deadlock: DeadlockRecord | None = None
    beams_placed: int = 0
    vertices_connected: int = 0
    simpy_events: int = 0

    @property
    def fired(self) -> tuple[FiredRule, ...]:
        """The fired rules in trace order (by HOSV, then order), built from the columns on each access."""
        return fired_rules(self.fired_columns)

    @property
    def fired_count(self) -> int:
        return len(self.fired_columns[0])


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
