#!/usr/bin/env bash
# Device-tool call 20 (timeouts sum to 480 s; rows written as measured): issue 2's "where the
# time goes" on the GPU. The RK4 AntMaze-U env stepped at 57K env steps/s on one H100 at 4096
# envs (target: 1M): bench_physics_parts.py times each stage of MJX's forward pass (smooth,
# collision, constraint rows, velocity, actuation/acceleration, solver) on a mid-rollout batch,
# beside a whole forward pass, a substep and an env step; with and without walls, with Euler,
# and for Reacher3D-wall.
source benchmarks/device/gpu_setup.sh
parts() {  # seconds, then bench_physics_parts arguments
  local t=$1; shift
  timeout "$t" python3 benchmarks/bench_physics_parts.py --out $R "$@" 2>&1 | grep '^{' | cut -c 300-900
}
parts 150 --envs antmaze-u antmaze-u-no-walls --batches 4096 1024
parts 90 --envs antmaze-u --batches 4096 --integrator Euler
parts 120 --envs reacher3d-wall --batches 4096 1024
parts 120 --envs antmaze-u --batches 16384
