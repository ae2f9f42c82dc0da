"""Fault injection (issue 15): HOSVs that fail mid-task, and what the rest of the team can still do.

The paper's motivation is fail-safe design — robots that complete their task "even when they can no
longer be controlled" — but its experiment only removes communication. This module makes HOSVs fail:

* ``stop``: the HOSV halts where it is, for good. It keeps what it holds (a beam in place stays in
  place, a beam on its way stays on board and claimed), its claim on a vertex and its slot in a bay; it
  never connects a vertex, and its own waits no longer count as a deadlock (it senses nothing). In
  every later iteration it is back at that place in that state from step 0: the iteration's reset is
  the learning's abstraction, the wreck stays where it broke down (docs/model.md, fault choice F2).
* ``leave``: the HOSV leaves the team: it gives up its bay slot and its claims; a beam it carries is
  lost for that iteration (the stock is not refilled, a placed but unfixed beam is taken away). In
  later iterations it does not take part.
* ``slow``: from then on, travelling one cell takes ``factor`` steps (it advances on the steps where
  ``floor(m / k)`` grows, m counting its moving steps).
* ``sensor``: from then on, one condition field of its detector reads a fixed value.

A fault struck at iteration *i* lasts to the end of the run, or until the start of iteration
``i + recover_after``, when the HOSV is back at the JEM, healthy, with the strengths it had.

How it is wired, without touching the hot loop: :class:`FaultSchedule` (one per learning run) says
at the start of each iteration which HOSVs have a fault (a :class:`FaultPlan` each). Those HOSVs are
:class:`FaultyHosv` objects and run :func:`life` (every-step) or :func:`life_at_decision_points` —
the plain process of :mod:`truss_des.sim.reference` with a strike point at each decision — in *both*
forms of the simulation, so the two forms agree by construction; every other HOSV runs as before. A
fault-free configuration builds no schedule, no plan and no extra event: its trace is unchanged.

Random faults (``faults.rate`` = p) come from a generator of their own, seeded from the run's seed
and a fixed tag, never from the HOSVs' streams: switching them on changes no HOSV's draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from truss_des.config import SENSOR_FIELDS, Config
from truss_des.sim import reference
from truss_des.sim.hosv import BUILD, CONNECT, RETURN, Hosv
from truss_des.sim.truss import Truss

if TYPE_CHECKING:
    from truss_des.sim.world import World

STOP, LEAVE, SLOW, SENSOR = "stop", "leave", "slow", "sensor"
HALTING = (STOP, LEAVE)  # modes after which the HOSV does nothing any more (and learns nothing)
FAULT_STREAM_TAG = 0x6661756C7473  # "faults": the random faults' generator is SeedSequence([seed, tag])
# the state index is ((previous_action * 4 + location) * 2 + beams_remain) * 2 + connected
_FIELD_ORDER = tuple(SENSOR_FIELDS)
_SIZES = (4, 4, 2, 2)


def misread(state: int, field_name: str, value: int) -> int:
    """``state`` with condition field ``field_name`` replaced by ``value`` (a stuck sensor)."""
    parts = []
    for size in reversed(_SIZES):
        parts.append(state % size)
        state //= size
    parts.reverse()  # previous action, location, beams remain, connected
    parts[_FIELD_ORDER.index(field_name)] = value
    p, loc, rem, conn = parts
    return ((p * 4 + loc) * 2 + rem) * 2 + conn


@dataclass(frozen=True)
class FaultRecord:
    """A fault as it struck (or, at ``step`` 0 of a later iteration, as it goes on): what is stored.

    ``holding`` is the beam the HOSV held or carried at that moment (-1: one taken back to the JEM),
    ``place`` where it was, ``origin`` ``"listed"`` or ``"random"``, ``event`` ``"strike"`` (it
    failed here) or ``"recover"`` (it is back, healthy, from this iteration on).
    """

    iteration: int
    step: int
    hosv: int
    mode: str
    event: str = "strike"
    origin: str = "listed"
    parameters: dict[str, Any] = field(default_factory=dict)
    holding: int | None = None
    place: str | None = None
    position: int | None = None


@dataclass
class Wreck:
    """Where and how a stopped HOSV halted: restored at step 0 of every later iteration."""

    position: int
    task: int | None
    target: int | None
    target_cell: int
    at_target: bool
    carrying: bool


@dataclass
class FaultPlan:
    """One HOSV's fault within one iteration: when it strikes (``step``), or that it goes on from the start."""

    hosv: int
    mode: str
    step: int
    origin: str
    factor: float | None = None
    field: str | None = None
    value: int | None = None
    recover_after: int | None = None
    ongoing: bool = False  # struck in an earlier iteration: in force from step 0, no new strike
    wreck: Wreck | None = None  # stop, ongoing: where it stands
    struck_at: int | None = None  # the step it struck at in this iteration
    moving_steps: int = 0  # slow: steps it spent trying to move since the fault
    record: FaultRecord | None = None

    @property
    def in_force(self) -> bool:
        return self.ongoing or self.struck_at is not None

    @property
    def parameters(self) -> dict[str, Any]:
        values = {"factor": self.factor, "field": self.field, "value": self.value,
                  "recover_after": self.recover_after}
        return {name: value for name, value in values.items() if value is not None}

    def advances(self) -> bool:
        """slow: whether this moving step takes it one cell further (every k-th one, for whole k)."""
        self.moving_steps += 1
        k = self.factor
        return math.floor(self.moving_steps / k) > math.floor((self.moving_steps - 1) / k)


