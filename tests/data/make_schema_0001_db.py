"""Re-create ``schema_0001.db``: a small stored run in a database at the FIRST schema revision.

Kept so the upgrade test reads a file exactly like one an early user has on disk, and so anyone can
see (and re-run) how it was made: store a tiny run at head, then downgrade to revision 0001, then
make the file self-contained (no WAL). Run: ``python tests/data/make_schema_0001_db.py``.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from alembic import command
from sqlalchemy import create_engine

from truss_des.config import build_config
from truss_des.db.migrate import alembic_config
from truss_des.db.store import open_store
from truss_des.runner import execute

TARGET = Path(__file__).with_name("schema_0001.db")


def main() -> None:
    TARGET.unlink(missing_ok=True)
    config = build_config({"hosv": 3, "seed": 7, "convergence": {"max_iterations": 6}})
    with open_store(TARGET) as store:
        sweep = store.begin_sweep("rev1 fixture", {"hosv": [3]}, 7)
        execute(config, store, sweep_id=sweep, run_key="rev1-fixture")
    engine = create_engine(f"sqlite:///{TARGET}")
    with engine.begin() as connection:
        command.downgrade(alembic_config(connection), "0001")
    engine.dispose()
    raw = sqlite3.connect(TARGET)
    raw.execute("PRAGMA journal_mode = DELETE")
    raw.execute("VACUUM")
    raw.close()
    print(f"wrote {TARGET} ({TARGET.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
