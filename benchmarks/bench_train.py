"""End-to-end env steps/s of one training epoch, summed over seeds, with the share of time in
physics, learner and planner, compile time and peak device memory.

Shares are measured by ablation on the same config: the evaluation alone, the epoch with the
learner off (updates_per_env_step = 0) and a physics-only rollout of the same envs (random
actions, at most PHYSICS_STEPS vector steps, scaled to the epoch's env steps; rows since session
34 give the steps as `physics_rollout_steps`). Each is timed apart, so they need not add up:
`share_planner_and_rest` is what the learner-off epoch has left after physics and the
evaluation, kept signed (a negative value says the standalone rollout or evaluation ran slower
than inside the epoch, not that the planner is free), and `share_physics` is the standalone
rollout's time as measured. The row without shares is printed first, so a time-boxed call
keeps it.

    python benchmarks/bench_train.py --env antmaze-u --seeds 1 8 --out benchmarks/rows.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from beag_jax.config import get_preset  # noqa: E402
from beag_jax.run import make_env, seed_keys  # noqa: E402
from beag_jax.train import make_train  # noqa: E402
from benchmarks.bench_env_step import bench_env  # noqa: E402
from benchmarks.common import emit, row, timed  # noqa: E402

PHYSICS_STEPS = 50


def peak_bytes():
    try:
        return jax.devices()[0].memory_stats().get("peak_bytes_in_use")
    except Exception:  # noqa: BLE001 - CPU has no memory stats
        return None


def initial_state(cfg, env, seeds):
    """The vmapped training state after `init` (warm-up episodes included) for seeds 0..n-1."""
    init = jax.jit(jax.vmap(make_train(cfg, env).init))
    return jax.block_until_ready(init(seed_keys(0, list(range(seeds)))))


def epoch_time(cfg, env, state, with_eval=False):
    """(compile s, run s, env steps per seed) of one jitted, vmapped epoch from `state`,
    timed on its second run; with_eval also (compile s, run s) of the epoch's evaluation
    alone (it is part of the epoch's run)."""
    tr = make_train(cfg, env)
    ep = jax.jit(jax.vmap(tr.epoch))
    first, run, _ = timed(lambda s: ep(s)[0].env_steps, state, repeats=1)
    out = (first - run, run, tr.steps_per_epoch)
    if with_eval:
        ev = jax.jit(jax.vmap(tr.evaluate))
        e_first, e_run, _ = timed(ev, state, repeats=1)
        out += (e_first - e_run, e_run)
    return out


def learner_off_run_s(cfg, env, state):
    """Seconds of one epoch from `state` with the learner off (updates_per_env_step = 0).
    Its state has the same shapes (the schedule only enters the epoch), so the main row's
    state is reused, and it is compiled ahead and run once: the device's one-off start-up was
    paid by the main row, and at 64 seeds on an H100 a second init and a second timed run
    would not fit a 400 s call (session 34)."""
    tr = make_train(dataclasses.replace(cfg, updates_per_env_step=0.0), env)
    ep = jax.jit(jax.vmap(tr.epoch)).lower(state).compile()
    t0 = time.perf_counter()
    jax.block_until_ready(ep(state)[0].env_steps)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="antmaze-u")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=8, help="episodes per epoch (timed)")
    ap.add_argument("--episode-length", type=int, default=None)
    ap.add_argument("--updates-per-env-step", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--ablate", action="store_true", help="also learner-off and physics-only")
    ap.add_argument("--integrator", default=None, help="TrainConfig.integrator (None: RK4)")
    ap.add_argument("--physics", default="mjx", choices=["mjx", "mujoco"],
                    help="TrainConfig.physics (mujoco: C MuJoCo through a callback)")
    ap.add_argument("--no-eval", action="store_true",
                    help="leave out the evaluation's own compile and run (its share); saves "
                         "a compile in a time-boxed call (the epoch still evaluates)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    if a.ablate and a.no_eval:
        ap.error("--ablate needs the evaluation's time (its shares subtract it): "
                 "leave out --no-eval")
    env = envs.make(a.env)
    base = get_preset(a.preset, a.env, env)
    t_len = a.episode_length or env.max_episode_steps
    cfg = dataclasses.replace(
        base, num_envs=a.num_envs, episodes_per_epoch=a.episodes, warmup_episodes=a.num_envs,
        episode_length=a.episode_length, tau_t=min(base.tau_t, t_len - 1),
        updates_per_env_step=a.updates_per_env_step, batch_size=a.batch,
        buffer=dataclasses.replace(base.buffer, capacity_episodes=max(4 * a.num_envs, 64)),
        integrator=a.integrator, physics=a.physics,
    )
    env = make_env(cfg)
    rows = []
    for s in a.seeds:
        state = initial_state(cfg, env, s)
        comp, run, steps, *ev = epoch_time(cfg, env, state, with_eval=not a.no_eval)
        eval_comp, eval_run = ev or (None, None)
        total = steps * s
        fields = dict(env=a.env, preset=a.preset, seeds=s, num_envs=a.num_envs,
                      integrator=a.integrator or "env default", physics=a.physics,
                      updates_per_env_step=a.updates_per_env_step, batch=a.batch,
                      env_steps_timed=total, jit_s=round(comp, 2), run_s=round(run, 3),
                      env_steps_per_s=round(total / run, 1), peak_bytes=peak_bytes(),
                      **({} if a.no_eval else dict(eval_jit_s=round(eval_comp, 2),
                                                   eval_run_s=round(eval_run, 3),
                                                   share_eval=round(eval_run / run, 3))))
        rows.append(row("train_epoch", **fields))
        emit(rows[-1:], a.out)  # before the ablations, which may not fit a time box
        if a.ablate:
            run_nl = learner_off_run_s(cfg, env, state)
            # a rollout of at most PHYSICS_STEPS vector steps, scaled to the epoch's: physics
            # time is linear in the steps, and 64 seeds x 128 envs x 200 steps took too long
            # for a call beside the rest (session 34)
            n = min(t_len, PHYSICS_STEPS)
            _, phys_run, _ = bench_env(env, s * a.num_envs, n, repeats=1)
            phys = phys_run * (steps / (a.num_envs * n))
            fields.update(physics_rollout_steps=n,
                          share_learner=round(max(run - run_nl, 0) / run, 3),
                          share_physics=round(phys / run, 3),
                          share_planner_and_rest=round((run_nl - phys - eval_run) / run, 3))
            rows.append(row("train_epoch", **fields))
            emit(rows[-1:], a.out)


if __name__ == "__main__":
    main()
