#!/usr/bin/env bash
# One GPU call for issue 13's learning curves at the paper's budget (Result 1 or 2):
#   1. install the carried wheels;
#   2. unpack what earlier calls brought back (gpu_results/RESULT.tar.gz, carried), so that
#      finished programs are skipped;
#   3. `experiment RESULT --spec experiments/RESULT_paper_gpu.json --jobs JOBS` under a time
#      limit (LIMIT s): JOBS programs at once on the one GPU, each in its own process;
#   4. `experiment RESULT --no-train`: curves and tables of what is there, cut programs drawn
#      as partial; everything but checkpoints packed into $OUT/RESULT.tar.gz.
# Run from the repo root through the device tool, carrying .whl (and gpu_results if present):
#   RESULT=result2 JOBS=4 LIMIT=480 HYBRID_ASSEMBLY_GIT_SHA=$(git rev-parse HEAD) bash benchmarks/gpu_results_session.sh
# ONLY="framework=hgcil ..." restricts the programs. Back here: tar xzf the archive into
# gpu_results/ (ignored) and carry that folder next time; docs/learning.md's tables come from its
# curves.csv / final.csv.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
RESULT="${RESULT:-result2}"; JOBS="${JOBS:-4}"; LIMIT="${LIMIT:-480}"
LOG="$OUT/gpu_results_$RESULT.log"
exec > >(tee -a "$LOG") 2>&1
source benchmarks/gpu_setup.sh
unpack "$RESULT"
SPEC="experiments/${RESULT}_paper_gpu.json"
stamp "== experiment $RESULT ($SPEC), $JOBS at a time, limit $LIMIT s"
timeout "$LIMIT" $CLI experiment "$RESULT" --spec "$SPEC" --out "$RUNS/$RESULT" --jobs "$JOBS" ${ONLY:+--only $ONLY}
stamp "experiment exit $?"
nvidia-smi --query-gpu=memory.used --format=csv,noheader
$CLI experiment "$RESULT" --spec "$SPEC" --out "$RUNS/$RESULT" --no-train 2>&1 | grep -v -i warp
tar czf "$OUT/$RESULT.tar.gz" --exclude=checkpoints --exclude=policies --exclude=bundle -C "$RUNS" "$RESULT"
cp "$RUNS/$RESULT"/*.csv "$RUNS/$RESULT"/curves.png "$OUT"/ 2>/dev/null
ls -la "$OUT"
stamp "== done"
