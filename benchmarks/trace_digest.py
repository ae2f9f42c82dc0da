"""One SHA-256 over the full records of 33 configurations: the yardstick for "every trace unchanged".

A refactor of the simulation must leave every run bit for bit as it was. This script runs a fixed set
of configurations — every method (a)-(e) x 5/7/10 HOSVs x both firing modes, plus narrow bays
(capacity 1), ``learning.sequence = "choices"`` and ``learning.deadlock_scope = "waiting"`` — for a
fixed iteration budget, and hashes every iteration record (outcome, steps, every fired-rule column
with its strengths before and after, the deadlock snapshot with its waits, counts) and every run
summary (the final strengths included). Floats are hashed by ``repr``, which is exact.

A deadlock is hashed as the ``repr`` its record had before ``DeadlockRecord.subkind`` was added
(:func:`deadlock_repr`): the sub-kind is a classification of the snapshot, not part of the dynamics,
so adding it leaves the digest of every trace as it was.

Compare the printed digest before and after a change; ``--each`` prints one digest per configuration
to find which one moved. ``--form reference`` runs the plain form of :mod:`truss_des.sim.reference`
instead of the fast one: the digest must be the same.

    python benchmarks/trace_digest.py [--iterations 40] [--each] [--form fast|reference]
"""

from __future__ import annotations

import argparse
import hashlib
import time

from truss_des.config import load_config
from truss_des.sim.learner import learn
from truss_des.sim.reference import FORMS

METHODS = ("a", "b", "c", "d", "e")


def configurations(iterations: int) -> list[tuple[str, list[str]]]:
    """(label, --set overrides) for each configuration hashed."""
    base = [f"convergence.max_iterations={iterations}"]
    cases = []
    for firing in ("every_step", "decision_point"):
        for method in METHODS:
            for hosv in (5, 7, 10):
                cases.append((f"{firing}/{method}/{hosv}",
                              base + [f"hosv={hosv}", f'learning.method="{method}"', f'rules.firing="{firing}"']))
    cases.append(("narrow-bays", base + ["hosv=7", "space.bay_capacity=1"]))
    cases.append(("sequence-choices", base + ["hosv=7", 'learning.sequence="choices"']))
    cases.append(("scope-waiting", base + ["hosv=7", 'learning.deadlock_scope="waiting"']))
    return cases


def deadlock_repr(deadlock) -> str:
    """``repr`` of a deadlock record without its ``subkind`` field (the fields the digest has always hashed)."""
    if deadlock is None:
        return "None"
    return (f"DeadlockRecord(time={deadlock.time!r}, kind={deadlock.kind!r}, detected_by={deadlock.detected_by!r}, "
            f"reason={deadlock.reason!r}, waits={deadlock.waits!r})")


def digest_of(sets: list[str], seed: int, form: str = "fast") -> str:
    config = load_config(sets=sets + [f"seed={seed}"])
    records, summary = learn(config, form=form)
    h = hashlib.sha256()
    for record in records:
        # the repr of the tuple (number, outcome, ..., vertices_connected), the deadlock as it was before subkind
        parts = (record.number, record.outcome, record.steps, record.fired_columns)
        tail = (record.beams_placed, record.vertices_connected)
        h.update(("(" + ", ".join([*map(repr, parts), deadlock_repr(record.deadlock), *map(repr, tail)]) + ")").encode())
    h.update(repr(summary).encode())
    return h.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=40, help="iteration budget of each run (default 40)")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--each", action="store_true", help="print one digest per configuration")
    parser.add_argument("--form", choices=FORMS, default="fast", help="which form of the simulation runs (default fast)")
    args = parser.parse_args()
    total = hashlib.sha256()
    started = time.perf_counter()
    cases = configurations(args.iterations)
    for label, sets in cases:
        digest = digest_of(sets, args.seed, args.form)
        total.update(digest.encode())
        if args.each:
            print(f"{label:28s} {digest[:16]}")
    print(f"configurations: {len(cases)}  iterations each: {args.iterations}  seed: {args.seed}  form: {args.form}  "
          f"({time.perf_counter() - started:.1f} s)")
    print(f"trace digest: {total.hexdigest()}")


if __name__ == "__main__":
    main()
