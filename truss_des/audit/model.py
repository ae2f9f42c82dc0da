"""The typed result of an audit, and its JSON form.

An audit answers "why did this iteration deadlock?" from the stored history, so everything in it
is read from the database or derived from what was read — or, for a trace the run was stored without,
recomputed exactly from its configuration and seed (:mod:`truss_des.replay`), which a note says. The
dataclasses here are the contract between the library (:mod:`truss_des.audit.explain`), the text
and plot renderers and scripts that read ``--format json``; ``to_json`` is the one place the JSON
shape is made, and ``docs/audit.md`` documents it. Changing a key here is a breaking change: bump
``AUDIT_SCHEMA`` / ``LIST_SCHEMA``.

Codes follow the paper (section 3.4), as in the database; they and their labels are spelled in
:mod:`truss_des.vocabulary` (``Action``, ``Location``, ``DeadlockKind``). A local state is written as
a rule condition is, ``"previous-action location beams-remain connected"``, e.g. ``"1 3 1 0"``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from truss_des.vocabulary import ACTION_LABELS, LOCATION_LABELS
from truss_des.vocabulary import KIND_TITLES as KIND_TITLES  # re-exported: kind -> title

AUDIT_SCHEMA = "truss-des/audit/1"
LIST_SCHEMA = "truss-des/audit-list/1"

ACTIONS = ACTION_LABELS  # action code -> label
LOCATIONS = LOCATION_LABELS  # location code -> label


class AuditError(Exception):
    """What the user asked about is not in the database (no such run or iteration, or no deadlock).

    The database itself is fine, so this is a usage error (exit code 2); the message says what
    is there instead.
    """


@dataclass(frozen=True)
class RunInfo:
    """The run an audited iteration belongs to: the parameters that explain its behaviour."""

    id: int
    status: str
    method: str
    hosv: int
    seed: int
    firing: str
    deadlock_period: int
    iterations: int | None  # stored iterations
    zero_strength: str  # what roulette does when every matching rule has strength 0
    learner: str = "profit-sharing"  # learning.learner: "q-learning" chooses epsilon-greedily, not by roulette
    q_schedule: tuple[float, float, float] | None = None  # q-learning: q_epsilon, q_epsilon_decay, q_epsilon_min


@dataclass(frozen=True)
class IterationInfo:
    number: int
    outcome: str
    steps: int
    fired_count: int
    beams_placed: int
    vertices_connected: int


@dataclass(frozen=True)
class FaultNote:
    """An HOSV that had failed when the deadlock was detected (issue 15), and who waited for it.

    ``iteration`` and ``step`` say when it failed (the iteration audited or an earlier one), ``holding``
    what it held then (a beam id, -1 a beam taken back, None nothing), ``waited_by`` the HOSVs whose
    wait names it in ``blocked_by``; ``sentence`` says all that in words."""

    hosv: int
    mode: str
    iteration: int
    step: int
    holding: int | None
    place: str | None
    parameters: dict[str, Any]
    waited_by: tuple[int, ...]
    sentence: str


@dataclass(frozen=True)
class Verdict:
    """The Fig. 7 kind and one sentence of evidence.

    ``recorded_reason`` is the sentence the simulation stored; ``reason`` is the audit's own,
    rebuilt from the waits. ``consistent`` is False when re-classifying the stored waits gives a
    different kind than the one stored (which would mean the classifier changed since the run).
    """

    kind: str
    title: str
    reason: str
    recorded_reason: str
    time: int
    detected_by: int
    consistent: bool
    # the finer pattern (DeadlockSubkind code) and what it means; stored since schema revision 0004,
    # derived from the stored waits for older deadlocks (subkind_recorded False then)
    subkind: str | None = None
    subkind_text: str | None = None
    subkind_recorded: bool = False
    # the HOSVs that had failed (faults, issue 15); the kinds above describe the others, the working team
    faults: tuple[FaultNote, ...] = ()


@dataclass(frozen=True)
class WaitNode:
    """One HOSV at the moment of detection."""

    hosv: int
    place: str
    position: int
    location: int
    holding: int | None  # beam id held; -1: a beam on board that is not being built (taken back)
    task: str | None
    waiting_for: str | None  # None, "connection", "beams", "passage"
    target: str | None
    since: int | None
    waited: int | None  # steps waited at detection
    blocked_by: tuple[int, ...]
    in_cycle: bool


@dataclass(frozen=True)
class WaitEdge:
    """``waiter`` waits for something (``waiting_for`` / ``target``) that ``holder`` holds or must bring."""

    waiter: int
    holder: int
    waiting_for: str
    target: str | None
    since: int | None
    holder_doing: str  # the holder's task and place, e.g. "build beam 0, beam 0 (0-1)"
    in_cycle: bool


@dataclass(frozen=True)
class WaitGraph:
    nodes: tuple[WaitNode, ...]
    edges: tuple[WaitEdge, ...]
    cycles: tuple[tuple[int, ...], ...]  # elementary cycles, each starting at its smallest HOSV
    cycles_truncated: bool = False  # more cycles than listed (see explain.CYCLE_LIMIT)


@dataclass(frozen=True)
class Span:
    """Consecutive firings of one HOSV with the same action, location and motion, merged.

    ``motion`` is ``travel`` (moved), ``blocked`` (a move asked for but refused a bay slot),
    ``wait`` (staying at its location before its beam or vertex is connected) or ``stay``.
    """

    hosv: int
    start: int
    end: int
    action: int
    location: int
    motion: str
    from_position: int
    to_position: int
    firings: int
    first_order: int
    last_order: int

    @property
    def duration(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class Firing:
    """One fired rule with its strength update and the chance of firing it before and after.

    ``p_before`` is the roulette probability of this rule among the rules matching ``state`` with
    the strengths this iteration ran with; ``p_after`` with the strengths the next iteration starts
    from. ``None`` when the run's rule table is not stored (a run that never finished).
    """

    hosv: int
    order: int
    time: int
    state: str
    rule_id: int | None
    action: int
    performed: bool
    position: int
    strength_before: float
    delta: float
    strength_after: float
    p_before: float | None
    p_after: float | None


@dataclass(frozen=True)
class Candidate:
    rule_id: int
    condition: str
    action: int
    strength_before: float
    strength_after: float
    p_before: float
    p_after: float
    fired: int  # how often it fired in this state in this iteration


@dataclass(frozen=True)
class Choice:
    """The rules matching one state an HOSV was in, and how this iteration's update moved their odds."""

    hosv: int
    state: str
    candidates: tuple[Candidate, ...]

    @property
    def is_choice(self) -> bool:
        return len(self.candidates) > 1


