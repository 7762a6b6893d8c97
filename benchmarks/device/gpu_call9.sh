#!/usr/bin/env bash
# Device-tool call 9 (timeouts sum to 470 s; items in priority order, each row written as soon
# as it is measured, so a call cut short keeps what it got): env-step rows at 4096 envs for
# the ant without walls (the walls ratio) and Reacher3D-wall, AntMaze-U at 16384 envs, then
# the other mazes at 4096.
source benchmarks/device/gpu_setup.sh
env_row 80 --envs antmaze-u --batches 4096 --plain
env_row 55 --envs reacher3d-wall --batches 4096
env_row 75 --envs antmaze-u --batches 16384
for e in antmaze-bottleneck antmaze-s antmaze-pi antmaze-complex; do
  env_row 65 --envs $e --batches 4096
done
