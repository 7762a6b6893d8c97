#!/usr/bin/env bash
# Device-tool call 30 (CALL_S, default 580 s): what gpu_call27.sh left of issue 5's end-to-end
# rows on an H100. Session 33's 64-seed row (24,425 env steps/s) took its whole 300 s timeout
# before its learner-off and physics-only shares, and the 1-seed row did not fit 100 s (the
# epoch compiles in about 60 s and the evaluation in 20 s before anything is timed).
start=$SECONDS
left() { echo $(( ${CALL_S:-580} - (SECONDS - start) )); }
fits() { [ "$(left)" -ge "$1" ]; }
source benchmarks/device/gpu_setup.sh
fits 400 && e2e 400 --seeds 64 --num-envs 128 --episodes 128
t=$(left); [ "$t" -gt 170 ] && t=170
[ "$t" -gt 130 ] && e2e "$t" --seeds 1 --num-envs 128 --episodes 128
echo "call took $((SECONDS - start)) s"
