#!/usr/bin/env bash
# Device-tool call 3 (fits one 10-minute call: timeouts sum to 550 s): planner rows (1, 4, 8
# sweeps per convergence test), end-to-end training-epoch rows (with time shares) for AntMaze-U
# at 8 seeds x 128 envs, and learner rows with the static and the traced actor schedule. The env
# rows and the bf16 / float32-highest learner rows are gpu_call4.sh.
source benchmarks/device/gpu_setup.sh
timeout 120 python3 benchmarks/bench_planner.py --caps 256 1024 4096 --seeds 1 64 --sweeps 1 4 8 --out $R 2>&1 | grep '^{' | cut -c 1-300
timeout 230 python3 benchmarks/bench_train.py --env antmaze-u --seeds 8 --num-envs 128 --episodes 128 --updates-per-env-step 0.5 --ablate --out $R 2>&1 | grep '^{' | cut -c 1-400
timeout 100 python3 benchmarks/bench_update.py --seeds 8 64 --inner 20 --schedule traced --out $R 2>&1 | grep '^{' | cut -c 1-400
timeout 100 python3 benchmarks/bench_update.py --seeds 8 64 --inner 20 --schedule static --out $R 2>&1 | grep '^{' | cut -c 1-400
