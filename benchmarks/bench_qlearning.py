"""Q-learning's cost per fired rule next to profit sharing's, in the same process (issue 14).

For each team size it runs a learning run with profit sharing (the given method) and one with
``learning.learner = "q-learning"``, same seed, same world, a fixed number of iterations (the convergence
window is set beyond the budget, so neither stops early and every repeat does the same work), and reports
fired rules, CPU seconds per million fired rules, and the ratio Q-learning / profit sharing. The two are
timed alternately, ``--repeat`` times each, and the best time of each is kept, so a change in the
machine's load falls on both. CPU time (``time.process_time``) is the figure of merit: on a shared
machine it is steadier than wall time, which is printed beside it. Each run's time is split into the
SimPy iteration (``simulate``) and the rest (``reinforce``: the Q-learning replay or profit sharing's
deltas and updates, and building the records). Target: Q-learning at most 1.3x profit sharing per fired
rule. The SimPy events per fired rule are counted too: a team that completes more iterations moves more
per fired rule, so part of a difference per fired rule is the trajectory's, not the learner's; the last
column divides it out (cost per SimPy event, Q-learning / profit sharing).

    python benchmarks/bench_qlearning.py [--hosv 5,7,10] [--iterations 150] [--method e] [--seed 0] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

from truss_des.config import Config, build_config
from truss_des.sim import learner
from truss_des.sim.learner import LearningRun

TARGET_RATIO = 1.3


def configuration(hosv: int, iterations: int, method: str, seed: int, learner_name: str) -> Config:
    return build_config({"hosv": hosv, "seed": seed, "learning": {"method": method, "learner": learner_name},
                         "convergence": {"max_iterations": iterations, "window": iterations + 1}})


def time_run(config: Config) -> tuple[int, float, float, float]:
    """(fired rules, CPU seconds, wall seconds, CPU seconds inside simulate) of one whole run."""
    original = learner.simulate
    inside = [0.0]

    def timed(*args, **kwargs):
        start = time.process_time()
        try:
            return original(*args, **kwargs)
        finally:
            inside[0] += time.process_time() - start

    learner.simulate = timed  # wraps, does not change, the model: LearningRun.step calls it by name
    try:
        wall, cpu = time.perf_counter(), time.process_time()
        fired = sum(record.fired_count for record in LearningRun(config))
        return fired, time.process_time() - cpu, time.perf_counter() - wall, inside[0]
    finally:
        learner.simulate = original


def events_per_rule(config: Config) -> float:
    """SimPy events per fired rule of the run (counted by the model's own counter): how much of a difference in
    cost is the trajectory's (a team that completes more moves more per fired rule), not the learner's."""
    fired = events = 0
    for record in LearningRun(config, count_events=True):
        fired += record.fired_count
        events += record.simpy_events
    return events / fired


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hosv", default="5,7,10", help="team sizes, comma-separated")
    parser.add_argument("--iterations", type=int, default=150)
    parser.add_argument("--method", default="e", help="profit sharing's deadlock method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{args.iterations} iterations per run, best of {args.repeat} (alternating), seed {args.seed}, "
          f"profit sharing = method ({args.method}); µs = CPU microseconds per fired rule")
    print(f"{'HOSVs':>5} {'learner':>15} {'fired':>9} {'µs/rule':>8} {'simulate':>9} {'reinforce':>10} "
          f"{'wall µs':>8} {'events/rule':>11} {'ratio':>6} {'per event':>9}")
    worst = 0.0
    for hosv in (int(h) for h in args.hosv.split(",")):
        best: dict[str, tuple[int, float, float, float]] = {}
        for _ in range(args.repeat):
            for name in ("profit-sharing", "q-learning"):
                figures = time_run(configuration(hosv, args.iterations, args.method, args.seed, name))
                if name not in best or figures[1] < best[name][1]:
                    best[name] = figures
        per_rule = {name: cpu / fired for name, (fired, cpu, _, _) in best.items()}
        ratio = per_rule["q-learning"] / per_rule["profit-sharing"]
        worst = max(worst, ratio)
        events = {name: events_per_rule(configuration(hosv, args.iterations, args.method, args.seed, name))
                  for name in best}
        per_event = ratio * events["profit-sharing"] / events["q-learning"]
        for name, (fired, cpu, wall, inside) in best.items():
            shown = f"{ratio:6.2f} {per_event:9.2f}" if name == "q-learning" else ""
            print(f"{hosv:>5} {name:>15} {fired:>9} {1e6 * cpu / fired:>8.2f} {1e6 * inside / fired:>9.2f} "
                  f"{1e6 * (cpu - inside) / fired:>10.2f} {1e6 * wall / fired:>8.2f} {events[name]:>11.2f} {shown}")
    verdict = "within" if worst <= TARGET_RATIO else "ABOVE"
    print(f"worst ratio Q-learning / profit sharing per fired rule: {worst:.2f} ({verdict} the target {TARGET_RATIO})")


if __name__ == "__main__":
    main()
