"""One validated configuration for a learning run: every model choice, named, bounded and documented.

The paper fixes some parameters (R = 1, G = 0.5, 13 beams, 5 to 10 HOSVs) and leaves many open
(``docs/model.md``, "The open choices", numbered 1..12). Each open choice is a field here with the default
we judge most faithful; ``docs/model.md`` gives the paper passage behind each one. A configuration comes from
a TOML file, CLI flags, or both (flags win), and is stored with every run together with its
fingerprint, so a stored run can always be re-run exactly.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, Optional, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from truss_des.vocabulary import FAULT_MODES, METHODS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

# Bump whenever a change to the simulation changes what some configuration computes: the revision is
# part of every fingerprint, so a sweep never reuses results of an older model for a newer one.
MODEL_REVISION = 3

# the deadlock methods, as the strings a configuration holds; the set is spelled in truss_des.vocabulary
Method = Literal[METHODS]  # type: ignore[valid-type]
BUILTIN_RULE_SETS = ("paper", "complete")
# LearningRun reads it through truss_des.sim.learner (make_agents, reinforce); docs/model.md, 6d and open choice 13
Learner = Literal["profit-sharing", "none", "q-learning"]


# Fields added after a configuration's results may already be stored, with the default that computes
# exactly what the configuration computed before the field existed: at that default they are left out
# of the fingerprint, so a stored run or a half-done sweep keeps its fingerprint (and is reused) when a
# new reading is added. Any other value is fingerprinted as usual.
FINGERPRINT_NEUTRAL_DEFAULTS: tuple[tuple[str, str, Any], ...] = (
    ("truss", "geometry", "warren"),
    ("learning", "positive_on", "complete"),
    ("learning", "floor", None),
    ("learning", "learner", "profit-sharing"),
    ("faults", "rate", 0.0),  # issue 15: fault injection; a fault-free run hashes as before faults existed
    ("faults", "events", []),
    ("faults", "random", None),
    # the Q-learning baseline's parameters (issue 14): read only when learning.learner = "q-learning"
    ("learning", "q_alpha", 0.1),
    ("learning", "q_gamma", 0.99),
    ("learning", "q_epsilon", 0.1),
    ("learning", "q_epsilon_decay", 0.99),
    ("learning", "q_epsilon_min", 0.0),
    ("learning", "q_initial", 0.0),
    ("learning", "q_step_reward", 0.0),
)


class ConfigError(ValueError):
    """A configuration that cannot be used; the message says what was wrong and what is allowed."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True)

    @field_validator("*", mode="before")
    @classmethod
    def _exact_types(cls, value: Any, info: Any) -> Any:
        """TOML has real types, so use them: pydantic's lax mode would read ``true`` or ``"5"`` as a
        number and ``"yes"`` as a boolean, and a typo in a file would go unnoticed."""
        annotation = cls.model_fields[info.field_name].annotation
        if annotation in (int, float, Optional[int], Optional[float]) and isinstance(value, (bool, str)):
            raise ValueError(f"must be a number, not {type(value).__name__} {value!r}")
        if annotation is bool and not isinstance(value, bool):
            raise ValueError(f"must be true or false, not {value!r}")
        return value


class TrussConfig(_Section):
    """Truss geometry (docs/model.md, open choice 1)."""

    triangles: int = Field(
        6, ge=1, le=50,
        description="Size of the truss: beams = 2*triangles+1 in both geometries (paper: 13 beams = 6 triangles); "
        "vertices (connecting locations) = triangles+2 (warren) or 2*triangles (chain). Allowed: 1..50.",
    )
    geometry: Literal["warren", "chain"] = Field(
        "warren",
        description="'warren': triangles in a row, a vertex connects once all its 2-4 beams are in place; 'chain': "
        "the beams end to end, two beams at each joint (Fig. 6 read as 'two bring two beams, a third connects').",
    )


