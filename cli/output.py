"""What the commands print, and how: for a person at a terminal, for a log file, for a script.

* **A terminal** gets rich tables fitted to its width, and progress bars.
* **Anything else** (a pipe, a file, CI's log): the same tables, never wrapped or cut at 80 columns
  — rich's default when it cannot ask a terminal — so run keys, seeds and paths can be copied from a
  log whole. ``COLUMNS`` still sets a width when given.
* **A script** asks for ``--format json`` (``run``, ``sweep``, ``sweep --dry-run``, ``report``, ``runs``):
  one JSON document on stdout and nothing else there (progress and notes go to stderr), so nobody has to
  parse a table. The shapes are documented in docs/sweep.md ("Output for scripts").
"""

from __future__ import annotations

import json
import math
import sys
from enum import Enum
from typing import Any

from rich.console import Console, ConsoleDimensions

# wide enough for any row we print; rich sizes a table to its content, so nothing gets padded to it
UNBOUNDED = 100_000


class OutputConsole(Console):
    """A rich Console that does not wrap at 80 columns when it writes to something other than a terminal."""

    def _size(self) -> ConsoleDimensions:
        size = Console.size.fget(self)  # type: ignore[attr-defined]
        columns = self._environ.get("COLUMNS", "")
        if self.is_terminal or columns.isdigit() or self._width is not None:
            return size
        return ConsoleDimensions(UNBOUNDED, size.height)

    size = property(_size, Console.size.fset)  # type: ignore[assignment]


class Format(str, Enum):
    """``--format`` of the summaries: a table for people, JSON for scripts."""

    table = "table"
    json = "json"


def jsonable(value: Any) -> Any:
    """``value`` with what JSON cannot hold made plain: NaN as null, tuples as lists, numpy scalars as numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):  # numpy / pandas scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def print_json(data: Any) -> None:
    """One JSON document on stdout (sorted keys, indented), with a final newline."""
    sys.stdout.write(json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n")
    sys.stdout.flush()
