"""truss-des: space robots (HOSVs) that learn to build a truss without communication (Takadama et al., 2003).

The Python API (README.md, "Python API"), imported lazily so that ``import truss_des`` stays cheap for the
simulation and the CLI:

* configurations: ``build_config`` (a nested dict, validated), ``load_config`` (a TOML file and ``--set``
  strings), ``Config``;
* one run: ``LearningRun(config)`` iterates over its iterations (``IterationRecord``), ``execute(config,
  store)`` runs it to the end (``RunResult``), ``open_store(db)`` is the database sink;
* sweeps: ``build_spec``, ``load_preset``, ``run_sweep`` (a script calling it needs the ``__main__`` guard);
* the pandas loaders ``load_runs``, ``load_iterations``, ``load_fired_rules``, ``load_deadlocks``,
  ``load_waits``, ``load_rules``, ``load_sweeps``;
* ``__version__``, the installed package's version.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LOADERS = ("load_sweeps", "load_runs", "load_iterations", "load_fired_rules", "load_deadlocks", "load_waits",
            "load_rules")
# public name -> the module that defines it
_API = {
    **{name: "truss_des.db.loaders" for name in _LOADERS},
    "Config": "truss_des.config", "build_config": "truss_des.config", "load_config": "truss_des.config",
    "ConfigError": "truss_des.config",
    "LearningRun": "truss_des.sim.learner", "IterationRecord": "truss_des.sim.records",
    "RunSummary": "truss_des.sim.records", "execute": "truss_des.runner", "RunResult": "truss_des.runner",
    "open_store": "truss_des.db.store", "StoreError": "truss_des.errors",
    "build_spec": "truss_des.sweep.grid", "load_preset": "truss_des.sweep.grid", "run_sweep": "truss_des.sweep",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name == "__version__":  # the installed distribution's version, the one `truss-des --version` prints
        from importlib.metadata import version

        return version("truss-des")
    if name in _API:
        return getattr(import_module(_API[name]), name)
    raise AttributeError(f"module 'truss_des' has no attribute {name!r}")
