"""The fewest steps in which N HOSVs can build the truss: an exact search over the joint state.

Searches over :mod:`truss_des.optimum.model`, the simulator's world restated as a step function, with
two helpers: :mod:`truss_des.optimum.relax` (a proven lower bound from a CP-SAT flow relaxation) and
:mod:`truss_des.optimum.upper` (heuristic searches for better schedules). :func:`solve` runs them in turn:

1. **A lower bound from the relaxation** (when OR-Tools is installed).
2. **An upper bound**: the coordinated teams of :func:`team_policy`, the beam search :func:`beam_search`
   (only HOSVs at a decision point choose; the ``width`` states whose team rollouts finish soonest go
   on), then :func:`truss_des.optimum.upper.improve`. Any complete schedule is feasible, so its steps
   bound the optimum from above.
3. **The proof** (:func:`astar`): A* over the full joint action space — every HOSV, every action that
   is not a stay in disguise (:func:`model.options`) — ordered by f = g + h with the admissible
   :func:`lower_bound` as h, pruning every state with f at least the incumbent's steps. States are
   merged by :meth:`model.State.key` (labels and the clock left out: identical HOSVs in the same
   decision order are interchangeable, which is the symmetry reduction), and a state reached again in
   fewer steps is reopened. When the open list empties, the incumbent is optimal; when a complete
   state is popped, it is. If the time limit comes first, the smallest f on the open list is a proven
   lower bound (every optimal path has a state on the open list with g on that path and h no larger
   than its remaining steps), and the result is labelled with both numbers. The printed lower bound
   is the larger of A*'s and the relaxation's; the bounds meeting is a proof of optimality too.

docs/model.md, *The optimum*, gives the argument in full and what the optimum assumes.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from truss_des.optimum import model
from truss_des.optimum.model import AT, BUILD, CARRY, CONNECT, LABEL, POS, RETURN, TARGET, TASK, Geometry, State

STAY, BRING_BEAM, GO_CONNECT, GO_BACK = model.STAY, model.BRING_BEAM, model.GO_CONNECT, model.GO_BACK


@dataclass
class Node:
    state: State
    parent: Node | None
    actions: tuple[int, ...] | None  # by label, the actions that led here from the parent
    dead: bool = False  # dominated by a state found later (Frontier): skipped when popped


@dataclass
class SearchResult:
    """What a search proved: ``steps`` of the best schedule (None: none found), ``lower_bound``, ``exact``."""

    steps: int | None
    lower_bound: int
    exact: bool
    schedule: list[list[int]] | None  # schedule[label][t]
    expanded: int = 0
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)


def schedule_of(node: Node, hosv: int) -> list[list[int]]:
    """The actions by label and step along the path to ``node``."""
    steps: list[tuple[int, ...]] = []
    while node.parent is not None:
        steps.append(node.actions)  # type: ignore[arg-type]
        node = node.parent
    steps.reverse()
    return [[joint[label] for joint in steps] for label in range(hosv)]


# --- the admissible heuristic -------------------------------------------------------------------------

def lower_bound(g: Geometry, s: State) -> int:
    """A lower bound on the steps from ``s`` to completion (0 only when complete).

    * Every beam that is neither placed nor carried out to its location (the free ones: in the JEM's
      stock, or carried back by a returner) must still be brought from the JEM (or turned round by a
      returner). HOSV i can take a beam at the JEM no sooner than ``pos_i`` steps from now, and after
      each beam it takes no sooner than one round trip to the nearest free location later; so the
      free beams need distinct pick-up slots, and the best any schedule can do is to give the
      farthest beam the earliest slot (an exchange argument): the bound is max over the pairing of
      slot + distance. A returner carrying a beam adds a slot at ``-pos`` (turning round), which only
      loosens the bound.
    * A beam being carried out arrives no sooner than its remaining distance (at least 1).
    * Every unconnected vertex needs a connector standing at it: at least the nearest HOSV's distance
      (at least 1), unless its connector is there.
    * The truss completes at an arrival, so at least 1 step remains when it is not complete.
    """
    if s.count == g.vertices:
        return 0
    best = 1
    free_cells = []
    slots_from = []
    for beam in range(g.beams):
        if not s.placed[beam] and s.beam_claim[beam] is None:
            free_cells.append(g.beam_cell[beam])
    for h in s.hosvs:
        pos = h[POS]
        if h[TASK] == BUILD and h[CARRY] and not h[AT]:
            best = max(best, abs(g.beam_cell[h[TARGET]] - pos) or 1)
        if h[TASK] == RETURN and h[CARRY]:
            slots_from.append((-pos, False))
        slots_from.append((pos, True))
    if free_cells:
        count = len(free_cells)
        trip = 2 * min(free_cells)
        slots = []
        for start, repeats in slots_from:
            if repeats:
                slots.extend(start + k * trip for k in range(count))
            else:
                slots.append(start)
        slots.sort()
        free_cells.sort(reverse=True)
        best = max(best, max(slot + cell for slot, cell in zip(slots, free_cells)))
    best = max(best, -(-work(g, s) // len(s.hosvs)))
    for vertex in range(g.vertices):
        if s.connected[vertex]:
            continue
        claim = s.vertex_claim[vertex]
        there = False
        if claim is not None:
            for h in s.hosvs:
                if h[LABEL] == claim:
                    there = h[AT]
                    break
        if not there:
            cell = g.vertex_cell[vertex]
            best = max(best, min(abs(cell - h[POS]) or 1 for h in s.hosvs))
    return best


def work(g: Geometry, s: State) -> int:
    """A lower bound on the HOSV-steps of travel the truss still needs (N HOSVs do at most N a step).

    Each step an HOSV moves at most one cell, in one direction, so the steps left are at least this
    divided by N. Two kinds of steps, never the same step:

    * *carrying a beam outward*: every location still without its beam gets it by a last trip that
      starts at the JEM (0) or, for a beam on board now, where that beam is now; so together at
      least the sum of the unplaced locations' cells minus the positions of the beams on board;
    * *coming home*: every pick-up from the JEM's stock beyond one each by the HOSVs idle at the JEM
      now needs an HOSV to arrive at the JEM first — one that is out now (at least its distance,
      once) or one that has just made a last delivery (at least that location's cell, once per
      location) — so at least the cheapest ``stock - idle`` of those. A trip that brings a beam back
      to the stock adds a pick-up and an arrival, which cancel.
    """
    unplaced = [g.beam_cell[b] for b in range(g.beams) if not s.placed[b]]
    outward = sum(unplaced)
    idle = 0
    comebacks = list(unplaced)
    for h in s.hosvs:
        pos = h[POS]
        if h[CARRY] and not h[AT]:
            outward -= pos
        if pos == 0 and not h[CARRY]:
            idle += 1
        elif pos:
            comebacks.append(pos)
    needed = s.stock - idle
    total = max(outward, 0)
    if needed > 0:
        comebacks.sort()
        total += sum(comebacks[:needed])
    return total


# --- successors ---------------------------------------------------------------------------------------

class OutOfTime(Exception):
    """The deadline passed in the middle of an expansion."""


def successors(g: Geometry, s: State, choices: Callable[[State], list[tuple[int, ...]]],
               deadline: float | None = None):
    """(actions by label, next state) for each joint action of ``choices``; deadlocks and caps left out.

    Raises :class:`OutOfTime` when ``deadline`` passes (checked every 64 joint actions)."""
    seen: set = set()
    for number, joint in enumerate(choices(s)):
        if deadline is not None and not number % 64 and time.monotonic() > deadline:
            raise OutOfTime
        nxt = model.step(g, s, joint)
        if nxt.outcome in ("deadlock", "step_cap"):
            continue
        key = nxt.key()
        if key in seen:
            continue
        seen.add(key)
        yield joint, nxt, key


def full_choices(s: State) -> list[tuple[int, ...]]:
    """Every joint action, by label, over each HOSV's :func:`model.options`."""
    people = s.by_label()
    return list(itertools.product(*(model.options(s, h) for h in people)))


