#!/bin/bash
# End-to-end check of both range sources on one simulated dataset, through the CLI (CONTRACT §6):
# simulate (depth with the stereo-like noise model + trinocular images), identify from the depth
# images and from the stereo range, eval, and the confident-wrong audit (bench/audit_report.py).
#
#   bash bench/e2e_audit.sh OUT_DIR [PRESET] [COUNT] [SEED]     (defaults: random 40 23)
#   CONFIG=x.toml bash bench/e2e_audit.sh ...                   (identify with that configuration)
#
# The random preset (1-4 shells of any inclination and exposure, neighbours, stacks, pit walls)
# is the harder test of the stereo path; the paper preset holds the paper's nine conditions.
# Session 5 figures, random 40 / seed 23 (94 objects): depth 81 found, 0 false, 6 listed (0
# beyond their covariance); stereo 69 found, 8 false, 21 listed (10 beyond).
set -euo pipefail
out=${1:?usage: e2e_audit.sh OUT_DIR [PRESET] [COUNT] [SEED]}
preset=${2:-random}
count=${3:-40}
seed=${4:-23}
here=$(cd "$(dirname "$0")" && pwd)
py=${PYTHON:-$here/../.venv/bin/python}
x="$(dirname "$py")/excavision"
cfg=()
[ -z "${CONFIG:-}" ] || cfg=(--config "$CONFIG")
mkdir -p "$out"
[ -d "$out/data" ] || $x simulate "$out/data" --preset "$preset" --count "$count" --seed "$seed"
for src in depth stereo; do
  $x identify "$out/data" --source "$src" --out "$out/$src.csv" --report "$out/$src.json" --jobs 2 --force "${cfg[@]}" >/dev/null
  echo "== $src"
  $x eval "$out/data" "$out/$src.csv" > "$out/$src-eval.txt"
  tail -3 "$out/$src-eval.txt" | head -1
  "$py" "$here/audit_report.py" "$out/data" "$out/$src.json" > "$out/$src-audit.txt"
  head -1 "$out/$src-audit.txt"
done
