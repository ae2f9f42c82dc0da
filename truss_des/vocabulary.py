"""The model's vocabulary, spelled once: every code and name the simulation, the store, the audit
and the report share.

The integer codes are the paper's (section 3.4) and are what the rules, the fired-rule trace and the
database hold, so they are :class:`~enum.IntEnum`; the names stored as text (outcomes, deadlock
kinds, methods) are ``str`` enums whose values are the stored strings. Everything else derives from
here: the configuration's ``Literal`` types, the rule-file validation, the check constraints of
the database, the audit's labels and the report's columns. Changing a value here changes what is
stored, so it is a new schema and a new ``MODEL_REVISION``.

This module imports nothing of the package (the configuration, the simulation and the store all
import it). Hot simulation code does not use the enum members themselves: an ``IntEnum`` attribute
lookup and comparison costs a Python-level call, so :mod:`truss_des.sim.hosv` binds plain ``int``
constants from them once, at import; and no enum member is ever put into a record (a trace holds
plain ints and strings, so its ``repr``, its rows and its digest do not depend on this module).
"""

from __future__ import annotations

import itertools
from enum import Enum, IntEnum


class Action(IntEnum):
    """What a rule tells an HOSV to do (section 3.4)."""

    STAY = 0
    BRING_BEAM = 1  # go to a beam construction location bringing a beam
    GO_CONNECT = 2  # go to a beam connecting location
    GO_BACK = 3  # go back to the JEM


class Location(IntEnum):
    """Where an HOSV's detector says it is (section 3.4)."""

    JEM = 0
    CONSTRUCTION = 1  # the beam construction location it claimed, after arriving
    CONNECTING = 2  # the beam connecting location it claimed, after arriving
    SPACE = 3  # anywhere else: travelling, or passing a bay


class Task(IntEnum):
    """What an HOSV is busy with between decisions; each is started by the action of the same code."""

    BUILD = Action.BRING_BEAM.value
    CONNECT = Action.GO_CONNECT.value
    RETURN = Action.GO_BACK.value

    @property
    def label(self) -> str:
        """The word the deadlock snapshot's task text starts with: ``build``, ``connect``, ``return``."""
        return self.name.lower()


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


class TraceLevel(str, Enum):
    """How much of a run's history the database keeps (``--trace``, ``runs.trace_level``).

    A storage option, not part of the model: the simulation is the same at every level, and so are a
    run's configuration fingerprint and a sweep's identity. The values are stored, so never rename one.
    """

    FULL = "full"  # everything: iterations, fired rules, deadlocks and their waits, rule strengths
    ITERATIONS = "iterations"  # everything but the fired-rule rows (the bulk of a database)
    OUTCOMES = "outcomes"  # the run, its rule strengths and its iteration rows only (studies of thousands)


class Method(str, Enum):
    """The deadlock reinforcement methods of Fig. 3 (Eqs. 2-6)."""

    A = "a"  # Eq. 2: the same penalty for all
    B = "b"  # Eq. 3: penalty largest for the first fired rule
    C = "c"  # Eq. 4: penalty largest for the last fired rule
    D = "d"  # Eq. 5: reward early rules, penalise the last one
    E = "e"  # Eq. 6: reward the first half, penalise the second half


class WaitingFor(str, Enum):
    """What an HOSV waits for at the moment a deadlock is detected (``deadlock_waits.waiting_for``)."""

    CONNECTION = "connection"  # holds a placed beam and waits for it to be connected
    BEAMS = "beams"  # at a connecting location, waits for beams to arrive
    PASSAGE = "passage"  # blocked entering a full bay


# --- derived forms: plain values, for code that must not carry enum members ----------------------

ACTION_CODES: tuple[int, ...] = tuple(a.value for a in Action)
LOCATION_CODES: tuple[int, ...] = tuple(loc.value for loc in Location)
TRAVEL_ACTIONS: tuple[int, ...] = tuple(a.value for a in Action if a is not Action.STAY)
OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome)
DEADLOCK_KINDS: tuple[str, ...] = tuple(k.value for k in DeadlockKind)
METHODS: tuple[str, ...] = tuple(m.value for m in Method)
TRACE_LEVELS: tuple[str, ...] = tuple(t.value for t in TraceLevel)

ACTION_LABELS: dict[int, str] = {
    Action.STAY: "stay", Action.BRING_BEAM: "bring a beam", Action.GO_CONNECT: "go to connect",
    Action.GO_BACK: "back to the JEM",
}
LOCATION_LABELS: dict[int, str] = {
    Location.JEM: "JEM", Location.CONSTRUCTION: "construction location", Location.CONNECTING: "connecting location",
    Location.SPACE: "space",
}
KIND_TITLES: dict[str, str] = {
    DeadlockKind.ALL_HOLD.value: "(a) every HOSV holds a beam",
    DeadlockKind.ALL_CONNECT.value: "(b) every HOSV waits at a connecting location",
    DeadlockKind.BLOCKED.value: "(c) blocked by waiting HOSVs in a narrow space",
    DeadlockKind.OTHER.value: "other: none of the kinds of Fig. 7",
}

# a rule's condition (and an HOSV's local state): four fields, in this order, with this many values each
CONDITION_FIELDS: tuple[str, ...] = ("previous_action", "location", "beams_remain", "connected")
CONDITION_RANGES: tuple[int, ...] = (len(Action), len(Location), 2, 2)
# every concrete local state, as its four fields, in the order of its index: the simulation matches and records
# a state by this index (truss_des.sim.rules.state_index computes it), the trace writer packs it
STATES: tuple[tuple[int, ...], ...] = tuple(itertools.product(*(range(size) for size in CONDITION_RANGES)))

# the runs table's deadlock counters, one per kind, in kind order (also the report's columns)
DEADLOCK_KIND_COLUMNS: tuple[str, ...] = tuple(f"deadlocks_{kind}" for kind in DEADLOCK_KINDS)


# --- faults (issue 15) ----------------------------------------------------------------------------

FAULT_MODES = ("stop", "leave", "slow", "sensor")  # how an HOSV fails (docs/model.md, "Faults")
FAULT_EVENTS = ("strike", "ongoing", "recover")  # faults.event: failed here, still failed, back healthy