def greedy_choices(s: State) -> list[tuple[int, ...]]:
    """The beam search's narrower joint actions: HOSVs on their way carry on, waiting ones wait, and only
    HOSVs at a decision point choose; the idle ones at the JEM as a group (the first k in decision
    order bring beams, the next m go to connect)."""
    fixed: dict[int, int] = {}
    free: list[tuple[int, tuple[int, ...]]] = []
    idle: list[int] = []
    for h in s.hosvs:
        label, task, at = h[LABEL], h[TASK], h[AT]
        if h[POS] == 0 and task is None:
            idle.append(label)
        elif task == BUILD:
            if h[CARRY]:
                fixed[label] = STAY if at else BRING_BEAM
            else:
                free.append((label, (GO_BACK, GO_CONNECT)))
        elif task == CONNECT:
            if not at:
                fixed[label] = GO_CONNECT
            elif not s.connected[h[TARGET]]:
                fixed[label] = STAY
            else:
                free.append((label, (GO_BACK, GO_CONNECT)))
        else:  # RETURN
            fixed[label] = GO_BACK if h[POS] else STAY
    idle_options = []
    k = len(idle)
    for bring in range(min(k, s.stock) + 1):
        for connect in range(k - bring + 1):
            idle_options.append([BRING_BEAM] * bring + [GO_CONNECT] * connect + [STAY] * (k - bring - connect))
    result = []
    labels = [label for label, _ in free]
    for combo in itertools.product(*(options for _, options in free)):
        for idle_actions in idle_options:
            joint = [0] * len(s.hosvs)
            for label, action in fixed.items():
                joint[label] = action
            for label, action in zip(labels, combo):
                joint[label] = action
            for label, action in zip(idle, idle_actions):
                joint[label] = action
            result.append(tuple(joint))
    return result


