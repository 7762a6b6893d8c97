#!/usr/bin/env bash
# Device-tool call 21, for a session whose budget fits the AntMaze-U run and little else:
# issue 3's FindPath rows at capacities 256, 1024 and 4096 x 1 and 64 seeds first (120 s),
# then the start of gpu_call12's AntMaze-U run (5 seeds x 128 envs x 0.5 updates per env step)
# for BUDGET_S (default 380 s). Go on with gpu_call12.sh / gpu_call13.sh on the warm machine.
source benchmarks/device/gpu_setup.sh
timeout 120 python3 benchmarks/bench_planner.py --caps 256 1024 4096 --seeds 1 64 --out $R 2>&1 \
  | grep '^{' | cut -c 1-300
BUDGET_S=${BUDGET_S:-380} bash benchmarks/device/gpu_call12.sh
