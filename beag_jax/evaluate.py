"""Evaluate a saved run: restore its last checkpoint and run the in-loop evaluation again."""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from beag_jax import checkpoint
from beag_jax.run import check_distance_fn, config_from_dict, make_env, seed_keys
from beag_jax.train import make_train


def evaluate_run(run_dir: str, make_distance_fn=None) -> dict[int, dict[str, float]]:
    """{seed: metrics}; a multi-process sweep's directory is evaluated process by process.
    A run trained with a swapped distance (`make_train`'s `make_distance_fn`) needs it again."""
    check_distance_fn(run_dir, make_distance_fn, "evaluate")
    sweep = os.path.join(run_dir, "sweep.json")
    if os.path.exists(sweep):
        from beag_jax.distributed import process_dir

        out = {}
        for p in range(json.load(open(sweep))["num_processes"]):
            out.update(_evaluate_one(process_dir(run_dir, p), make_distance_fn))
        return out
    return _evaluate_one(run_dir, make_distance_fn)


def _evaluate_one(run_dir: str, make_distance_fn=None) -> dict[int, dict[str, float]]:
    meta = json.load(open(os.path.join(run_dir, "config.json")))
    cfg = config_from_dict(meta["config"])
    env = make_env(cfg)
    trainer = make_train(cfg, env, make_distance_fn)
    template = jax.eval_shape(jax.vmap(trainer.init), seed_keys(meta["base_seed"], meta["seeds"]))
    # (the restored state carries each row's own traced hparams)
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype) if not jax.dtypes.issubdtype(
        s.dtype, jax.dtypes.prng_key) else jax.random.split(jax.random.key(0), s.shape[0]),
        template)
    mgr = checkpoint.manager(os.path.join(run_dir, "checkpoints"))
    state, step = checkpoint.restore(mgr, template)
    if state is None:
        raise ValueError(f"no checkpoint in {run_dir}/checkpoints")
    metrics = jax.device_get(jax.jit(jax.vmap(trainer.evaluate))(state))
    return {seed: {k: float(v[i]) for k, v in metrics.items()}
            for i, seed in enumerate(meta["seeds"])}
