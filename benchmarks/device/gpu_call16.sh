#!/usr/bin/env bash
# Device-tool call 16 (timeouts sum to 580 s): what gpu_call15.sh leaves of gpu_call11.sh and
# gpu_call14.sh. The rolled RK4's A/B at 4096 envs (through mjx.step), end-to-end AntMaze-U at
# 64 seeds x 16 envs and, with the Euler option, at 8 seeds x 128 envs (on the H200 the RK4
# physics took about as long as the learner at that size: 30K env steps/s at 1024 envs against
# 1,586 updates/s), Reacher3D-wall, the other mazes.
source benchmarks/device/gpu_setup.sh
env_row 60 --envs antmaze-u --batches 4096 --mjx-step
e2e 150 --seeds 64 --num-envs 16 --episodes 16
e2e 140 --seeds 8 --num-envs 128 --episodes 128 --integrator Euler
env_row 50 --envs reacher3d-wall --batches 1 4096
for e in antmaze-bottleneck antmaze-s antmaze-pi antmaze-complex; do
  env_row 45 --envs $e --batches 4096
done
