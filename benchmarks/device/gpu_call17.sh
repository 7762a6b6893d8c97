#!/usr/bin/env bash
# Device-tool call 17 (call gpu_call18.sh right after, while the machine is warm): AntMaze-U,
# paper preset, 5 seeds x 16 envs at 0.5 updates per env step, 32 episodes per epoch, toward
# the released 1.02M env steps per seed; BUDGET_S (default 450 s) of training. Why 16 envs:
# after about 150K gradient updates the one-env CPU run (runs/antmaze_u_cpu_e1) had eval
# success 0.5 at final distance 5.7, while the 40- and 128-env H100 runs (results/antmaze_u_e40,
# results/antmaze_u) had 0.0 and 0.0-0.1 at final distances 13-19: parallel envs of one seed
# chase the same frontier with the same policy. 0.5 updates per env step is what the
# 10-minute budget allows. Into $OUT/antmaze_u_e16.tar.gz.
bash experiments/gpu_train_resumable.sh antmaze_u_e16 antmaze-u "${BUDGET_S:-450}" \
  --seeds 5 --config.num-envs 16 --config.updates-per-env-step 0.5 \
  --config.episodes-per-epoch 32