# --- a coordinated team: the upper bound's starting point ---------------------------------------------

def team_policy(s: State, connectors: int, builders: int) -> tuple[int, ...]:
    """A coordinated team's joint action: at most ``connectors`` HOSVs connect and ``builders`` carry at once.

    Idle HOSVs at the JEM, in decision order, first make up the connectors, then fetch beams while
    fewer than ``builders`` are out with one; holders wait until their beam is fixed and go back;
    connectors go on to the next vertex. Not optimal, only feasible often: a starting incumbent.
    """
    active = sum(1 for h in s.hosvs if h[TASK] == CONNECT and not s.connected[h[TARGET]])
    carrying = sum(1 for h in s.hosvs if h[CARRY])
    free_vertex = any(claim is None and not done for claim, done in zip(s.vertex_claim, s.connected))
    stock = s.stock
    joint = [STAY] * len(s.hosvs)
    for h in s.hosvs:
        task, at, label = h[TASK], h[AT], h[LABEL]
        if h[POS] == 0 and task is None:
            if active < connectors and free_vertex:
                joint[label], active = GO_CONNECT, active + 1
            elif stock and carrying < builders:
                joint[label], carrying, stock = BRING_BEAM, carrying + 1, stock - 1
        elif task == BUILD:
            joint[label] = (STAY if at else BRING_BEAM) if h[CARRY] else GO_BACK
        elif task == CONNECT:
            if not at or not s.connected[h[TARGET]]:
                joint[label] = GO_CONNECT if not at else STAY
            else:
                joint[label] = GO_CONNECT if free_vertex else GO_BACK
        elif h[POS]:
            joint[label] = GO_BACK
    return tuple(joint)


def rollout(g: Geometry, node: Node, connectors: int, builders: int, deadline: float | None = None) -> Node | None:
    """Follow :func:`team_policy` from ``node`` to the end: the complete node, or None."""
    while node.state.outcome is None:
        if deadline is not None and time.monotonic() > deadline:
            return None
        joint = team_policy(node.state, connectors, builders)
        node = Node(model.step(g, node.state, joint), node, joint)
    return node if node.state.outcome == "complete" else None


def best_team(g: Geometry, deadline: float | None = None) -> Node | None:
    """The fastest of the coordinated teams of :func:`team_policy` over its two parameters."""
    best = None
    root = Node(model.initial(g), None, None)
    for connectors in (1, 2, 3):
        for builders in range(2, g.hosv + 1):
            if connectors + 1 > g.hosv:
                continue
            done = rollout(g, root, connectors, builders, deadline)
            if done is not None and (best is None or done.state.t < best.state.t):
                best = done
    return best


