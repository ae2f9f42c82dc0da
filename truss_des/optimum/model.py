"""The simulation's world as a plain state machine: one joint step of N HOSVs under every-step firing.

The optimum (``truss-des optimum``) searches over what a team *could* do in the SimPy world of
:mod:`truss_des.sim.world` and :mod:`truss_des.sim.hosv` with global information: at every step a
coordinator picks each HOSV's action (0 stay, 1 bring a beam, 2 go to a connecting location, 3 go
back), and the world answers exactly as the simulator does. A search cannot clone a SimPy
environment, so this module restates one step of that world as a function of a copyable state:

* the geometry is the simulator's own :class:`~truss_des.sim.truss.Truss`, the corridor, the bay
  capacity and the deadlock period come from the same :class:`~truss_des.config.Config` properties;
* the effector (:func:`_decide`, :func:`_leave_task`) and the routine (:func:`_arrive`,
  :func:`_try_connect`) are line-by-line restatements of ``Hosv.decide``, ``Hosv._leave_task``,
  ``Hosv._arrive`` and ``World.try_connect``;
* the order in which HOSVs decide within a step is tracked as the simulator's event queue makes it:
  processes resume in the order their step events were scheduled, so an HOSV that waited for a slot
  in a full bay and was let in during the step by an HOSV leaving that bay decides after the one that
  let it in from then on, and one still refused a slot decides after everyone else (SimPy resumes it
  through a condition scheduled when its step ends). A bay grants a freed slot to the first waiting
  request (SimPy's FIFO), and a granted HOSV moves in the same step.

The restatement is checked against the simulator: ``tests/test_optimum.py`` replays random schedules
(small bays, many refusals) in both forms of the SimPy world and in this model and requires the same
positions, outcome and steps at every step; every schedule the optimum prints is replayed in the
simulator too (:mod:`truss_des.optimum.replay`). Firing mode ``decision_point`` is not modelled.

The previous action, the rules and the strengths are not part of the state: with global information
the coordinator is not bound by the local state a rule matches (the ``complete`` rule set has a rule
for every local state and action, so any schedule can be fired; see docs/model.md, *The optimum*).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from truss_des.config import Config
from truss_des.sim.truss import Truss
from truss_des.vocabulary import Action, Task

STAY, BRING_BEAM, GO_CONNECT, GO_BACK = (a.value for a in Action)
BUILD, CONNECT, RETURN = Task.BUILD.value, Task.CONNECT.value, Task.RETURN.value

# one HOSV: a list [label, position, task, target, target_cell, at_target, carrying, wait_since, blocked_since]
LABEL, POS, TASK, TARGET, CELL, AT, CARRY, WAIT, BLOCKED = range(9)


@dataclass(frozen=True)
class Geometry:
    """What one step needs to know about the world that never changes: from the simulator's own sources."""

    beams: int
    vertices: int
    beam_ends: tuple[tuple[int, int], ...]
    incident: tuple[tuple[int, ...], ...]
    beam_cell: tuple[int, ...]
    vertex_cell: tuple[int, ...]
    cell_bay: tuple[int, ...]
    capacity: int
    period: int
    max_steps: int
    hosv: int

    @classmethod
    def of(cls, config: Config) -> Geometry:
        truss = Truss(config.truss.triangles, config.truss.geometry)
        space = config.space
        bay_cells = [space.jem_distance + k * space.bay_spacing for k in range(truss.bay_count)]
        cell_bay = [-1] * (bay_cells[-1] + 1)
        for bay, cell in enumerate(bay_cells):
            cell_bay[cell] = bay
        return cls(
            beams=len(truss.beams), vertices=truss.vertex_count,
            beam_ends=tuple((b.left, b.right) for b in truss.beams), incident=truss.incident,
            beam_cell=tuple(bay_cells[truss.bay_of_beam(b.id)] for b in truss.beams),
            vertex_cell=tuple(bay_cells[truss.bay_of_vertex(v)] for v in range(truss.vertex_count)),
            cell_bay=tuple(cell_bay), capacity=space.bay_capacity, period=config.deadlock_period,
            max_steps=config.iteration.max_steps, hosv=config.hosv,
        )


