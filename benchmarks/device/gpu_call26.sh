#!/usr/bin/env bash
# Device-tool call 26 (CALL_S, default 580 s): issue 2's env rows for every environment but
# AntMaze-U (which has its rows at 1/1024/4096/16384 envs, H200, sessions 26-28): Reacher3D-wall
# and the Bottleneck, S, pi and Complex mazes, first each at 4096 envs, then each at 16384, then
# at 1 and 1024. Each row only if its timeout still fits before CALL_S, each kept as measured
# (one row per env and batch, compile time apart). U easy/moderate share U's model.
source benchmarks/device/gpu_setup.sh
start=$SECONDS
left() { echo $(( ${CALL_S:-580} - (SECONDS - start) )); }
others=(reacher3d-wall antmaze-bottleneck antmaze-s antmaze-pi antmaze-complex)
for batches in 4096 16384 "1 1024"; do
  for e in "${others[@]}"; do
    t=$(left); [ "$t" -gt 60 ] && t=60
    # shellcheck disable=SC2086  # batches is a list
    [ "$t" -gt 25 ] && env_row "$t" --envs "$e" --batches $batches
  done
done
echo "call took $((SECONDS - start)) s"
