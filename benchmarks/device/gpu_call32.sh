#!/usr/bin/env bash
# Device-tool call 32 (CALL_S, default 570 s, a fresh machine): does TrainConfig.learner_stream
# (each vector step's updates on GPU stream 1, beside the step's physics) speed up the
# end-to-end AntMaze-U epoch? The 8-seed x 128-env row (200-step episodes, 0.5 updates per
# env step) with the stream (its whole log into $OUT/stream.log, so a failure to compile
# shows), then the same row without it at the same commit (its log into $OUT/base.log; session
# 35's H100: 12,368 env steps/s, before the batched replay draw of 4a27a49 and the
# learn-before-physics order), both without the ablations so that the pair fits one short call,
# then, in what is left, the 1-seed row with its shares. Session 43's H200 took over 200 s for
# the 8-seed row with the evaluation's own compile (the 1-seed row: epoch compile 123 s,
# evaluation compile 38 s), so the pair runs --no-eval, shares one persistent compilation
# cache (the warm-up programs are the same), and the stream row gets half of what is left.
start=$SECONDS
left() { echo $(( ${CALL_S:-570} - (SECONDS - start) )); }
source benchmarks/device/gpu_setup.sh
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=1
row8() {  # log name, the divisor of what is left that the row may use, then bench_train arguments
  local log=$OUT/$1.log t=$(( $(left) / $2 - 5 )); shift 2
  timeout "$t" python3 benchmarks/bench_train.py --env antmaze-u --episode-length 200 \
    --updates-per-env-step 0.5 --out $R --seeds 8 --num-envs 128 --episodes 128 --no-eval "$@" \
    > "$log" 2>&1
  echo "row $* rc=$?"; grep '^{' "$log" | cut -c 230-800
  grep -q '^{' "$log" || grep -v -i warn "$log" | tail -15
}
[ "$(left)" -ge 120 ] && row8 stream 2 --learner-stream
[ "$(left)" -ge 120 ] && row8 base 1
[ "$(left)" -ge 130 ] && e2e "$(( $(left) - 5 ))" --seeds 1 --num-envs 128 --episodes 128
echo "call took $((SECONDS - start)) s"
