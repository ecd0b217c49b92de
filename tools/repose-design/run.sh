#!/bin/bash
# The angle-of-repose design the surrogate's repose model is calibrated from (`canetwin calibrate
# --repose`): the paper's hollow-cylinder test (config/angle_of_repose.toml, 800 billets) for the baseline
# billets and for each overlay in tools/repose-design/overlays (billet-billet and billet-steel static
# friction x0.7 and x1.4, rolling friction x0.5 and x2, billet length 40 and 60 mm): seeds 1-5 of the
# baseline, 1-3 of each overlay (SEEDS, BASE_SEEDS override).
# About 1-3 min per run on 2 threads. Usage: tools/repose-design/run.sh [OUT_DIR] [NAME ...]
# (NAME: base or an overlay's name, default all). Runs already in OUT_DIR are kept. Prints one line per run.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/repose-design}
shift || true
names=("$@")
if [ ${#names[@]} -eq 0 ]; then
  names=(base bb070 bb140 bs070 bs140 len040 len060 rf050 rf200)
fi
seeds=(${SEEDS:-1 2 3})
base_seeds=(${BASE_SEEDS:-1 2 3 4 5})
cargo build --release -q -p canetwin-cli
mkdir -p "$out"
for n in "${names[@]}"; do
  run_seeds=("${seeds[@]}")
  [ "$n" = base ] && run_seeds=("${base_seeds[@]}")
  for s in "${run_seeds[@]}"; do
    d=$out/$n-s$s
    [ -f "$d/summary.json" ] && continue
    if [ "$n" = base ]; then
      ./target/release/canetwin repose --seed "$s" --quiet --out "$d" >/dev/null
    else
      overlay=tools/repose-design/overlays/$n.toml
      [ -f "$overlay" ] || { echo "no overlay $overlay" >&2; exit 2; }
      ./target/release/canetwin repose --seed "$s" --overlay "$overlay" --quiet --out "$d" >/dev/null
    fi
    python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], d['seed'], round(d['angle_deg'], 2), round(d['angle_height_radius_deg'], 2))" "$d/summary.json" "$n"
  done
done