@dataclass(frozen=True)
class Audit:
    run: RunInfo
    iteration: IterationInfo
    verdict: Verdict
    graph: WaitGraph
    timeline: tuple[tuple[Span, ...], ...]  # one tuple of spans per HOSV, in HOSV order
    firings: tuple[Firing, ...]  # every HOSV's fired rules, by HOSV then order
    choices: tuple[Choice, ...]
    notes: tuple[str, ...] = ()
    query_seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The documented JSON shape (``docs/audit.md``)."""
        return {
            "schema": AUDIT_SCHEMA,
            "run": asdict(self.run),
            "iteration": asdict(self.iteration),
            "verdict": asdict(self.verdict),
            "wait_for": {
                "nodes": [_lists(asdict(n)) for n in self.graph.nodes],
                "edges": [asdict(e) for e in self.graph.edges],
                "cycles": [list(c) for c in self.graph.cycles],
                "cycles_truncated": self.graph.cycles_truncated,
            },
            "timeline": [
                {"hosv": hosv, "spans": [dict(asdict(s), duration=s.duration) for s in spans]}
                for hosv, spans in enumerate(self.timeline)
            ],
            "fired_rules": [asdict(f) for f in self.firings],
            "choices": [
                {"hosv": c.hosv, "state": c.state, "candidates": [asdict(k) for k in c.candidates]}
                for c in self.choices
            ],
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class DeadlockSummary:
    """One row of a run's deadlock list."""

    iteration: int
    time: int
    kind: str
    detected_by: int
    involved: tuple[int, ...]  # HOSVs waiting for something at detection
    reason: str
    subkind: str | None = None  # as stored (NULL for deadlocks stored before schema revision 0004)


@dataclass(frozen=True)
class DeadlockList:
    run: RunInfo
    kind_filter: str | None
    deadlocks: tuple[DeadlockSummary, ...]  # after the filter, in iteration order
    distribution: dict[str, int] = field(default_factory=dict)  # every deadlock of the run, by kind
    outcomes: dict[str, int] = field(default_factory=dict)  # every iteration of the run, by outcome
    notes: tuple[str, ...] = ()  # e.g. that the deadlocks were replayed (a run stored with --trace outcomes)

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": LIST_SCHEMA,
            "run": asdict(self.run),
            "kind_filter": self.kind_filter,
            "outcomes": dict(self.outcomes),
            "distribution": dict(self.distribution),
            "deadlocks": [_lists(asdict(d)) for d in self.deadlocks],
            "notes": list(self.notes),
        }


def _lists(data: dict[str, Any]) -> dict[str, Any]:
    """Tuples become lists so the dict equals its JSON round trip."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}
