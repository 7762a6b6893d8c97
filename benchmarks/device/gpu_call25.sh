#!/usr/bin/env bash
# Device-tool call 25, for about 520 s of run time on a fresh H100 (name kind nvidia-h100-x1):
# gpu_call22.sh's rows (issue 4's learner at 8 and 64 seeds; issue 2's AntMaze-U at 4096 envs
# with and without walls, then 1 and 1024 envs), then what a fresh machine's first epoch of the
# GPU AntMaze-U runs pays before it trains (issue 5's one-call run: the first epoch took 175 s
# of which about 33 s trained, session 28): the trainer's programs traced, lowered and compiled
# at those runs' settings (5 seeds x 128 envs, 0.5 updates per env step, 128 episodes per
# epoch), with XLA's default GPU autotuning and with it off (--xla_gpu_autotune_level=0).
source benchmarks/device/gpu_setup.sh
bash benchmarks/device/gpu_call22.sh
compile_row() {  # seconds, then XLA_FLAGS
  local t=$1; shift
  XLA_FLAGS="$*" timeout "$t" python3 benchmarks/bench_compile.py --env antmaze-u --seeds 5 \
    --num-envs 128 --updates-per-env-step 0.5 --episodes-per-epoch 128 --out $R 2>&1 \
    | grep '^{' | cut -c 230-900
}
compile_row 200 ""
compile_row 200 --xla_gpu_autotune_level=0
