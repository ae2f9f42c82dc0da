"""Better schedules, hence tighter upper bounds: nested Monte-Carlo search over the joint state.

A schedule's steps bound the optimum from above whatever way it was found, so this module is free to
be heuristic; only :mod:`truss_des.optimum.search` and :mod:`truss_des.optimum.relax` prove anything.
The beam search of :mod:`~truss_des.optimum.search` ranks states by one fixed coordinated team and gets
stuck far above the optimum on the 13-beam truss. Here:

* :func:`random_joint` is a randomised coordinated team: HOSVs on their way mostly carry on (sometimes
  wait, which lets others through a narrow bay first), holders wait for their beam to be fixed,
  connectors move on to the next free vertex, idle HOSVs at the JEM fetch a beam, go to connect or
  wait, with weights drawn per rollout, so different rollouts try different team shapes;
* :func:`layered` is a beam search over the same joint actions, ranked either by the admissible bound
  of :func:`truss_des.optimum.search.lower_bound` (good with many HOSVs) or by where a random rollout
  finishes (good with few), widened each round;
* :func:`nested` is a nested Monte-Carlo search (Cazenave 2009): at each step every joint action of
  :func:`truss_des.optimum.search.greedy_choices` (plus the rollout's own move, which may keep a
  traveller waiting) is scored by a level-below search from the child, the best sequence found so far
  is remembered and followed when no child beats it. Level 0 is one random rollout.

Every result is a real path of :func:`truss_des.optimum.model.step`, and the command replays it in
the simulator before it prints it (:func:`truss_des.optimum.optimum.verify`).
"""

from __future__ import annotations

import random
import time

from truss_des.optimum import model
from truss_des.optimum.model import AT, BUILD, CARRY, CONNECT, LABEL, POS, TARGET, TASK, Geometry, State
from truss_des.optimum.search import greedy_choices

STAY, BRING_BEAM, GO_CONNECT, GO_BACK = model.STAY, model.BRING_BEAM, model.GO_CONNECT, model.GO_BACK
NEVER = 1 << 20


class Out(Exception):
    """The deadline passed."""


def random_joint(s: State, rng: random.Random, w: tuple[float, float, float, float]) -> tuple[int, ...]:
    """One randomised coordinated joint action (see the module docstring); ``w``: the rollout's weights
    (wait while travelling, fetch at the JEM, connect at the JEM, connectors wanted at once)."""
    pause, fetch, connect, connectors = w
    free_vertex = any(c is None and not done for c, done in zip(s.vertex_claim, s.connected))
    active = sum(1 for h in s.hosvs if h[TASK] == CONNECT and not s.connected[h[TARGET]])
    joint = [STAY] * len(s.hosvs)
    stock = s.stock
    for h in s.hosvs:
        label, task, at = h[LABEL], h[TASK], h[AT]
        if h[POS] == 0 and task is None:
            if free_vertex and active < connectors and rng.random() < connect:
                joint[label], active = GO_CONNECT, active + 1
            elif stock and rng.random() < fetch:
                joint[label], stock = BRING_BEAM, stock - 1
        elif task == BUILD:
            if h[CARRY]:
                joint[label] = STAY if at or rng.random() < pause else BRING_BEAM
            elif free_vertex and active < connectors and rng.random() < connect / 4:
                joint[label], active = GO_CONNECT, active + 1
            else:
                joint[label] = GO_BACK
        elif task == CONNECT:
            if not at:
                joint[label] = STAY if rng.random() < pause else GO_CONNECT
            elif not s.connected[h[TARGET]]:
                joint[label] = STAY
            else:
                joint[label] = GO_CONNECT if free_vertex else GO_BACK
        elif h[POS]:
            joint[label] = STAY if rng.random() < pause / 2 else GO_BACK
    return tuple(joint)


def draw_weights(rng: random.Random) -> tuple[float, float, float, float]:
    return (rng.choice((0.0, 0.0, 0.02, 0.05, 0.1)), rng.uniform(0.5, 1.0), rng.uniform(0.3, 1.0),
            rng.choice((1, 1, 2, 2, 3)))


