"""A sweep specification and its expansion into runs: a base configuration, a grid, replicates.

A sweep is the product of a ``[grid]`` table — dotted configuration field → list of values, any field
of :class:`~truss_des.config.Config` (``learning.method``, ``hosv``, ``learning.G``,
``iteration.deadlock_period``, ``space.bay_capacity``, ...) — times ``seeds`` replicates, every point
laid over one base configuration. The file format is a run configuration plus five sweep keys, so a
``run.toml`` becomes a sweep by adding a ``[grid]`` table::

    name = "team-size"      # optional label stored with the sweep
    seeds = 5               # replicates per grid point
    root_seed = 0           # every run seed derives from it (truss_des.sweep.seeds)
    trace = "iterations"    # optional: how much of each run is stored (truss_des.trace); default "full"
    [learning]
    G = 0.5                 # the base configuration: any run field
    [grid]
    "learning.method" = ["c", "d", "e"]
    hosv = [5, 6, 7]

A grid axis can also take *combinations* of fields: each ``[[grid.cases]]`` table is a small grid of
its own (field → list of values, the product of its lists), and the cases together are one axis whose
values are the union of their points, crossed with the ``[grid]`` entries. A field a case does not
name keeps its base value in that case. This is how a study crosses some fields with only some
others — untrained play with none of the learning methods, say — without running the useless
combinations::

    [grid]
    hosv = [5, 7, 10]
    [[grid.cases]]                      # trained: every method x both sequences
    "learning.method" = ["a", "b", "c", "d", "e"]
    "learning.sequence" = ["all", "choices"]
    [[grid.cases]]                      # a second case: a different combination of values
    "learning.method" = ["e"]
    "learning.G" = [0.25]

(5 x 2 + 1) x 3 = 33 points. A sweep without cases expands exactly as before (same runs, order, keys).

Everything is validated here, before a database is opened: an empty or non-list grid entry, an
unknown parameter (with the nearest known name), a value the configuration refuses (through
:func:`~truss_des.config.build_config`, whose message names the field). A sweep that would fail on its
50th run must fail before its first.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from truss_des.config import Config, ConfigError, build_config, merge, parse_override, read_toml, suggestion
from truss_des.sweep.keys import run_key
from truss_des.sweep.seeds import check_replicates, check_root_seed, replicate_seed
from truss_des.trace import DEFAULT_TRACE, check_trace

SWEEP_KEYS = ("name", "seeds", "root_seed", "grid", "trace")
PRESETS = ("paper", "smoke", "reproduction", "reproduction-smoke", "reproduction-mechanism", "failsafe",
           "failsafe-smoke", "baselines")
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base configuration (without seed), grid in the order given, replicates."""

    name: str
    base: dict[str, Any]
    grid: dict[str, tuple[Any, ...]]
    seeds: int
    root_seed: int
    cases: tuple[dict[str, tuple[Any, ...]], ...] = ()
    trace: str = DEFAULT_TRACE  # how much of each run is stored (truss_des.trace): not the sweep's identity

    def to_dict(self) -> dict[str, Any]:
        """The JSON form stored with the sweep; the database fingerprints it to find the sweep again.
        ``cases`` appears only when there are some, so a sweep without cases keeps its stored form.
        ``trace`` is left out: it says what is stored, not which runs the sweep is, so a sweep started
        at one level resumes at another (each run records its own level in ``runs.trace_level``)."""
        data = {"base": self.base, "grid": {k: list(v) for k, v in self.grid.items()},
                "seeds": self.seeds, "root_seed": self.root_seed}
        if self.cases:
            data["cases"] = [{k: list(v) for k, v in case.items()} for case in self.cases]
        return data

    @property
    def fields(self) -> tuple[str, ...]:
        """Every field a grid point may set: the cases' fields (in the order first named), then the grid's."""
        named = [dotted for case in self.cases for dotted in case] + list(self.grid)
        return tuple(dict.fromkeys(named))

    @property
    def size(self) -> int:
        count = self.seeds
        for values in self.grid.values():
            count *= len(values)
        return count * (sum(math.prod(len(v) for v in case.values()) for case in self.cases) if self.cases else 1)


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: where it sits in the grid, its resolved configuration, and its key."""

    index: int
    replicate: int
    point: dict[str, Any]
    config: Config
    key: str

    def values(self, fields: tuple[str, ...]) -> tuple[Any, ...]:
        """This run's value of each of ``fields``; "—" for a field its case leaves at the base value
        (a list value, such as ``faults.events``, as a short text: tables group runs by these)."""
        return tuple(shown_value(self.point.get(dotted, "—")) for dotted in fields)

    def label(self) -> str:
        parts = [f"{name}={shown_value(value)}" for name, value in self.point.items()]
        return ", ".join(parts + [f"seed#{self.replicate}"])


def shown_value(value: Any) -> Any:
    """A grid value as tables show it: scalars as they are, a list of faults as ``HOSV 0 stop @200:10``,
    any other list as compact JSON (hashable, so runs can be grouped by it)."""
    if not isinstance(value, (list, tuple)):
        return value
    if value and all(isinstance(item, dict) and "mode" in item for item in value):
        parts = []
        for item in value:
            extra = "".join(f" {key}={item[key]}" for key in ("factor", "field", "value", "recover_after")
                            if key in item)
            parts.append(f"HOSV {item.get('hosv')} {item['mode']}{extra} @{item.get('iteration')}:{item.get('step', 0)}")
        return "; ".join(parts)
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _section(model: Any) -> bool:
    return hasattr(model, "model_fields")


def check_parameter(dotted: str) -> None:
    """Raise :class:`ConfigError` unless ``dotted`` names a leaf field a grid may vary."""
    model: Any = Config
    parts = dotted.split(".")
    for depth, part in enumerate(parts):
        fields = model.model_fields
        if part not in fields:
            where = ".".join(parts[:depth]) or "the configuration"
            known = sorted(fields)
            hint = suggestion(parts[:depth + 1])
            raise ConfigError(f"grid: unknown parameter {dotted!r}{hint} (fields of {where}: {', '.join(known)})")
        model = fields[part].annotation
    if _section(model):
        raise ConfigError(f"grid: {dotted!r} is a section, not a field; vary one of its fields, "
                          f"e.g. {dotted}.{sorted(model.model_fields)[0]}")
    if dotted == "seed":
        raise ConfigError("grid: 'seed' cannot be varied directly; set 'seeds' (replicates) and 'root_seed'")


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"learning": {"G": [..]}}`` and ``{"learning.G": [..]}`` are the same grid entry."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def _check_values(dotted: str, values: Any, where: str = "grid") -> tuple[Any, ...]:
    if not isinstance(values, (list, tuple)):
        fix = ("put a single fixed value in the base configuration instead" if where == "grid"
               else f"write [{values!r}] for a single value")
        raise ConfigError(f"{where}: {dotted} must be a list of values (got {values!r}); {fix}")
    if not values:
        raise ConfigError(f"{where}: {dotted} is an empty list — give at least one value")
    seen = set()
    for value in values:
        marker = _marker(value)
        if marker in seen:
            raise ConfigError(f"{where}: {dotted} lists {value!r} twice")
        seen.add(marker)
    return tuple(values)


def _marker(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _case_points(case: dict[str, tuple[Any, ...]]):
    for values in itertools.product(*case.values()):
        yield dict(zip(case, values))


def _check_cases(raw: Any, grid_fields: set[str]) -> tuple[dict[str, tuple[Any, ...]], ...]:
    """Validate ``[[grid.cases]]``: an array of non-empty tables of field = [values], no field also in
    ``[grid]``, and no point given by two cases (the second would silently be the same runs)."""
    if not isinstance(raw, list) or not raw or not all(isinstance(case, dict) for case in raw):
        raise ConfigError("grid.cases: must be a non-empty array of tables, one per case — in TOML, "
                          "[[grid.cases]] followed by field = [values] lines, repeated for each case")
    cases: list[dict[str, tuple[Any, ...]]] = []
    seen: dict[str, int] = {}
    for number, table in enumerate(raw, start=1):
        where = f"[[grid.cases]] #{number}"
        entries = _flatten(table)
        if not entries:
            raise ConfigError(f"{where}: an empty case; give at least one field = [values]")
        case: dict[str, tuple[Any, ...]] = {}
        for dotted, values in entries.items():
            try:
                check_parameter(dotted)
            except ConfigError as exc:
                raise ConfigError(f"{where}: {str(exc).removeprefix('grid: ')}") from None
            if dotted in grid_fields:
                raise ConfigError(f"{where}: {dotted} is also varied in [grid] (or by --grid, --methods, --hosv); "
                                  "vary each field in one place")
            case[dotted] = _check_values(dotted, values, where)
        for point in _case_points(case):
            marker = _marker(point)
            if marker in seen:
                raise ConfigError(f"{where}: the point {_point_text(point)} is already given by "
                                  f"[[grid.cases]] #{seen[marker]}")
            seen[marker] = number
        cases.append(case)
    return tuple(cases)


def _with(base: dict[str, Any], point: dict[str, Any]) -> dict[str, Any]:
    data = base
    for dotted, value in point.items():
        data = merge(data, dotted.split("."), value)
    return data


def _point_text(point: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in point.items())


def _validate_base(base: dict[str, Any]) -> dict[str, Any]:
    if "seed" in base:
        raise ConfigError("seed: a sweep sets each run's seed from 'root_seed' and the replicate; "
                          "remove 'seed' (use root_seed = N)")
    try:
        config = build_config(base)
    except ConfigError as exc:
        raise ConfigError(f"base configuration: {exc}\n  (sweep files also take: {', '.join(SWEEP_KEYS)})") from None
    resolved = config.to_dict()
    del resolved["seed"]
    return resolved


def build_spec(
    data: dict[str, Any] | None = None,
    *,
    grid: dict[str, list[Any]] | None = None,
    sets: list[str] | None = None,
    seeds: int | None = None,
    root_seed: int | None = None,
    name: str | None = None,
    trace: str | None = None,
) -> SweepSpec:
    """Validate a sweep mapping (from a file or preset) with command-line additions that win over it.

    ``grid`` entries replace the file's entries for the same parameter; ``sets`` (``field=value``)
    change the base configuration; ``trace`` (``--trace``) wins over the file's ``trace`` key. Every grid
    value and every grid point is checked with
    :func:`build_config`, so an invalid sweep raises :class:`ConfigError` before anything runs.
    """
    data = dict(data or {})
    file_grid = data.pop("grid", {})
    if not isinstance(file_grid, dict):
        raise ConfigError("grid: must be a table of parameter = [values]")
    file_grid = dict(file_grid)
    file_cases = file_grid.pop("cases", None)
    file_name, file_seeds, file_root = data.pop("name", "sweep"), data.pop("seeds", 1), data.pop("root_seed", 0)
    file_trace = data.pop("trace", DEFAULT_TRACE)
    level = check_trace(file_trace, "trace") if trace is None else check_trace(trace, "--trace")
    label = file_name if name is None else name
    if not isinstance(label, str) or not label.strip():
        raise ConfigError(f"name: must be a non-empty string (got {label!r})")
    replicates = check_replicates(file_seeds if seeds is None else seeds)
    root = check_root_seed(file_root if root_seed is None else root_seed)
    for text in sets or []:
        path, value = parse_override(text)
        data = merge(data, path, value)
    entries = _flatten(file_grid)
    entries.update(grid or {})
    checked: dict[str, tuple[Any, ...]] = {}
    for dotted, values in entries.items():
        check_parameter(dotted)
        checked[dotted] = _check_values(dotted, values)
    cases = _check_cases(file_cases, set(checked)) if file_cases is not None else ()
    base = _validate_base(data)
    spec = SweepSpec(label.strip(), base, checked, replicates, root, cases, level)
    if spec.size > MAX_RUNS:
        raise ConfigError(f"grid: {spec.size} runs is more than the limit of {MAX_RUNS}; split the sweep")
    _validate_points(spec)
    return spec


def _validate_points(spec: SweepSpec) -> None:
    """Check each value alone (clear message), then every combination (fields that constrain each other)."""
    for table in (spec.grid, *spec.cases):
        for dotted, values in table.items():
            for value in values:
                _config({**spec.base, "seed": 0}, {dotted: value})
    rule_sets: set[str] = set()
    for point in _points(spec):
        config = _config({**spec.base, "seed": 0}, point)
        rule_sets.update([config.rules.rule_set, *config.rules.per_hosv.values()])
    from truss_des.sim.rules import load_rule_set  # a missing rule file fails here, not in run 1 of 150

    for name in sorted(rule_sets):
        load_rule_set(name)


def _config(base: dict[str, Any], point: dict[str, Any]) -> Config:
    try:
        return build_config(_with(base, point))
    except ConfigError as exc:
        raise ConfigError(f"grid point {_point_text(point)}: {exc}") from None


def _points(spec: SweepSpec):
    """Grid points in order: the cases' points outermost (case by case), then the ``[grid]`` product."""
    names = list(spec.grid)
    case_points = [point for case in spec.cases for point in _case_points(case)] or [{}]
    for case_point in case_points:
        for values in itertools.product(*(spec.grid[n] for n in names)):
            yield {**case_point, **dict(zip(names, values))}


