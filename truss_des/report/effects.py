"""Which readings move which claims: single flips and two-way interactions over a factorial of configurations.

A *configuration* is one combination of reading values (one row of the input); its *verdicts* are the
claims' verdicts there (:mod:`truss_des.report.claims`, plus ``not tested``). The verdicts are ordered,
``not reproduced`` < ``partly`` < ``reproduced``, so a change has a direction; ``not tested`` takes part in
nothing.

*Flip alone* (main effect). For a reading r, a *pair* is two configurations that differ in r and in
nothing else; the claim *flips* in the pair when its verdicts differ. ``up`` counts the flips in which
the value later in the reading's order (the order of the sweep file) has the better verdict, ``down``
the others. A study over binary readings has 2^(k-1) pairs per reading.

*Two-way interaction.* For readings r and s, a *square* is four configurations x, x_r, x_s, x_rs that
agree on every other reading (x_r: r changed; x_s: s changed; x_rs: both). With the verdicts as ranks
0, 1, 2, the *interaction contrast* is v(x_rs) - v(x_r) - v(x_s) + v(x): non-zero when what flipping r
does depends on s (and, the same number, what flipping s does depends on r). A square is *joint-only*
when three corners share a verdict and the fourth differs: from the corner opposite the odd one,
flipping r alone or s alone leaves the verdict as it is, flipping both changes it — the case a study
that changes one reading at a time cannot see. Every joint-only square has a non-zero contrast.
``joint_at`` names the odd corner's values (the most frequent, if they differ between squares).
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from truss_des.report.claims import NOT_REPRODUCED, NOT_TESTED, PARTLY, REPRODUCED

RANK = {NOT_REPRODUCED: 0, PARTLY: 1, REPRODUCED: 2}
MAIN_COLUMNS = ("reading", "values", "outcome", "pairs", "flips", "up", "down")
PAIR_COLUMNS = ("reading", "other", "outcome", "squares", "interacting", "joint_only", "joint_at")


def value_order(frame: pd.DataFrame, readings: Sequence[str],
                order: Mapping[str, Sequence[Any]] | None = None) -> dict[str, list[Any]]:
    """Each reading's values in the given order (the sweep's), values not listed there after them, sorted."""
    order = order or {}
    result = {}
    for reading in readings:
        present = list(dict.fromkeys(frame[reading].tolist()))
        listed = [v for v in order.get(reading, ()) if v in present]
        result[reading] = listed + sorted((v for v in present if v not in listed), key=str)
    return result


def _index(frame: pd.DataFrame, readings: Sequence[str]) -> dict[tuple, Mapping[str, Any]]:
    index: dict[tuple, Mapping[str, Any]] = {}
    for row in frame.to_dict("records"):
        key = tuple(row[r] for r in readings)
        if key in index:
            raise ValueError(f"two rows for the configuration {dict(zip(readings, key))}")
        index[key] = row
    return index


def _rank(row: Mapping[str, Any] | None, outcome: str) -> int | None:
    return None if row is None else RANK.get(row[outcome])


def _with(key: tuple, position: int, value: Any) -> tuple:
    return key[:position] + (value,) + key[position + 1:]


def main_effects(frame: pd.DataFrame, readings: Sequence[str], outcomes: Sequence[str],
                 order: Mapping[str, Sequence[Any]] | None = None) -> pd.DataFrame:
    """One row per reading x outcome column: pairs, flips, up, down (see the module docstring)."""
    index = _index(frame, readings)
    values = value_order(frame, readings, order)
    rows = []
    for position, reading in enumerate(readings):
        later = {v: i for i, v in enumerate(values[reading])}
        for outcome in outcomes:
            pairs = flips = up = down = 0
            for key, row in index.items():
                for value in values[reading]:
                    if later[value] <= later[key[position]]:
                        continue
                    first, second = _rank(row, outcome), _rank(index.get(_with(key, position, value)), outcome)
                    if first is None or second is None:
                        continue
                    pairs += 1
                    if first != second:
                        flips += 1
                        up += second > first
                        down += second < first
            rows.append({"reading": reading, "values": " / ".join(map(str, values[reading])), "outcome": outcome,
                         "pairs": pairs, "flips": flips, "up": up, "down": down})
    return pd.DataFrame(rows, columns=list(MAIN_COLUMNS))


def interactions(frame: pd.DataFrame, readings: Sequence[str], outcomes: Sequence[str],
                 order: Mapping[str, Sequence[Any]] | None = None) -> pd.DataFrame:
    """One row per pair of readings x outcome column: squares, interacting, joint_only, joint_at."""
    index = _index(frame, readings)
    values = value_order(frame, readings, order)
    rows = []
    for (p, r), (q, s) in itertools.combinations(enumerate(readings), 2):
        rank_r = {v: i for i, v in enumerate(values[r])}
        rank_s = {v: i for i, v in enumerate(values[s])}
        for outcome in outcomes:
            squares = interacting = joint = 0
            odd: Counter[str] = Counter()
            for key, row in index.items():
                for vr, vs in itertools.product(values[r], values[s]):
                    if rank_r[vr] <= rank_r[key[p]] or rank_s[vs] <= rank_s[key[q]]:
                        continue
                    corners = [key, _with(key, p, vr), _with(key, q, vs), _with(_with(key, p, vr), q, vs)]
                    ranks = [_rank(index.get(c), outcome) for c in corners]
                    if any(v is None for v in ranks):
                        continue
                    squares += 1
                    interacting += ranks[3] - ranks[1] - ranks[2] + ranks[0] != 0
                    counts = Counter(ranks)
                    if sorted(counts.values()) == [1, 3]:
                        joint += 1
                        lone = next(c for c, v in zip(corners, ranks) if counts[v] == 1)
                        odd[f"{r}={lone[p]}, {s}={lone[q]}"] += 1
            at = min(odd.items(), key=lambda item: (-item[1], item[0]))[0] if odd else ""
            rows.append({"reading": r, "other": s, "outcome": outcome, "squares": squares,
                         "interacting": interacting, "joint_only": joint, "joint_at": at})
    return pd.DataFrame(rows, columns=list(PAIR_COLUMNS))
