"""Trace levels: how much of each run the database keeps (``--trace full | iterations | outcomes``).

A 1000-iteration run fires some 250 000 rules; even at the ~10 bytes a firing of the compact trace (~43
before schema revision 0007), the fired rules are nearly all of a database, and a study of thousands of
runs rarely reads them (Fig. 9 and the claims need only the runs and their iterations). A level says which rows are written, and it is applied where the
simulation's records become rows (:class:`truss_des.db.writer.TraceWriter`), so rows a level leaves out
are never built, pickled to a background writer or sent to the sweep process: a lower level costs less
time as well as less space.

The level is a storage option, not the model: it is in neither a run's configuration fingerprint nor a
sweep's identity, so the same run stored at two levels has the same key, and a sweep started at one
level resumes at another. Each run records the level it was stored at in ``runs.trace_level`` (NULL for
runs stored before levels existed, which were stored in full).

This module imports neither SQLAlchemy nor the simulation: the command line validates ``--trace`` (and
a sweep file's ``trace`` key) before anything is opened.
"""

from __future__ import annotations

from truss_des.config import ConfigError
from truss_des.vocabulary import TRACE_LEVELS, TraceLevel

DEFAULT_TRACE = TraceLevel.FULL.value

# what each level leaves out, in words (the audit and the report say it when they need what is missing)
NOT_STORED: dict[str, str] = {
    TraceLevel.FULL.value: "",
    TraceLevel.ITERATIONS.value: "no fired rules",
    TraceLevel.OUTCOMES.value: "no deadlock snapshot or fired rules",
}


def check_trace(value: object, where: str = "--trace") -> str:
    """``value`` as a trace level, or a :class:`ConfigError` naming ``where`` and the allowed values."""
    if isinstance(value, TraceLevel):
        return value.value
    if isinstance(value, str) and value in TRACE_LEVELS:
        return value
    raise ConfigError(f"{where}: unknown trace level {value!r}; allowed: {', '.join(TRACE_LEVELS)} "
                      "(full = everything, iterations = all but the fired rules, outcomes = runs, rule "
                      "strengths and iteration rows only)")


def stored_level(value: str | None) -> str:
    """The level a stored run was written at: ``runs.trace_level``, NULL meaning full (before levels)."""
    return DEFAULT_TRACE if value is None else value


def keeps_fired_rules(level: str | None) -> bool:
    return stored_level(level) == TraceLevel.FULL.value


def keeps_deadlocks(level: str | None) -> bool:
    return stored_level(level) != TraceLevel.OUTCOMES.value


def _set_value(value: object) -> str | None:
    """``value`` as ``--set`` parses it back (TOML syntax, bare words are strings), or None if it cannot be."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str) and value and value.replace("_", "").replace("-", "").replace(".", "").isalnum():
        return value
    return None


def rerun_command(stored: dict) -> str | None:
    """A ``truss-des run`` command that computes the run whose configuration is ``stored`` (``runs.config``)
    again — the same run bit for bit, since runs are deterministic — or None when one cannot be written.

    The command names the method, team size and seed, and sets every other field that differs from
    its default; it is checked by building its configuration and comparing fingerprints, so it is
    only offered when it is exactly the stored run.
    """
    from truss_des.config import build_config, load_config

    try:
        wanted = build_config(stored)
        default = build_config({}).to_dict()
    except Exception:  # noqa: BLE001 - a configuration this version no longer accepts: no command
        return None
    sets: list[str] = []

    def walk(have: dict, base: dict, prefix: str) -> bool:
        for key, value in have.items():
            dotted = f"{prefix}{key}"
            if dotted in ("hosv", "seed", "learning.method"):
                continue
            if isinstance(value, dict) and isinstance(base.get(key), dict):
                if not walk(value, base[key], dotted + "."):
                    return False
            elif value != base.get(key):
                text = _set_value(value)
                if text is None:
                    return False
                sets.append(f"--set {dotted}={text}")
        return True

    if not walk(wanted.to_dict(), default, ""):
        return None
    options = [f"--method {wanted.learning.method}", f"--hosv {wanted.hosv}", f"--seed {wanted.seed}", *sets]
    try:
        again = load_config(None, {"learning.method": wanted.learning.method, "hosv": wanted.hosv,
                                   "seed": wanted.seed}, [s.removeprefix("--set ") for s in sets])
    except Exception:  # noqa: BLE001 - the command would not parse back: offer none
        return None
    if again.fingerprint() != wanted.fingerprint():
        return None
    return "truss-des run " + " ".join(options)
