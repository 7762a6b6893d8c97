#!/usr/bin/env bash
# Device-tool call 32 (CALL_S, default 570 s, a fresh machine): does TrainConfig.learner_stream
# (each vector step's updates on GPU stream 1, beside the step's physics) speed up the
# end-to-end AntMaze-U epoch? The 8-seed x 128-env row (200-step episodes, 0.5 updates per
# env step) with the stream (its whole log into $OUT/stream.log, so a failure to compile
# shows), then without it at the same commit (session 35's H100: 12,368 env steps/s, before
# the batched replay draw of 4a27a49 and the learn-before-physics order), then, in what is
# left, the 1-seed row with its shares. Each row only if its timeout fits.
start=$SECONDS
left() { echo $(( ${CALL_S:-570} - (SECONDS - start) )); }
source benchmarks/device/gpu_setup.sh
if [ "$(left)" -ge 200 ]; then
  timeout 200 python3 benchmarks/bench_train.py --env antmaze-u --episode-length 200 \
    --updates-per-env-step 0.5 --out $R --seeds 8 --num-envs 128 --episodes 128 \
    --learner-stream > $OUT/stream.log 2>&1
  echo "learner-stream row: rc=$?"; grep '^{' $OUT/stream.log | cut -c 230-800
  grep -q '^{' $OUT/stream.log || grep -v -i warn $OUT/stream.log | tail -15
fi
[ "$(left)" -ge 200 ] && e2e 200 --seeds 8 --num-envs 128 --episodes 128
[ "$(left)" -ge 130 ] && e2e "$(( $(left) - 5 ))" --seeds 1 --num-envs 128 --episodes 128
echo "call took $((SECONDS - start)) s"
