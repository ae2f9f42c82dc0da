"""Sweeps: a grid of learning runs, expanded, seeded, keyed, executed in parallel and stored once.

* :mod:`~truss_des.sweep.grid` — the sweep specification and its expansion (validated up front);
* :mod:`~truss_des.sweep.seeds` — each run's seed from the root seed and its replicate;
* :mod:`~truss_des.sweep.keys` — each run's identity, the fingerprint of its resolved configuration;
* :mod:`~truss_des.sweep.executors` — in this process, a process pool, or a Dask cluster;
* :mod:`~truss_des.sweep.worker` — how a run reaches the database (a worker's run file is merged by
  :mod:`truss_des.db.merge`: the database package is the only writer);
* :mod:`~truss_des.sweep.sweep` — plan, execute, collect.
"""

from truss_des.sweep.grid import PlannedRun, SweepSpec, build_spec, expand, load_preset, load_spec
from truss_des.sweep.keys import run_key
from truss_des.sweep.seeds import replicate_seed
from truss_des.sweep.sweep import Plan, SweepReport, collect, plan, preview, run_sweep

__all__ = ["Plan", "PlannedRun", "SweepReport", "SweepSpec", "build_spec", "collect", "expand", "load_preset",
           "load_spec", "plan", "preview", "replicate_seed", "run_key", "run_sweep"]
