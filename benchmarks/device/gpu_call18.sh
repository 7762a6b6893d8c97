#!/usr/bin/env bash
# Device-tool call 18: gpu_call17's run resumed on the warm machine for BUDGET_S (default
# 420 s), then AntMaze-U env rows at 4096 envs with and without walls in what is left.
BUDGET_S=${BUDGET_S:-420} bash benchmarks/device/gpu_call17.sh
source benchmarks/device/gpu_setup.sh
env_row 55 --envs antmaze-u --batches 4096 --plain
