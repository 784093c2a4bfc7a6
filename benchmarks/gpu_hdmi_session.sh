#!/usr/bin/env bash
# One GPU call for HDMI on its robust distribution (the port's 0.8 mm lead-in, the fixture
# believed within +-0.5 mm across, the trajectory level's target clipped at the goal): the
# policy-free baselines at 256 held-out episodes (every constant, the per-axis ones, the
# scripted path in the true and the believed frame, the force-twist rule 0.2/N) beside SAC
# from scratch and as a residual on the force-twist rule (env.force_yield; also with the actor's
# learning rate falling to a tenth over the second half, and that with the critics alone for the
# first 6,000 updates), 3 seeds each at the
# paper's budget side by side (experiments/hdmi_lead_gpu.json), their final
# policies exported.
#   run: OUT=$OUT bash benchmarks/gpu_hdmi_session.sh   (carry .whl and gpu_results)
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
exec > >(tee -a "$OUT/gpu_hdmi.log") 2>&1
source benchmarks/gpu_setup.sh
stamp "== baselines, 256 episodes (background)"
( timeout 540 $CLI experiment baselines --task hdmi --preset paper --frameworks hgcil --starts 256 \
    --skill gpu_results/skill_hdmi --per-axis --blind --force-twist 0.2 --twist-below None \
    --out "$OUT/baselines_hdmi256" > "$OUT/baselines_hdmi256.log" 2>&1; echo "baselines exit $?" >> "$OUT/baselines_hdmi256.log" ) &
BL=$!
EXPORT=1 SPEC=experiments/hdmi_lead_gpu.json JOBS=4 LIMIT="${LIMIT:-470}" bash benchmarks/gpu_sweep_session.sh
wait $BL
tail -30 "$OUT/baselines_hdmi256.log"
stamp "== all done"
