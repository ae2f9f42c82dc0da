"""Optimum benchmark: how long ``truss-des optimum`` takes per team size, and what it proves in that time.

For each N (default 5..10) and geometry (default warren), on the default truss (13 beams), prints the
wall time of each phase of :func:`truss_des.optimum.search.solve` — the coordinated team, the beam
search (its budget is half the time limit), the A* proof (the rest) — the states A* expanded, and the
result: ``exact`` with the optimum, or the proven lower bound and the best schedule's steps. The
schedule is replayed in both simulator forms (part of :func:`truss_des.optimum.optimum.compute`, timed
as ``replay``). Nothing is stored.

Run: ``python benchmarks/bench_optimum.py`` (``--hosv 5-10``, ``--geometry warren,chain``,
``--time-limit S`` per N, default 60; ``--set truss.triangles=2`` etc. for another world). The command's
own default time limit is 600 s; at 60 s the lower bounds are the ones of ``results/optimum/``.
"""

from __future__ import annotations

import argparse
import time

from truss_des.config import load_config
from truss_des.optimum import model, search
from truss_des.optimum.optimum import verify, world_config


def team_sizes(text: str) -> list[int]:
    if "-" in text:
        low, high = (int(part) for part in text.split("-"))
        return list(range(low, high + 1))
    return [int(part) for part in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hosv", default="5-10", help="team sizes: 5-10 or 5,7,10")
    parser.add_argument("--geometry", default="warren", help="warren, chain or both: warren,chain")
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds per team size")
    parser.add_argument("--set", action="append", default=[], help="a configuration override, e.g. truss.triangles=2")
    args = parser.parse_args()
    print(f"{'geometry':8} {'N':>3} {'team s':>7} {'beam s':>7} {'A* s':>7} {'replay s':>8} {'expanded':>9}  result")
    for geometry in args.geometry.split(","):
        for n in team_sizes(args.hosv):
            config = world_config(load_config(None, {"hosv": n, "truss.geometry": geometry}, args.set))
            g = model.Geometry.of(config)
            began = time.monotonic()
            deadline = began + args.time_limit
            team = search.best_team(g, deadline)
            after_team = time.monotonic()
            found = search.beam_search(g, 8, began + args.time_limit / 2, search.best_team_parameters(g))
            if found is not None and (team is None or found.state.t < team.state.t):
                team = found
            after_beam = time.monotonic()
            result = search.astar(g, team, deadline)
            after_astar = time.monotonic()
            if result.schedule is not None:
                verify(config, result.schedule, result.steps)
            after_replay = time.monotonic()
            if result.exact:
                verdict = f"exact: {result.steps} steps"
            elif result.steps is not None:
                verdict = f"bounds: {result.lower_bound} <= optimum <= {result.steps}"
            else:
                verdict = f"bounds: optimum >= {result.lower_bound}, no schedule"
            print(f"{geometry:8} {n:3d} {after_team - began:7.1f} {after_beam - after_team:7.1f} "
                  f"{after_astar - after_beam:7.1f} {after_replay - after_astar:8.2f} {result.expanded:9d}  {verdict}",
                  flush=True)


if __name__ == "__main__":
    main()
