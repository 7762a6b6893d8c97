#!/usr/bin/env bash
# Device-tool call 10 (timeouts sum to 190 s): the GPU A/B of envs/physics.py's rolled RK4
# against mjx.step (its stages unrolled), AntMaze-U at 4096 envs, rows kept as measured.
source benchmarks/device/gpu_setup.sh
timeout 70 python3 benchmarks/bench_env_step.py --envs antmaze-u --batches 4096 --steps 10 --out $R 2>&1 | grep '^{' | cut -c 230-480
timeout 120 python3 benchmarks/bench_env_step.py --envs antmaze-u --batches 4096 --steps 10 --mjx-step --out $R 2>&1 | grep '^{' | cut -c 230-480
