#!/usr/bin/env bash
# Device-tool call 5 (one 10-minute call): planner rows at 1024 nodes (1 and 4 sweeps per
# convergence test), learner rows as training runs them (run_updates) and plain traced steps,
# then an AntMaze-U run of 5 seeds x 40 envs at one update per env step into $OUT/antmaze_u_e40.
source benchmarks/gpu_setup.sh
planner_and_learner_rows
bash experiments/gpu_train.sh antmaze_u_e40 antmaze-u 400 --seeds 5 --config.num-envs 40 \
  --config.updates-per-env-step 1.0 --config.episodes-per-epoch 80
