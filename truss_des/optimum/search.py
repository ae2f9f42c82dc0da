"""The fewest steps in which N HOSVs can build the truss: an exact search over the joint state.

Two searches over :mod:`truss_des.optimum.model`, the simulator's world restated as a step function:

1. **An upper bound first** (:func:`beam_search`): a beam search that lets only HOSVs at a decision
   point choose (at the JEM, or done at their location) and keeps the ``width`` most promising states
   of each step. Any complete schedule it finds is feasible, so its steps bound the optimum from above.
2. **The proof** (:func:`astar`): A* over the full joint action space — every HOSV, every action that
   is not a stay in disguise (:func:`model.options`) — ordered by f = g + h with the admissible
   :func:`lower_bound` as h, pruning every state with f at least the incumbent's steps. States are
   merged by :meth:`model.State.key` (labels and the clock left out: identical HOSVs in the same
   decision order are interchangeable, which is the symmetry reduction), and a state reached again in
   fewer steps is reopened. When the open list empties, the incumbent is optimal; when a complete
   state is popped, it is. If the time limit comes first, the smallest f on the open list is a proven
   lower bound (every optimal path has a state on the open list with g on that path and h no larger
   than its remaining steps), and the result is labelled with both numbers.

docs/model.md, *The optimum*, gives the argument in full and what the optimum assumes.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from truss_des.optimum import model
from truss_des.optimum.model import AT, BUILD, CARRY, CELL, CONNECT, LABEL, POS, RETURN, TARGET, TASK, Geometry, State

STAY, BRING_BEAM, GO_CONNECT, GO_BACK = model.STAY, model.BRING_BEAM, model.GO_CONNECT, model.GO_BACK


@dataclass
class Node:
    state: State
    parent: Node | None
    actions: tuple[int, ...] | None  # by label, the actions that led here from the parent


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


# --- successors ---------------------------------------------------------------------------------------

def successors(g: Geometry, s: State, choices: Callable[[State], list[tuple[int, ...]]]):
    """(actions by label, next state) for each joint action of ``choices``; deadlocks and caps left out."""
    seen: set = set()
    for joint in choices(s):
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


# --- the searches -------------------------------------------------------------------------------------

def beam_search(g: Geometry, width: int = 64, deadline: float | None = None) -> Node | None:
    """The first complete state a beam search of ``width`` reaches (an upper bound), or None."""
    layer = [Node(model.initial(g), None, None)]
    while layer:
        if deadline is not None and time.monotonic() > deadline:
            return None
        ranked: dict = {}
        for node in layer:
            for joint, nxt, key in successors(g, node.state, greedy_choices):
                if nxt.outcome == "complete":
                    return Node(nxt, node, joint)
                if key not in ranked:
                    score = (lower_bound(g, nxt), -nxt.count, -sum(nxt.placed), len(ranked))
                    ranked[key] = (score, Node(nxt, node, joint))
        layer = [node for _, node in sorted(ranked.values(), key=lambda item: item[0])[:width]]
    return None


def astar(g: Geometry, incumbent: Node | None, deadline: float) -> SearchResult:
    """A* over the full joint action space below the incumbent's steps (see the module docstring)."""
    bound = incumbent.state.t if incumbent is not None else g.max_steps
    start = model.initial(g)
    counter = itertools.count()
    h0 = lower_bound(g, start)
    open_list = [(h0, 0, next(counter), Node(start, None, None))]
    best_g = {start.key(): 0}
    expanded = 0
    while open_list:
        f, neg_g, _, node = open_list[0]
        if f >= bound:  # nothing left below the incumbent: it is optimal
            open_list = []
            break
        if time.monotonic() > deadline:
            break
        heapq.heappop(open_list)
        s = node.state
        if best_g.get(s.key(), 1 << 30) < s.t:
            continue
        if s.outcome == "complete":
            return SearchResult(s.t, s.t, True, schedule_of(node, g.hosv), expanded)
        expanded += 1
        for joint, nxt, key in successors(g, s, full_choices):
            t = nxt.t
            if best_g.get(key, 1 << 30) <= t:
                continue
            h = 0 if nxt.outcome == "complete" else lower_bound(g, nxt)
            if t + h >= bound:
                continue
            best_g[key] = t
            heapq.heappush(open_list, (t + h, -t, next(counter), Node(nxt, node, joint)))
    schedule = schedule_of(incumbent, g.hosv) if incumbent is not None else None
    steps = incumbent.state.t if incumbent is not None else None
    if not open_list:  # proven: nothing shorter than the incumbent exists
        return SearchResult(steps, steps if steps is not None else bound, steps is not None, schedule, expanded)
    return SearchResult(steps, min(open_list[0][0], bound), False, schedule, expanded)


def solve(g: Geometry, time_limit: float, width: int = 64) -> SearchResult:
    """The optimum within ``time_limit`` seconds: exact, or a proven lower bound and the best schedule found."""
    began = time.monotonic()
    deadline = began + time_limit
    incumbent = beam_search(g, width, deadline)
    result = astar(g, incumbent, deadline)
    result.seconds = time.monotonic() - began
    return result
