#!/usr/bin/env bash
# Device-tool call 29 (about 300 s): the start-up of the GPU AntMaze-U runs (5 seeds x 128
# envs, 0.5 updates per env step, 128 episodes per epoch) with its programs compiled side by
# side (the default) and one after the other (BEAG_COMPILE_ORDER=chained), one epoch each, no
# compilation cache, alternating; each run's run_info.json into $OUT/startup_<order>_<i>.json.
# Session 32's H100 compiled the epoch in 59.9 s beside the other programs and in 28.8 s alone.
# ROUNDS (default 2) sets the rounds; no run starts after CALL_S (default 440) seconds, and
# each gets at most 140 s.
source benchmarks/device/gpu_setup.sh
export BEAG_COMPILATION_CACHE=none
for i in $(seq "${ROUNDS:-2}"); do
  for order in chained side_by_side; do
    [ $((SECONDS)) -gt "${CALL_S:-440}" ] && break 2
    rm -rf runs/startup_${order}_$i  # from an earlier call on this warm machine
    BEAG_COMPILE_ORDER=$order timeout 140 python3 -m beag_jax.cli train --env antmaze-u \
      --seeds 5 --config.num-envs 128 --config.updates-per-env-step 0.5 \
      --config.episodes-per-epoch 128 --max-epochs 1 --no-checkpoints \
      --out runs/startup_${order}_$i 2>&1 | grep -v -i -E "warn|warp" | tail -2
    cp runs/startup_${order}_$i/run_info.json $OUT/startup_${order}_$i.json 2>/dev/null
    python3 -c "import json, sys; d = json.load(open(sys.argv[1])); print({k: d.get(k) for k in (
      'compile_order', 'startup_s', 'epoch_compile_s', 'eval_compile_s', 'epoch_s')})" \
      runs/startup_${order}_$i/run_info.json 2>/dev/null
  done
done
