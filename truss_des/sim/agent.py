"""An HOSV's memory and mechanism (Fig. 1): its own rule set, strengths and random generator.

The agent persists across iterations: the world is rebuilt from the JEM every iteration, but the
strengths it learned stay. Selection is the roulette of section 2.1 — among the rules that match
the HOSV's local state, one is drawn with probability proportional to its strength. :class:`QAgent`,
the Q-learning baseline, reads the strengths as Q values and chooses epsilon-greedily instead.
"""

from __future__ import annotations

import numpy as np

from truss_des.sim.qlearning import epsilon_greedy
from truss_des.sim.rules import RuleSet

_BUFFER = 4096


class Agent:
    """Rule strengths plus roulette selection over a precomputed state -> matching-rules table."""

    __slots__ = ("id", "rule_set", "table", "only", "actions", "strengths", "initial", "_rng", "_draws", "_next",
                 "zero_uniform", "single_fires_at_zero", "draws")

    def __init__(self, hosv_id: int, rule_set: RuleSet, initial_strength: float, rng: np.random.Generator,
                 zero_strength: str = "uniform") -> None:
        self.id = hosv_id
        self.rule_set = rule_set
        self.table = rule_set.matching_table()
        # per state, the one matching rule when exactly one matches, else None (Hosv.life's shortcut)
        self.only = tuple(rules[0] if len(rules) == 1 else None for rules in self.table)
        self.actions = tuple(rule.action for rule in rule_set.rules)
        self.strengths = rule_set.initial_strengths(initial_strength)
        self.initial = list(self.strengths)
        self._rng = rng
        self._draws: list[float] = []
        self._next = 0
        # learning.zero_strength: a real choice all at 0 picks uniformly ('uniform') or stays; a single
        # matching rule at 0 fires unless 'stay' (section 2.1: roulette chooses "from among plural rules")
        self.zero_uniform = zero_strength == "uniform"
        self.single_fires_at_zero = zero_strength != "stay"
        self.draws = 0  # U[0, 1) draws consumed so far: a run with none in an iteration may be frozen

    def _uniform(self) -> float:
        """One U[0, 1) draw from this agent's own generator (drawn in blocks for speed; same stream)."""
        if self._next >= len(self._draws):
            self._draws = self._rng.random(_BUFFER).tolist()
            self._next = 0
        value = self._draws[self._next]
        self._next += 1
        self.draws += 1
        return value

    def choose(self, state: int) -> int | None:
        """Roulette selection among the rules matching ``state``; ``None`` when nothing applies."""
        candidates = self.table[state]
        if not candidates:
            return None
        if len(candidates) == 1:
            rule = candidates[0]
            return rule if self.strengths[rule] > 0.0 or self.single_fires_at_zero else None
        strengths = self.strengths
        total = 0.0
        for rule in candidates:
            total += strengths[rule]
        if total <= 0.0:
            if not self.zero_uniform:
                return None
            return candidates[int(self._uniform() * len(candidates))]
        threshold = self._uniform() * total
        running = 0.0
        for rule in candidates:
            running += strengths[rule]
            if threshold < running:
                return rule
        return candidates[-1]  # guards against rounding at the top end


class QAgent(Agent):
    """An HOSV that learns by independent tabular Q-learning (``learning.learner = "q-learning"``).

    The same memory as :class:`Agent` — its own rule set, the state -> matching-rules table, its own
    generator — with the strengths read as Q values, one per rule (:mod:`truss_des.sim.qlearning`), and
    roulette replaced by epsilon-greedy selection. ``epsilon`` is set by the learning run before every
    iteration (the schedule of :func:`~truss_des.sim.qlearning.epsilon_at`). A single matching rule fires
    whatever its value (Q values may be negative), so both forms of the HOSV's process take their shortcut
    for it exactly as :meth:`choose` would.
    """

    __slots__ = ("epsilon",)

    def __init__(self, hosv_id: int, rule_set: RuleSet, initial_value: float, rng: np.random.Generator,
                 epsilon: float) -> None:
        super().__init__(hosv_id, rule_set, initial_value, rng)
        # every rule starts at the initial Q value: a rule file's strengths are roulette priors, not Q values
        self.strengths = [initial_value] * len(rule_set.rules)
        self.initial = list(self.strengths)
        self.single_fires_at_zero = True
        self.epsilon = epsilon

    def choose(self, state: int) -> int | None:
        """Epsilon-greedy selection among the rules matching ``state``; ``None`` when nothing applies.

        :func:`~truss_des.sim.qlearning.epsilon_greedy` written out (it runs once per real choice), with the
        two-rule choice of the paper's rule set as its own case; the same draws and the same result
        (``tests/test_sim_qlearning.py`` compares them)."""
        candidates = self.table[state]
        n = len(candidates)
        if n < 2:
            return candidates[0] if n else None
        epsilon = self.epsilon
        if epsilon > 0.0 and self._uniform() < epsilon:
            return candidates[int(self._uniform() * n)]
        q = self.strengths
        if n == 2:
            first, second = candidates
            if q[first] != q[second]:
                return first if q[first] > q[second] else second
            return candidates[int(self._uniform() * 2)]
        return epsilon_greedy(q, candidates, 0.0, self._uniform)  # the greedy part, with its tie-break
