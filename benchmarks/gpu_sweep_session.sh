#!/usr/bin/env bash
# One GPU call for any sweep file (e.g. the learning variants of docs/learning.md):
#   1. install the carried wheels;
#   2. unpack what earlier calls brought back (gpu_results/NAME.tar.gz, carried), so finished
#      programs are skipped and cut ones resume;
#   3. `sweep SPEC --jobs JOBS` under a time limit (LIMIT s): JOBS programs at once on the one
#      GPU, each in its own process;
#   (a spec with "skill_path": "gpu_results/skill" gets that skill trained first if absent);
#   4. the sweep's table of what is there; everything but checkpoints packed into
#      $OUT/NAME.tar.gz (the runs' metrics.csv, config.json, logs).
# Run from the repo root through the device tool, carrying .whl (and gpu_results if present):
#   SPEC=experiments/learning_variants_gpu.json JOBS=6 LIMIT=500 bash benchmarks/gpu_sweep_session.sh
# EXPORT=1 also brings back each finished program's final policies as bundles (NAME_bundles.tar.gz).
# Back here: mkdir -p gpu_results && cp FILES_AT/NAME.tar.gz gpu_results/, then
#   tar xzf gpu_results/NAME.tar.gz -C runs/ and `hybrid-assembly experiment compare` the runs.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
SPEC="${SPEC:?set SPEC to a sweep file}"; JOBS="${JOBS:-4}"; LIMIT="${LIMIT:-480}"
NAME="$(basename "$SPEC" .json)"
LOG="$OUT/gpu_sweep_$NAME.log"
exec > >(tee -a "$LOG") 2>&1
source benchmarks/gpu_setup.sh
unpack "$NAME"
# A sweep whose programs share one skill policy (base "skill_path": "gpu_results/skill") gets
# it trained here once, unless a call before brought it back (carry gpu_results).
if grep -q '"gpu_results/skill"' "$SPEC" && [ ! -f gpu_results/skill/skill.msgpack ]; then
  stamp "== skill policy for the sweep (gpu_results/skill)"
  mkdir -p gpu_results && $CLI skill train --method hgcil --steps 5000 --out gpu_results/skill
  mkdir -p "$OUT/skill" && cp gpu_results/skill/* "$OUT/skill/"
fi
stamp "== sweep $SPEC, $JOBS at a time, limit $LIMIT s"
timeout "$LIMIT" $CLI sweep "$SPEC" --out "$RUNS/$NAME" --jobs "$JOBS" ${ONLY:+--only $ONLY}
stamp "sweep exit $?"
nvidia-smi --query-gpu=memory.used,utilization.gpu --format=csv,noheader
tar czf "$OUT/$NAME.tar.gz" --exclude=checkpoints --exclude=policies --exclude=bundle --exclude=bundles --exclude=tb -C "$RUNS" "$NAME"
# EXPORT=1: every seed's final policy of the programs finished in this call, as bundles
# ($OUT/NAME_bundles.tar.gz; keep it out of gpu_results, which travels to every call).
if [ "${EXPORT:-0}" = 1 ]; then bash benchmarks/export_bundles.sh "$RUNS/$NAME" "$OUT/${NAME}_bundles.tar.gz"; fi
ls -la "$OUT"
stamp "== done"
