#!/usr/bin/env bash
# Device-tool call 13: gpu_call12's AntMaze-U run (the same UPE) resumed on the warm machine for BUDGET_S
# (default 400 s), then, in what is left of the call, the run's coverage map (`beag eval
# --coverage`, paper Figure 6) with its evaluation episodes (`--trajectories`), then the first
# env rows of gpu_call11 (AntMaze-U at 4096 envs with and without walls, then 1/1024/16384),
# each kept as measured. Every piece after the run gets at most what is left before CALL_S
# (default 580 s, under the device tool's 600 s per call), so the call ends with its run
# packed instead of being killed mid-piece.
start=$SECONDS
left() { echo $(( ${CALL_S:-580} - (SECONDS - start) )); }
BUDGET_S=${BUDGET_S:-400} bash benchmarks/device/gpu_call12.sh
source benchmarks/device/gpu_setup.sh
t=$(left); [ "$t" -gt 150 ] && t=150
if [ "$t" -gt 20 ]; then
  name=$(bash benchmarks/device/gpu_run_name.sh)
  timeout "$t" python3 -m beag_jax.cli eval "runs/$name" --coverage --trajectories 2>&1 | grep -v -i warn | tail -3
  pack_run "$name"
fi
t=$(left); [ "$t" -gt 55 ] && t=55; [ "$t" -gt 20 ] && env_row "$t" --envs antmaze-u --batches 4096 --plain
t=$(left); [ "$t" -gt 75 ] && t=75; [ "$t" -gt 20 ] && env_row "$t" --envs antmaze-u --batches 1 1024 16384
echo "call took $((SECONDS - start)) s"
