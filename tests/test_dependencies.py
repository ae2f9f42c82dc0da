"""Every third-party module the package imports is a declared dependency of truss-des.

The test environment installs the extras (Dask, psycopg, ...), which bring their own dependencies, so a
module imported by the package but declared nowhere still imports here while ``pip install -e .`` on a
fresh machine lacks it (``click`` once did: newer typer releases stopped installing it). This reads the
package's imports from its source and checks each against the requirements installed for truss-des.
"""

from __future__ import annotations

import ast
import re
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCES = [*(ROOT / "truss_des").rglob("*.py"), *(ROOT / "cli").rglob("*.py"), *(ROOT / "migrations").rglob("*.py")]


def imported_top_level_modules() -> set[str]:
    names: set[str] = set()
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def declared() -> tuple[set[str], set[str]]:
    """(core requirements, requirements of extras), as normalised distribution names."""
    core, extras = set(), set()
    for requirement in metadata.requires("truss-des") or []:
        name = re.split(r"[\s\[<>=!~;]", requirement, maxsplit=1)[0].lower().replace("_", "-")
        bracket = re.match(r"[^\[;]*\[([^\]]*)\]", requirement)  # dask[distributed] brings distributed
        names = {name} | ({n.strip().lower() for n in bracket.group(1).split(",")} if bracket else set())
        (extras if "extra ==" in requirement else core).update(names)
    return core, extras


def test_every_third_party_import_is_declared():
    modules = imported_top_level_modules() - set(sys.stdlib_module_names) - {"truss_des", "__future__"}
    providers = metadata.packages_distributions()
    core, extras = declared()
    missing = {}
    for module in sorted(modules):
        distributions = {d.lower().replace("_", "-") for d in providers.get(module, [])}
        if not distributions:  # not installed here: only a requirement for other Pythons (tomli) may be
            assert module in core | extras, f"{module} is imported but neither installed nor declared"
            continue
        if not distributions & (core | extras):
            missing[module] = sorted(distributions)
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"
    assert "click" in core  # the one that slipped through once: the CLI imports it directly
