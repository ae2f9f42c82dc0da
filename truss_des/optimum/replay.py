"""A scripted team that follows a schedule in the SimPy simulator: the optimum's check against the model.

A schedule gives each HOSV one action per step (``schedule[label][t]``). Each HOSV gets the
``complete`` rule set (one rule for every local state and action, :func:`~truss_des.sim.rules.complete_rule_set`)
and a :class:`ScheduledAgent` that, at its t-th firing, fires the rule of its current state whose
action is the scheduled one. In every-step firing an HOSV fires exactly one rule per step from step 0
on (a refused move included), so its t-th firing is at step t; the agent checks it against the
firing times the trace records afterwards (:func:`replay`).

Nothing here learns and nothing is stored: :func:`replay` runs one iteration with
:func:`truss_des.sim.learner.simulate` (either form) and returns its episode.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from truss_des.config import Config, ConfigError
from truss_des.sim.agent import Agent
from truss_des.sim.learner import Episode, simulate
from truss_des.sim.rules import complete_rule_set
from truss_des.sim.truss import Truss


class ScheduledAgent(Agent):
    """An agent whose roulette is replaced by a script: the t-th firing takes the scheduled action."""

    __slots__ = ("script", "fired")

    def __init__(self, hosv_id: int, script: Sequence[int]) -> None:
        rule_set = complete_rule_set()
        super().__init__(hosv_id, rule_set, 0.5, np.random.Generator(np.random.PCG64(0)))
        self.script = list(script)
        self.fired = 0

    def choose(self, state: int) -> int | None:
        """The rule matching ``state`` whose action is this step's scheduled one (stay after the script ends)."""
        action = self.script[self.fired] if self.fired < len(self.script) else 0
        self.fired += 1
        for rule in self.table[state]:
            if self.actions[rule] == action:
                return rule
        raise AssertionError(f"the complete rule set has no rule for state {state} and action {action}")


def replay(config: Config, schedule: Sequence[Sequence[int]], form: str = "fast") -> Episode:
    """Simulate one iteration in which HOSV ``i`` does ``schedule[i][t]`` at step ``t``.

    Every-step firing only (a trip is many steps); the iteration ends as the world says (complete,
    deadlock or step cap). Raises ``AssertionError`` if some HOSV's t-th firing was not at step t.
    """
    if config.rules.firing != "every_step":
        raise ConfigError("a schedule is replayed with rules.firing = \"every_step\" (one action per step)")
    if len(schedule) != config.hosv:
        raise ConfigError(f"the schedule has {len(schedule)} HOSVs, the configuration {config.hosv}")
    agents = [ScheduledAgent(i, script) for i, script in enumerate(schedule)]
    episode = simulate(config, Truss(config.truss.triangles, config.truss.geometry), agents, form=form)
    for hosv in episode.hosvs:
        times = [firing[0] for firing in hosv.fired]
        if times != list(range(len(times))):
            raise AssertionError(f"HOSV {hosv.id} fired at steps {times[:10]}..., not once per step")
    return episode
