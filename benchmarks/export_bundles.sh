#!/usr/bin/env bash
# Export every seed's final policy of every finished run under a sweep folder as a bundle, and
# pack the bundles into one archive (a GPU call brings back metrics, not checkpoints: this is
# how its policies come back for `deploy eval` / `deploy stress` on the CPU).
#   bash benchmarks/export_bundles.sh SWEEP_DIR OUT.tar.gz
# A run is finished when it wrote final.json (runs unpacked from earlier calls, without
# checkpoints, are left out); each bundle is SWEEP_DIR/bundles/RUN_seedS
# (`hybrid-assembly export RUN --seed S --epoch last`), its SOURCE.json naming the run.
set -uo pipefail
SWEEP="${1:?usage: export_bundles.sh SWEEP_DIR OUT.tar.gz}"; TAR="${2:?usage: export_bundles.sh SWEEP_DIR OUT.tar.gz}"
CLI="${CLI:-python -m hybrid_assembly.cli}"
mkdir -p "$SWEEP/bundles"
n=0
for run in "$SWEEP"/*/; do
  run="${run%/}"; [ -f "$run/final.json" ] && [ -d "$run/checkpoints" ] || continue  # finished here
  read -r first count < <(python -c "import json,sys; c=json.load(open(sys.argv[1]))['config']; print(c['seed'], c['num_seeds'])" "$run/config.json")
  for ((s = first; s < first + count; s++)); do
    out="$SWEEP/bundles/$(basename "$run" | tr '=' '_')_seed$s"
    if $CLI export "$run" --seed "$s" --epoch last --out "$out" > /dev/null; then n=$((n + 1)); else echo "export of $run seed $s failed"; fi
  done
done
tar czf "$TAR" -C "$SWEEP" bundles
echo "exported $n bundle(s) into $TAR ($(du -h "$TAR" | cut -f1))"
