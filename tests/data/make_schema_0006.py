"""Build tests/data/schema_0006.db: three real runs stored by the code of schema revision 0006.

It must run with the package as it was at revision 0006 (before the compact trace), not with this one:

    git archive b457ead | tar -x -C OLD            # the last commit at revision 0006
    ln -s ../migrations OLD/truss_des/migrations && ln -s ../cli OLD/truss_des/cli
    PYTHONPATH=OLD python tests/data/make_schema_0006.py tests/data/schema_0006.db
    sqlite3 tests/data/schema_0006.db "PRAGMA journal_mode = DELETE; VACUUM"

Both firing modes, clipping on and off (a floor above 0), 12 iterations each: 3983 fired-rule rows.
"""
import sys

from truss_des.config import build_config
from truss_des.db import migrate
from truss_des.db.store import open_store
from truss_des.runner import execute

assert migrate.head() == "0006", "run this with the package at revision 0006 (see the docstring)"
configs = [
    {"hosv": 5, "seed": 1, "learning": {"method": "e"}, "convergence": {"max_iterations": 12}},
    {"hosv": 4, "seed": 2, "learning": {"method": "c"}, "rules": {"firing": "decision_point"},
     "convergence": {"max_iterations": 12}},
    {"hosv": 3, "seed": 3, "learning": {"method": "d", "clip": False, "floor": 0.05},
     "convergence": {"max_iterations": 12}},
]
with open_store(sys.argv[1]) as store:
    for data in configs:
        execute(build_config(data), store)