def playout(g: Geometry, s: State, rng: random.Random, bound: int, deadline: float) -> tuple[int, list]:
    """A random rollout from ``s``: (finish time or NEVER, the joint actions taken)."""
    w = draw_weights(rng)
    moves = []
    while s.outcome is None:
        if s.t >= bound:
            return NEVER, moves
        joint = random_joint(s, rng, w)
        moves.append(joint)
        s = model.step(g, s, joint)
    if time.monotonic() > deadline:
        raise Out
    return (s.t if s.outcome == "complete" else NEVER), moves


def nested(g: Geometry, s: State, level: int, rng: random.Random, bound: int, deadline: float) -> tuple[int, list]:
    """Nested Monte-Carlo search from ``s``: (best finish found or NEVER, its joint actions)."""
    if level == 0:
        return playout(g, s, rng, bound, deadline)
    best, best_moves = NEVER, []
    played: list = []
    while s.outcome is None:
        if s.t >= min(bound, best):
            break
        options = list(dict.fromkeys(greedy_choices(s) + [random_joint(s, rng, draw_weights(rng))]))
        for joint in options:
            child = model.step(g, s, joint)
            if child.outcome == "complete":
                score, tail = child.t, []
            elif child.outcome is not None:
                continue
            else:
                score, tail = nested(g, child, level - 1, rng, min(bound, best), deadline)
            if score < best:
                best, best_moves = score, played + [joint] + tail
        if best >= NEVER:
            break
        joint = best_moves[len(played)]  # follow the best sequence known
        played.append(joint)
        s = model.step(g, s, joint)
    return best, best_moves


def layered(g: Geometry, width: int, deadline: float, rng: random.Random, rank: str,
            bound: int = NEVER) -> tuple[int, list] | None:
    """A beam search over :func:`~truss_des.optimum.search.greedy_choices` plus a few randomised joint
    actions (which may keep travellers waiting): the ``width`` best states of each step go on.

    ``rank`` is ``"bound"`` (the admissible :func:`~truss_des.optimum.search.lower_bound` added to the
    time, then progress) or ``"rollout"`` (where a random rollout from the state finishes). Returns the
    first complete (steps, joint actions), or None.
    """
    from truss_des.optimum.search import lower_bound

    layer: list[tuple[State, list]] = [(model.initial(g), [])]
    found = None
    while layer:
        ranked: dict = {}
        for s, moves in layer:
            if time.monotonic() > deadline:
                raise Out
            options = greedy_choices(s) + [random_joint(s, rng, draw_weights(rng)) for _ in range(3)]
            for joint in dict.fromkeys(options):
                child = model.step(g, s, joint)
                if child.outcome == "complete":
                    if child.t < bound and (found is None or child.t < found[0]):
                        found = (child.t, moves + [joint])
                    continue
                if child.outcome is not None:
                    continue
                key = child.key()
                if key in ranked:
                    continue
                low = child.t + lower_bound(g, child)
                if low >= min(bound, found[0] if found else NEVER):
                    continue
                if rank == "bound":
                    score = (low, -child.count, -sum(child.placed), rng.random())
                else:
                    finish, tail = playout(g, child, rng, min(bound, found[0] if found else NEVER), deadline)
                    if finish < NEVER and (found is None or finish < found[0]):
                        found = (finish, moves + [joint] + tail)
                    score = (finish, low, -child.count, rng.random())
                ranked[key] = (score, child, moves + [joint])
        if found is not None and rank == "bound":
            return found
        layer = [(child, moves) for _, child, moves in sorted(ranked.values(), key=lambda item: item[0])[:width]]
    return found


def improve(g: Geometry, start: State, incumbent: int | None, deadline: float, seed: int = 0,
            floor: int = 0) -> tuple[int, list] | None:
    """Repeated nested searches (level 1, then 2) until ``deadline`` or a schedule of ``floor`` steps:
    the best (steps, joint actions by step) better than ``incumbent``, or None."""
    rng = random.Random(seed)
    best = incumbent if incumbent is not None else NEVER
    found = None
    level = 1
    width = 64
    try:
        while time.monotonic() < deadline and best > floor:
            for rank in ("bound", "rollout"):
                result = layered(g, width if rank == "bound" else max(width // 16, 4), deadline, rng, rank, best)
                if result is not None and result[0] < best:
                    best, found = result[0], result
            score, moves = nested(g, start, level, rng, best, deadline)
            if score < best:
                best, found = score, (score, moves)
            level = 2 if level == 1 else 1
            width *= 2
    except Out:
        pass
    return found
