"""If-then rules with strengths (section 3.4) and the rule sets the HOSVs start from.

A condition has four fields — previous action (0-3), location (0-3), beams remain at the JEM (0/1),
beams connected (0/1) — each of which may be ``#`` (don't care). A rule set is matched against an
HOSV's local state through a table built once: for each of the 64 concrete states, the ids of the
rules that match it. Rule files are TOML (``docs/model.md`` shows the format); the built-in
``paper`` set lives in ``truss_des/rulesets/paper.toml`` as an example of the format.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from truss_des.config import BUILTIN_RULE_SETS, ConfigError, read_toml
from truss_des.vocabulary import ACTION_CODES, CONDITION_FIELDS, CONDITION_RANGES, STATES

FIELD_RANGES = CONDITION_RANGES  # previous action, location, beams remain, connected
FIELD_NAMES = tuple(name.replace("_", " ") for name in CONDITION_FIELDS)
STATE_COUNT = math.prod(FIELD_RANGES)
BUILTIN = BUILTIN_RULE_SETS

Condition = tuple[int | None, int | None, int | None, int | None]


def state_index(previous_action: int, location: int, beams_remain: int, connected: int) -> int:
    """Dense index of a concrete local state, used to look up the matching rules.

    The layout of :func:`_matching_table`; ``Hosv.sense`` computes the same index from an HOSV's state
    inline, once per fired rule, where a second call would cost ~1 % of a run's time.
    """
    return ((previous_action * 4 + location) * 2 + beams_remain) * 2 + connected


@dataclass(frozen=True)
class Rule:
    condition: Condition
    action: int
    strength: float | None = None  # None: the run's initial strength

    @property
    def condition_text(self) -> str:
        return " ".join("#" if value is None else str(value) for value in self.condition)

    def matches(self, state: tuple[int, int, int, int]) -> bool:
        return condition_matches(self.condition, state)


def condition_matches(condition: Sequence[int | None], state: Sequence[int]) -> bool:
    """Whether a concrete local state satisfies a condition: every field equal or ``#`` (None).

    The one definition of matching: the simulation's table and the audit's candidate rules use it.
    """
    return all(want is None or want == have for want, have in zip(condition, state))


@dataclass(frozen=True)
class RuleSet:
    name: str
    rules: tuple[Rule, ...]

    def matching_table(self) -> tuple[tuple[int, ...], ...]:
        """For each concrete state index, the ids of the rules whose condition matches it.

        Computed once per rule set (it is immutable), not once per HOSV and run.
        """
        return _matching_table(self.rules)

    def initial_strengths(self, default: float) -> list[float]:
        return [default if rule.strength is None else rule.strength for rule in self.rules]


@functools.lru_cache(maxsize=64)
def _matching_table(rules: tuple[Rule, ...]) -> tuple[tuple[int, ...], ...]:
    table = []
    for state in STATES:  # in state_index order
        table.append(tuple(i for i, rule in enumerate(rules) if rule.matches(state)))
    return tuple(table)


def parse_condition(text: str, where: str) -> Condition:
    parts = str(text).split()
    if len(parts) != len(FIELD_NAMES):
        raise ConfigError(f"{where}: condition {text!r} needs {len(FIELD_NAMES)} fields ({', '.join(FIELD_NAMES)}), each a digit or #")
    values: list[int | None] = []
    for name, size, part in zip(FIELD_NAMES, FIELD_RANGES, parts):
        if part == "#":
            values.append(None)
        elif part.isdigit() and int(part) < size:
            values.append(int(part))
        else:
            raise ConfigError(f"{where}: {name} {part!r} must be # or 0..{size - 1}")
    return tuple(values)  # type: ignore[return-value]


def rule_set_from_mapping(data: dict[str, Any], name: str) -> RuleSet:
    """Validate the parsed contents of a rule file."""
    unknown = set(data) - {"name", "description", "rules"}
    if unknown:
        raise ConfigError(f"rule set {name}: unknown keys {sorted(unknown)}; allowed: name, description, rules")
    entries = data.get("rules")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"rule set {name}: needs a non-empty [[rules]] array")
    rules = []
    for number, entry in enumerate(entries, start=1):
        where = f"rule set {name}, rule {number}"
        if not isinstance(entry, dict) or set(entry) - {"condition", "action", "strength"}:
            raise ConfigError(f"{where}: a rule has keys condition, action and optional strength")
        action = entry.get("action")
        if isinstance(action, bool) or not isinstance(action, int) or action not in ACTION_CODES:
            allowed = ", ".join(map(str, ACTION_CODES[:-1])) + f" or {ACTION_CODES[-1]}"
            raise ConfigError(f"{where}: action {action!r} must be {allowed}")
        strength = entry.get("strength")
        if strength is not None and (isinstance(strength, bool) or not isinstance(strength, (int, float))
                                     or not 0 <= strength <= 1):
            raise ConfigError(f"{where}: strength {strength!r} must be a number from 0 to 1")
        rules.append(Rule(parse_condition(entry.get("condition", ""), where), action,
                          None if strength is None else float(strength)))
    return RuleSet(str(data.get("name", name)), tuple(rules))


def complete_rule_set() -> RuleSet:
    """Every concrete condition with every action: no prior knowledge at all (256 rules)."""
    rules = [
        Rule(state, action)
        for state in STATES
        for action in ACTION_CODES
    ]
    return RuleSet("complete", tuple(rules))


def load_rule_set(spec: str) -> RuleSet:
    """A built-in rule set by name, or a TOML rule file by path."""
    if spec == "complete":
        return complete_rule_set()
    if spec in BUILTIN:
        text = resources.files("truss_des").joinpath(f"rulesets/{spec}.toml").read_text(encoding="utf-8")
        import tomllib

        return rule_set_from_mapping(tomllib.loads(text), spec)
    path = Path(spec)
    if not path.exists():
        raise ConfigError(f"rules.rule_set: {spec!r} is neither a built-in rule set ({', '.join(BUILTIN)}) nor a file")
    return rule_set_from_mapping(read_toml(path), path.stem)
