#!/usr/bin/env bash
# Device-tool call 19 (timeouts sum to 530 s; rows written as measured), for a budget of one
# short call, ordered by what closes an issue first. Issue 3: FindPath rows at capacities 256,
# 1024 and 4096 x 1 and 64 seeds (the H100 rows so far cover 1024 only). Issue 2: AntMaze-U
# with and without walls at 4096 envs. Issue 4: learner rows. Issue 5: end-to-end AntMaze-U at
# 8 seeds x 128 envs with time shares.
source benchmarks/device/gpu_setup.sh
timeout 120 python3 benchmarks/bench_planner.py --caps 256 1024 4096 --seeds 1 64 --out $R 2>&1 \
  | grep '^{' | cut -c 1-300
env_row 55 --envs antmaze-u --batches 4096 --plain
timeout 70 python3 benchmarks/bench_update.py --seeds 8 64 --inner 20 --schedule static --out $R 2>&1 \
  | grep '^{' | cut -c 230-600
e2e 240 --seeds 8 --num-envs 128 --episodes 128
