#!/usr/bin/env bash
# Regenerate this directory (written by `truss-des report --study reproduction`): the stored sweep, as
# the sweep file configs/reproduction.toml, then the report. The sweep resumes: run it again after an
# interruption and stored runs are reused. The database is not committed.
#
#   run.sh [DB [MECH_DB]]   (defaults: repro.db and mech.db in the working directory; WORKERS=N
#                           processes, default 2)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
db="${1:-repro.db}"
truss-des sweep --config "$here/configs/reproduction.toml" --db "$db" --workers "${WORKERS:-2}" --quiet
truss-des report --db "$db" --out "$here" --study reproduction
# the mechanism (mechanism.md): a companion sweep with the whole trace (truss_des/report/mechanism.py)
mech="${2:-mech.db}"
truss-des sweep --preset reproduction-mechanism --db "$mech" --workers "${WORKERS:-2}" --quiet
python -m truss_des.report.mechanism --db "$mech" --out "$here/mechanism.md"
