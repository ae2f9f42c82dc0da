"""Optimum benchmark: how long ``truss-des optimum`` takes per team size, and what it proves in that time.

For each N (default 5..10) and geometry (default warren), on the default truss (13 beams), runs
:func:`truss_des.optimum.search.solve` — the CP-SAT flow relaxation's lower bound (up to 40 % of the time
limit, each horizon's verdict and time printed below the row), the coordinated teams, beam and nested
Monte-Carlo searches for schedules (up to 85 % in all), A* with the rest — and prints its wall time, the
states A* expanded, the replay in both simulator forms (part of
:func:`truss_des.optimum.optimum.compute`, timed as ``replay``) and the result: ``exact`` with the
optimum, or the proven lower bound and the best schedule's steps. Nothing is stored.

Run: ``python benchmarks/bench_optimum.py`` (``--hosv 5-10``, ``--geometry warren,chain``,
``--time-limit S`` per N, default 100 as in ``results/optimum/run.sh``; ``--set truss.triangles=2`` etc.
for another world). The command's own default time limit is 600 s.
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
    parser.add_argument("--time-limit", type=float, default=100.0, help="seconds per team size")
    parser.add_argument("--set", action="append", default=[], help="a configuration override, e.g. truss.triangles=2")
    args = parser.parse_args()
    print(f"{'geometry':8} {'N':>3} {'solve s':>8} {'replay s':>8} {'expanded':>9}  result")
    for geometry in args.geometry.split(","):
        for n in team_sizes(args.hosv):
            config = world_config(load_config(None, {"hosv": n, "truss.geometry": geometry}, args.set))
            g = model.Geometry.of(config)
            began = time.monotonic()
            result = search.solve(g, args.time_limit)
            after_solve = time.monotonic()
            if result.schedule is not None:
                verify(config, result.schedule, result.steps)
            after_replay = time.monotonic()
            if result.exact:
                verdict = f"exact: {result.steps} steps"
            elif result.steps is not None:
                verdict = f"bounds: {result.lower_bound} <= optimum <= {result.steps}"
            else:
                verdict = f"bounds: optimum >= {result.lower_bound}, no schedule"
            print(f"{geometry:8} {n:3d} {after_solve - began:8.1f} {after_replay - after_solve:8.2f} "
                  f"{result.expanded:9d}  {verdict}", flush=True)
            for note in result.notes:
                print(f"{'':22}{note}", flush=True)

if __name__ == "__main__":
    main()
