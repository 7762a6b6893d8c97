#!/usr/bin/env bash
# Device-tool call 30 (CALL_S, default 580 s): the 64-seed end-to-end AntMaze-U row with its
# learner-off and physics-only shares, the one end-to-end row issue 5 still lacks on an H100.
# Sessions 33 and 34 gave it 300 s and 400 s: both times the main row (24,425 and 24,256 env
# steps/s; jit 87 s, two timed epochs of 68 s, evaluation compile 30 s) used the timeout before
# the shares; bench_train.py now reuses the main row's state for the learner-off epoch and runs
# it once, and the whole call goes to this row.
start=$SECONDS
source benchmarks/device/gpu_setup.sh
e2e $(( ${CALL_S:-580} - 20 )) --seeds 64 --num-envs 128 --episodes 128
echo "call took $((SECONDS - start)) s"
