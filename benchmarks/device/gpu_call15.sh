#!/usr/bin/env bash
# Device-tool call 15 (timeouts sum to 525 s; rows written as measured): one call that gives
# each open issue its first GPU rows, for a session whose budget fits one call. Issue 2:
# AntMaze-U with and without walls at 4096 envs, then 1/1024/16384 envs. Issues 3 and 4: the
# planner and learner rows. Issue 5: end-to-end AntMaze-U at 1 and 8 seeds x 128 envs (200-step
# episodes, 0.5 updates per env step) with time shares, compile time and peak memory.
# gpu_call16.sh is the rest.
source benchmarks/device/gpu_setup.sh
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 75 --envs antmaze-u --batches 1 1024 16384
planner_and_learner_rows
e2e 280 --seeds 8 1 --num-envs 128 --episodes 128  # 8 first: the issue-5 target row