class SpaceConfig(_Section):
    """Positions, travel durations and narrow spaces (docs/model.md, open choices 2 and 3)."""

    jem_distance: int = Field(
        2, ge=1, le=100,
        description="Steps to travel from the JEM to the first bay of the truss. Allowed: 1..100.",
    )
    bay_spacing: int = Field(
        1, ge=1, le=100,
        description="Steps between two neighbouring bays (one step per cell). Allowed: 1..100.",
    )
    bay_capacity: int = Field(
        3, ge=1, le=100,
        description="HOSVs a bay (one vertex with its two beams) holds at once, workers and passers "
        "together: the narrow space of Fig. 7c. 3 = exactly the crew the bay needs. Allowed: 1..100.",
    )


class LearningConfig(_Section):
    """Reinforcement (paper section 2.2) and strength handling (docs/model.md, open choices 4, 6, 7, 11 and 12)."""

    method: Method = Field(
        "e", description=f"Deadlock reinforcement method of Fig. 3: {', '.join(METHODS[:-1])} or {METHODS[-1]}."
    )
    R: float = Field(1.0, gt=0, le=1e6, description="Reward size R (paper: 1). Allowed: 0 < R <= 1e6.")
    G: float = Field(0.5, gt=0, lt=1, description="Geometric ratio G (paper: 0.5). Allowed: 0 < G < 1.")
    initial_strength: float = Field(
        0.5, ge=0, le=1, description="Strength of every rule at the start of a run (paper: 0.5). Allowed: 0..1."
    )
    clip: bool = Field(
        True, description="Clip strengths to [floor, 1] after every update (paper: strengths are numbers from "
        "0 to 1); false: no ceiling, and then learning.floor must be set (strengths never go below it, so "
        "roulette stays proportional).",
    )
    floor: Optional[float] = Field(
        None, ge=0, lt=1,
        description="Strength floor epsilon: no update takes a strength below it (epsilon > 0: a rule never dies). "
        "Unset = 0 with clipping on; required with clip = false. Allowed: 0 <= floor < 1, floor <= initial_strength.",
    )
    zero_strength: Literal["uniform", "stay", "stay_if_choice"] = Field(
        "uniform",
        description="When every matching rule has strength 0: 'uniform' picks one of them uniformly, "
        "'stay' makes the HOSV stay without firing, 'stay_if_choice' stays only when several rules match "
        "(a single matching rule fires whatever its strength: roulette chooses 'from among plural rules').",
    )
    positive_on: Literal["complete", "stock_empty"] = Field(
        "complete",
        description="When the positive reward (Eq. 1) is self-generated: 'complete' (the truss is built) or "
        "'stock_empty' (per HOSV, the first time it is at the JEM and finds no beams left, section 3.2.2).",
    )
    learner: Learner = Field(
        "profit-sharing",
        description="How strengths learn: 'profit-sharing' (Eq. 1 and the deadlock method of Fig. 3), "
        "'none' (untrained play: roulette at the initial strengths, no strength ever changes; "
        "learning.method, R, G, half, positive_on and the other reinforcement fields are then ignored) or "
        "'q-learning' (the baseline: independent tabular Q-learning, one Q value per rule, epsilon-greedy; "
        "reads R, step_cap_reinforcement and the q_* fields, ignores the other reinforcement fields).",
    )
    q_alpha: float = Field(
        0.1, gt=0, le=1, description="Q-learning: learning rate alpha. Allowed: 0 < q_alpha <= 1.",
    )
    q_gamma: float = Field(
        0.99, ge=0, le=1,
        description="Q-learning: discount gamma per fired rule (= per step in every-step firing). Allowed: 0..1.",
    )
    q_epsilon: float = Field(
        0.1, ge=0, le=1,
        description="Q-learning: exploration rate epsilon of iteration 1 (epsilon-greedy). Allowed: 0..1.",
    )
    q_epsilon_decay: float = Field(
        0.99, gt=0, le=1,
        description="Q-learning: epsilon of iteration k = max(q_epsilon_min, q_epsilon * q_epsilon_decay^(k-1)). "
        "Allowed: 0 < q_epsilon_decay <= 1 (1 = constant epsilon).",
    )
    q_epsilon_min: float = Field(
        0.0, ge=0, le=1,
        description="Q-learning: the lowest epsilon the schedule reaches. Allowed: 0 <= q_epsilon_min <= q_epsilon.",
    )
    q_initial: float = Field(
        0.0, ge=-1e6, le=1e6, description="Q-learning: the Q value every rule starts at. Allowed: -1e6..1e6.",
    )
    q_step_reward: float = Field(
        0.0, ge=-1e6, le=1e6,
        description="Q-learning: the reward of every fired rule but an iteration's last (which gets +R on "
        "completion, -R on deadlock). Allowed: -1e6..1e6.",
    )
    half: Literal["floor", "ceil"] = Field(
        "floor",
        description="n/2 in method (e) for odd n: 'floor' rewards i <= floor(n/2) (the literal i <= n/2), "
        "'ceil' rewards i <= ceil(n/2).",
    )
    deadlock_scope: Literal["all", "waiting"] = Field(
        "all",
        description="Which HOSVs reinforce on a deadlock: 'all' (the iteration ends for everyone) or "
        "'waiting' (only those waiting at the moment of detection).",
    )
    sequence: Literal["all", "choices"] = Field(
        "all",
        description="Which fired rules form the sequence i = 1..n that Eqs. 1-6 reinforce: 'all' (the paper: "
        "'all of the fired rules') or 'choices' (only firings where more than one rule matched).",
    )
    step_cap_reinforcement: Literal["none", "deadlock"] = Field(
        "none",
        description="What an iteration that hit the step cap reinforces: 'none' or as a 'deadlock'.",
    )

    @property
    def strength_floor(self) -> float:
        """The lowest strength an update may leave: ``floor``, or 0 when it is unset (clipping on)."""
        return 0.0 if self.floor is None else self.floor

    @model_validator(mode="after")
    def _floor_below_start(self) -> LearningConfig:
        """A floor above the initial strength would make the first update jump: refuse it instead.

        Without clipping and without a floor, penalties drive strengths below 0 and roulette selection
        (weights proportional to strength) is undefined; revision 3 summed the negative weights as they
        were. Rather than give those configurations a new meaning under the same fingerprint, they are
        refused: set a floor (0.0 keeps strengths non-negative with no ceiling)."""
        if not self.clip and self.floor is None:
            raise ValueError("learning.clip = false needs learning.floor (for example 0.0): without a ceiling "
                             "or a floor, strengths go negative and roulette selection is undefined")
        if self.q_epsilon_min > self.q_epsilon:
            raise ValueError(f"learning.q_epsilon_min ({self.q_epsilon_min}) must not exceed learning.q_epsilon "
                             f"({self.q_epsilon}): the schedule starts at q_epsilon and decays towards q_epsilon_min")
        if self.strength_floor > self.initial_strength:
            raise ValueError(f"learning.floor ({self.floor}) must not exceed learning.initial_strength "
                             f"({self.initial_strength}): no strength may start below the floor")
        return self


