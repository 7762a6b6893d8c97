"""Success per region of the maze (paper Figure 6): goals sampled in each square tile of the
free goal space, one deterministic episode each from the fixed start, planner in the loop.

    beag eval runs/u --coverage                    # tile = the grid's delta0, 10 goals a tile
    beag eval runs/u --coverage --tile 8 --goals-per-tile 20

Writes coverage.json (per tile and seed) and coverage.png (mean over seeds) into the run
directory. The training state is only read, as in the in-loop evaluation.
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import numpy as np


@dataclasses.dataclass(frozen=True)
class Tiles:
    """Square tiles over the goal box with at least `goals_per_tile` free goals each."""

    low: np.ndarray  # (T, 2), each tile's lower corner (clipped to the goal box)
    high: np.ndarray  # (T, 2)
    goals: np.ndarray  # (T, goals_per_tile, 2), uniform over each tile's free part
    skipped: int  # tiles with too little free space to hold goals_per_tile samples


def check_coverage_args(env, tile: float, goals_per_tile: int) -> None:
    """Refuse what cannot be mapped, before anything is restored or compiled."""
    if env.goal_size != 2:
        raise ValueError(f"coverage maps tile a 2-D goal space; {env.name}'s goal space is "
                         f"{env.goal_size}-D")
    if not (np.isfinite(tile) and tile > 0):
        raise ValueError(f"tile={tile}; must be a finite length > 0")
    span = float(np.max(np.asarray(env.goal_high) - np.asarray(env.goal_low)))
    if tile > span:
        raise ValueError(f"tile={tile}; must be at most the goal box's side ({span})")
    if goals_per_tile < 1:
        raise ValueError(f"goals_per_tile={goals_per_tile}; must be >= 1")


def make_tiles(env, tile: float, goals_per_tile: int, seed: int = 0) -> Tiles:
    """Tiles of side `tile` from `env.goal_low`; goals rejection-sampled in each tile's free
    part (`env.free_space`) from 64 candidates per goal. A tile where fewer than
    `goals_per_tile` candidates are free (inside a wall, or a sliver) is skipped."""
    check_coverage_args(env, tile, goals_per_tile)
    lo, hi = np.asarray(env.goal_low, np.float64), np.asarray(env.goal_high, np.float64)
    counts = np.ceil((hi - lo) / tile - 1e-9).astype(int)
    rng = np.random.default_rng(seed)
    lows, highs, goals, skipped = [], [], [], 0
    for i in range(counts[0]):
        for j in range(counts[1]):
            t_lo = lo + np.array([i, j]) * tile
            t_hi = np.minimum(t_lo + tile, hi)
            cand = rng.uniform(t_lo, t_hi, (64 * goals_per_tile, 2)).astype(np.float32)
            free = cand[np.asarray(env.free_space(cand))]
            if len(free) < goals_per_tile:
                skipped += 1
                continue
            lows.append(t_lo)
            highs.append(t_hi)
            goals.append(free[rng.choice(len(free), goals_per_tile, replace=False)])
    return Tiles(np.asarray(lows), np.asarray(highs), np.asarray(goals, np.float32), skipped)


def coverage(trainer, state, tiles: Tiles, max_episodes_per_call: int = 4096) -> dict:
    """{metric: (seeds, T)} success rates per tile (and mean final distance), for a batch of
    seed states (leading axis). Episodes run `max_episodes_per_call` goals at a time."""
    goals = tiles.goals.reshape(-1, 2)
    fn = jax.jit(jax.vmap(trainer.evaluate_goals, in_axes=(0, None)))
    parts = []
    for start in range(0, len(goals), max_episodes_per_call):
        part = jax.device_get(fn(state, goals[start:start + max_episodes_per_call]))
        parts.append({k: np.asarray(part[k], np.float64)
                      for k in ("success", "success_strict", "final_dist")})
    per = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}
    t, g = tiles.goals.shape[:2]
    return {k: v.reshape(v.shape[0], t, g).mean(-1) for k, v in per.items()}


def write_coverage(run_dir: str, env, tiles: Tiles, result: dict, seeds: list[int],
                   epoch: int, env_steps: int | None, tile: float) -> list[str]:
    """coverage.json and coverage.png (the mean over seeds) in `run_dir`."""
    layout = getattr(env, "layout", None)
    start = [float(x) for x in getattr(layout, "start", (0.0, 0.0))]
    out_json = os.path.join(run_dir, "coverage.json")
    with open(out_json, "w") as f:
        json.dump({
            "env": env.name, "epoch": epoch, "env_steps_per_seed": env_steps, "tile": tile,
            "start": start, "eval_goals": np.asarray(env.eval_goals).tolist(),
            "goals_per_tile": int(tiles.goals.shape[1]), "tiles_skipped": tiles.skipped,
            "seeds": seeds, "success_rule": f"final distance <= {env.eval_success_threshold}",
            "tiles": [{"low": lo.tolist(), "high": hi.tolist(),
                       **{k: v[:, t].tolist() for k, v in result.items()}}
                      for t, (lo, hi) in enumerate(zip(tiles.low, tiles.high, strict=True))],
        }, f, indent=1)
    from beag_jax.plots import coverage_figure

    return [out_json, coverage_figure(run_dir, getattr(layout, "walls_array", None))]
