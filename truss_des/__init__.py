"""truss-des: space robots (HOSVs) that learn to build a truss without communication (Takadama et al., 2003).

The pandas loaders (``load_runs``, ``load_iterations``, ``load_fired_rules``, ``load_deadlocks``,
``load_waits``, ``load_rules``, ``load_sweeps``) are exported here for notebooks, imported lazily so
that ``import truss_des`` stays cheap for the simulation and the CLI.
"""

from __future__ import annotations

from typing import Any

_LOADERS = ("load_sweeps", "load_runs", "load_iterations", "load_fired_rules", "load_deadlocks", "load_waits",
            "load_rules")

__all__ = ["__version__", *_LOADERS]


def __getattr__(name: str) -> Any:
    if name == "__version__":  # the installed distribution's version, the one `truss-des --version` prints
        from importlib.metadata import version

        return version("truss-des")
    if name in _LOADERS:
        from truss_des.db import loaders

        return getattr(loaders, name)
    raise AttributeError(f"module 'truss_des' has no attribute {name!r}")
