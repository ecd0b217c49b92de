#!/bin/bash
# The angle-of-repose test beside each DEM truth (spec/diagnosis.md's material signature): the paper's
# hollow-cylinder test with the truth's billets, 3 repeats (seeds 21-23, apart from the repose design's
# 1-5), written into the trial's trial.toml as [repose] angles_deg. A mechanism that does not change the
# billets (box, chain, bar) has the baseline's billets: their runs are shared. About 1-3 min per run on 2
# threads. Usage: tools/dem-truth/add-repose.sh [OUT_DIR] [MECHANISM ...] (default: every truth in OUT_DIR).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/demtruth}
shift || true
mechs=("$@")
if [ ${#mechs[@]} -eq 0 ]; then
  for d in "$out"/*/trial.toml; do mechs+=("$(basename "$(dirname "$d")")"); done
fi
cargo build --release -q -p canetwin-cli
for m in "${mechs[@]}"; do
  [ -f "$out/$m/trial.toml" ] || { echo "no trial $out/$m" >&2; exit 2; }
  overlay=tools/dem-truth/overlays/$m.toml
  if grep -qE '^\[(billet_shape|material_parameters)\]' "$overlay"; then
    name=$m; args=(--overlay "$overlay")
  else
    name=base; args=()
  fi
  angles=()
  for s in 21 22 23; do
    d=$out/repose/$name-s$s
    if [ ! -f "$d/summary.json" ]; then
      ./target/release/canetwin repose --seed $s "${args[@]}" --quiet --out "$d" >/dev/null
    fi
    angles+=("$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['angle_deg'])" "$d/summary.json")")
  done
  python3 - "$out/$m/trial.toml" "${angles[@]}" <<'PY'
import sys
path, angles = sys.argv[1], sys.argv[2:]
text = open(path).read()
i = text.find("\n[repose]")
if i >= 0:
    text = text[: i + 1]
text = text.rstrip("\n") + "\n\n[repose]\nangles_deg = [" + ", ".join(angles) + "]\n"
open(path + ".tmp", "w").write(text)
import os
os.replace(path + ".tmp", path)
PY
  echo "$m: repose $(IFS=,; echo "${angles[*]}")"
done
