"""Which stored sweep a study reads, and its finished runs: one home for what every study does first.

The studies (``report --study reproduction | baselines | failsafe``) each read one sweep of a database
that may hold several. They name it the same way (``--sweep ID``, else the sweep named like the study's
preset), refuse the same way (the message lists the sweeps there are), and read the same runs: the
sweep's own and those it reused from another sweep of the same database (a reused run keeps the sweep
id it was stored under, so it is found by its run key), complete ones only, the rest counted as skipped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from truss_des.config import ConfigError
from truss_des.db import loaders
from truss_des.db.database import Target
from truss_des.report.summary import ReportError, as_dict, flatten


def listing(sweeps: pd.DataFrame) -> str:
    """``1 'paper'; 2 'baselines'`` — what a refusal shows so the user can pick one with ``--sweep ID``."""
    return "; ".join(f"{int(r.id)} {r.name!r}" for r in sweeps.itertuples()) or "none"


def sweep_by_id(sweeps: pd.DataFrame, sweep_id: int) -> pd.Series:
    found = sweeps[sweeps["id"] == sweep_id]
    if found.empty:
        raise ReportError(f"no sweep {sweep_id} in the database (sweeps: {listing(sweeps)})")
    return found.iloc[0]


def chosen(row: pd.Series) -> tuple[int, str, dict[str, Any]]:
    """A sweep row as (id, name, spec)."""
    return int(row["id"]), str(row["name"]), as_dict(row["spec"])


def spec_keys(spec: Mapping[str, Any]) -> set[str]:
    """Run keys of the stored spec, when this version can still expand it (runs reused from another sweep)."""
    from truss_des.sweep.grid import build_spec, expand

    grid = dict(spec.get("grid", {}))
    if spec.get("cases"):
        grid["cases"] = spec["cases"]
    try:
        built = build_spec({**spec.get("base", {}), "grid": grid, "seeds": spec.get("seeds", 1),
                            "root_seed": spec.get("root_seed", 0)})
        return {run.key for run in expand(built)}
    except ConfigError:
        return set()


@dataclass(frozen=True)
class FinishedRuns:
    """The complete runs of a sweep (``config`` as dicts, ``flats`` their flattened configurations, in order),
    and how many of its other runs were left out, by status."""

    runs: pd.DataFrame
    flats: list[dict[str, Any]]
    skipped: dict[str, int]


def finished_runs(url: Target, sweep_id: int, name: str, spec: Mapping[str, Any]) -> FinishedRuns:
    """The sweep's runs and those it reused by run key; complete ones only, or an error saying what to do."""
    runs = loaders.load_runs(url)
    runs = runs[(runs["sweep_id"] == sweep_id) | runs["run_key"].isin(spec_keys(spec))]
    if runs.empty:
        raise ReportError(f"sweep {sweep_id} {name!r} has no runs yet; run its sweep first")
    skipped = {str(k): int(v) for k, v in runs.loc[runs["status"] != "complete", "status"].value_counts().items()}
    runs = runs[runs["status"] == "complete"].copy()
    if runs.empty:
        raise ReportError(f"none of the runs of sweep {sweep_id} {name!r} finished (statuses: {skipped}); "
                          "finish the sweep first")
    runs["config"] = [as_dict(c) for c in runs["config"]]
    return FinishedRuns(runs, [flatten(c) for c in runs["config"]], skipped)