class RulesConfig(_Section):
    """When rules fire and which rules the HOSVs start with (docs/model.md, open choice 5)."""

    firing: Literal["every_step", "decision_point"] = Field(
        "every_step",
        description="'every_step': each HOSV fires a rule every step (Fig. 8's 'continue' and 'stay' rules); "
        "'decision_point': only at the JEM, on arrival and when a wait ends.",
    )
    rule_set: str = Field(
        "paper",
        description="Rule set every HOSV starts with: a built-in name ('paper', 'complete') or a path to a "
        "TOML rule file.",
    )
    per_hosv: dict[int, str] = Field(
        default_factory=dict,
        description="Rule set for particular HOSVs (0-based index -> name or path), overriding rule_set (ref. [16]).",
    )


class IterationConfig(_Section):
    """How an iteration ends (docs/model.md, open choice 4)."""

    deadlock_period: Optional[int] = Field(
        None, ge=1, le=100_000,
        description="Steps a wait may last (at a location, or for passage) before it is a deadlock; unset = two "
        "round trips between the JEM and the farthest bay (36 steps with the default geometry). Allowed: 1..100000.",
    )
    max_steps: int = Field(
        500, ge=1, le=10_000_000,
        description="Step cap: an iteration still running after this many steps ends as 'step_cap'. Allowed: 1..1e7.",
    )


