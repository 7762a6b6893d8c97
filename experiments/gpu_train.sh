#!/usr/bin/env bash
# One training run on the device tool's GPU, packed into $OUT/<name>.tar.gz.
#   bash experiments/gpu_train.sh NAME ENV BUDGET_S [extra beag train args...]
set -u
name=$1; env=$2; budget=$3; shift 3
source benchmarks/gpu_setup.sh
# The run directory lives in $OUT so that its files come back even if the call is cut short.
python3 -m beag_jax.cli train --env "$env" --preset paper --out $OUT/$name \
  --time-budget-s "$budget" --no-checkpoints "$@" 2>&1 | grep -v -i -E "warn|warp" | tr '\r' '\n' | tail -25
tar -czf $OUT/${name}_graphs.tar.gz -C $OUT/$name graphs