# --- the searches -------------------------------------------------------------------------------------

def beam_search(g: Geometry, width: int = 8, deadline: float | None = None,
                team: tuple[int, int] = (1, 3)) -> Node | None:
    """A beam search over :func:`greedy_choices`, ranking each state by where the coordinated team of
    :func:`team_policy` (parameters ``team``) would finish from it: the best complete node found, or None.

    Every state kept is rolled out to the end; the best finished rollout is the incumbent, and the
    ``width`` states whose rollouts finish soonest (then the most progress) go on to the next step.
    """
    root = Node(model.initial(g), None, None)
    best = rollout(g, root, *team, deadline)
    layer = [root]
    while layer:
        ranked: dict = {}
        for node in layer:
            for joint, nxt, key in successors(g, node.state, greedy_choices):
                if deadline is not None and time.monotonic() > deadline:
                    return best
                child = Node(nxt, node, joint)
                if nxt.outcome == "complete":
                    if best is None or nxt.t < best.state.t:
                        best = child
                    continue
                if key in ranked:
                    continue
                if best is not None and nxt.t + lower_bound(g, nxt) >= best.state.t:
                    continue
                done = rollout(g, child, *team, deadline)
                finish = done.state.t if done is not None else 1 << 20
                if done is not None and (best is None or finish < best.state.t):
                    best = done
                ranked[key] = ((finish, -nxt.count, -sum(nxt.placed), len(ranked)), child)
        layer = [node for _, node in sorted(ranked.values(), key=lambda item: item[0])[:width]]
    return best


def best_team_parameters(g: Geometry) -> tuple[int, int]:
    best, chosen = None, (1, min(3, g.hosv))
    root = Node(model.initial(g), None, None)
    for connectors in (1, 2, 3):
        for builders in range(2, g.hosv + 1):
            done = rollout(g, root, connectors, builders)
            if done is not None and (best is None or done.state.t < best):
                best, chosen = done.state.t, (connectors, builders)
    return chosen


class Frontier:
    """The states seen, by :meth:`State.split_key`: per core, the (steps, ages) not dominated by another.

    An entry (t', a') dominates (t, a) when t' <= t and every age of a' is at most that of a: the
    dominated state can do nothing the other cannot, no sooner (:meth:`State.split_key`).
    """

    def __init__(self) -> None:
        self.seen: dict[tuple, list[list]] = {}

    def admit(self, state: State, node: Node) -> bool:
        core, ages = state.split_key()
        entries = self.seen.setdefault(core, [])
        t = state.t
        for other_t, other_ages, _ in entries:
            if other_t <= t and all(x <= y for x, y in zip(other_ages, ages)):
                return False
        kept = []
        for entry in entries:
            if t <= entry[0] and all(x <= y for x, y in zip(ages, entry[1])):
                entry[2].dead = True
            else:
                kept.append(entry)
        kept.append([t, ages, node])
        self.seen[core] = kept
        return True


def astar(g: Geometry, incumbent: Node | None, deadline: float) -> SearchResult:
    """A* over the full joint action space below the incumbent's steps (see the module docstring)."""
    bound = incumbent.state.t if incumbent is not None else g.max_steps
    start = model.initial(g)
    counter = itertools.count()
    root = Node(start, None, None)
    open_list = [(lower_bound(g, start), 0, next(counter), root)]
    frontier = Frontier()
    frontier.admit(start, root)
    expanded = 0
    while open_list:
        f, _, _, node = open_list[0]
        if f >= bound:  # nothing left below the incumbent: it is optimal
            open_list = []
            break
        if time.monotonic() > deadline:
            break
        heapq.heappop(open_list)
        if node.dead:
            continue
        s = node.state
        if s.outcome == "complete":
            return SearchResult(s.t, s.t, True, schedule_of(node, g.hosv), expanded)
        children = []
        try:
            for joint, nxt, _key in successors(g, s, full_choices, deadline):
                h = 0 if nxt.outcome == "complete" else lower_bound(g, nxt)
                child_f = max(nxt.t + h, f)  # pathmax: a path through the child is one through this node
                if child_f < bound:
                    children.append((child_f, nxt, joint))
        except OutOfTime:  # the node stays open, unexpanded: the lower bound below still holds
            heapq.heappush(open_list, (f, -s.t, next(counter), node))
            break
        expanded += 1
        for child_f, nxt, joint in children:
            child = Node(nxt, node, joint)
            if frontier.admit(nxt, child):
                heapq.heappush(open_list, (child_f, -nxt.t, next(counter), child))
    open_list = [entry for entry in open_list if not entry[3].dead]
    schedule = schedule_of(incumbent, g.hosv) if incumbent is not None else None
    steps = incumbent.state.t if incumbent is not None else None
    if not open_list:  # proven: nothing shorter than the incumbent exists
        return SearchResult(steps, steps if steps is not None else bound, steps is not None, schedule, expanded)
    return SearchResult(steps, min(min(entry[0] for entry in open_list), bound), False, schedule, expanded)


