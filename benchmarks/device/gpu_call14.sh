#!/usr/bin/env bash
# Device-tool call 14 (timeouts sum to 430 s; rows written as measured): issue 5's end-to-end
# rows with time shares (learner, physics, planner and the rest, evaluation), compile time and
# peak memory. AntMaze-U, 200-step episodes so that an epoch fits: 1 and 8 seeds x 128 envs at
# 0.5 updates per env step (the GPU training runs' settings), then 64 seeds x 16 envs.
source benchmarks/device/gpu_setup.sh
e2e 280 --seeds 1 8 --num-envs 128 --episodes 128
e2e 150 --seeds 64 --num-envs 16 --episodes 16
