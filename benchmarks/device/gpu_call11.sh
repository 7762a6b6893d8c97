#!/usr/bin/env bash
# Device-tool call 11 (timeouts sum to 550 s; items in priority order, each row written as
# soon as it is measured, so a call cut short keeps what it got): the rows a session without a
# training budget can still fill. AntMaze-U at 1/1024/4096/16384 envs with the rolled RK4 and
# the ant without walls (issue 2's sweep and walls ratio), the same at 4096 through mjx.step
# (the rolled RK4's A/B), planner and learner rows, then Reacher3D-wall and the other mazes.
source benchmarks/device/gpu_setup.sh
env_row 55 --envs antmaze-u --batches 4096 --plain
env_row 75 --envs antmaze-u --batches 1 1024 16384
env_row 60 --envs antmaze-u --batches 4096 --mjx-step
planner_and_learner_rows
env_row 50 --envs reacher3d-wall --batches 1 4096
for e in antmaze-bottleneck antmaze-s antmaze-pi antmaze-complex; do
  env_row 45 --envs $e --batches 4096
done
