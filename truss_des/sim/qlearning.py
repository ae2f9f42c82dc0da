"""Independent tabular Q-learning as pure functions: the baseline learner of ``learning.learner = "q-learning"``.

The standard multi-agent learner of the field, run in the paper's world with the paper's prior knowledge:
each HOSV keeps its own table of Q values, **one value per rule of its rule set** (the rule set defines the
allowed (condition, action) pairs; a rule's condition generalises over the states it matches, as the paper's
rules do; with ``rules.rule_set = "complete"`` the table is the textbook table over the 64 local states x 4
actions). docs/model.md, open choice 13, argues the mapping and the defaults.

* Selection (:func:`epsilon_greedy`): among the rules matching the HOSV's local state, with probability
  epsilon a uniformly random one, else one of highest Q (ties broken uniformly at random); a single matching
  rule fires whatever its value. Epsilon follows :func:`epsilon_at`, a per-iteration schedule.
* Update (:func:`replay`): one-step Q-learning over the HOSV's fired sequence of the iteration, in fired order,
  ``Q(r_k) += alpha * (target_k - Q(r_k))`` with ``target_k = step_reward + gamma * max Q(rules matching
  s_{k+1})`` and, for the last firing, the terminal reward (+R on completion, -R on deadlock; none when the
  iteration was cut by the step cap and is not read as a deadlock: the last firing is then not updated).

Replaying the sequence in fired order at the iteration's end performs exactly the table operations online
updating would (each update reads the values left by the updates before it); only the policy inside an
iteration uses the values the iteration started with, as profit sharing's roulette does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence


def epsilon_at(iteration: int, start: float, decay: float, minimum: float) -> float:
    """The exploration rate of ``iteration`` (1-based): ``max(minimum, start * decay ** (iteration - 1))``."""
    return max(minimum, start * decay ** (iteration - 1))


def td_target(reward: float, gamma: float, next_value: float | None) -> float:
    """The one-step target: ``reward + gamma * next_value``, or ``reward`` alone at a terminal transition (None)."""
    return reward if next_value is None else reward + gamma * next_value


def q_delta(value: float, target: float, alpha: float) -> float:
    """The change of one Q value: ``alpha * (target - value)``."""
    return alpha * (target - value)


def state_value(q: Sequence[float], candidates: Sequence[int]) -> float:
    """``max Q`` over the rules matching a state; 0 when none matches (the HOSV then acts as a stay)."""
    if not candidates:
        return 0.0
    best = q[candidates[0]]
    for rule in candidates:
        if q[rule] > best:
            best = q[rule]
    return best


def replay(q: list[float], rule_ids: Sequence[int | None], states: Sequence[int],
           table: Sequence[Sequence[int]], final_reward: float | None, alpha: float, gamma: float,
           step_reward: float = 0.0) -> tuple[list[float], list[float], list[float]]:
    """Apply one-step Q-learning to one HOSV's fired sequence, in fired order, in place of ``q``.

    ``rule_ids[k]`` fired in state ``states[k]`` (``None``: nothing matched, nothing to update); the next
    state of firing k is ``states[k + 1]``, whose value is :func:`state_value` over ``table`` (state index ->
    matching rule ids). The last firing's transition is terminal with reward ``final_reward``, or, when that
    is None (a truncated iteration), not updated. Returns (values before, deltas, values after), one per
    firing; a firing that is not updated has delta 0 and before = after (0.0 for a firing without a rule).
    """
    n = len(rule_ids)
    before: list[float] = [0.0] * n
    deltas: list[float] = [0.0] * n
    after: list[float] = [0.0] * n
    last = n - 1
    for k in range(n):
        rule = rule_ids[k]
        if rule is None:
            continue
        value = q[rule]
        before[k] = value
        if k < last:
            target = step_reward + gamma * state_value(q, table[states[k + 1]])
        elif final_reward is not None:
            target = final_reward
        else:
            after[k] = value
            continue
        delta = alpha * (target - value)
        q[rule] = value + delta
        deltas[k] = delta
        after[k] = q[rule]
    return before, deltas, after


def epsilon_greedy(q: Sequence[float], candidates: Sequence[int], epsilon: float,
                   uniform: Callable[[], float]) -> int | None:
    """One rule among ``candidates`` (the rules matching the state): explore with probability ``epsilon``.

    ``uniform`` draws U[0, 1) from the HOSV's own generator. No candidate: None; one: it, with no draw (as
    roulette). Several: one draw decides exploring (``u < epsilon``; no draw when epsilon is 0), exploring
    takes a second draw to pick uniformly; otherwise the rule of highest Q, and when several share it, one
    more draw picks among them uniformly (so a fresh table, all at the initial value, plays at random).
    """
    if not candidates:
        return None
    if len(candidates) == 1:
        return candidates[0]
    if epsilon > 0.0 and uniform() < epsilon:
        return candidates[int(uniform() * len(candidates))]
    best = state_value(q, candidates)
    ties = [rule for rule in candidates if q[rule] == best]
    if len(ties) == 1:
        return ties[0]
    return ties[int(uniform() * len(ties))]


def epsilon_greedy_probabilities(q: Sequence[float], epsilon: float) -> list[float]:
    """The probability :func:`epsilon_greedy` picks each of the rules whose values are ``q`` (the audit's
    "what the update does to the next choice"): ``epsilon / m`` each, plus ``(1 - epsilon) / t`` for each of
    the ``t`` rules of highest value; a single rule always."""
    m = len(q)
    if m == 0:
        return []
    if m == 1:
        return [1.0]
    best = max(q)
    ties = sum(1 for value in q if value == best)
    return [epsilon / m + ((1.0 - epsilon) / ties if value == best else 0.0) for value in q]