class State:
    """The world between two steps: time ``t``, after the arrivals of ``t``, before anyone decides at ``t``.

    ``hosvs`` is in decision order; each HOSV's ``LABEL`` is its index in the simulator (its agent).
    """

    __slots__ = ("t", "hosvs", "stock", "beam_claim", "placed", "fixed", "vertex_claim", "connected", "count",
                 "users", "outcome")

    def __init__(self, geometry: Geometry) -> None:
        self.t = 0
        # label, position, task, target, target cell, at target, carrying, wait since, blocked since
        self.hosvs = [[i, 0, None, None, 0, False, False, None, None] for i in range(geometry.hosv)]
        self.stock = geometry.beams
        self.beam_claim: list[int | None] = [None] * geometry.beams
        self.placed = [False] * geometry.beams
        self.fixed = [False] * geometry.beams
        self.vertex_claim: list[int | None] = [None] * geometry.vertices
        self.connected = [False] * geometry.vertices
        self.count = 0
        self.users = [0] * len([c for c in geometry.cell_bay if c >= 0])
        self.outcome: str | None = None  # "complete", "deadlock", "step_cap" once the iteration ended

    def copy(self) -> State:
        other = State.__new__(State)
        other.t, other.stock, other.count, other.outcome = self.t, self.stock, self.count, self.outcome
        other.hosvs = [h[:] for h in self.hosvs]
        other.beam_claim, other.placed, other.fixed = self.beam_claim[:], self.placed[:], self.fixed[:]
        other.vertex_claim, other.connected, other.users = self.vertex_claim[:], self.connected[:], self.users[:]
        return other

    def key(self) -> tuple:
        """Everything the future depends on, without labels or the clock: waits as their ages.

        Two states with equal keys have the same futures (the dynamics never read a label, and the
        deadlock check reads a wait's age only), so a search keeps the one reached first.
        """
        t = self.t
        people = tuple((h[POS], h[TASK], h[TARGET], h[AT], h[CARRY], None if h[WAIT] is None else t - h[WAIT],
                        None if h[BLOCKED] is None else t - h[BLOCKED]) for h in self.hosvs)
        return people, tuple(self.placed), tuple(self.fixed), tuple(self.connected), self.stock

    def split_key(self) -> tuple[tuple, tuple[int, ...]]:
        """:meth:`key` as (everything but the waits' ages, the ages): for dominance between states.

        A state whose waits are all at most as old as another's, with the rest equal, has every
        future the other has (the deadlock check is the only reader of an age, and it is monotone),
        so a search may drop the older one when it was not reached sooner.
        """
        t = self.t
        people = tuple((h[POS], h[TASK], h[TARGET], h[AT], h[CARRY], h[WAIT] is None, h[BLOCKED] is None)
                       for h in self.hosvs)
        ages = tuple(age for h in self.hosvs for age in (0 if h[WAIT] is None else t - h[WAIT],
                                                          0 if h[BLOCKED] is None else t - h[BLOCKED]))
        return (people, tuple(self.placed), tuple(self.fixed), tuple(self.connected), self.stock), ages

    def by_label(self) -> list[list]:
        found: list[list] = [None] * len(self.hosvs)  # type: ignore[list-item]
        for h in self.hosvs:
            found[h[LABEL]] = h
        return found


def initial(geometry: Geometry) -> State:
    """Every HOSV and every beam at the JEM, time 0, HOSVs deciding in the order of their index."""
    return State(geometry)


# --- the effector and the routine: Hosv.decide, Hosv._leave_task, Hosv._arrive, World.try_connect ------

def _free_beam(s: State) -> int | None:
    for beam, claim in enumerate(s.beam_claim):
        if claim is None and not s.placed[beam]:
            return beam
    return None