class FaultyHosv(Hosv):
    """An HOSV with a fault planned in this iteration; the plain process of :mod:`reference` drives it."""

    __slots__ = ("plan", "halted", "fault")

    def __init__(self, agent, world, every_step: bool, period: int, plan: FaultPlan) -> None:
        super().__init__(agent, world, every_step, period, plain_events=True)
        self.plan = plan
        self.halted = False  # stopped: connects nothing, waits for nothing
        self.fault: str | None = None  # the mode once in force

    def sense(self) -> int:
        state = Hosv.sense(self)
        plan = self.plan
        if self.fault == SENSOR:
            state = misread(state, plan.field, plan.value)
        return state

    def _move_one_cell(self, patience: float):
        """A slow HOSV spends k steps per cell: on a step that does not advance it stays where it is."""
        if (self.fault == SLOW and self.target_cell != self.position and not self.plan.advances()):
            yield from self._end_of_step(self.env.now)
            return True
        return (yield from Hosv._move_one_cell(self, patience))


# --- what a fault does to the world --------------------------------------------------------------


def _holding(hosv: Hosv) -> int | None:
    if not hosv.carrying:
        return None
    return hosv.target if hosv.task == BUILD else -1


def _place(hosv: Hosv) -> str:
    from truss_des.sim.deadlock import _place as place_of

    return place_of(hosv)


def strike(hosv: FaultyHosv, plan: FaultPlan, iteration: int) -> None:
    """The fault takes effect now, at a decision point of ``hosv``."""
    now = int(hosv.env.now)
    plan.struck_at = now
    plan.record = FaultRecord(iteration, now, hosv.id, plan.mode, "strike", plan.origin, plan.parameters,
                              _holding(hosv), _place(hosv), hosv.position)
    hosv.fault = plan.mode
    if plan.mode == STOP:
        plan.wreck = Wreck(hosv.position, hosv.task, hosv.target, hosv.target_cell, hosv.at_target, hosv.carrying)
        _halt(hosv)
    elif plan.mode == LEAVE:
        _depart(hosv)


def _halt(hosv: FaultyHosv) -> None:
    hosv.halted = True
    hosv.wait_since = hosv.blocked_since = hosv.blocked_bay = None


def _depart(hosv: FaultyHosv) -> None:
    """Leave the team: give up the bay slot and every claim; a beam on board is lost for this iteration."""
    world = hosv.world
    hosv._leave_task()  # releases a claim; a placed, unfixed beam is taken out of the truss
    hosv.carrying = False  # not given back to the stock
    hosv.task = hosv.target = None
    bay = world.cell_bay[hosv.position]
    if bay >= 0:
        world.move(hosv, bay, hosv.bay_request, -1)
    hosv.bay_request = None
    hosv.position, hosv.target_cell = 0, 0
    _halt(hosv)


def restore_wreck(hosv: FaultyHosv, wreck: Wreck) -> None:
    """At step 0 of a later iteration, before anything runs: the stopped HOSV stands where it stopped."""
    world = hosv.world
    hosv.fault = STOP
    hosv.position, hosv.task, hosv.target = wreck.position, wreck.task, wreck.target
    hosv.target_cell, hosv.at_target, hosv.carrying = wreck.target_cell, wreck.at_target, wreck.carrying
    bay = world.cell_bay[wreck.position]
    if bay >= 0:
        request = world.bays[bay].request()  # granted at once: nothing else holds a slot at step 0
        world.move(hosv, -1, None, bay)
        hosv.bay_request = request
    if wreck.carrying:
        world.stock -= 1
    if wreck.task == BUILD and wreck.carrying:
        world.beam_claim[wreck.target] = hosv
        if wreck.at_target:
            world.beam_placed[wreck.target] = True
    elif wreck.task == CONNECT:
        world.vertex_claim[wreck.target] = hosv
    _halt(hosv)


# --- the processes of faulty HOSVs (both forms) --------------------------------------------------


