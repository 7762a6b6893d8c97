#!/usr/bin/env bash
# Device-tool call 30 (CALL_S, default 580 s): end-to-end AntMaze-U rows with their
# learner-off and physics-only shares, which no H100 row has yet, at each seed count in SEEDS
# (default "64 8 1"), each given what is left of the call (its main row is written before its
# shares, so a cut row keeps its speed). Sessions 33 and 34 gave the 64-seed row 300 s and
# 400 s: both times the main row (jit 87 s, two timed epochs of 68 s, evaluation compile 30 s)
# used the timeout before the shares. bench_train.py now reuses the main row's state for the
# learner-off epoch, runs it once and times physics over at most 50 vector steps.
start=$SECONDS
left() { echo $(( ${CALL_S:-580} - (SECONDS - start) )); }
source benchmarks/device/gpu_setup.sh
for s in ${SEEDS:-64 8 1}; do
  [ "$(left)" -ge 130 ] && e2e "$(( $(left) - 5 ))" --seeds "$s" --num-envs 128 --episodes 128
done
echo "call took $((SECONDS - start)) s"