def _free_vertex(s: State) -> int | None:
    for vertex, claim in enumerate(s.vertex_claim):
        if claim is None and not s.connected[vertex]:
            return vertex
    return None


def _leave_task(s: State, h: list) -> None:
    if h[TASK] == BUILD and h[CARRY]:
        if h[AT]:
            s.placed[h[TARGET]] = False  # World.unplace
        s.beam_claim[h[TARGET]] = None
    elif h[TASK] == CONNECT and not s.connected[h[TARGET]]:
        s.vertex_claim[h[TARGET]] = None
    h[WAIT] = None
    h[AT] = False


def _start(h: list, task: int, target: int | None, cell: int) -> None:
    h[TASK], h[TARGET], h[CELL], h[AT] = task, target, cell, False


def _decide(g: Geometry, s: State, h: list, action: int) -> bool:
    """``Hosv.decide``: carry out the decision part of ``action``; False when it cannot be done."""
    if action == STAY:
        return True
    if action == BRING_BEAM:
        if h[CARRY] and h[TASK] == BUILD:
            return not h[AT]
        if not h[CARRY] and (h[POS] != 0 or s.stock == 0):
            return False
        beam = _free_beam(s)
        if beam is None:
            return False
        if not h[CARRY]:
            s.stock -= 1
            h[CARRY] = True
        _leave_task(s, h)
        _start(h, BUILD, beam, g.beam_cell[beam])
        s.beam_claim[beam] = h[LABEL]
        return True
    if action == GO_CONNECT:
        if h[CARRY]:
            return False
        if h[TASK] == CONNECT and not s.connected[h[TARGET]]:
            return not h[AT]
        vertex = _free_vertex(s)
        if vertex is None:
            return False
        _leave_task(s, h)
        _start(h, CONNECT, vertex, g.vertex_cell[vertex])
        s.vertex_claim[vertex] = h[LABEL]
        return True
    if h[POS] == 0:  # GO_BACK at the JEM
        return False
    _leave_task(s, h)
    _start(h, RETURN, None, 0)
    return True


def _routine_done(h: list) -> None:
    h[WAIT] = None
    if h[TASK] == BUILD:
        h[CARRY] = False


def _try_connect(g: Geometry, s: State, vertex: int, people: list[list]) -> None:
    if s.connected[vertex]:
        return
    claim = s.vertex_claim[vertex]
    if claim is None or not people[claim][AT]:
        return
    if any(not s.placed[beam] for beam in g.incident[vertex]):
        return
    s.connected[vertex] = True
    s.count += 1
    _routine_done(people[claim])
    for beam in g.incident[vertex]:
        if not s.fixed[beam]:
            s.fixed[beam] = True
            holder = s.beam_claim[beam]
            if holder is not None:
                other = people[holder]
                if other[CARRY] and other[TARGET] == beam:
                    _routine_done(other)
    if s.count == g.vertices and s.outcome is None:
        s.outcome = "complete"


def _arrive(g: Geometry, s: State, h: list, people: list[list]) -> None:
    if h[TASK] == RETURN:
        if h[CARRY]:
            s.stock += 1
            h[CARRY] = False
        h[TASK], h[TARGET] = None, None
        return
    h[AT] = True
    h[WAIT] = s.t
    if h[TASK] == BUILD:
        s.placed[h[TARGET]] = True
        left, right = g.beam_ends[h[TARGET]]
        _try_connect(g, s, left, people)
        _try_connect(g, s, right, people)
    else:
        _try_connect(g, s, h[TARGET], people)


# --- one step ----------------------------------------------------------------------------------------

def deadlocked(g: Geometry, s: State) -> bool:
    """``World.deadlocked_now``: some wait (at a location, or for a slot) has reached the deadlock period."""
    t = s.t
    for h in s.hosvs:
        if h[WAIT] is not None and t - h[WAIT] >= g.period:
            return True
        if h[BLOCKED] is not None and t - h[BLOCKED] >= g.period:
            return True
    return False