def out_of_action(hosv: FaultyHosv, plan, iteration: int) -> bool:
    """The strike point of both processes: the fault strikes at the first decision at or after its step;
    whether the HOSV is halted (stopped or left) from now on."""
    if plan.struck_at is None and not plan.ongoing and hosv.env.now >= plan.step:
        strike(hosv, plan, iteration)
    return hosv.halted


def life(hosv: FaultyHosv, iteration: int):
    """Every-step mode: :func:`reference.life` with the fault's strike point at each decision."""
    env, world, plan = hosv.env, hosv.world, hosv.plan
    while not world.end.triggered:
        yield reference.decision_phase(env)
        if world.deadlocked_now():
            return
        if out_of_action(hosv, plan, iteration):
            return
        action, performed = hosv._fire()
        if hosv._travelling(action, performed):
            yield from hosv._move_one_cell(1)
        else:
            hosv.blocked_since = hosv.blocked_bay = None
            yield env.timeout(1)


def life_at_decision_points(hosv: FaultyHosv, iteration: int):
    """Decision-point mode: :meth:`Hosv.life_at_decision_points`, the fault striking at the first
    decision at or after its step (a trip under way is finished first)."""
    env, world, plan = hosv.env, hosv.world, hosv.plan
    while not world.end.triggered:
        yield hosv.decision_phase(env)
        if world.deadlocked_now():
            return
        if out_of_action(hosv, plan, iteration):
            return
        action, performed = hosv._fire()
        if hosv._travelling(action, performed):
            while not hosv.at_target and hosv.task is not None and not world.end.triggered:
                patience = hosv.period if hosv.blocked_since is None else hosv.period - (env.now - hosv.blocked_since)
                moved = yield from hosv._move_one_cell(max(patience, 0))
                if not moved:
                    yield hosv.decision_phase(env)
                    if world.deadlocked_now():
                        return
        elif action == 0 and hosv.wait_since is not None:
            hosv.signal = env.event()
            yield hosv.signal | env.timeout(max(hosv.period - (env.now - hosv.wait_since), 0))
        else:
            yield env.timeout(1)


def build_hosvs(agents, world: World, every_step: bool, period: int, plain: bool,
                plans: dict[int, FaultPlan]) -> list[Hosv]:
    """The iteration's HOSVs: a :class:`FaultyHosv` for each one with a plan, the usual kind otherwise."""
    return [FaultyHosv(agent, world, every_step, period, plans[agent.id]) if agent.id in plans
            else Hosv(agent, world, every_step, period, plain_events=plain) for agent in agents]


def prepare(hosvs: list[Hosv], iteration: int):
    """Put ongoing faults in force at step 0 (wrecks in place, leavers gone); the processes of the faulty
    HOSVs by id (``None``: no process at all, it does nothing this iteration)."""
    processes: dict[int, Any] = {}
    for hosv in hosvs:
        if not isinstance(hosv, FaultyHosv):
            continue
        plan = hosv.plan
        if plan.ongoing:
            hosv.fault = plan.mode
            plan.record = FaultRecord(iteration, 0, hosv.id, plan.mode, "ongoing", plan.origin, plan.parameters)
            if plan.mode == STOP:
                restore_wreck(hosv, plan.wreck)
            elif plan.mode == LEAVE:
                _halt(hosv)
            if hosv.halted:
                processes[hosv.id] = None
                continue
        processes[hosv.id] = (life(hosv, iteration) if hosv.every_step
                              else life_at_decision_points(hosv, iteration))
    return processes


# --- the schedule of one learning run -------------------------------------------------------------


@dataclass
class _Active:
    plan: FaultPlan
    since: int  # the iteration it struck in
    until: int | None  # the first iteration it is over (recovered); None: for good