def expand(spec: SweepSpec) -> list[PlannedRun]:
    """Every run of the sweep, in grid order with replicates innermost; a repeated configuration once."""
    runs: list[PlannedRun] = []
    seen: set[str] = set()
    seeds = [replicate_seed(spec.root_seed, r) for r in range(spec.seeds)]
    for point in _points(spec):
        for replicate, seed in enumerate(seeds):
            config = _config({**spec.base, "seed": seed}, point)
            key = run_key(config)
            if key in seen:
                continue
            seen.add(key)
            runs.append(PlannedRun(len(runs), replicate, point, config, key))
    return runs


def load_spec(path: Path) -> dict[str, Any]:
    """Read a sweep TOML file (validation happens in :func:`build_spec`)."""
    return read_toml(Path(path))


def load_preset(name: str) -> dict[str, Any]:
    """Read a preset shipped with the package (``truss_des/presets/NAME.toml``)."""
    if name not in PRESETS:
        raise ConfigError(f"--preset: unknown preset {name!r}; available: {', '.join(PRESETS)}")
    text = resources.files("truss_des").joinpath("presets", f"{name}.toml").read_text(encoding="utf-8")
    import tomllib  # noqa: PLC0415 - Python >= 3.11 here; config.py handles 3.10 via read_toml

    return tomllib.loads(text)


def parse_values(text: str) -> list[Any]:
    """``a,b,c`` → ``['a','b','c']``; numbers stay numbers (TOML syntax per item); ``5-10`` is a range."""
    items: list[Any] = []
    for raw in (part.strip() for part in text.split(",")):
        if not raw:
            raise ConfigError(f"empty item in list {text!r}")
        low, dash, high = raw.partition("-")
        if dash and low.strip().isdigit() and high.strip().isdigit():
            first, last = int(low), int(high)
            if last < first:
                raise ConfigError(f"range {raw!r} runs backwards; write {last}-{first}")
            items.extend(range(first, last + 1))
            continue
        _, value = parse_override(f"v={raw}")
        items.append(value)
    return items


def parse_grid_option(text: str) -> tuple[str, list[Any]]:
    """``--grid learning.G=0.25,0.5`` → ``("learning.G", [0.25, 0.5])``."""
    key, eq, values = text.partition("=")
    if not eq or not key.strip():
        raise ConfigError(f"--grid expects FIELD=V1,V2,... (for example learning.G=0.25,0.5), got {text!r}")
    return key.strip(), parse_values(values) if values.strip() else []
