"""An HOSV as a SimPy process: detector, effector and the rule firing loop (Fig. 1, section 3.2).

Each HOSV senses only its own local state (previous action, where it is, whether beams remain at
the JEM, whether the beam or vertex at its location is connected), fires one rule by roulette and
carries out its action. An HOSV carries a beam or connects beams, never both (section 3.2, i).

Two firing modes (docs/model.md, open choice 5):

* ``every_step``: a rule fires every step; travelling one cell takes one step, so "continue" and
  "stay" are rules like any other (Fig. 8, rules 3 and 4). A wait is a sequence of stays; it is a
  deadlock when it reaches the deadlock period.
* ``decision_point``: a rule fires only at the JEM, on arrival and when a wait ends; a trip is one
  firing, and a wait is ``signal | timeout(remaining patience)``.

In both, moving into a full bay is ``request | timeout(patience)`` — the resource-contention
timeout that detects deadlock kind (c).

Every-step mode runs in one of two forms that give the same runs bit for bit: the fast
:meth:`Hosv.life`, and the plain reference form of :mod:`truss_des.sim.reference`, built from this
class's delegated methods (:meth:`Hosv._fire`, :meth:`Hosv._move_one_cell`). Decision-point mode
runs the delegated methods in both forms, with lean or with SimPy's own events.
"""

from __future__ import annotations

from heapq import heappush
from itertools import count

import simpy

from truss_des.sim import reference
from truss_des.sim.agent import Agent
from truss_des.sim.events import DecisionPhase, FirstOf, Step, scheduler, withdraw_request
from truss_des.sim.world import World
from truss_des.vocabulary import Action, Location, Task

# The codes of truss_des.vocabulary as plain ints, bound once: the hot loop compares and stores these,
# never the IntEnum members (an enum attribute lookup and comparison is a Python-level call, and a
# member in the trace would change its repr).
STAY, BRING_BEAM, GO_CONNECT, GO_BACK = (a.value for a in (Action.STAY, Action.BRING_BEAM, Action.GO_CONNECT,
                                                             Action.GO_BACK))
BUILD, CONNECT, RETURN = (t.value for t in (Task.BUILD, Task.CONNECT, Task.RETURN))
JEM, CONSTRUCTION, CONNECTING, SPACE = (loc.value for loc in (Location.JEM, Location.CONSTRUCTION,
                                                              Location.CONNECTING, Location.SPACE))
TASK_NAMES = {task.value: task.label for task in Task}
FIRING_FIELDS = 6  # entries per firing in Hosv.trace


