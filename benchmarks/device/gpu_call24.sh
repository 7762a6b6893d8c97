#!/usr/bin/env bash
# Device-tool call 24, for a session left with little call time (CALL_S, default 390 s): issue
# 4's learner rows at 8 and 64 seeds, the same 8-seed row with XLA's command buffers (CUDA
# graphs) extended to while loops and conditionals and with them switched off (is the update
# launch-bound?), issue 2's AntMaze-U rows at 4096 envs with and without walls and at 1 and 1024
# envs, then issue 5's end-to-end AntMaze-U row with shares at 8 seeds x 128 envs. A piece runs
# only if its timeout fits in what is left of CALL_S; each row is written as measured.
start=$SECONDS
left() { echo $(( ${CALL_S:-390} - (SECONDS - start) )); }
fits() { [ "$(left)" -ge "$1" ]; }
source benchmarks/device/gpu_setup.sh
cb=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN
fits 70 && learner_row 70 --seeds 8 64 --schedule static
fits 35 && XLA_FLAGS="--xla_gpu_enable_command_buffer=$cb,WHILE,CONDITIONAL" \
  learner_row 35 --seeds 8 --schedule static
fits 35 && XLA_FLAGS="--xla_gpu_enable_command_buffer=" learner_row 35 --seeds 8 --schedule static
fits 55 && env_row 55 --envs antmaze-u --batches 4096 --plain
fits 55 && env_row 55 --envs antmaze-u --batches 1 1024
t=$(left); [ "$t" -gt 230 ] && t=230
[ "$t" -gt 60 ] && e2e "$t" --seeds 8 --num-envs 128 --episodes 128
echo "call took $((SECONDS - start)) s"
