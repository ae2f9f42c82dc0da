"""Build tests/data/schema_0006.db with the code of revision 0006 (run from an extracted checkout)."""
import sys
from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.runner import execute
import truss_des.db.migrate as m
print(m.head(), file=sys.stderr)
path = sys.argv[1]
configs = [
    {"hosv": 5, "seed": 1, "learning": {"method": "e"}, "convergence": {"max_iterations": 12}},
    {"hosv": 4, "seed": 2, "learning": {"method": "c"}, "rules": {"firing": "decision_point"}, "convergence": {"max_iterations": 12}},
    {"hosv": 3, "seed": 3, "learning": {"method": "d", "clip": False, "floor": 0.05}, "convergence": {"max_iterations": 12}},
]
with open_store(path) as store:
    for data in configs:
        execute(build_config(data), store)
