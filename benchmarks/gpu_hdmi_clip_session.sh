#!/usr/bin/env bash
# One GPU call: HDMI with its trajectory level's target clipped at the goal (train.TASK_DEFAULTS),
# on its robust distribution: the policy-free baselines at 256 held-out episodes (per-axis
# constants, the scripted path in the true and the believed frame) beside SAC from scratch,
# 3 seeds at the paper's budget (experiments/hdmi_clip_gpu.json), their final policies exported.
#   run: OUT=$OUT bash benchmarks/gpu_hdmi_clip_session.sh   (carry .whl and gpu_results)
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
exec > >(tee -a "$OUT/gpu_hdmi_clip.log") 2>&1
source benchmarks/gpu_setup.sh
stamp "== baselines, 256 episodes (background)"
( timeout 540 $CLI experiment baselines --task hdmi --preset paper --frameworks hgcil --starts 256 \
    --skill gpu_results/skill_hdmi --per-axis --blind --out "$OUT/baselines_hdmi_clip256" \
    > "$OUT/baselines_hdmi_clip256.log" 2>&1; echo "baselines exit $?" >> "$OUT/baselines_hdmi_clip256.log" ) &
BL=$!
EXPORT=1 SPEC=experiments/hdmi_clip_gpu.json JOBS=1 LIMIT="${LIMIT:-470}" bash benchmarks/gpu_sweep_session.sh
wait $BL
tail -25 "$OUT/baselines_hdmi_clip256.log"
stamp "== all done"
