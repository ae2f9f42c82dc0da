#!/bin/sh
# The optima of the default world (13 beams, jem_distance 2, bay_spacing 1, bay_capacity 3, deadlock period
# derived) for 5..10 HOSVs on both geometries, at a time limit of 100 s each; writes optima.csv and schedules.json
# from the table (about 22 minutes on a loaded 2-core machine).
# Run from the repository root: sh results/optimum/run.sh
set -e
db=results/optimum/optima.db
for geometry in warren chain; do
  for n in 5 6 7 8 9 10; do
    truss-des optimum --hosv "$n" --geometry "$geometry" --time-limit 100 --db "$db" --format json > /dev/null
  done
done
truss-des query --db "$db" --format csv \
  "SELECT geometry, hosv, bound_kind, lower_bound, steps, time_limit, round(solve_seconds, 1) AS solve_seconds, config_fingerprint FROM optima ORDER BY geometry DESC, hosv" \
  > results/optimum/optima.csv
python - "$db" <<'PY'
import json, sys
from truss_des.db.loaders import load_optima
rows = [{"geometry": r.geometry, "hosv": int(r.hosv), "bound": r.bound_kind, "lower_bound": int(r.lower_bound),
         "steps": None if r.steps != r.steps else int(r.steps), "schedule": json.loads(r.schedule) if r.schedule else None}
        for r in load_optima(sys.argv[1]).itertuples()]
with open("results/optimum/schedules.json", "w") as out:
    out.write("[\n" + ",\n".join(json.dumps(row, separators=(",", ":")) for row in rows) + "\n]\n")
PY
