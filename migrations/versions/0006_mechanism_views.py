"""Mechanism views of the reproduction study (issue 12): where the deadlock penalty lands, saturation, freezing.

Why Fig. 9 does not reproduce is a question about the fired-rule trace, so its numbers are views over
``fired_rules`` and ``rules`` (plain SQL that SQLite and PostgreSQL both accept; they need a run stored
with ``--trace full``):

* ``firing_candidates`` — every fired rule with ``candidates``, the number of that HOSV's rules whose
  condition matches the local state it fired in. One candidate is no choice at all (a routine "stay"
  or "continue"); the roulette of §2.1 chooses only "from among plural rules".
* ``deadlock_penalty`` — per deadlocked iteration, the penalty the deadlock method handed out (the sum
  of the negative deltas, as a positive number: the formula's value), the strength it actually took
  (before - after, after clipping), and the share of each that landed on real choices.
* ``rule_saturation`` — per run, HOSV and iteration, of the rules fired in that iteration, how many
  ended it at strength 0 and at 1: the bounds that turn the roulette deterministic.
* ``frozen_runs`` — the runs stopped in an absorbing state (``runs.frozen_at``, revision 0003).

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def _field(position: int, column: str) -> str:
    """The condition text's field at ``position`` ("p l r c", 1-based characters 1, 3, 5, 7) matches ``column``."""
    return f"substr(r.condition, {position}, 1) IN ('#', CAST(f.{column} AS VARCHAR(1)))"


VIEWS = {
    "firing_candidates": f"""
        SELECT f.run_id, f.iteration, f.hosv, f.order_i, f.rule_id, f.action, f.strength_before, f.delta,
               f.strength_after,
               (SELECT COUNT(*) FROM rules r
                WHERE r.run_id = f.run_id AND r.hosv = f.hosv
                  AND {_field(1, "previous_action")} AND {_field(3, "location")}
                  AND {_field(5, "beams_remain")} AND {_field(7, "connected")}) AS candidates
        FROM fired_rules f
    """,
    "deadlock_penalty": """
        SELECT c.run_id, c.iteration, COUNT(*) AS penalised_firings,
               SUM(-c.delta) AS penalty,
               SUM(CASE WHEN c.candidates > 1 THEN -c.delta ELSE 0 END) AS penalty_on_choices,
               SUM(CASE WHEN c.candidates > 1 THEN -c.delta ELSE 0 END) / SUM(-c.delta) AS share_on_choices,
               SUM(c.strength_before - c.strength_after) AS strength_lost,
               SUM(CASE WHEN c.candidates > 1 THEN c.strength_before - c.strength_after ELSE 0 END)
                   AS strength_lost_on_choices
        FROM firing_candidates c
        JOIN iterations i ON i.run_id = c.run_id AND i.number = c.iteration
        WHERE i.outcome = 'deadlock' AND c.rule_id IS NOT NULL AND c.delta < 0
        GROUP BY c.run_id, c.iteration
    """,
    "rule_saturation": """
        SELECT run_id, hosv, iteration, COUNT(*) AS rules_fired,
               SUM(CASE WHEN strength_after <= 0 THEN 1 ELSE 0 END) AS at_zero,
               SUM(CASE WHEN strength_after >= 1 THEN 1 ELSE 0 END) AS at_one
        FROM (SELECT run_id, hosv, iteration, rule_id, strength_after,
                     ROW_NUMBER() OVER (PARTITION BY run_id, hosv, iteration, rule_id
                                        ORDER BY order_i DESC) AS latest
              FROM fired_rules WHERE rule_id IS NOT NULL) last_firing
        WHERE latest = 1
        GROUP BY run_id, hosv, iteration
    """,
    "frozen_runs": """
        SELECT id AS run_id, sweep_id, run_key, method, hosv, seed, firing, frozen_at, iterations
        FROM runs WHERE frozen_at IS NOT NULL
    """,
}


def upgrade() -> None:
    for name, body in VIEWS.items():
        op.execute(f"CREATE VIEW {name} AS {body.strip()}")


def downgrade() -> None:
    for name in reversed(list(VIEWS)):
        op.execute(f"DROP VIEW {name}")
