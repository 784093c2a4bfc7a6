#!/usr/bin/env bash
# One GPU session for force learning: install the carried wheels, then in order
#   1. bench train: our HGCIL+SAC P-14 run (kept in /tmp/runs/gpu_p14) under a wall-clock
#      budget, then Brax's SAC trainer on the same env for the same env steps;
#   2. export our run as a bundle ($OUT/bundle_gpu_p14, to ship in assets/);
#   3. optionally experiment result1 / result2 (EXPERIMENTS="result1 result2").
# Run through the device tool from the repo root with .whl/ carried:
#   HYBRID_ASSEMBLY_GIT_SHA=<sha> bash benchmarks/gpu_train_session.sh
# Knobs: BUDGET (s, ours), BENCH_TIMEOUT, SKIP_BENCH, NO_BRAX=1, RUN=name, SET="field=value ..." (train overrides),
#        EXPERIMENTS, EXP_STEPS, EXP_SEEDS, EXP_TIMEOUT, EXP_SET.
# Checkpoints stay on the device (the replay buffer is large); metrics, curves, TensorBoard
# files, final.json, the bundle and results.jsonl come back under $OUT.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
LOG="$OUT/gpu_train_session.log"
exec > >(tee -a "$LOG") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
echo "== host"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
echo "== install wheels"
python -m pip install --no-index --no-deps .whl/*.whl 2>&1 | tail -2; echo "pip exit ${PIPESTATUS[0]}"
python -c "import hybrid_assembly, jax, mujoco, brax, tensorboardX, matplotlib; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | grep -v -i warp
RUNS=/tmp/runs; mkdir -p "$RUNS"
copy_run() {  # everything of a run but its checkpoints
  mkdir -p "$OUT/$2"; (cd "$1" && find . -path ./checkpoints -prune -o -type f -print | cpio -pdm "$OUT/$2" 2>/dev/null)
}
if [ -z "${SKIP_BENCH:-}" ]; then
  echo "== bench train (ours, then Brax SAC)"
  timeout ${BENCH_TIMEOUT:-480} python -m hybrid_assembly.cli bench train --preset gpu --budget-s ${BUDGET:-150} \
    --run-dir "$RUNS/${RUN:-gpu_p14}" --out "$OUT/results.jsonl" --tag "${TAG:-gpu-preset}" ${NO_BRAX:+--no-brax} ${SET:+--set $SET}
  echo "bench exit $?"
  echo "== export"
  python -m hybrid_assembly.cli export "$RUNS/${RUN:-gpu_p14}" --out "$OUT/bundle_${RUN:-gpu_p14}" 2>&1 | grep -v -i warp
  copy_run "$RUNS/${RUN:-gpu_p14}" "run_${RUN:-gpu_p14}"
fi
for e in ${EXPERIMENTS:-}; do
  echo "== experiment $e"
  timeout ${EXP_TIMEOUT:-400} python -m hybrid_assembly.cli experiment $e --preset gpu --out "$RUNS/$e" \
    --seeds ${EXP_SEEDS:-3} --total-steps ${EXP_STEPS:-100000} ${EXP_SET:+--set $EXP_SET}
  echo "experiment exit $?"
  mkdir -p "$OUT/$e"; cp "$RUNS/$e"/*.csv "$RUNS/$e"/*.png "$RUNS/$e"/*.json "$OUT/$e"/ 2>/dev/null
  for d in "$RUNS/$e"/*/; do [ -f "$d/metrics.csv" ] && copy_run "$d" "$e/$(basename "$d")"; done
done
echo "== done"
