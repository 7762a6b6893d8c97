#!/usr/bin/env bash
# Device-tool call 28 (one 10-minute call, all of it training): issue 5's Bottleneck on one
# GPU (only a CPU run, results/bottleneck_cpu, exists): paper preset, 5 seeds x 128 envs at 0.5
# updates per env step and 128 episodes per epoch (AntMaze-U's GPU settings), evaluated every
# third epoch and at the last, for BUDGET_S (default 550 s); a second call on the warm machine
# resumes it. Into $OUT/bottleneck_gpu.tar.gz.
bash experiments/gpu_train_resumable.sh bottleneck_gpu antmaze-bottleneck "${BUDGET_S:-550}" \
  --seeds 5 --config.num-envs 128 --config.updates-per-env-step 0.5 \
  --config.episodes-per-epoch 128 --config.eval-every 3
