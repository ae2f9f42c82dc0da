"""A proven lower bound on the optimum: a flow relaxation of the world, decided by OR-Tools CP-SAT.

The exact search (:mod:`truss_des.optimum.search`) proves optimality by exhausting the joint state; for
the 13-beam truss that state is too large, and its heuristic alone leaves the lower bound far below the
best schedule. This module proves a much stronger one by asking a constraint solver a simpler question:
*can the truss be finished by time T in a world that forgets who is who?*

The relaxation keeps, as integer variables, only **how many** HOSVs are at each cell at each time,
split into the empty ones and the ones carrying a beam, plus for each vertex the time it connects and
for each beam whether it is held in place at a time. Its constraints are facts every schedule of the
real world (:mod:`truss_des.optimum.model`) satisfies:

1. at time 0 every HOSV is empty at the JEM (cell 0); between two times an HOSV moves at most one cell;
2. an empty HOSV becomes a carrying one only at the JEM (``BRING_BEAM`` takes from the stock at cell 0,
   then moves at most one cell); a carrying one becomes empty only by arriving at the JEM (a returner
   puts its beam back, cells 0-1 before) or when its beam is fixed — and then it is at that beam's cell,
   possibly in the very step it took the beam, when a beam cell is next to the JEM;
3. the JEM's stock never goes negative: pick-ups minus beams put back is at most the beam count;
4. a bay never holds more than its capacity at any time (``World``'s slots are taken before a move and
   given back after it, so the count at every integer time is within the capacity);
5. a vertex connects at time t only with an empty HOSV (its connector, not a holder unloaded at t) at
   its cell at t and every incident beam placed at t: fixed before t, or held at t by an HOSV at the
   beam's cell that is carrying at t or was unloaded at t; beams sharing a cell need distinct holders;
6. a beam is fixed exactly when one of its vertices connects, and each fixing unloads exactly one
   carrying HOSV at the beam's cell at that time (its holder: ``World.try_connect``'s routine-done);
7. the truss is complete at T: every vertex connected by then.

Everything the relaxation forgets (which beam or vertex an HOSV claimed and the leftmost-first rule,
the decision order and the bays' queues, the deadlock period, that a beam must stay held from its
arrival to its fixing) only removes constraints, so every real schedule that completes at T gives a
solution of the relaxation for that T: its counts, connection times and holdings. If CP-SAT proves the
relaxation *infeasible* for T, no real schedule completes by T, and T + 1 is a lower bound; the
smallest T it cannot refute (or the first T it could not decide in time) bounds the optimum from below.
Only an infeasibility proof (``INFEASIBLE``) ever raises the bound; a timeout never does.

docs/model.md, *The optimum*, states the argument; ``tests/test_optimum.py`` checks that the bound never
exceeds the brute-force optimum on small trusses.

OR-Tools is an optional dependency (``pip install 'truss-des[optimum]'``); without it :func:`available`
is False and the command falls back to the search's own lower bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from truss_des.optimum.model import CARRY, POS, Geometry, State


def available() -> bool:
    """Whether OR-Tools (CP-SAT) can be imported."""
    try:
        import ortools.sat.python.cp_model  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class Verdict:
    """CP-SAT's answer for one horizon: ``infeasible`` (proven: nothing completes by ``horizon``),
    ``feasible`` (the relaxation completes by then; says nothing of the real world) or ``unknown``."""

    horizon: int
    status: str
    seconds: float


def check(g: Geometry, horizon: int, time_limit: float, workers: int = 2,
          trajectory: list[State] | None = None) -> Verdict:
    """Decide whether the relaxation can complete the truss by time ``horizon``.

    ``trajectory`` (the states at times 0..horizon of a real schedule, for the tests) pins the counts
    of empty and carrying HOSVs per cell and the vertices connected at every time to what that
    schedule did: the relaxation must then still be feasible, or one of its constraints is not a fact
    of the real world.
    """
    from ortools.sat.python import cp_model

    began = time.monotonic()
    n, T = g.hosv, horizon
    cells = len(g.cell_bay)
    if T < 1:
        return Verdict(horizon, "infeasible", 0.0)
    m = cp_model.CpModel()
    moves = (-1, 0, 1)

    def flows(kind: str):
        return {(t, c, d): m.NewIntVar(0, n, f"{kind}{t}_{c}_{d}")
                for t in range(T) for c in range(cells) for d in moves if 0 <= c + d < cells}

    fe, fl = flows("e"), flows("l")  # empty / carrying HOSVs going from c at t to c+d at t+1, staying so
    # taking a beam: empty at 0 at t -> carrying at d at t+1; putting one back: carrying at c -> empty at 0
    pick = {(t, d): m.NewIntVar(0, n, f"p{t}_{d}") for t in range(T) for d in (0, 1) if d < cells}
    back = {(t, c): m.NewIntVar(0, n, f"r{t}_{c}") for t in range(T) for c in (0, 1) if c < cells}
    # unloading at a fixing: carrying at c' at t -> empty at c at t+1, |c - c'| <= 1
    beam_cells = sorted(set(g.beam_cell))
    unload = {(t, c, d): m.NewIntVar(0, n, f"u{t}_{c}_{d}")
              for t in range(T) for c in beam_cells for d in moves if 0 <= c - d < cells}
    # taken at the JEM and fixed on arrival in the same step (a beam cell next to the JEM): empty 0 -> empty d
    quick = {(t, d): m.NewIntVar(0, n, f"q{t}_{d}") for t in range(T) for d in (0, 1) if d in beam_cells}
    e = {(t, c): m.NewIntVar(0, n, f"E{t}_{c}") for t in range(T + 1) for c in range(cells)}
    l = {(t, c): m.NewIntVar(0, n, f"L{t}_{c}") for t in range(T + 1) for c in range(cells)}
    for c in range(cells):
        m.Add(e[0, c] == (n if c == 0 else 0))
        m.Add(l[0, c] == 0)
    for t in range(T):
        for c in range(cells):
            out_e = [fe[t, c, d] for d in moves if (t, c, d) in fe]
            out_l = [fl[t, c, d] for d in moves if (t, c, d) in fl]
            if c == 0:
                out_e += [pick[t, d] for d in (0, 1) if (t, d) in pick]
                out_e += [quick[t, d] for d in (0, 1) if (t, d) in quick]
            if (t, c) in back:
                out_l.append(back[t, c])
            out_l += [unload[t, c + d, d] for d in moves if (t, c + d, d) in unload]
            m.Add(sum(out_e) == e[t, c])
            m.Add(sum(out_l) == l[t, c])
            in_e = [fe[t, c - d, d] for d in moves if (t, c - d, d) in fe]
            in_l = [fl[t, c - d, d] for d in moves if (t, c - d, d) in fl]
            if c == 0:
                in_e += [back[t, k] for k in (0, 1) if (t, k) in back]
            if (t, c) in pick:
                in_l.append(pick[t, c])
            in_e += [unload[t, c, d] for d in moves if (t, c, d) in unload]
            if (t, c) in quick:
                in_e.append(quick[t, c])
            m.Add(sum(in_e) == e[t + 1, c])
            m.Add(sum(in_l) == l[t + 1, c])
    # 3. the stock
    for t in range(T):
        m.Add(sum(pick[s, d] for s in range(t + 1) for d in (0, 1) if (s, d) in pick)
              + sum(quick[s, d] for s in range(t + 1) for d in (0, 1) if (s, d) in quick)
              - sum(back[s, k] for s in range(t) for k in (0, 1) if (s, k) in back) <= g.beams)
    # 4. bay capacity
    bays: dict[int, list[int]] = {}
    for c, bay in enumerate(g.cell_bay):
        if bay >= 0:
            bays.setdefault(bay, []).append(c)
    for t in range(1, T + 1):
        for bay_cells in bays.values():
            m.Add(sum(e[t, c] + l[t, c] for c in bay_cells) <= g.capacity)
    # connections (x: connected by t), fixing, holding
    x = {(v, t): m.NewBoolVar(f"x{v}_{t}") for v in range(g.vertices) for t in range(T + 1)}
    for v in range(g.vertices):
        m.Add(x[v, 0] == 0)
        m.Add(x[v, T] == 1)
        for t in range(1, T + 1):
            m.AddImplication(x[v, t - 1], x[v, t])
    fixed = {}
    for b in range(g.beams):
        ends = sorted(set(g.beam_ends[b]))
        for t in range(T + 1):
            f = m.NewBoolVar(f"f{b}_{t}")
            m.AddMaxEquality(f, [x[v, t] for v in ends])
            fixed[b, t] = f
    held = {(b, t): m.NewBoolVar(f"h{b}_{t}") for b in range(g.beams) for t in range(1, T + 1)}
    for t in range(1, T + 1):
        for c in range(cells):
            here_v = [v for v in range(g.vertices) if g.vertex_cell[v] == c]
            here_b = [b for b in range(g.beams) if g.beam_cell[b] == c]
            unloaded = [unload[t - 1, c, d] for d in moves if (t - 1, c, d) in unload]
            if (t - 1, c) in quick:
                unloaded.append(quick[t - 1, c])
            newly_fixed = [fixed[b, t] - fixed[b, t - 1] for b in here_b]
            # 6. each fixing unloads its holder, here and now
            m.Add(sum(unloaded) == sum(newly_fixed))
            # 5. holders: carrying at t or unloaded at t, one per held beam
            if here_b:
                m.Add(sum(held[b, t] for b in here_b) <= l[t, c] + sum(unloaded))
            # 5. connectors: empty, not the unloaded holders, one per vertex connecting here now
            if here_v:
                m.Add(sum(x[v, t] - x[v, t - 1] for v in here_v) <= e[t, c] - sum(unloaded))
    for v in range(g.vertices):
        for t in range(1, T + 1):
            for b in g.incident[v]:
                # connecting at t needs the beam fixed before t or held at t
                m.Add(x[v, t] - x[v, t - 1] <= fixed[b, t - 1] + held[b, t])
    if trajectory is not None:
        for t, state in enumerate(trajectory[:T + 1]):
            for c in range(cells):
                m.Add(e[t, c] == sum(1 for h in state.hosvs if h[POS] == c and not h[CARRY]))
                m.Add(l[t, c] == sum(1 for h in state.hosvs if h[POS] == c and h[CARRY]))
            for v in range(g.vertices):
                m.Add(x[v, t] == int(state.connected[v]))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(time_limit, 0.01)
    solver.parameters.num_workers = workers
    status = solver.Solve(m)
    seconds = time.monotonic() - began
    if status == cp_model.INFEASIBLE:
        return Verdict(horizon, "infeasible", seconds)
    if status in (cp_model.FEASIBLE, cp_model.OPTIMAL):
        return Verdict(horizon, "feasible", seconds)
    return Verdict(horizon, "unknown", seconds)


def lower_bound(g: Geometry, start: int, stop: int, time_limit: float) -> tuple[int, list[Verdict]]:
    """The largest L in ``start..stop`` such that the relaxation is proven infeasible for every horizon below L.

    Horizons are tried upwards from ``start`` (itself a proven lower bound); the first one CP-SAT does
    not refute (feasible, or undecided when the time runs out) ends the climb. Returns (L, verdicts).
    """
    deadline = time.monotonic() + time_limit
    bound = start
    verdicts: list[Verdict] = []
    while bound < stop:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        verdict = check(g, bound, left)
        verdicts.append(verdict)
        if verdict.status != "infeasible":
            break
        bound += 1
    return bound, verdicts
