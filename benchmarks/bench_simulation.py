"""Simulation throughput against a bare SimPy loop with the same number of events (issue 2).

For each team size it runs one learning run (paper rule set, every_step firing, 13 beams, the
given method and seed) and reports iterations/s, fired rules/s and SimPy events per fired rule,
then times, in the same process, a bare SimPy loop — N processes each yielding ``env.timeout(1)``
in a loop — that processes the same number of events. The ratio of the model's wall time to the
bare loop's is the figure of merit; the target is at most 2x.

The event count comes from a run with ``count_events=True``; the model's time is the best of
``--repeat`` runs without counting (the trajectory is identical: a run is a function of its
configuration), taken alternately with the bare loop so that a change in the machine's load falls
on both. Wall time is the figure of merit; CPU time (``time.process_time``) is printed beside it
because on a shared machine it is the steadier of the two. The model's time is split into the SimPy
iteration (``simulate``) and the rest (reinforcement and building the typed records).

``--instructions`` counts machine instructions instead, each side under valgrind's callgrind: the
same figure every time, for comparing versions of the model on a noisy machine (it is not the wall
time ratio: the bare loop retires more instructions per cycle).

    python benchmarks/bench_simulation.py [--iterations 300] [--method e] [--seed 0] [--repeat 7] [--profile]
    python benchmarks/bench_simulation.py --instructions --iterations 60   # repeatable, with valgrind
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import io
import math
import os
import pstats
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import simpy

from truss_des.config import Config, build_config
from truss_des.sim import learner
from truss_des.sim.learner import CountingEnvironment, LearningRun
from truss_des.vocabulary import METHODS

TARGET_RATIO = 2.0


@dataclass
class ModelFigures:
    iterations: int
    fired: int
    events: int
    wall: float
    simulate: float


def configuration(hosv: int, iterations: int, method: str, seed: int) -> Config:
    # window > budget: the run never stops early, so every repeat does the same work
    return build_config({"hosv": hosv, "seed": seed, "learning": {"method": method},
                         "convergence": {"max_iterations": iterations, "window": iterations + 1}})


def count_model_events(config: Config) -> tuple[int, int, int]:
    """(iterations, fired rules, SimPy events) of the run, counted by the model's own counter."""
    iterations = fired = events = 0
    for record in LearningRun(config, count_events=True):
        iterations += 1
        fired += record.fired_count
        events += record.simpy_events
    return iterations, fired, events


def time_model(config: Config) -> tuple[float, float, float]:
    """Wall time of the whole run, its CPU time, and the wall time spent inside ``simulate``."""
    original = learner.simulate
    spent = 0.0

    def timed(*args, **kwargs):
        nonlocal spent
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            spent += time.perf_counter() - start

    learner.simulate = timed  # wraps, does not change, the model: LearningRun.step calls it by name
    try:
        start, cpu = time.perf_counter(), time.process_time()
        for _ in LearningRun(config):
            pass
        return time.perf_counter() - start, time.process_time() - cpu, spent
    finally:
        learner.simulate = original


def bare_simpy(processes: int, events: int, counting: bool = False) -> tuple[float, float, int]:
    """Time ``processes`` SimPy processes looping over ``env.timeout(1)`` until ``events`` are processed.

    Returns wall time, CPU time and the events processed: each process contributes its start
    event, its timeouts and its own termination event.
    """
    per_process = max(1, math.ceil(events / processes) - 2)
    env = CountingEnvironment() if counting else simpy.Environment()

    def loop(env: simpy.Environment, count: int):
        for _ in range(count):
            yield env.timeout(1)

    for _ in range(processes):
        env.process(loop(env, per_process))
    start, cpu = time.perf_counter(), time.process_time()
    env.run()
    return (time.perf_counter() - start, time.process_time() - cpu,
            getattr(env, "processed", processes * (per_process + 2)))


def interleaved(repeat: int, model: Callable[[], tuple], bare: Callable[[], tuple]) -> tuple[list, list]:
    """``repeat`` pairs of (model, bare) measurements taken alternately, so drift in the machine's
    load falls on both sides alike."""
    models, bares = [], []
    for _ in range(repeat):
        models.append(model())
        bares.append(bare())
    return models, bares


