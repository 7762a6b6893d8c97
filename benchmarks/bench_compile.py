"""How long the trainer's programs take to trace, lower and compile (nothing is run), one after
the other, as `train_run` builds them: the vmapped `init` (warm-up included), `epoch` (training
only: `epoch_with_eval` False; rows before 2081389 compiled the epoch with the evaluation
inside) and `evaluate`, for an env and preset, with each program's size. (`train_run` compiles
them side by side on threads; the sum here is what one thread would pay.)

    python benchmarks/bench_compile.py --env antmaze-u --seeds 1 --num-envs 40 --out rows.jsonl

`--cache-dir D` turns on JAX's persistent compilation cache there (as `beag` does, see
beag_jax.cli.use_compilation_cache): run it twice with the same D and the second row's
`*_compile_s` is what loading the programs from the cache costs (`cache_hits` says how many
came from it; tracing and lowering are paid either way).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from beag_jax.config import get_preset  # noqa: E402
from beag_jax.run import compilation_cache_counter  # noqa: E402
from beag_jax.train import make_train  # noqa: E402
from benchmarks.common import emit, row  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="antmaze-u")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--num-envs", type=int, default=40)
    ap.add_argument("--episodes-per-epoch", type=int, default=80)
    ap.add_argument("--updates-per-env-step", type=float, default=None,
                    help="default: the preset's (the GPU runs use 0.5)")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    if a.cache_dir:
        jax.config.update("jax_compilation_cache_dir", a.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    cache_use = compilation_cache_counter()
    env = envs.make(a.env)
    cfg = get_preset(a.preset, a.env, env)
    cfg = dataclasses.replace(cfg, num_envs=a.num_envs, episodes_per_epoch=a.episodes_per_epoch,
                              updates_per_env_step=(cfg.updates_per_env_step
                                                    if a.updates_per_env_step is None
                                                    else a.updates_per_env_step))
    tr = make_train(cfg, env)
    keys = jax.random.split(jax.random.key(0), a.seeds)
    t0 = time.perf_counter()
    state = jax.eval_shape(jax.vmap(tr.init), keys)  # the epoch's input, traced not run
    fields = {"trace_init_shapes_s": round(time.perf_counter() - t0, 2)}
    programs = (("init", jax.vmap(tr.init), keys),
                ("epoch", jax.vmap(functools.partial(tr.epoch, evaluate_now=False)), state),
                ("eval", jax.vmap(tr.evaluate), state))
    for name, fn, arg in programs:
        t0 = time.perf_counter()
        lowered = jax.jit(fn).lower(arg)
        t1 = time.perf_counter()
        lowered.compile()
        t2 = time.perf_counter()
        fields.update({f"{name}_lower_s": round(t1 - t0, 2), f"{name}_compile_s": round(t2 - t1, 2),
                       f"{name}_stablehlo_mchars": round(len(lowered.as_text()) / 1e6, 2)})
    emit([row("train_compile", env=a.env, preset=a.preset, seeds=a.seeds, num_envs=a.num_envs,
              updates_per_env_step=cfg.updates_per_env_step,
              integrator=cfg.integrator or "default", cache_dir=a.cache_dir,
              cache_hits=cache_use()["hits"] if a.cache_dir else None, epoch_with_eval=False,
              **fields)], a.out)


if __name__ == "__main__":
    main()