class ConvergenceConfig(_Section):
    """When 'the values of the steps converge' (docs/model.md, open choice 8)."""

    window: int = Field(
        5, ge=1, le=10_000,
        description="Converged when this many consecutive iterations complete with steps within tolerance. Allowed: 1..10000.",
    )
    tolerance: float = Field(
        0.0, ge=0, le=1,
        description="Allowed relative spread (max-min)/min of steps inside the window (0 = identical). Allowed: 0..1.",
    )
    max_iterations: int = Field(
        1000, ge=1, le=10_000_000,
        description="Iteration budget: a run not converged after this many iterations is reported as not converged. "
        "Allowed: 1..1e7.",
    )



# the condition fields a stuck sensor can misread, with their allowed values (docs/model.md, section 3.4)
SENSOR_FIELDS = {"previous_action": (0, 3), "location": (0, 3), "beams_remain": (0, 1), "connected": (0, 1)}


class FaultMode(_Section):
    """How an HOSV fails, and for how long: shared by a listed fault and the random faults' template."""

    mode: Literal[FAULT_MODES] = Field(  # type: ignore[valid-type]
        "stop",
        description="How the HOSV fails: 'stop' (halts where it is, for good, keeping its beam and bay slot), "
        "'leave' (leaves the team; a beam it carries is lost for that iteration), 'slow' (travel takes "
        "`factor` times as long), 'sensor' (condition field `field` reads `value`).",
    )
    factor: Optional[float] = Field(
        None, description="mode 'slow' only: k, travel takes k times as long. Allowed: 1 <= k <= 100.")
    field: Optional[Literal[tuple(SENSOR_FIELDS)]] = Field(  # type: ignore[valid-type]
        None, description="mode 'sensor' only: the condition field that reads wrong: "
        f"{', '.join(SENSOR_FIELDS)}.")
    value: Optional[int] = Field(
        None, description="mode 'sensor' only: the fixed value it reads: previous_action, location 0..3; "
        "beams_remain, connected 0..1.")
    recover_after: Optional[int] = Field(
        None, ge=1, le=10_000_000,
        description="A temporary fault: the HOSV is back, healthy, at the start of the iteration this many "
        "iterations after the one it failed in. Unset = for good. Allowed: 1..1e7.",
    )

    @model_validator(mode="after")
    def _parameters_fit_mode(self) -> FaultMode:
        """Each mode takes exactly its own parameters: a factor on a stop is a typo, not a no-op."""
        if self.mode == "slow":
            if self.factor is None:
                raise ValueError("mode 'slow' needs factor = k (travel takes k times as long); allowed: 1 <= k <= 100")
            if not 1 <= self.factor <= 100:
                raise ValueError(f"factor = {self.factor}: allowed 1 <= k <= 100 (a slow HOSV cannot be faster "
                                 "than one cell per step, and k <= 0 is no travel time at all)")
        elif self.factor is not None:
            raise ValueError(f"factor is for mode 'slow' only, not {self.mode!r}")
        if self.mode == "sensor":
            if self.field is None or self.value is None:
                raise ValueError("mode 'sensor' needs field (one of " + ", ".join(SENSOR_FIELDS)
                                 + ") and value (the fixed reading)")
            low, high = SENSOR_FIELDS[self.field]
            if not low <= self.value <= high:
                raise ValueError(f"value = {self.value}: field {self.field} reads {low}..{high}")
        elif self.field is not None or self.value is not None:
            raise ValueError(f"field and value are for mode 'sensor' only, not {self.mode!r}")
        return self


