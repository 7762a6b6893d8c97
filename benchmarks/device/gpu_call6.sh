#!/usr/bin/env bash
# Device-tool call 6 (a shortened call: timeouts sum to 210 s + E2E_S, default 250): planner
# rows at 1024 nodes (1 and 4 sweeps per convergence test), learner rows as training runs them
# (run_updates) and as plain traced steps, ant env rows at 4096 envs in RK4 and Euler, then one
# end-to-end AntMaze-U epoch at 8 seeds x 40 envs x 1 update per env step with time shares.
source benchmarks/device/gpu_setup.sh
planner_and_learner_rows
for integ in RK4 Euler; do
  timeout 40 python3 benchmarks/bench_env_step.py --envs antmaze-u --batches 4096 --steps 10 --integrator $integ --out $R 2>&1 | grep '^{' | cut -c 230-420
done
timeout ${E2E_S:-250} python3 benchmarks/bench_train.py --env antmaze-u --seeds 8 --num-envs 40 --episodes 40 --updates-per-env-step 1.0 --ablate --out $R 2>&1 | grep '^{' | cut -c 230-800
