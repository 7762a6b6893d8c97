#!/usr/bin/env bash
# Device-tool call 27 (CALL_S, default 580 s): the rows issue 5 and issue 2 still lack on an
# H100. Issue 5 asks for end-to-end rows at 1, 8 and 64 seeds and names >= 20K env steps/s
# summed over 8+ seeds: only the 8-seed row exists (12,279 env steps/s, session 32), and with 8
# seeds x 128 envs the card is far from full (physics alone steps 69K env steps/s at 16384
# envs), so the 64-seed row (8192 envs, 64 updates per seed per step vmapped) is where the
# target may be met. Then AntMaze-U at 16384 envs (issue 2's one missing H100 env row), the
# walls' cost with max_geom_pairs = 4 (issue 2's 1.3x; results/wall_contact_pairs says how
# often 4 would drop a wall contact), the 1-seed row and the 8-seed end-to-end row with the
# Euler integrator beside session 32's RK4 one.
# A piece runs only if its timeout fits in what is left of CALL_S; each row is written as
# measured (the end-to-end rows before their learner-off and physics-only shares).
start=$SECONDS
left() { echo $(( ${CALL_S:-580} - (SECONDS - start) )); }
fits() { [ "$(left)" -ge "$1" ]; }
source benchmarks/device/gpu_setup.sh
fits 300 && e2e 300 --seeds 64 --num-envs 128 --episodes 128
fits 60 && env_row 60 --envs antmaze-u --batches 16384
fits 55 && env_row 55 --envs antmaze-u --batches 4096 --plain --max-geom-pairs 4
fits 100 && e2e 100 --seeds 1 --num-envs 128 --episodes 128
t=$(left); [ "$t" -gt 200 ] && t=200
[ "$t" -gt 90 ] && e2e "$t" --seeds 8 --num-envs 128 --episodes 128 --integrator Euler
echo "call took $((SECONDS - start)) s"