def step(g: Geometry, state: State, actions: dict[int, int] | list[int]) -> State:
    """The state one step later when HOSV ``label`` does ``actions[label]`` at ``state.t``.

    The result's ``outcome`` is set when the iteration ended at its time: ``complete`` (the last
    vertex connected by an arrival), ``step_cap``, or ``deadlock`` (found at the *start* of the step:
    then nobody acted and the result is the state itself, one step on is never reached).
    """
    s = state.copy()
    if s.outcome is not None:
        return s
    if deadlocked(g, s):
        s.outcome = "deadlock"
        return s
    people = s.by_label()
    t = s.t
    order: list[list] = []  # the order of the step events, hence of the next step's decisions
    refused: deque[list] = deque()
    waiting: dict[int, deque] = {}  # bay -> HOSVs whose request for a slot in it is queued, FIFO
    moving: set[int] = set()
    target_of: dict[int, int] = {}  # label -> the cell it asked to move into (while refused)

    def step_into(h: list, nxt: int) -> None:
        old = g.cell_bay[h[POS]]
        h[POS] = nxt
        h[BLOCKED] = None
        if old >= 0:
            s.users[old] -= 1
        order.append(h)
        if old >= 0 and waiting.get(old):  # the freed slot goes to the first queued request
            j = waiting[old].popleft()
            refused.remove(j)
            s.users[old] += 1
            step_into(j, target_of.pop(j[LABEL]))

    for h in list(s.hosvs):
        action = actions[h[LABEL]]
        performed = _decide(g, s, h, action) if action else True
        go = performed and action != STAY and h[TASK] is not None and not h[AT]
        if not go:
            h[BLOCKED] = None
            order.append(h)
            continue
        moving.add(h[LABEL])
        direction = (h[CELL] > h[POS]) - (h[CELL] < h[POS])
        if not direction:
            order.append(h)
            continue
        nxt = h[POS] + direction
        bay = g.cell_bay[nxt]
        if bay >= 0 and s.users[bay] >= g.capacity:  # a full bay: queue for a slot, within this step
            if h[BLOCKED] is None:
                h[BLOCKED] = t
            waiting.setdefault(bay, deque()).append(h)
            refused.append(h)
            target_of[h[LABEL]] = nxt
            continue
        if bay >= 0:
            s.users[bay] += 1
        step_into(h, nxt)
    for h in refused:  # still refused: resumed by a condition scheduled at the next step, after everyone
        moving.discard(h[LABEL])
        order.append(h)
    s.hosvs = order
    s.t = t + 1
    if s.t >= g.max_steps:  # the step cap's event comes before the step's arrivals
        s.outcome = "step_cap"
        return s
    for h in order:
        if h[LABEL] in moving and h[POS] == h[CELL]:
            _arrive(g, s, h, people)
    return s


def options(s: State, h: list) -> tuple[int, ...]:
    """The actions that can do different things for ``h`` in ``s``; any other one acts as stay.

    A sound reduction of the four actions (stay is always listed): an action the effector would
    refuse in every order of the step is left out, since it is a stay. Which of the listed ones
    succeed can still depend on the HOSVs deciding before ``h`` (a last beam, a last free vertex).
    """
    if h[POS] == 0 and not h[CARRY] and h[TASK] is None:
        return (STAY, BRING_BEAM, GO_CONNECT) if s.stock else (STAY, GO_CONNECT)
    found = [STAY]
    task, at = h[TASK], h[AT]
    if h[CARRY]:
        if task == BUILD:
            if not at:
                found.append(BRING_BEAM)
        else:
            found.append(BRING_BEAM)  # a returner with a beam turns round
    else:
        if h[POS] == 0 and s.stock:
            found.append(BRING_BEAM)
        if not (task == CONNECT and at and not s.connected[h[TARGET]]):
            found.append(GO_CONNECT)
    if h[POS] != 0:
        found.append(GO_BACK)
    return tuple(found)
