"""``truss-des optimum``: the fewest steps N HOSVs need with global information, checked in the simulator.

:func:`compute` validates the request, runs the search of :mod:`truss_des.optimum.search` within the
time limit, replays the schedule it found in the SimPy simulator (:mod:`truss_des.optimum.replay`)
and refuses to return a schedule the simulator does not complete in exactly the printed steps — so
the restated world of :mod:`truss_des.optimum.model` cannot drift from the simulation silently.

The answer is a property of the *world* (hosv, truss, space, deadlock period, step cap), not of the
learning configuration: :func:`world_config` keeps only those fields, and its fingerprint identifies
the stored row (table ``optima``, docs/schema.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from truss_des.config import Config, ConfigError, build_config
from truss_des.optimum import model, search
from truss_des.optimum.replay import replay
from truss_des.sim.records import Outcome
from truss_des.vocabulary import Action

MIN_HOSV, MAX_HOSV = 3, 20
DEFAULT_TIME_LIMIT = 600.0
MAX_TIME_LIMIT = 86_400.0
BOUND_KINDS = ("exact", "lower", "upper")
ACTION_LETTERS = {Action.STAY.value: "S", Action.BRING_BEAM.value: "B", Action.GO_CONNECT.value: "C",
                  Action.GO_BACK.value: "R"}


@dataclass
class Optimum:
    """The optimum for one world: exact, or a proven lower bound and the best schedule found.

    ``bound_kind``: ``exact`` (``steps == lower_bound``, proven optimal); ``upper`` (``steps`` is the
    best schedule found, an upper bound, and ``lower_bound`` < ``steps`` is proven); ``lower`` (no
    schedule found within the time limit: ``steps`` is None, only ``lower_bound`` is known).
    """

    hosv: int
    geometry: str
    triangles: int
    config_fingerprint: str
    steps: int | None
    bound_kind: str
    lower_bound: int
    schedule: list[list[int]] | None
    time_limit: float
    seconds: float = 0.0
    expanded: int = 0
    world: dict[str, Any] = field(default_factory=dict)
    reused: bool = False

    def as_json(self) -> dict[str, Any]:
        """What ``--format json`` prints."""
        return {
            "hosv": self.hosv, "geometry": self.geometry, "triangles": self.triangles, "steps": self.steps,
            "bound": self.bound_kind, "lower_bound": self.lower_bound, "upper_bound": self.steps,
            "config_fingerprint": self.config_fingerprint, "seconds": round(self.seconds, 3),
            "time_limit": self.time_limit, "reused": self.reused,
            "schedule": self.schedule, "timeline": timeline(self) if self.schedule else None,
        }


def world_config(config: Config) -> Config:
    """``config`` with every field that does not change the world at its default.

    The world: ``hosv``, ``truss.*``, ``space.*``, ``iteration.*``. Learning, rules, convergence and
    the seed decide what a team *learns*, never what it *can* do (the optimum's schedule is fired
    through the ``complete`` rule set).
    """
    data = config.to_dict()
    return build_config({"hosv": data["hosv"], "truss": data["truss"], "space": data["space"],
                         "iteration": data["iteration"]})


def check_request(config: Config, time_limit: float) -> None:
    """Refuse what the optimum cannot answer, with what is allowed (exit 2 at the command line)."""
    if not MIN_HOSV <= config.hosv <= MAX_HOSV:
        raise ConfigError(f"--hosv {config.hosv}: the optimum is computed for {MIN_HOSV} to {MAX_HOSV} HOSVs "
                          f"(fewer than {MIN_HOSV} can never build a truss: the first connection needs two holders "
                          "and a connector at once)")
    if config.rules.firing != "every_step":
        raise ConfigError(f"rules.firing = {config.rules.firing!r}: the optimum is computed for every-step firing "
                          "(one action per HOSV per step), the default; remove the override")
    if not (0 < time_limit <= MAX_TIME_LIMIT):
        raise ConfigError(f"--time-limit {time_limit:g}: give seconds, more than 0 and at most {MAX_TIME_LIMIT:g}")


def compute(config: Config, time_limit: float = DEFAULT_TIME_LIMIT) -> Optimum:
    """Search for the optimum of ``config``'s world within ``time_limit`` s and check it in the simulator."""
    check_request(config, time_limit)
    world = world_config(config)
    geometry = model.Geometry.of(world)
    result = search.solve(geometry, time_limit)
    if result.schedule is not None:
        verify(world, result.schedule, result.steps)
    if result.exact:
        kind = "exact"
    elif result.steps is not None:
        kind = "upper"
    else:
        kind = "lower"
    return Optimum(
        hosv=world.hosv, geometry=world.truss.geometry, triangles=world.truss.triangles,
        config_fingerprint=world.fingerprint(), steps=result.steps, bound_kind=kind,
        lower_bound=result.lower_bound, schedule=result.schedule, time_limit=time_limit,
        seconds=result.seconds, expanded=result.expanded, world=world.to_dict(),
    )


def verify(config: Config, schedule: list[list[int]], steps: int | None) -> None:
    """Replay ``schedule`` in both forms of the simulator; it must complete in exactly ``steps``."""
    for form in ("fast", "reference"):
        episode = replay(config, schedule, form=form)
        if episode.outcome is not Outcome.COMPLETE or episode.steps != steps:
            raise RuntimeError(f"the optimum's schedule ({steps} steps) ends as {episode.outcome.value} after "
                               f"{episode.steps} steps in the {form} simulator: truss_des/optimum/model.py no "
                               "longer matches the simulation")


def timeline(optimum: Optimum) -> list[str]:
    """What happens at each step of the schedule, in words (taking beams, placing, connecting, going back)."""
    world = build_config(optimum.world) if optimum.world else None
    if world is None or optimum.schedule is None:
        return []
    g = model.Geometry.of(world)
    state = model.initial(g)
    events: dict[int, list[str]] = {}
    while state.outcome is None:
        t = state.t
        joint = [row[t] if t < len(row) else 0 for row in optimum.schedule]
        before = [h[:] for h in state.by_label()]
        placed, connected = state.placed[:], state.connected[:]
        state = model.step(g, state, joint)
        decided = events.setdefault(t, [])
        for label, (old, new) in enumerate(zip(before, state.by_label())):
            if new[model.TASK] != old[model.TASK] or new[model.TARGET] != old[model.TARGET]:
                if new[model.TASK] == model.BUILD:
                    decided.append(f"H{label} takes beam {new[model.TARGET]}")
                elif new[model.TASK] == model.CONNECT:
                    decided.append(f"H{label} heads for vertex {new[model.TARGET]}")
                elif new[model.TASK] == model.RETURN:
                    decided.append(f"H{label} goes back")
        arrived = events.setdefault(t + 1, [])  # arrivals, placing and connecting happen at the next step
        arrived += [f"beam {b} placed" for b, (was, now) in enumerate(zip(placed, state.placed)) if now and not was]
        arrived += [f"vertex {v} connected" for v, (was, now) in enumerate(zip(connected, state.connected))
                    if now and not was]
    return [f"t{t}: " + "; ".join(words) for t, words in sorted(events.items()) if words]


def action_grid(optimum: Optimum) -> list[str]:
    """One line per HOSV: its action at each step as a letter (S stay, B bring/continue, C connect/continue, R back)."""
    if optimum.schedule is None:
        return []
    return [f"H{label}: " + "".join(ACTION_LETTERS[a] for a in row) for label, row in enumerate(optimum.schedule)]
