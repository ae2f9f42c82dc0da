"""Each run's random seed, derived from the sweep's root seed and the run's replicate index.

Why the replicate index and nothing else: replicate ``r`` gets the *same* seed for every method, team
size and any other grid value. That is the method of common random numbers — when method (c) and
method (e) are compared in replicate 2, both start from identical random streams (and because the
learner spawns one stream per HOSV from the run seed, HOSV ``i`` draws the same numbers whatever the
team size), so the difference between them is the method's, not the dice's. Paired comparisons then
need far fewer replicates than independent draws would.

Why not worker order or a counter: a seed that depended on which worker took a run, or on the order
runs were submitted, would change a run's result with ``--workers`` and make a resumed sweep differ
from an uninterrupted one. Here the seed is a pure function of (root seed, replicate), computed with
``numpy.random.SeedSequence`` — whose spawn keys are designed to give independent, well-mixed streams
for neighbouring indices — before anything is submitted.
"""

from __future__ import annotations

import numpy as np

from truss_des.config import ConfigError

MAX_SEED = 2**63 - 1  # Config.seed's upper bound
MAX_REPLICATES = 100_000


def check_root_seed(root_seed: object) -> int:
    """Validate a root seed (a whole number 0..2^63-1) or raise :class:`ConfigError`."""
    if isinstance(root_seed, bool) or not isinstance(root_seed, int) or not 0 <= root_seed <= MAX_SEED:
        raise ConfigError(f"root_seed: must be a whole number 0..2^63-1 (got {root_seed!r})")
    return root_seed


def check_replicates(seeds: object) -> int:
    """Validate the number of replicates (``seeds``) or raise :class:`ConfigError`."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_REPLICATES:
        raise ConfigError(f"seeds: the number of replicates must be a whole number 1..{MAX_REPLICATES} (got {seeds!r})")
    return seeds


def replicate_seed(root_seed: int, replicate: int) -> int:
    """The run seed of replicate ``replicate`` (0-based) in a sweep with ``root_seed``.

    Equal to ``SeedSequence(root_seed).spawn(n)[replicate]`` reduced to 63 bits, for any ``n``.
    """
    check_root_seed(root_seed)
    if isinstance(replicate, bool) or not isinstance(replicate, int) or replicate < 0:
        raise ConfigError(f"replicate index must be a whole number >= 0 (got {replicate!r})")
    child = np.random.SeedSequence(root_seed, spawn_key=(replicate,))
    return int(child.generate_state(1, dtype=np.uint64)[0]) >> 1
