#!/usr/bin/env bash
# Device-tool call 12 (call it again right away to go on, while the machine is warm): the
# AntMaze-U headline run, paper preset, 5 seeds x 128 envs at 0.5 updates per env step and
# 128 episodes per epoch (the settings of results/antmaze_u, which was rising at 384K steps
# when its budget ran out), to the released 1.02M env steps per seed. Each call stops before
# an epoch that would overrun BUDGET_S (default 480 s). Evaluates every second epoch and the
# last one a call allows (an evaluation was about a fifth of an epoch on the H200, share_eval
# 0.207), so the 12 epochs need about 50 s less. UPE (default 0.5) sets the updates per env
# step: UPE=1 is the released replay ratio (one gradient step per env step), its run named
# antmaze_u_1m_upe1. EVAL_EVERY (default 2) sets how often it evaluates (the evaluation never
# changes training, so the run learns the same), BASE_SEED (default 0) which seeds it trains
# (the run's name gets _base<BASE_SEED>), FAILURE_RULE (default per_step) how parallel envs'
# failures add up in n^a (per_env, per_round, per_tau_t: the run's name gets _<rule>),
# PRESET (default paper) the preset (released-code: the name gets _released_code),
# INTEGRATOR (default: the ant's RK4) the integrator (Euler: the name gets _euler),
# REFINE_CHOICE (default any) which cut node Algorithm 6 refines (on_path: _on_path),
# GRID_ORIGIN (default: the goal box's lower corner, Algorithm 4) the grid's first coordinate
# per axis, space-separated ("-2 -2": half an interval off the walls; the name gets
# _originm2_m2). Into $OUT/<run name>.tar.gz.
name=$(bash benchmarks/device/gpu_run_name.sh)
bash experiments/gpu_train_resumable.sh "$name" antmaze-u "${BUDGET_S:-480}" \
  --seeds 5 --base-seed "${BASE_SEED:-0}" --config.num-envs 128 \
  --config.updates-per-env-step "${UPE:-0.5}" --config.episodes-per-epoch 128 \
  --config.eval-every "${EVAL_EVERY:-2}" --config.failure-rule "${FAILURE_RULE:-per_step}" \
  --config.refine-choice "${REFINE_CHOICE:-any}" ${INTEGRATOR:+--config.integrator "$INTEGRATOR"} \
  ${GRID_ORIGIN:+--config.graph.grid-origin $GRID_ORIGIN}
