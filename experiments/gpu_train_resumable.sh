#!/usr/bin/env bash
# A training run that goes on over several device-tool calls while the machine stays warm.
# The run directory (checkpoints included) and JAX's compilation cache live under runs/, which
# git ignores, so the device tool keeps them between calls on a warm machine: the first call
# starts the run, each later one resumes it (recompiling from the cache) for BUDGET_S more
# seconds. Everything but the checkpoints and TensorBoard events is packed into
# $OUT/NAME.tar.gz after each call (gpu_setup.sh's pack_run).
#   bash experiments/gpu_train_resumable.sh NAME ENV BUDGET_S [extra beag train args...]
# (the extra args only count when the run starts; PRESET, default paper, picks the preset).
# If the machine went cold between calls, runs/ is gone and the run starts afresh: the output
# says which happened.
set -u
name=$1; env=$2; budget=$3; shift 3
source benchmarks/device/gpu_setup.sh
export JAX_COMPILATION_CACHE_DIR=$PWD/runs/jax_cache
run=runs/$name
if [ -f $run/config.json ]; then
  echo "resuming $run (epochs so far: $(wc -l < $run/metrics.jsonl) rows)"
  args=(--resume $run --time-budget-s "$budget")
else
  echo "starting $run"
  args=(--env "$env" --preset "${PRESET:-paper}" --out $run --time-budget-s "$budget" "$@")
fi
python3 -m beag_jax.cli train "${args[@]}" 2>&1 | grep -v -i -E "warn|warp" | tr '\r' '\n' \
  | tail -25
# this process's start-up and compile seconds, in the call's output as well as in the pack
python3 -c "import json, sys; d = json.load(open(sys.argv[1])); print({k: d.get(k) for k in (
    'startup_s', 'epoch_compile_s', 'eval_compile_s', 'compilation_cache', 'epoch_s', 'eval_s')})" \
  $run/run_info.json 2>/dev/null
pack_run "$name"
du -sh $run
