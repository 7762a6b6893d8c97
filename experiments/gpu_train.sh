#!/usr/bin/env bash
# One training run on the device tool's GPU, packed into $OUT/<name>.tar.gz.
#   bash experiments/gpu_train.sh NAME ENV BUDGET_S [extra beag train args...]
# The trainer stops before an epoch that would overrun BUDGET_S, so the packing runs; give
# BUDGET_S some minutes less than the call's limit.
set -u
name=$1; env=$2; budget=$3; shift 3
source benchmarks/device/gpu_setup.sh
rm -rf runs/$name  # a call on a warm machine starts its run afresh (beag train refuses a run dir)
python3 -m beag_jax.cli train --env "$env" --preset paper --out runs/$name \
  --time-budget-s "$budget" --no-checkpoints "$@" 2>&1 | grep -v -i -E "warn|warp" | tr '\r' '\n' | tail -25
pack_run "$name"
