#!/usr/bin/env bash
# Device-tool call 9 (a shortened call, timeouts sum to 430 s): env-step rows at 4096 envs for
# the ant without walls (the walls ratio), Reacher3D-wall and the other mazes, then AntMaze-U at
# 16384 envs (RK4, the faithful model).
source benchmarks/gpu_setup.sh
env_row() {  # seconds, then bench_env_step arguments
  local t=$1; shift
  timeout "$t" python3 benchmarks/bench_env_step.py --steps 10 --out $R "$@" 2>&1 | grep '^{' | cut -c 230-420
}
env_row 80 --envs antmaze-u --batches 4096 --plain
for e in reacher3d-wall antmaze-bottleneck antmaze-s antmaze-pi antmaze-complex; do
  env_row 55 --envs $e --batches 4096
done
env_row 75 --envs antmaze-u --batches 16384
