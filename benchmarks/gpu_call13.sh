#!/usr/bin/env bash
# Device-tool call 13: gpu_call12's AntMaze-U run resumed on the warm machine for BUDGET_S
# (default 400 s), then, in what is left of the call, the first env rows of gpu_call11
# (AntMaze-U at 4096 envs with and without walls, then 1/1024/16384), each kept as measured,
# and the run's coverage map (`beag eval --coverage`).
BUDGET_S=${BUDGET_S:-400} bash benchmarks/gpu_call12.sh
source benchmarks/gpu_setup.sh
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 75 --envs antmaze-u --batches 1 1024 16384
# The run's success per tile of the maze from its last checkpoint (paper Figure 6).
timeout 150 python3 -m beag_jax.cli eval runs/antmaze_u_1m --coverage 2>&1 | grep -v -i warn | tail -3
pack_run antmaze_u_1m
