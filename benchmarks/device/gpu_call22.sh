#!/usr/bin/env bash
# Device-tool call 22, for a budget of about 200 s of run time: issue 4's learner rows at 8 and
# 64 seeds, then issue 2's AntMaze-U rows at 4096 envs with and without walls, then 1 and 1024
# envs, each kept as measured.
source benchmarks/device/gpu_setup.sh
timeout 70 python3 benchmarks/bench_update.py --seeds 8 64 --inner 20 --schedule static --out $R 2>&1 \
  | grep '^{' | cut -c 230-600
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 60 --envs antmaze-u --batches 1 1024
