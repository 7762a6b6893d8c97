#!/usr/bin/env bash
# Device-tool call 17 (call gpu_call18.sh right after, while the machine is warm): AntMaze-U,
# paper preset, 5 seeds x 16 envs at 0.5 updates per env step, 32 episodes per epoch, toward
# the released 1.02M env steps per seed; BUDGET_S (default 450 s) of training. Why 16 envs:
# per gradient update, the one-env CPU run (results/antmaze_u_cpu_e1: 0.5 success after 153K
# updates, 39 nodes reached) explored about 3x faster than the 40- and 128-env H100 runs
# (results/antmaze_u_e40, results/antmaze_u: 10-13 nodes reached after 144K-192K updates):
# parallel envs of one seed chase the same frontier with the same policy. The number of
# updates per env step is what the 10-minute budget allows. Into $OUT/antmaze_u_e16.
bash experiments/gpu_train_resumable.sh antmaze_u_e16 antmaze-u "${BUDGET_S:-450}" \
  --seeds 5 --config.num-envs 16 --config.updates-per-env-step 0.5 \
  --config.episodes-per-epoch 32