class FaultEvent(FaultMode):
    """One listed fault: which HOSV fails, when (iteration, and step within it), and how."""

    hosv: int = Field(..., ge=0, le=99, description="The HOSV that fails (0-based; must be < hosv).")
    iteration: int = Field(..., ge=1, le=10_000_000,
                           description="The iteration it fails in (1-based; at most convergence.max_iterations).")
    step: int = Field(0, ge=0, le=10_000_000,
                      description="The step of that iteration it fails at (0 = before its first decision; "
                      "below iteration.max_steps).")


class RandomFaults(FaultMode):
    """What a random fault (``faults.rate``) is: its mode and parameters, and when in the iteration it strikes."""

    within: int = Field(
        50, ge=1, le=10_000_000,
        description="A random fault strikes at a step drawn uniformly from 0..within-1 of its iteration. Allowed: 1..1e7.",
    )


class FaultsConfig(_Section):
    """Fault injection (issue 15, docs/model.md "Faults"): HOSVs that fail mid-task, listed or at random."""

    rate: float = Field(
        0.0, ge=0, le=1,
        description="p: each working HOSV fails with probability p per iteration (drawn from a generator of "
        "its own, seeded from the run's seed). Allowed: 0 <= p <= 1.",
    )
    random: Optional[RandomFaults] = Field(
        None, description="The random faults' mode and parameters: a table with mode, factor, field, value, "
        "recover_after and within (the step is drawn from 0..within-1); unset: mode 'stop', within 50.")
    events: list[FaultEvent] = Field(
        default_factory=list,
        description="Listed faults: an array of TOML tables named faults.events, each with hosv, iteration, step, "
        "mode (stop, leave, slow, sensor) and the mode's factor or field + value, and recover_after; at most one "
        "per HOSV (docs/model.md, Faults).",
    )

    @property
    def active(self) -> bool:
        return bool(self.events) or self.rate > 0

    @property
    def random_template(self) -> RandomFaults:
        return self.random if self.random is not None else RandomFaults()


class Config(_Section):
    """A complete, validated learning-run configuration."""

    hosv: int = Field(5, ge=1, le=100, description="Number of HOSVs (paper: 5 to 10). Allowed: 1..100.")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="Random seed of the run. Allowed: 0..2^63-1.")
    truss: TrussConfig = TrussConfig()
    space: SpaceConfig = SpaceConfig()
    learning: LearningConfig = LearningConfig()
    rules: RulesConfig = RulesConfig()
    iteration: IterationConfig = IterationConfig()
    convergence: ConvergenceConfig = ConvergenceConfig()
    faults: FaultsConfig = FaultsConfig()

    @model_validator(mode="after")
    def _faults_in_range(self) -> Config:
        """A listed fault must name an HOSV of the team, and a moment the run can reach."""
        seen: set[int] = set()
        for number, event in enumerate(self.faults.events):
            where = f"faults.events[{number}]"
            if event.hosv >= self.hosv:
                raise ValueError(f"{where}.hosv = {event.hosv}: no such HOSV; allowed 0..{self.hosv - 1} "
                                 f"(hosv = {self.hosv})")
            if event.iteration > self.convergence.max_iterations:
                raise ValueError(f"{where}.iteration = {event.iteration}: beyond the budget; allowed "
                                 f"1..{self.convergence.max_iterations} (convergence.max_iterations)")
            if event.step >= self.iteration.max_steps:
                raise ValueError(f"{where}.step = {event.step}: beyond the step cap; allowed "
                                 f"0..{self.iteration.max_steps - 1} (iteration.max_steps)")
            if event.hosv in seen:
                raise ValueError(f"{where}.hosv = {event.hosv}: HOSV {event.hosv} has a fault listed already; "
                                 "allowed: at most one listed fault per HOSV")
            seen.add(event.hosv)
        return self


    @property
    def method(self) -> str:
        return self.learning.method

    @property
    def bay_count(self) -> int:
        """Bays along the corridor, one per connecting location (see truss_des/sim/truss.py)."""
        t = self.truss.triangles
        return 2 * t if self.truss.geometry == "chain" else t + 2

    @property
    def farthest_cell(self) -> int:
        """Steps from the JEM to the last bay of the truss."""
        return self.space.jem_distance + (self.bay_count - 1) * self.space.bay_spacing

    @property
    def deadlock_period(self) -> int:
        """The configured period, or two round trips to the farthest bay: the longest wait that
        ordinary work (someone fetching a beam from the JEM, twice) can explain."""
        explicit = self.iteration.deadlock_period
        return explicit if explicit is not None else 4 * self.farthest_cell

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def _rule_files(self) -> dict[str, str]:
        """SHA-256 of each rule set given as a file path (built-in names are covered by the revision)."""
        digests = {}
        for spec in {self.rules.rule_set, *self.rules.per_hosv.values()}:
            path = Path(spec)
            if spec not in BUILTIN_RULE_SETS and path.is_file():
                digests[spec] = hashlib.sha256(path.read_bytes()).hexdigest()
        return digests

    def fingerprint(self) -> str:
        """A stable hash of every field, the model revision and the content of any rule file:
        equal fingerprints run identically (an edited rule file is a different run)."""
        return fingerprint(self.identity())

    def identity(self) -> dict[str, Any]:
        """What the fingerprint hashes: the model revision, every field (those of
        :data:`FINGERPRINT_NEUTRAL_DEFAULTS` only when they differ from their neutral default) and the
        content of any rule file."""
        config = self.to_dict()
        for section, name, default in FINGERPRINT_NEUTRAL_DEFAULTS:
            if config[section].get(name) == default:
                del config[section][name]
        if config.get("faults") == {}:  # a section that is all neutral defaults did not exist before
            del config["faults"]
        return {"model_revision": MODEL_REVISION, "config": config, "rule_files": self._rule_files()}


