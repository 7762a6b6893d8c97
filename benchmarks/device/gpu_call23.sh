#!/usr/bin/env bash
# Device-tool call 23, for a session left with about 700 s of device time (a start included):
# gpu_call22's rows (issue 4's learner at 8 and 64 seeds; issue 2's AntMaze-U at 4096 envs with
# and without walls, then 1 and 1024 envs), then issue 5's end-to-end AntMaze-U row with time
# shares at 8 seeds x 128 envs (gpu_call14's first row without its 1-seed half). Timeouts sum
# to 415 s; each row is written as measured.
source benchmarks/device/gpu_setup.sh
learner_row 70 --seeds 8 64 --schedule static
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 60 --envs antmaze-u --batches 1 1024
e2e 230 --seeds 8 --num-envs 128 --episodes 128
