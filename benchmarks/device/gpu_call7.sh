#!/usr/bin/env bash
# Device-tool call 7 (one 10-minute call, all of it training; call it again right away to go
# on, while the machine is warm): AntMaze-U, 5 seeds x 40 envs at one update per env step (the
# released code's ratio; 40 x 1 keeps the Polyak step static), 80 episodes per epoch, each call
# stopping before an epoch that would overrun BUDGET_S (default 470 s, leaving time for the
# checkpoint). FAILURE_RULE (default per_round; results/antmaze_u_e40 is the per_env run) picks
# how the 40 envs' failures count. Into $OUT/antmaze_u_e40_<rule>.tar.gz.
rule=${FAILURE_RULE:-per_round}
bash experiments/gpu_train_resumable.sh antmaze_u_e40_$rule antmaze-u "${BUDGET_S:-470}" \
  --seeds 5 --config.num-envs 40 --config.updates-per-env-step 1.0 \
  --config.episodes-per-epoch 80 --config.failure-rule "$rule"
