#!/usr/bin/env bash
# One GPU call for issue 14's compilation targets: the training program of `--preset gpu`
# (1024 envs, the epoch and the evaluation) compiled with an empty cache and again warm (the
# stored module loaded, XLA's compile a cache hit), for each XLA_FLAGS setting in VARIANTS
# (default: XLA's defaults, then autotuning off). Each run trains 2 epochs so its env steps/s
# show what a flag costs at run time.
# Run from the repo root through the device tool with .whl/ carried:
#   HYBRID_ASSEMBLY_GIT_SHA=$(git rev-parse HEAD) bash benchmarks/gpu_compile_session.sh
# Log: $OUT/gpu_compile_session.log (the "compiled in" and progress lines are the figures).
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
LOG="$OUT/gpu_compile_session.log"
exec > >(tee -a "$LOG") 2>&1
source benchmarks/gpu_setup.sh
CLI="python -m hybrid_assembly.cli"
stamp "== skill (once, shared by every run)"
$CLI skill train --steps ${SKILL_STEPS:-5000} --out /tmp/skill 2>&1 | tail -n 2
i=0
for flags in ${VARIANTS:-"default" "--xla_gpu_autotune_level=0"}; do
  i=$((i + 1)); [ "$flags" = default ] && flags=""
  for pass in cold warm; do
    stamp "== XLA_FLAGS='$flags' ($pass cache: /tmp/cache_$i)"
    rm -rf "/tmp/run_$i"
    XLA_FLAGS="$flags" HYBRID_ASSEMBLY_CACHE_DIR="/tmp/cache_$i" timeout ${RUN_TIMEOUT:-240} \
      $CLI train --preset gpu --skill /tmp/skill --out "/tmp/run_$i" \
      --set total_steps=40960 eval_every=2 checkpoint_every=1000 2>&1 | grep -v -i warp | grep -E "compil|epoch|done in|rror|exported"
    stamp "train exit $?"
  done
done
stamp "== done"
