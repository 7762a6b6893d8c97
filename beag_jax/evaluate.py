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
    out = {}
    for d in _process_dirs(run_dir):
        out.update(_evaluate_one(d, make_distance_fn))
    return out


def coverage_run(run_dir: str, tile: float | None = None, goals_per_tile: int = 10,
                 make_distance_fn=None, seed: int = 0) -> list[str]:
    """Success per tile of the maze (paper Figure 6, `beag_jax.coverage`) from the run's last
    checkpoint, every seed; `tile` None = the grid's delta0. Writes coverage.json and
    coverage.png into `run_dir` and returns their paths."""
    from beag_jax import coverage as C

    check_distance_fn(run_dir, make_distance_fn, "map")
    meta = json.load(open(os.path.join(run_dir, "config.json")))
    cfg = config_from_dict(meta["config"])
    env = make_env(cfg)
    tile = cfg.graph.delta0 if tile is None else float(tile)
    tiles = C.make_tiles(env, tile, goals_per_tile, seed)  # refuses bad input first
    trainer = make_train(cfg, env, make_distance_fn)
    seeds, results, epoch, steps = [], [], None, None
    for d in _process_dirs(run_dir):
        m = json.load(open(os.path.join(d, "config.json")))
        state = _restore(d, trainer, m)
        results.append(C.coverage(trainer, state, tiles))
        seeds += m["seeds"]
        epoch, steps = int(state.epoch[0]), int(state.env_steps[0])
    result = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    return C.write_coverage(run_dir, env, tiles, result, seeds, epoch, steps, tile)


def _process_dirs(run_dir: str) -> list[str]:
    """The directories holding a run's checkpoints: one, or one per sweep process."""
    sweep = os.path.join(run_dir, "sweep.json")
    if not os.path.exists(sweep):
        return [run_dir]
    from beag_jax.distributed import process_dir

    return [process_dir(run_dir, p) for p in range(json.load(open(sweep))["num_processes"])]


def _restore(run_dir: str, trainer, meta: dict):
    """The seeds' training state from the last checkpoint of `run_dir`."""
    template = jax.eval_shape(jax.vmap(trainer.init), seed_keys(meta["base_seed"], meta["seeds"]))
    # (the restored state carries each row's own traced hparams)
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype) if not jax.dtypes.issubdtype(
        s.dtype, jax.dtypes.prng_key) else jax.random.split(jax.random.key(0), s.shape[0]),
        template)
    mgr = checkpoint.manager(os.path.join(run_dir, "checkpoints"))
    state, _ = checkpoint.restore(mgr, template)
    if state is None:
        raise ValueError(f"no checkpoint in {run_dir}/checkpoints")
    return state


def _evaluate_one(run_dir: str, make_distance_fn=None) -> dict[int, dict[str, float]]:
    meta = json.load(open(os.path.join(run_dir, "config.json")))
    cfg = config_from_dict(meta["config"])
    trainer = make_train(cfg, make_env(cfg), make_distance_fn)
    state = _restore(run_dir, trainer, meta)
    metrics = jax.device_get(jax.jit(jax.vmap(trainer.evaluate))(state))
    return {seed: {k: float(v[i]) for k, v in metrics.items()}
            for i, seed in enumerate(meta["seeds"])}