class FaultSchedule:
    """Which HOSV fails when, over a learning run: the listed faults, the random ones, and what persists."""

    def __init__(self, config: Config) -> None:
        self.config = config
        faults = config.faults
        self.listed = {(event.iteration, event.hosv): event for event in faults.events}
        self.last_listed = max((event.iteration for event in faults.events), default=0)
        self.rate = faults.rate
        self.template = faults.random_template
        self.rng = (np.random.Generator(np.random.PCG64(np.random.SeedSequence([config.seed, FAULT_STREAM_TAG])))
                    if self.rate > 0 else None)
        self.active: dict[int, _Active] = {}
        self.pending: dict[int, FaultPlan] = {}  # struck too late in its iteration: strikes at step 0 of the next
        self.truss = Truss(config.truss.triangles, config.truss.geometry)
        self.recovered: list[FaultRecord] = []
        self.recoveries_due: set[int] = set()  # iterations at which some temporary fault ends

    # -- planning -------------------------------------------------------------------------------

    def plan(self, iteration: int) -> dict[int, FaultPlan]:
        """The plans of the HOSVs with a fault in ``iteration`` (called once per iteration, in order)."""
        self.recovered = []
        for hosv, active in list(self.active.items()):
            if active.until is not None and active.until <= iteration:
                del self.active[hosv]
                self.recovered.append(FaultRecord(iteration, 0, hosv, active.plan.mode, "recover",
                                                  active.plan.origin, active.plan.parameters))
        plans: dict[int, FaultPlan] = {}
        for hosv, active in self.active.items():
            old = active.plan
            plans[hosv] = FaultPlan(hosv, old.mode, 0, old.origin, old.factor, old.field, old.value,
                                    old.recover_after, ongoing=True, wreck=old.wreck, moving_steps=old.moving_steps)
        for hosv, plan in self.pending.items():
            plans.setdefault(hosv, plan)
        self.pending = {}
        for hosv in range(self.config.hosv):
            event = self.listed.get((iteration, hosv))
            if event is not None and hosv not in plans:
                plans[hosv] = FaultPlan(hosv, event.mode, event.step, "listed", event.factor, event.field,
                                        event.value, event.recover_after)
        if self.rng is not None:
            template = self.template
            for hosv in range(self.config.hosv):  # two draws per HOSV and iteration, whatever happens
                chance, step = self.rng.random(), int(self.rng.integers(template.within))
                if chance < self.rate and hosv not in plans:
                    plans[hosv] = FaultPlan(hosv, template.mode, step, "random", template.factor, template.field,
                                            template.value, template.recover_after)
        return plans

    def settle(self, iteration: int, plans: dict[int, FaultPlan]) -> tuple[FaultRecord, ...]:
        """After the iteration: note what struck (and persists), carry over what did not; the records."""
        records = list(self.recovered)
        for hosv, plan in sorted(plans.items()):
            if plan.ongoing:
                records.append(plan.record)
                self.active[hosv].plan.moving_steps = plan.moving_steps
                continue
            if plan.struck_at is None:  # the iteration ended before the fault's step
                plan.step = 0
                self.pending[hosv] = plan
                continue
            records.append(plan.record)
            until = iteration + plan.recover_after if plan.recover_after is not None else None
            if until is not None:
                self.recoveries_due.add(until)
            self.active[hosv] = _Active(plan, iteration, until)
        return tuple(records)

    def resets_convergence(self, iteration: int, records: tuple[FaultRecord, ...]) -> bool:
        """A new regime starts here (a fault struck, or one ended): convergence is counted afresh."""
        return any(record.event in ("strike", "recover") for record in records)

    def settled(self, iteration: int) -> bool:
        """Nothing about the faults changes after ``iteration``: the run may stop (converged, frozen)."""
        return (self.rate == 0 and iteration >= self.last_listed and not self.pending
                and not any(due > iteration for due in self.recoveries_due))

    # -- can the task still be done? --------------------------------------------------------------

    def impossible(self) -> str | None:
        """Why the truss can never be built again with the faults in force for good, or None.

        Sound, not complete: each reason is a proof (see docs/model.md, fault choice F6); a team that
        cannot build for a reason not listed here runs its budget out.
        """
        permanent = {hosv: a.plan for hosv, a in self.active.items() if a.until is None and a.plan.mode in HALTING}
        if not permanent:
            return None
        truss = self.truss
        held_in_place: set[int] = set()
        for hosv, plan in sorted(permanent.items()):
            wreck = plan.wreck
            if plan.mode != STOP or wreck is None:
                continue
            if wreck.task == CONNECT:
                return (f"HOSV {hosv} stopped for good {'at' if wreck.at_target else 'on its way to'} vertex "
                        f"{wreck.target}, which no other HOSV may connect")
            if wreck.carrying and wreck.task == BUILD and not wreck.at_target:
                return (f"HOSV {hosv} stopped for good carrying beam {wreck.target} short of its location: the beam "
                        "can never be placed")
            if wreck.carrying and wreck.task == RETURN:
                return f"HOSV {hosv} stopped for good carrying a beam back to the JEM: the truss is one beam short"
            if wreck.carrying and wreck.task == BUILD:
                held_in_place.add(wreck.target)
        working = self.config.hosv - len(permanent)
        need = 1 + min(sum(1 for beam in beams if beam not in held_in_place) for beams in truss.incident)
        if working < need:
            gone = ", ".join(f"{hosv} ({plan.mode})" for hosv, plan in sorted(permanent.items()))
            return (f"only {working} HOSV{'s' if working != 1 else ''} still work (failed for good: {gone}); "
                    f"connecting any vertex needs at least {need} at once (a connector and the holders of its beams)")
        return None