def path_of(g: Geometry, moves: list[tuple[int, ...]]) -> Node:
    """The node reached by playing the joint actions ``moves`` from the start (a schedule found elsewhere)."""
    node = Node(model.initial(g), None, None)
    for joint in moves:
        node = Node(model.step(g, node.state, joint), node, joint)
    return node


def solve(g: Geometry, time_limit: float, width: int = 8, relaxation: bool = True) -> SearchResult:
    """The optimum within ``time_limit`` seconds: exact, or a proven lower bound and the best schedule found.

    In order, each phase stopping early once the bounds meet: the flow relaxation's lower bound
    (:mod:`truss_des.optimum.relax`, up to 40 % of the time, when OR-Tools is installed and
    ``relaxation``); the coordinated teams; a short A* (to 10 % of the time: small worlds end here); the
    beam search; the nested Monte-Carlo search of
    :mod:`truss_des.optimum.upper` (up to 85 % of the time in all); A* with the rest. The lower bound
    printed is the larger of the relaxation's and A*'s, both proven.
    """
    from truss_des.optimum import relax, upper

    began = time.monotonic()
    deadline = began + time_limit
    notes: list[str] = []
    start_bound = lower_bound(g, model.initial(g))
    proven = start_bound
    if relaxation and relax.available() and g.hosv >= 3:  # fewer never connect a vertex (docs/model.md)
        proven, verdicts = relax.lower_bound(g, start_bound, g.max_steps, 0.4 * time_limit)
        notes.append("relaxation: " + ", ".join(f"T={v.horizon} {v.status} ({v.seconds:.1f} s)" for v in verdicts))
    incumbent = best_team(g, deadline)
    # a short A* first: on a small world it proves the optimum in milliseconds, where the schedule searches
    # below would use their whole share of the time limit before A* ran (and its interrupted bound is proven)
    quick = astar(g, incumbent, min(deadline, began + 0.1 * time_limit))
    if quick.exact:
        quick.notes, quick.seconds = notes, time.monotonic() - began
        return quick
    proven = max(proven, quick.lower_bound)
    team = best_team_parameters(g)
    for beam_width in (width, 4 * width):  # a wider second pass while time is left
        if time.monotonic() > began + 0.45 * time_limit or (incumbent is not None and incumbent.state.t <= proven):
            break
        found = beam_search(g, beam_width, began + 0.5 * time_limit, team)
        if found is not None and (incumbent is None or found.state.t < incumbent.state.t):
            incumbent = found
    if incumbent is None or incumbent.state.t > proven:
        better = upper.improve(g, model.initial(g), incumbent.state.t if incumbent is not None else None,
                               began + 0.85 * time_limit, floor=proven)
        if better is not None:
            node = path_of(g, better[1])
            if node.state.outcome == "complete" and (incumbent is None or node.state.t < incumbent.state.t):
                incumbent = node
    if incumbent is not None and incumbent.state.t <= proven:  # it meets a proven lower bound: optimal
        result = SearchResult(incumbent.state.t, incumbent.state.t, True, schedule_of(incumbent, g.hosv))
    else:
        result = astar(g, incumbent, deadline)
        if not result.exact and proven > result.lower_bound:
            result.lower_bound = proven
            if result.steps is not None and result.steps <= proven:
                result.lower_bound, result.exact = result.steps, True
    result.notes = notes
    result.seconds = time.monotonic() - began
    return result