def fingerprint(data: Any) -> str:
    """The one hash of stored identities (a run's configuration, a sweep's specification): SHA-256 of the
    canonical JSON (sorted keys, no spaces; anything not JSON by ``str``), first 16 hex digits."""
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


# pydantic's own words for a few error types, in the project's ("hosv: must be a whole number (got 2.5)")
_PLAIN_MESSAGES = {
    "int_from_float": "must be a whole number",
    "int_parsing": "must be a whole number",
    "int_type": "must be a whole number",
    "float_parsing": "must be a number",
    "float_type": "must be a number",
    "dict_type": "must be a table, e.g. {0 = \"paper\"}",
    "string_type": "must be a string",
}


def plain_message(error: dict[str, Any]) -> str:
    """One pydantic error's message without pydantic's wording: "Value error, " dropped, "Input should
    be" said as "must be"."""
    kind, message = error["type"], error["msg"]
    if kind in _PLAIN_MESSAGES:
        return _PLAIN_MESSAGES[kind]
    if kind == "value_error":
        return message.removeprefix("Value error, ")
    return message.replace("Input should be", "must be")


def suggestion(location: Sequence[Any]) -> str:
    """" — did you mean 'learning.method'?" for an unknown key at ``location`` (a path of keys from the
    top of the configuration), or "" when no field of its section is close: the one spelling hint of
    ``--set``, ``--config`` and ``--grid``."""
    model: Any = Config
    *section, unknown = [str(part) for part in location]
    for part in section:
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return ""
        model = fields[part].annotation
    known = sorted(getattr(model, "model_fields", {}))
    near = difflib.get_close_matches(unknown, known, n=1)
    return f" — did you mean {'.'.join([*section, *near])!r}?" if near else ""


def _describe(error: dict[str, Any]) -> str:
    location = ".".join(str(part) for part in error["loc"])
    if error["type"] == "extra_forbidden":
        return f"{location}: unknown key{suggestion(error['loc'])}"
    message = plain_message(error)
    if error["type"] == "value_error" and not location:  # a model validator's own sentence, which names its fields
        return message
    given = error.get("input")
    if error["type"] == "value_error" and isinstance(given, dict):
        return message  # a check across a section's fields: its message names them
    shown = "" if isinstance(given, dict) or error["type"] == "value_error" else f" (got {given!r})"
    return f"{location}: {message}{shown}"


