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


def stock_empty_deltas(rewarded: int, R: float, remainder: Sequence[float]) -> list[float]:
    """§3.2.2's self-generated positive reward ("when HOSVs can no longer find new beams at the JEM").

    The HOSV's first ``rewarded`` firings — all it fired before the moment it sensed the JEM empty —
    get Eq. 1 with n = ``rewarded`` (+R each). The firings from that moment on form a new sequence
    (its i = 1 is the firing made on that sensing) whose deltas, ``remainder``, the caller computes from
    how the iteration ended for it (nothing more on completion: its positive reward came already).
    """
    return completion_deltas(rewarded, R) + list(remainder)


def first_sighting(states: Sequence[int], wanted: frozenset[int]) -> int | None:
    """The 0-based index of the first firing whose sensed state is in ``wanted``, or None."""
    for index, state in enumerate(states):
        if state in wanted:
            return index
    return None


def clipped(value: float, clip: bool, floor: float = 0.0) -> float:
    """Strengths are numbers from 0 to 1 (section 2.1) when clipping is on, [floor, 1] with a floor;
    with clipping off there is no ceiling, but never a value below the floor (roulette needs weights >= 0)."""
    if value < floor:
        return floor
    return 1.0 if clip and value > 1.0 else value


def apply_updates(
    strengths: list[float], rule_ids: Sequence[int | None], deltas: Sequence[float], clip: bool,
    floor: float = 0.0,
) -> list[tuple[float, float]]:
    """Add ``deltas[k]`` to the strength of ``rule_ids[k]`` in fired order, in place.

    Returns (strength before, strength after) per fired rule. Updates are sequential so a rule that
    fired several times is updated once per firing, each firing seeing the previous one's result.
    A firing with no rule (``None``: nothing matched) changes nothing. No result falls below
    ``floor`` (learning.floor, with clipping on or off); ``clip`` adds the ceiling 1.
    """
    result = []
    append = result.append
    for rule_id, delta in zip(rule_ids, deltas, strict=True):
        if rule_id is None:
            append((0.0, 0.0))
            continue
        before = strengths[rule_id]
        after = before + delta
        # clipped(), written out: this runs once per fired rule
        if after < floor:
            after = floor
        elif clip and after > 1.0:
            after = 1.0
        strengths[rule_id] = after
        append((before, after))
    return result
