#!/usr/bin/env bash
# Device-tool call 8 (one 10-minute call, all of it training): Reacher3D-wall, paper preset,
# 5 seeds x 40 envs at one update per env step, 80 episodes per epoch (2 rounds of the 40
# envs), stopping before an epoch that would overrun BUDGET_S (default 530 s); a second call on
# the warm machine resumes it (session 34's first call: 33 of the 94 epochs of the released
# 770K env steps per seed, about 11.8 s an epoch on an H100). Into $OUT/reacher3d_wall_e40.tar.gz.
bash experiments/gpu_train_resumable.sh reacher3d_wall_e40 reacher3d-wall "${BUDGET_S:-530}" --seeds 5 \
  --config.num-envs 40 --config.updates-per-env-step 1.0 --config.episodes-per-epoch 80