def _allowed(location: tuple[Any, ...]) -> str | None:
    model: Any = Config
    description = None
    for part in location:
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        model = info.annotation
        description = info.description
    return description


def build_config(data: dict[str, Any]) -> Config:
    """Validate a nested mapping into a :class:`Config`, or raise :class:`ConfigError` naming each bad field."""
    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        lines = []
        for error in exc.errors():
            line = _describe(error)
            hint = _allowed(tuple(error["loc"]))
            if hint and error["type"] != "extra_forbidden":
                line += f" — {hint}"
            elif error["type"] == "extra_forbidden":
                line += f" (allowed keys here: {', '.join(_allowed_keys(tuple(error['loc'][:-1])))})"
            lines.append(line)
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(lines)) from None
    for value in _floats(config.to_dict()):
        if not math.isfinite(value):  # pragma: no cover - pydantic already forbids inf/nan
            raise ConfigError("invalid configuration: non-finite number")
    return config


def _allowed_keys(location: tuple[Any, ...]) -> list[str]:
    model: Any = Config
    for part in location:
        model = model.model_fields[part].annotation
    return sorted(model.model_fields)


def _floats(tree: Any):
    if isinstance(tree, dict):
        for value in tree.values():
            yield from _floats(value)
    elif isinstance(tree, float):
        yield tree


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning every way it can be unreadable into a :class:`ConfigError`."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"configuration path is a directory, not a file: {path}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {path}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path} is not UTF-8 text (byte {exc.start}); TOML files must be UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``section.field=value`` (the value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set expects KEY=VALUE (for example learning.G=0.25), got {text!r}")
    key, _, raw = text.partition("=")
    path = [part.strip() for part in key.strip().split(".")]
    if not all(path):
        raise ConfigError(f"--set: empty key in {text!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def merge(base: dict[str, Any], path: list[str], value: Any) -> dict[str, Any]:
    """Return a copy of ``base`` with ``value`` set at the nested ``path``."""
    result = dict(base)
    head, *rest = path
    if rest:
        inner = result.get(head, {})
        if not isinstance(inner, dict):
            raise ConfigError(f"{head} is a value, not a section: cannot set {'.'.join(path)}")
        result[head] = merge(inner, rest, value)
    else:
        result[head] = value
    return result


UNSET = "none"  # how --set spells "no value" for an optional field (TOML has no null), e.g. learning.floor=none


def toml_spelling(value: Any) -> str:
    """``value`` as ``--set`` (and a TOML file) spells it: ``true``/``false``, numbers as Python writes
    them, strings quoted, ``{}`` for an empty table, :data:`UNSET` for no value. ``run --help`` prints
    every default this way, so each can be typed back."""
    if value is None:
        return UNSET
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_spelling(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_spelling(v) for v in value) + "]"
    raise TypeError(f"no TOML spelling for {value!r}")


def optional_field(path: Sequence[str]) -> bool:
    """Whether the field at ``path`` may be unset (its type admits None: ``--set FIELD=none`` unsets it)."""
    model: Any = Config
    info = None
    for part in path:
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return False
        info = fields[part]
        model = info.annotation
    return info is not None and type(None) in get_args(info.annotation)


def load_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None, sets: list[str] | None = None
) -> Config:
    """Build a configuration from an optional TOML file, then dotted overrides (flags win over the file).

    In ``--set``, :data:`UNSET` (``none``) for an optional field means no value (its default)."""
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    for dotted, value in (overrides or {}).items():
        if value is not None:
            data = merge(data, dotted.split("."), value)
    for text in sets or []:
        key, value = parse_override(text)
        if isinstance(value, str) and value.lower() == UNSET and optional_field(key):
            value = None
        data = merge(data, key, value)
    return build_config(data)
