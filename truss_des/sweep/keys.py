"""A run's identity in the database: the fingerprint of its fully resolved configuration.

The key is computed from the :class:`~truss_des.config.Config` after every default is filled in and
the replicate's seed is set, so it names exactly what the run computes. Two consequences users rely
on: re-running a sweep recognises finished runs whatever the grid they came from (editing the grid
adds the new points, it never re-labels or mixes old results), and two grid points that resolve to
the same configuration are one run, not two. A change of a default in a later version changes the
resolved configuration, hence the key, so old results are never silently reused for a different model.
"""

from __future__ import annotations

from truss_des.config import Config


def run_key(config: Config) -> str:
    """The unique key under which ``config``'s run is stored (``Config.fingerprint``)."""
    return config.fingerprint()
