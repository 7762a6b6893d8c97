#!/usr/bin/env bash
# Device-tool call 13: gpu_call12's AntMaze-U run resumed on the warm machine for BUDGET_S
# (default 400 s), then, in what is left of the call, the first env rows of gpu_call11
# (AntMaze-U at 4096 envs with and without walls, then 1/1024/16384), each kept as measured.
BUDGET_S=${BUDGET_S:-400} bash benchmarks/gpu_call12.sh
source benchmarks/gpu_setup.sh
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 75 --envs antmaze-u --batches 1 1024 16384