def measure(hosv: int, args: argparse.Namespace) -> None:
    config = configuration(hosv, args.iterations, args.method, args.seed)
    iterations, fired, events = count_model_events(config)
    _, _, bare_events = bare_simpy(hosv, events, counting=True)
    models, bares = interleaved(args.repeat, lambda: time_model(config), lambda: bare_simpy(hosv, events))
    wall, cpu, simulate = min(models)
    bare_wall = min(b[0] for b in bares)
    bare_cpu = min(b[1] for b in bares)
    ratio, cpu_ratio = wall / bare_wall, min(m[1] for m in models) / bare_cpu
    pairs = sorted(m[0] / b[0] for m, b in zip(models, bares))
    print(f"\n{hosv} HOSVs, method ({args.method}), seed {args.seed}: {iterations} iterations, "
          f"{fired} fired rules, {events} SimPy events; best of {args.repeat} interleaved repeats")
    print(f"  iterations/s                 {iterations / wall:12,.0f}")
    print(f"  fired rules/s                {fired / wall:12,.0f}")
    print(f"  SimPy events per fired rule  {events / fired:12.3f}")
    print(f"  model wall time              {wall:12.3f} s   (simulate {simulate:.3f} s, "
          f"reinforce + records {wall - simulate:.3f} s; CPU {cpu:.3f} s)")
    print(f"  bare SimPy: {bare_events} events in {bare_wall:.3f} s = {bare_events / bare_wall:,.0f} events/s "
          f"(CPU {bare_cpu:.3f} s)")
    print(f"  model / bare SimPy, wall     {ratio:12.2f}x  (simulate only: {simulate / bare_wall:.2f}x; "
          f"pairwise {pairs[0]:.2f}-{pairs[-1]:.2f}x, median {pairs[len(pairs) // 2]:.2f}x)  "
          f"target <= {TARGET_RATIO:g}x: {'met' if ratio <= TARGET_RATIO else 'NOT met'}")
    print(f"  model / bare SimPy, CPU      {cpu_ratio:12.2f}x")
    if args.profile:
        profile(config, args.top)


def profile(config: Config, top: int) -> None:
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in LearningRun(config):
        pass
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    print("\n  cProfile, sorted by own time:\n" + "\n".join("    " + line for line in out.getvalue().splitlines()
                                                        if line.strip()))


def instructions(hosv: int, args: argparse.Namespace) -> None:
    """Machine instructions of the model's run and of the bare loop, counted by valgrind's callgrind.

    Wall time on a shared machine moves by tens of percent from one run to the next; an instruction
    count is the same every time for the same program and inputs, so this ratio shows whether a
    change to the model made it cheaper. It is not wall time: the bare loop runs from a tiny working
    set at a higher rate of instructions per cycle than the model does. Each side runs in its own
    ``valgrind --tool=callgrind`` process that counts only inside one ``functools.reduce`` call
    wrapping the measured work (start-up and imports excluded).
    """
    config = configuration(hosv, args.iterations, args.method, args.seed)
    _, fired, events = count_model_events(config)
    counts = {}
    for side in ("model", "bare"):
        command = ["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=functools_reduce",
                   "--callgrind-out-file=/dev/null", sys.executable, __file__, "--_count", side, str(events),
                   "--hosv", str(hosv), "--iterations", str(args.iterations), "--method", args.method,
                   "--seed", str(args.seed)]
        done = subprocess.run(command, capture_output=True, text=True, env=os.environ | {"PYTHONHASHSEED": "0"})
        found = re.search(r"Collected : (\d+)", done.stderr)
        if done.returncode != 0 or not found:
            raise SystemExit(f"callgrind failed ({' '.join(command[:2])}):\n{done.stderr[-2000:]}")
        counts[side] = int(found.group(1))
    print(f"\n{hosv} HOSVs, method ({args.method}), seed {args.seed}: {args.iterations} iterations, {fired} fired "
          f"rules, {events} SimPy events (callgrind)")
    print(f"  model instructions           {counts['model']:14,}  ({counts['model'] / fired:,.0f} per fired rule)")
    print(f"  bare SimPy instructions      {counts['bare']:14,}  ({counts['bare'] / events:,.0f} per event)")
    print(f"  model / bare SimPy           {counts['model'] / counts['bare']:14.3f}x  (instructions)")


def counted_side(side: str, events: int, args: argparse.Namespace) -> None:
    """One side of :func:`instructions`, run inside callgrind: warm up, then the measured work."""
    hosv = args.hosv[0]
    config = configuration(hosv, args.iterations, args.method, args.seed)
    for _ in LearningRun(configuration(hosv, 1, args.method, args.seed)):  # lazy imports, caches
        pass
    bare_simpy(hosv, 100)

    def model(*_):
        for _ in LearningRun(config):
            pass

    def bare(*_):
        bare_simpy(hosv, events)

    functools.reduce(model if side == "model" else bare, [0, 0])  # callgrind counts inside this call only


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=300, help="iterations per run (default 300)")
    parser.add_argument("--method", default="e", choices=METHODS, help="deadlock method (default e)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hosv", type=int, nargs="+", default=[5, 10], help="team sizes (default 5 10)")
    parser.add_argument("--repeat", type=int, default=7,
                        help="interleaved model/bare repeats, best of each kept (default 7)")
    parser.add_argument("--profile", action="store_true", help="also profile each run with cProfile")
    parser.add_argument("--top", type=int, default=20, help="functions to show when profiling")
    parser.add_argument("--instructions", action="store_true",
                        help="count machine instructions with valgrind (repeatable; slow: ~1 min per team size "
                             "at --iterations 60) instead of timing")
    parser.add_argument("--_count", nargs=2, metavar=("SIDE", "EVENTS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._count:
        counted_side(args._count[0], int(args._count[1]), args)
        return
    for hosv in args.hosv:
        if args.instructions:
            instructions(hosv, args)
        else:
            measure(hosv, args)


if __name__ == "__main__":
    main()
