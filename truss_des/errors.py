"""Errors a user can cause, each with the exit code the CLI gives it (docs/errors.md lists them)."""

from __future__ import annotations

from truss_des.config import ConfigError

EXIT_RUNTIME = 1
EXIT_USAGE = 2
EXIT_DATABASE = 3
EXIT_INTERRUPTED = 130


class StoreError(RuntimeError):
    """The database cannot be used as asked: the message says why and what to do (exit code 3)."""


__all__ = ["ConfigError", "StoreError", "EXIT_RUNTIME", "EXIT_USAGE", "EXIT_DATABASE", "EXIT_INTERRUPTED"]
