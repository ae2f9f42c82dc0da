#!/usr/bin/env bash
# Regenerate results/sensitivity/: one sweep per alternative (configs/*.toml, 45 runs each), the paper
# preset as the baseline, then the claims under every alternative (sensitivity.md/.csv/.png/.svg).
#
#   results/sensitivity/run.sh [DB_DIR]      (from the repository root; DB_DIR default: sensitivity-dbs)
#
# Sweeps are resumable: run it again after an interruption and stored runs are reused. The databases
# (several GB with every fired rule) stay in DB_DIR and are not committed. WORKERS=N sets the number
# of worker processes (default 2).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
dbs="${1:-sensitivity-dbs}"
workers="${WORKERS:-2}"
mkdir -p "$dbs"
for cfg in "$here"/configs/*.toml; do
  name="$(basename "$cfg" .toml)"
  echo "== $name"
  truss-des sweep --config "$cfg" --db "$dbs/$name.db" --workers "$workers" --quiet
done
echo "== paper (baseline; also the data of results/paper)"
truss-des sweep --preset paper --db "$dbs/paper.db" --workers "$workers" --quiet
python -m truss_des.report.sensitivity --dbs "$dbs" --out "$here"
