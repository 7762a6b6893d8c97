#!/usr/bin/env bash
# Device-tool call 31 (about 150 s of device time, a session's remainder): the walls' cost at
# 4096 envs with MJX keeping 6 wall pairs per geom-type pair, between session 33's 4 (1.20x on
# an H100, but 1.27% of the pushed ant's wall-contact substeps lose a contact) and the
# trainer's 8 (1.36x); C MuJoCo rollouts of the ant pushed into the walls drop no contact at 6
# (`results/wall_contact_pairs`). The default 8 again on the same machine as the baseline.
# Each row pair (with and without walls) gets at most what is left before CALL_S (default 150).
start=$SECONDS
left() { echo $(( ${CALL_S:-150} - (SECONDS - start) )); }
source benchmarks/device/gpu_setup.sh
for pairs in 6 8; do
  t=$(left); [ "$t" -gt 20 ] && env_row "$t" --envs antmaze-u --batches 4096 --plain --max-geom-pairs "$pairs"
done
echo "call took $((SECONDS - start)) s"
