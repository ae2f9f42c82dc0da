"""The measurement behind docs/model.md "Deadlock sub-kinds": deadlocks by kind and by sub-kind.

Runs every method (a)-(e) x the given seeds x 5/7/10 HOSVs x both firing modes with the default
configuration (up to ``--iterations`` per run, stopping at convergence as a run does) and prints two
Markdown tables, the share of each kind and of each sub-kind among the deadlocks of every team size x
firing mode. ``unexplained`` is what the sub-kinds leave unnamed. In memory; nothing is stored.

    python benchmarks/deadlock_subkinds.py [--seeds 1 2 3] [--iterations 1000] [--hosv 5 7 10]
"""

from __future__ import annotations

import argparse
from collections import Counter

from truss_des.config import METHODS, load_config
from truss_des.sim.learner import LearningRun
from truss_des.sim.records import DeadlockKind, DeadlockSubkind

FIRINGS = ("every_step", "decision_point")


def count(hosvs: list[int], seeds: list[int], iterations: int) -> tuple[Counter, Counter, Counter]:
    totals, kinds, subkinds = Counter(), Counter(), Counter()
    for hosv in hosvs:
        for firing in FIRINGS:
            for method in METHODS:
                for seed in seeds:
                    config = load_config(sets=[f"hosv={hosv}", f'rules.firing="{firing}"', f'learning.method="{method}"',
                                               f"seed={seed}", f"convergence.max_iterations={iterations}"])
                    for record in LearningRun(config):
                        if record.deadlock is not None:
                            totals[hosv, firing] += 1
                            kinds[hosv, firing, record.deadlock.kind] += 1
                            subkinds[hosv, firing, record.deadlock.subkind] += 1
    return totals, kinds, subkinds


def table(totals: Counter, counts: Counter, columns: list) -> str:
    header = "| HOSVs | firing | deadlocks | " + " | ".join(c.value for c in columns) + " |"
    lines = [header, "|---|---|---:|" + "---:|" * len(columns)]
    for (hosv, firing), total in totals.items():
        shares = " | ".join(f"{100 * counts[hosv, firing, c] / total:.1f}%" for c in columns)
        lines.append(f"| {hosv} | {firing} | {total} | {shares} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--hosv", type=int, nargs="+", default=[5, 7, 10])
    args = parser.parse_args()
    totals, kinds, subkinds = count(args.hosv, args.seeds, args.iterations)
    print(table(totals, kinds, list(DeadlockKind)))
    print()
    print(table(totals, subkinds, list(DeadlockSubkind)))


if __name__ == "__main__":
    main()
