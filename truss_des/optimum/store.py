"""An :class:`~truss_des.optimum.optimum.Optimum` as a row of table ``optima``, and back.

``load_optima(connection)`` is the loader for other code (the report's baselines): every stored
optimum as a DataFrame, with ``schedule`` as JSON text. The SQL is in :mod:`truss_des.db.optima`.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone
from typing import Any

from truss_des.config import MODEL_REVISION
from truss_des.db import optima
from truss_des.db.database import Target
from truss_des.db.optima import load_optima
from truss_des.optimum.optimum import Optimum

__all__ = ["load_optima", "find", "save", "to_row", "from_row"]


def to_row(optimum: Optimum) -> dict[str, Any]:
    from truss_des.db.store import package_version

    return {
        "hosv": optimum.hosv, "geometry": optimum.geometry, "config_fingerprint": optimum.config_fingerprint,
        "steps": optimum.steps, "bound_kind": optimum.bound_kind, "lower_bound": optimum.lower_bound,
        "schedule": None if optimum.schedule is None else json.dumps(optimum.schedule, separators=(",", ":")),
        "created_at": datetime.now(timezone.utc).replace(tzinfo=None),
        "triangles": optimum.triangles, "config": optimum.world, "time_limit": optimum.time_limit,
        "solve_seconds": optimum.seconds, "expanded": optimum.expanded, "model_revision": MODEL_REVISION,
        "package_version": package_version(),
    }


def from_row(row: dict[str, Any]) -> Optimum:
    schedule = row["schedule"]
    return Optimum(
        hosv=row["hosv"], geometry=row["geometry"], triangles=row["triangles"],
        config_fingerprint=row["config_fingerprint"], steps=row["steps"], bound_kind=row["bound_kind"],
        lower_bound=row["lower_bound"], schedule=None if schedule is None else json.loads(schedule),
        time_limit=row["time_limit"], seconds=row["solve_seconds"], expanded=row["expanded"],
        world=row["config"] if isinstance(row["config"], dict) else json.loads(row["config"]), reused=True,
    )


def find(target: Target, fingerprint: str, time_limit: float) -> Optimum | None:
    """A stored optimum this request may reuse: exact, or found with at least this time limit."""
    row = optima.find(target, fingerprint)
    if row is None or row["model_revision"] != MODEL_REVISION:
        return None
    if row["bound_kind"] != "exact" and row["time_limit"] < time_limit:
        return None
    return from_row(row)


def save(target: Target, optimum: Optimum) -> int:
    return optima.save(target, to_row(optimum))
