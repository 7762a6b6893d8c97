#!/usr/bin/env bash
# Device-tool call 4: env-step rows at 4096 envs for every env, the ant without walls (walls
# ratio), the Euler option, and learner rows in bfloat16 and float32-highest; each item
# time-boxed (timeouts sum to 520 s) so the call ends inside one 10-minute call.
source benchmarks/device/gpu_setup.sh
timeout 75 python3 benchmarks/bench_env_step.py --envs antmaze-u --batches 4096 --steps 10 --plain --out $R 2>&1 | grep '^{' | cut -c 230-420
for e in reacher3d-wall antmaze-bottleneck antmaze-complex antmaze-s antmaze-pi; do
  timeout 45 python3 benchmarks/bench_env_step.py --envs $e --batches 4096 --steps 10 --out $R 2>&1 | grep '^{' | cut -c 230-420
done
timeout 40 python3 benchmarks/bench_env_step.py --envs antmaze-u --batches 4096 --steps 10 --integrator Euler --out $R 2>&1 | grep '^{' | cut -c 230-420
timeout 90 python3 benchmarks/bench_update.py --seeds 64 --inner 20 --dtype bfloat16 --out $R 2>&1 | grep '^{' | cut -c 1-400
timeout 90 python3 benchmarks/bench_update.py --seeds 64 --inner 20 --precision highest --out $R 2>&1 | grep '^{' | cut -c 1-400