class Hosv:
    """One robot's body in one iteration, driven by its persistent :class:`Agent`."""

    __slots__ = ("agent", "id", "world", "env", "every_step", "period", "actions", "position", "bay_request",
                 "task", "target", "target_cell", "at_target", "carrying", "previous_action", "wait_since",
                 "blocked_since", "blocked_bay", "signal", "trace", "decision_phase", "first_of")
    # a healthy HOSV: never halted, no fault (class attributes, slots of truss_des.sim.faults.FaultyHosv)
    halted = False
    fault: str | None = None

    def __init__(self, agent: Agent, world: World, every_step: bool, period: int, plain_events: bool = False) -> None:
        """``plain_events``: make the events of the delegated methods with SimPy's own constructors
        (the reference form, :mod:`truss_des.sim.reference`) instead of the lean ones of
        :mod:`truss_des.sim.events`; the run is the same either way."""
        self.agent = agent
        self.id = agent.id
        self.world = world
        self.env: simpy.Environment = world.env
        self.every_step = every_step
        self.period = period
        self.actions = agent.actions
        self.position = 0
        self.bay_request: simpy.resources.resource.Request | None = None
        self.task: int | None = None
        self.target: int | None = None
        self.target_cell = 0
        self.at_target = False
        self.carrying = False  # a beam is on board (being brought, held in place, or taken back)
        self.previous_action = 0  # every iteration starts with "stay" at the JEM (Fig. 8, rule 1)
        self.wait_since: int | None = None  # waiting for its routine at a location
        self.blocked_since: int | None = None  # waiting for a slot in a bay
        self.blocked_bay: int | None = None
        self.signal: simpy.Event | None = None
        # what it fired, flat: (time, state, rule, action, performed, position) per firing, one after
        # the other; plain numbers in one list, so millions of firings leave the garbage collector idle
        self.trace: list[int | bool | None] = []
        if plain_events:
            self.decision_phase, self.first_of = reference.decision_phase, reference.first_of
        else:
            self.decision_phase, self.first_of = DecisionPhase, FirstOf

    @property
    def fired(self) -> list[tuple[int, int, int | None, int, bool, int]]:
        """The firings as (time, state index, rule id, action, performed, position) tuples."""
        trace = self.trace
        return list(zip(*(trace[k::FIRING_FIELDS] for k in range(FIRING_FIELDS))))

    @property
    def fired_count(self) -> int:
        return len(self.trace) // FIRING_FIELDS

    # --- detector --------------------------------------------------------------------------------

    @property
    def location(self) -> int:
        if self.position == 0:
            return JEM
        if self.at_target:
            return CONSTRUCTION if self.task == BUILD else CONNECTING
        return SPACE

    def sense(self) -> int:
        """The state index of (previous action, location, beams remain, connected): the detector.

        Both forms of the process call this one function for every fired rule (:meth:`life`
        through a local name), so the local state the rules match is defined here only.
        """
        world = self.world
        if self.position == 0:
            location, connected = JEM, 0
        elif self.at_target:
            if self.task == BUILD:
                location, connected = CONSTRUCTION, world.beam_fixed[self.target]
            else:
                location, connected = CONNECTING, world.vertex_connected[self.target]
        else:
            location, connected = SPACE, 0
        return ((self.previous_action * 4 + location) * 2 + (world.stock > 0)) * 2 + connected

    # --- effector: what an action changes in the world -----------------------------------------

    def decide(self, action: int) -> bool:
        """Carry out the decision part of ``action``; False when it cannot be done (acts as stay)."""
        world = self.world
        if action == STAY:
            return True
        if action == BRING_BEAM:
            if self.carrying and self.task == BUILD:
                return not self.at_target
            if not self.carrying:
                if self.position != 0 or world.stock == 0:
                    return False
            beam = world.free_beam()
            if beam is None:
                return False
            if not self.carrying:
                world.stock -= 1
                self.carrying = True
            self._leave_task()
            self._start(BUILD, beam, world.beam_cell(beam))
            world.beam_claim[beam] = self
            return True
        if action == GO_CONNECT:
            if self.carrying:
                return False
            if self.task == CONNECT and not world.vertex_connected[self.target]:
                return not self.at_target
            vertex = world.free_vertex()
            if vertex is None:
                return False
            self._leave_task()
            self._start(CONNECT, vertex, world.vertex_cell(vertex))
            world.vertex_claim[vertex] = self
            return True
        # GO_BACK: go back to the JEM, taking an unconnected beam back with it
        if self.position == 0:
            return False
        self._leave_task()
        self._start(RETURN, None, 0)
        return True

    def _start(self, task: int, target: int | None, cell: int) -> None:
        self.task, self.target, self.target_cell, self.at_target = task, target, cell, False

    def _leave_task(self) -> None:
        world = self.world
        if self.task == BUILD and self.carrying:
            if self.at_target:
                world.unplace(self.target)
            else:
                world.beam_claim[self.target] = None
        elif self.task == CONNECT and not world.vertex_connected[self.target]:
            world.vertex_claim[self.target] = None
        self.wait_since = None
        self.at_target = False

    def routine_done(self) -> None:
        """The world finished this HOSV's routine (its beam or vertex got connected)."""
        self.wait_since = None
        if self.task == BUILD:
            self.carrying = False
        if self.signal is not None and not self.signal.triggered:
            self.signal.succeed()

    def _arrive(self) -> None:
        world = self.world
        if self.task == RETURN:
            if self.carrying:
                world.stock += 1
                self.carrying = False
            self.task, self.target = None, None
            return
        self.at_target = True
        self.wait_since = self.env.now
        if self.task == BUILD:
            world.place(self, self.target)
        else:
            world.try_connect(self.target)

    # --- movement through the corridor ---------------------------------------------------------

    def _step_into(self, nxt: int, bay: int, request) -> None:
        """Move to cell ``nxt``: leave the current bay (if any) and hold ``request``'s slot in ``bay``."""
        world = self.world
        world.move(self, world.cell_bay[self.position], self.bay_request, bay)
        self.bay_request = request
        self.position = nxt
        self.blocked_since = self.blocked_bay = None

    def _move_one_cell(self, patience: float):
        """Move one cell toward the target (or settle in the current one); False if blocked."""
        env, world = self.env, self.world
        start = env.now
        step = (self.target_cell > self.position) - (self.target_cell < self.position)
        if step:
            nxt = self.position + step
            bay = world.cell_bay[nxt]
            request = None
            if bay >= 0:
                request = world.bays[bay].request()
                if not request.triggered:
                    return (yield from self._wait_for_slot(request, nxt, bay, patience))
            self._step_into(nxt, bay, request)
        yield from self._end_of_step(start)
        return True

    def _end_of_step(self, start: float):
        """Let the rest of the step that began at ``start`` pass, then arrive if this was the last cell."""
        remaining = start + 1 - self.env.now
        if remaining > 0:
            yield self.env.timeout(remaining)
        if self.position == self.target_cell:
            self._arrive()

    def _wait_for_slot(self, request, nxt: int, bay: int, patience: float):
        """Wait at most ``patience`` for ``request``, a slot in the full ``bay``, then step in; False if none came.

        This is the resource-contention timeout that detects deadlock kind (c).
        """
        env = self.env
        start = env.now
        if self.blocked_since is None:
            self.blocked_since, self.blocked_bay = start, bay
        yield self.first_of(env, request, env.timeout(patience))  # request | timeout
        if not request.triggered:
            request.cancel()
            return False
        self._step_into(nxt, bay, request)
        yield from self._end_of_step(start)
        return True

    # --- the process ---------------------------------------------------------------------------

    def _fire(self) -> tuple[int, bool]:
        state = self.sense()
        rule = self.agent.choose(state)
        action = 0 if rule is None else self.actions[rule]
        performed = self.decide(action)
        self.trace.extend((self.env.now, state, rule, action, performed, self.position))
        self.previous_action = action if performed else 0  # "a previously performed action" (§3.4)
        return action, performed

    def _travelling(self, action: int, performed: bool) -> bool:
        return performed and action != 0 and self.task is not None and not self.at_target

    def life(self):
        """Every-step mode: one fired rule and one action per step; the fast form of :func:`reference.life`.

        The hot loop of the whole tool (one pass per fired rule), so the common cases are written
        out here rather than delegated to :meth:`_fire`, :meth:`Agent.choose` and
        :meth:`_move_one_cell`: the once-per-instant deadlock check is skipped without a call when
        another HOSV already made it, a single matching rule is taken without the roulette, a move
        into open space or into a bay with room is done in place, and a move into a full bay waits
        as :meth:`_wait_for_slot` does. Sensing is not written out: :meth:`sense` is the one
        definition of the state. Its events are the reusable ones of :mod:`truss_des.sim.events`.
        The events scheduled, their order and the trace are exactly those of the reference form
        (``tests/test_sim_fast_path.py``; every simulation test runs on both).
        """
        env, world = self.env, self.world
        agent = self.agent
        choose, decide, record, sense = agent.choose, self.decide, self.trace.extend, self.sense
        only, strengths, single_at_zero = agent.only, agent.strengths, agent.single_fires_at_zero
        actions = self.actions
        cell_bay, bays = world.cell_bay, world.bays
        # one DecisionPhase and one Step, scheduled again and again (see sim/events.py),
        phase, tick = DecisionPhase.idle(env), Step.idle(env)
        wait = FirstOf.idle(env)  # and one request | tick, for a full bay
        check = wait._check
        # scheduled as env.schedule would, without the call: heappush(queue, (time, priority, next(ids), event))
        queue, ids = scheduler(env)
        phase_priority, tick_priority = phase.PRIORITY, tick.PRIORITY
        # one pass per step: every way through it ends at now + 1 (at the tick, or after a full bay's
        # wait, which the tick bounds), so the time is counted here rather than read from SimPy
        for now in count(env.now):
            if world.outcome is not None:  # world.end.triggered, as a plain attribute
                return
            phase.callbacks = []
            heappush(queue, (now, phase_priority, next(ids), phase))
            yield phase
            if now == world.checked_at:
                if world.outcome is not None:
                    return
            elif world.deadlocked_now():
                return
            # _fire(), written out
            position = self.position
            state = sense()
            rule = only[state]  # Agent.choose's first case, written out: most states have one rule
            if rule is None or not (single_at_zero or strengths[rule] > 0.0):
                rule = choose(state)
            action = 0 if rule is None else actions[rule]
            performed = decide(action) if action else True
            record((now, state, rule, action, performed, position))
            if performed:
                self.previous_action = action  # "a previously performed action" (section 3.4)
                moving = action and self.task is not None and not self.at_target
            else:
                self.previous_action = 0
                moving = False
            if moving:
                direction = (self.target_cell > position) - (self.target_cell < position)
                if direction:
                    nxt = position + direction
                    bay = cell_bay[nxt]
                    if bay < 0:
                        self._step_into(nxt, bay, None)
                    else:
                        resource = bays[bay]
                        request = resource.request()
                        if request not in resource.users:  # not granted at once (request.triggered, without the call)
                            # the bay is full: _wait_for_slot(request, nxt, bay, 1), written out, with
                            # the tick as its timeout (request | timeout(1))
                            if self.blocked_since is None:
                                self.blocked_since, self.blocked_bay = now, bay
                            tick.callbacks = []
                            heappush(queue, (now + 1, tick_priority, next(ids), tick))
                            wait.callbacks, wait.waiting = [], True  # FirstOf(env, request, tick), reused
                            request.callbacks.append(check)
                            tick.callbacks.append(check)
                            yield wait
                            if request not in resource.users:  # no slot came within the step
                                withdraw_request(resource, request)  # request.cancel(), without its check
                                continue
                            # a slot came within the step; if before the tick, the tick still fires at
                            # now + 1, normal priority, calling the triggered wait in vain: both are done
                            # before this HOSV's next decision reuses them
                            self._step_into(nxt, bay, request)
                            later = now + 1 - env.now
                            if later > 0:
                                yield env.timeout(later)
                            if self.position == self.target_cell:
                                self._arrive()
                            continue
                        self._step_into(nxt, bay, request)
            else:
                self.blocked_since = self.blocked_bay = None
            tick.callbacks = []
            heappush(queue, (now + 1, tick_priority, next(ids), tick))
            yield tick
            if moving and self.position == self.target_cell:
                self._arrive()

    def life_at_decision_points(self):
        """Decision-point mode: a rule fires at the JEM, on arrival, and when a wait ends."""
        env, world = self.env, self.world
        while not world.end.triggered:
            yield self.decision_phase(env)
            if world.deadlocked_now():
                return
            action, performed = self._fire()
            if self._travelling(action, performed):
                while not self.at_target and self.task is not None and not world.end.triggered:
                    patience = self.period if self.blocked_since is None else self.period - (env.now - self.blocked_since)
                    moved = yield from self._move_one_cell(max(patience, 0))
                    if not moved:  # the patience ran out: a deadlock, unless freed at this very instant
                        yield self.decision_phase(env)
                        if world.deadlocked_now():
                            return
            elif action == 0 and self.wait_since is not None:
                self.signal = env.event()
                yield self.signal | env.timeout(max(self.period - (env.now - self.wait_since), 0))
            else:
                yield env.timeout(1)
