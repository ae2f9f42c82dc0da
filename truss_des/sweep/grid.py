"""A sweep specification and its expansion into runs: a base configuration, a grid, replicates.

A sweep is the product of a ``[grid]`` table — dotted configuration field → list of values, any field
of :class:`~truss_des.config.Config` (``learning.method``, ``hosv``, ``learning.G``,
``iteration.deadlock_period``, ``space.bay_capacity``, ...) — times ``seeds`` replicates, every point
laid over one base configuration. The file format is a run configuration plus four sweep keys, so a
``run.toml`` becomes a sweep by adding a ``[grid]`` table::

    name = "team-size"      # optional label stored with the sweep
    seeds = 5               # replicates per grid point
    root_seed = 0           # every run seed derives from it (truss_des.sweep.seeds)
    [learning]
    G = 0.5                 # the base configuration: any run field
    [grid]
    "learning.method" = ["c", "d", "e"]
    hosv = [5, 6, 7]

Everything is validated here, before a database is opened: an empty or non-list grid entry, an
unknown parameter (with the nearest known name), a value the configuration refuses (through
:func:`~truss_des.config.build_config`, whose message names the field). A sweep that would fail on its
50th run must fail before its first.
"""

from __future__ import annotations

import difflib
import itertools
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from truss_des.config import Config, ConfigError, build_config, merge, parse_override, read_toml
from truss_des.sweep.keys import run_key
from truss_des.sweep.seeds import check_replicates, check_root_seed, replicate_seed

SWEEP_KEYS = ("name", "seeds", "root_seed", "grid")
PRESETS = ("paper", "smoke")
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base configuration (without seed), grid in the order given, replicates."""

    name: str
    base: dict[str, Any]
    grid: dict[str, tuple[Any, ...]]
    seeds: int
    root_seed: int

    def to_dict(self) -> dict[str, Any]:
        """The JSON form stored with the sweep; the database fingerprints it to find the sweep again."""
        return {"base": self.base, "grid": {k: list(v) for k, v in self.grid.items()},
                "seeds": self.seeds, "root_seed": self.root_seed}

    @property
    def size(self) -> int:
        count = self.seeds
        for values in self.grid.values():
            count *= len(values)
        return count


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: where it sits in the grid, its resolved configuration, and its key."""

    index: int
    replicate: int
    point: dict[str, Any]
    config: Config
    key: str

    def label(self) -> str:
        parts = [f"{name}={value}" for name, value in self.point.items()]
        return ", ".join(parts + [f"seed#{self.replicate}"])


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
            near = difflib.get_close_matches(part, known, n=1)
            hint = f" — did you mean {'.'.join(parts[:depth] + near)!r}?" if near else ""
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


def _check_values(dotted: str, values: Any) -> tuple[Any, ...]:
    if not isinstance(values, (list, tuple)):
        raise ConfigError(f"grid: {dotted} must be a list of values (got {values!r}); "
                          "put a single fixed value in the base configuration instead")
    if not values:
        raise ConfigError(f"grid: {dotted} is an empty list — give at least one value")
    seen = set()
    for value in values:
        marker = json.dumps(value, sort_keys=True, default=str)
        if marker in seen:
            raise ConfigError(f"grid: {dotted} lists {value!r} twice")
        seen.add(marker)
    return tuple(values)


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
) -> SweepSpec:
    """Validate a sweep mapping (from a file or preset) with command-line additions that win over it.

    ``grid`` entries replace the file's entries for the same parameter; ``sets`` (``field=value``)
    change the base configuration. Every grid value and every grid point is checked with
    :func:`build_config`, so an invalid sweep raises :class:`ConfigError` before anything runs.
    """
    data = dict(data or {})
    file_grid = data.pop("grid", {})
    if not isinstance(file_grid, dict):
        raise ConfigError("grid: must be a table of parameter = [values]")
    file_name, file_seeds, file_root = data.pop("name", "sweep"), data.pop("seeds", 1), data.pop("root_seed", 0)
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
    base = _validate_base(data)
    spec = SweepSpec(label.strip(), base, checked, replicates, root)
    if spec.size > MAX_RUNS:
        raise ConfigError(f"grid: {spec.size} runs is more than the limit of {MAX_RUNS}; split the sweep")
    _validate_points(spec)
    return spec


def _validate_points(spec: SweepSpec) -> None:
    """Check each value alone (clear message), then every combination (fields that constrain each other)."""
    for dotted, values in spec.grid.items():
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
    names = list(spec.grid)
    for values in itertools.product(*(spec.grid[n] for n in names)):
        yield dict(zip(names, values))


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
