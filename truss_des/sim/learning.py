"""The learning rules of section 2.2 as pure functions: reward sequences and strength updates.

Profit sharing on completion (Eq. 1) and the five deadlock methods of Fig. 3 (Eqs. 2-6) are each
a function of the fired-rule count ``n`` alone, returning one delta per fired rule in fired order
(index 0 is the paper's i = 1). Applying them to strengths is separate, so the formulas can be
checked by hand and the stored trace can be re-derived from the order of each fired rule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from truss_des.vocabulary import METHODS, Method

DEADLOCK_METHODS = METHODS  # the names of Fig. 3's methods, as configured


def completion_deltas(n: int, R: float) -> list[float]:
    """Eq. 1: every fired rule of a completed task gets the same positive reward R."""
    return [R] * n


def rewarded_prefix(n: int, half: str = "floor") -> int:
    """How many of the first fired rules method (e) rewards: n/2, rounded as configured for odd n."""
    return n // 2 if half == "floor" else math.ceil(n / 2)


def deadlock_deltas(method: str, n: int, R: float, G: float, half: str = "floor") -> list[float]:
    """Eqs. 2-6: the delta of each of ``n`` fired rules (i = 1..n) after a deadlock."""
    orders = range(1, n + 1)
    if method == Method.A:  # Eq. 2: the same penalty for all
        return [-R for _ in orders]
    if method == Method.B:  # Eq. 3: penalty largest for the first fired rule
        return [-R * G ** (i - 1) for i in orders]
    if method == Method.C:  # Eq. 4: penalty largest for the last fired rule
        return [-R * G ** (n - i) for i in orders]
    if method == Method.D:  # Eq. 5: reward early rules, penalise the last one
        return [R * (1 - 2 * G ** (n - i)) for i in orders]
    if method == Method.E:  # Eq. 6: reward the first half, penalise the second half
        cut = rewarded_prefix(n, half)
        return [R * G ** (i - 1) if i <= cut else -R * G ** (n - i) for i in orders]
    raise ValueError(f"unknown deadlock method {method!r}; allowed: {', '.join(DEADLOCK_METHODS)}")


def clipped(value: float, clip: bool) -> float:
    """Strengths are numbers from 0 to 1 (section 2.1) when clipping is on."""
    if not clip:
        return value
    return 0.0 if value < 0.0 else 1.0 if value > 1.0 else value


def apply_updates(
    strengths: list[float], rule_ids: Sequence[int | None], deltas: Sequence[float], clip: bool
) -> list[tuple[float, float]]:
    """Add ``deltas[k]`` to the strength of ``rule_ids[k]`` in fired order, in place.

    Returns (strength before, strength after) per fired rule. Updates are sequential so a rule that
    fired several times is updated once per firing, each firing seeing the previous one's result.
    A firing with no rule (``None``: nothing matched) changes nothing.
    """
    result = []
    append = result.append
    for rule_id, delta in zip(rule_ids, deltas, strict=True):
        if rule_id is None:
            append((0.0, 0.0))
            continue
        before = strengths[rule_id]
        after = before + delta
        if clip:  # clipped(), written out: this runs once per fired rule
            after = 0.0 if after < 0.0 else 1.0 if after > 1.0 else after
        strengths[rule_id] = after
        append((before, after))
    return result
