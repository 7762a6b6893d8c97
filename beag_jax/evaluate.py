"""A saved run, back in Python: restore its last checkpoint, evaluate it again, map its success
over the maze (paper Figure 6) or record its evaluation episodes' trajectories.

    run = load_run("runs/u")                       # config, env, trainer, seed-batched state
    jax.jit(jax.vmap(run.trainer.evaluate))(run.state)
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from beag_jax import checkpoint
from beag_jax.config import TrainConfig
from beag_jax.run import check_distance_fn, config_from_dict, graph_snapshots, make_env, seed_keys
from beag_jax.train import Trainer, TrainState, make_train


@dataclasses.dataclass(frozen=True)
class SavedRun:
    """A run directory's last checkpoint: every seed's training state (leading axis = seeds,
    in the order of `seeds`) with the config, env and trainer that made it. In a run of
    `beag sweep` the rows are traced combinations x seeds; `state.hparams` says which row has
    which tau_n, tau_t and reach radius."""

    config: TrainConfig
    env: object
    trainer: Trainer
    state: TrainState  # state.buffer is None unless loaded with replay=True
    seeds: list[int]

    @property
    def epoch(self) -> int:
        return int(self.state.epoch[0])

    @property
    def env_steps(self) -> int:
        """Env steps per seed, warm-up included."""
        return int(self.state.env_steps[0])


def _saved_config(run_dir: str) -> TrainConfig:
    if not os.path.exists(os.path.join(run_dir, "config.json")):
        raise ValueError(f"run_dir={run_dir!r}: no config.json there (not a run directory)")
    with open(os.path.join(run_dir, "config.json")) as f:
        return config_from_dict(json.load(f)["config"])


def load_run(run_dir: str, make_distance_fn=None, replay: bool = False) -> SavedRun:
    """The last checkpoint of `run_dir` (`beag train --out`, `train_run`, or a multi-process
    sweep's directory, its processes' seeds joined). A run trained with a swapped distance
    (`make_train`'s `make_distance_fn`) needs it again.

    Evaluating, planning and reading the graph or the agent need no replay, so by default the
    replay buffers are not read (`state.buffer` is None): they are most of a checkpoint (410
    MB of an AntMaze seed's 418 MB at the paper preset), which a many-seed sweep would
    otherwise hold in host memory at once. `replay=True` restores them too, as training on
    from the state (`trainer.epoch`) needs."""
    if not isinstance(replay, bool):
        raise TypeError(f"replay={replay!r}; must be True or False")
    check_distance_fn(run_dir, make_distance_fn, "load")
    return _load_run(run_dir, make_distance_fn, *_saved_env(run_dir), replay=replay)


def _saved_env(run_dir: str):
    """(config, env) of a run directory: what input is checked against before restoring."""
    cfg = _saved_config(run_dir)
    return cfg, make_env(cfg)


def _load_run(run_dir: str, make_distance_fn, cfg: TrainConfig, env,
              replay: bool = False) -> SavedRun:
    trainer = make_train(cfg, env, make_distance_fn)
    states, seeds = [], []
    for d in _process_dirs(run_dir):
        meta = json.load(open(os.path.join(d, "config.json")))
        states.append(_restore(d, trainer, meta, replay))
        seeds += meta["seeds"]
    state = states[0] if len(states) == 1 else jax.tree.map(
        lambda *xs: jnp.concatenate(xs), *states)
    return SavedRun(cfg, env, trainer, state, seeds)


def check_goals(env, goals) -> np.ndarray:
    """Goals a user asked for, as (G, K) float32; refused by value when one has the wrong size,
    lies outside the goal box or in a wall (`env.free_space`)."""
    wants = f"{env.name} wants one {env.goal_size}-D point per goal, at least one goal"
    try:
        points = np.asarray(goals, np.float32)
    except ValueError:  # ragged
        raise ValueError(f"goals={goals!r}; {wants}") from None
    if points.ndim != 2 or points.shape[1] != env.goal_size or not len(points):
        raise ValueError(f"goals={goals!r}; {wants}")
    goals = points
    lo, hi = np.asarray(env.goal_low), np.asarray(env.goal_high)
    free = np.asarray(env.free_space(goals))
    for g, ok in zip(goals, free, strict=True):
        if not (np.all(np.isfinite(g)) and np.all(g >= lo) and np.all(g <= hi)):
            raise ValueError(f"goal {g.tolist()}: outside {env.name}'s goal box "
                             f"[{lo.tolist()}, {hi.tolist()}]")
        if not ok:
            raise ValueError(f"goal {g.tolist()}: inside a wall of {env.name}")
    return goals


def goal_label(goal) -> str:
    """The name of a goal in metrics: `goal(16,0)`."""
    return "goal(" + ",".join(f"{float(x):g}" for x in goal) + ")"


def _episode_goals(run: SavedRun, goals: np.ndarray | None):
    """Each evaluation episode's goal for one seed's state: the in-loop evaluation's, or
    `eval_episodes` episodes toward each of `goals`."""
    if goals is None:
        return run.trainer.evaluation_goals
    per_episode = jnp.repeat(jnp.asarray(goals), run.config.eval_episodes, axis=0)
    return lambda ts: per_episode


def evaluate_run(run_dir: str, make_distance_fn=None,
                 goals=None) -> dict[int, dict[str, float]]:
    """{seed: metrics} of the in-loop evaluation run again on the last checkpoint; with
    `goals` (G, K), `eval_episodes` episodes toward each of them instead, their metrics named
    by goal (`goal(16,0)/success`, `/success_strict`, `/final_dist`)."""
    check_distance_fn(run_dir, make_distance_fn, "evaluate")
    if goals is None:
        run = _load_run(run_dir, make_distance_fn, *_saved_env(run_dir))
        metrics = jax.device_get(jax.jit(jax.vmap(run.trainer.evaluate))(run.state))
        return {seed: {k: float(v[i]) for k, v in metrics.items()}
                for i, seed in enumerate(run.seeds)}
    cfg, env = _saved_env(run_dir)
    goals = check_goals(env, goals)  # before restoring or compiling
    run = _load_run(run_dir, make_distance_fn, cfg, env)
    episode_goals = _episode_goals(run, goals)
    out = jax.device_get(jax.jit(jax.vmap(
        lambda ts: run.trainer.evaluate_goals(ts, episode_goals(ts))))(run.state))
    per_goal = {k: np.asarray(out[k], np.float64).reshape(len(run.seeds), len(goals), -1)
                .mean(-1) for k in ("success", "success_strict", "final_dist")}
    return {seed: {f"{goal_label(g)}/{k}": float(v[i, j]) for j, g in enumerate(goals)
                   for k, v in per_goal.items()} for i, seed in enumerate(run.seeds)}


def coverage_run(run_dir: str, tile: float | None = None, goals_per_tile: int = 10,
                 make_distance_fn=None, seed: int = 0) -> list[str]:
    """Success per tile of the maze (paper Figure 6, `beag_jax.coverage`) from the run's last
    checkpoint, every seed; `tile` None = the grid's delta0. Writes coverage.json and
    coverage.png into `run_dir` and returns their paths."""
    from beag_jax import coverage as C

    check_distance_fn(run_dir, make_distance_fn, "map")
    cfg, env = _saved_env(run_dir)
    tile = cfg.graph.delta0 if tile is None else float(tile)
    tiles = C.make_tiles(env, tile, goals_per_tile, seed)  # refuses bad input first
    run = _load_run(run_dir, make_distance_fn, cfg, env)
    result = C.coverage(run.trainer, run.state, tiles)
    return C.write_coverage(run_dir, run.env, tiles, result, run.seeds, run.epoch,
                            run.env_steps, tile)


def trajectories_run(run_dir: str, make_distance_fn=None, goals=None) -> list[str]:
    """The in-loop evaluation's episodes on the last checkpoint (or, with `goals` (G, K),
    `eval_episodes` toward each), recorded: phi(s) at every step and the waypoint each step
    chased, per seed and episode, with each seed's graph. Writes trajectories.npz and
    trajectories.png into `run_dir` and returns their paths."""
    check_distance_fn(run_dir, make_distance_fn, "record")
    cfg, env = _saved_env(run_dir)
    if goals is not None:
        goals = check_goals(env, goals)
    run = _load_run(run_dir, make_distance_fn, cfg, env)
    episode_goals = _episode_goals(run, goals)

    def episodes(ts):
        goals = episode_goals(ts)
        return {**run.trainer.evaluate_goals(ts, goals, trajectory=True), "goal": goals}

    out = jax.device_get(jax.jit(jax.vmap(episodes))(run.state))
    graphs = graph_snapshots(run.state)
    path = os.path.join(run_dir, "trajectories.npz")
    np.savez_compressed(
        path, seeds=np.asarray(run.seeds), epoch=run.epoch, env_steps=run.env_steps,
        env=run.env.name, success_threshold=run.env.eval_success_threshold,
        **{k: out[k] for k in ("trajectory", "target", "goal", "success", "final_dist")},
        **{f"graph_{k}": v for k, v in graphs.items()})
    from beag_jax.plots import trajectories_figure

    layout = getattr(run.env, "layout", None)
    return [path, trajectories_figure(run_dir, getattr(layout, "walls_array", None))]


def _process_dirs(run_dir: str) -> list[str]:
    """The directories holding a run's checkpoints: one, or one per sweep process."""
    sweep = os.path.join(run_dir, "sweep.json")
    if not os.path.exists(sweep):
        return [run_dir]
    from beag_jax.distributed import process_dir

    return [process_dir(run_dir, p) for p in range(json.load(open(sweep))["num_processes"])]


def _restore(run_dir: str, trainer, meta: dict, replay: bool):
    """The seeds' training state from the last checkpoint of `run_dir` (without the replay
    buffers unless `replay`)."""
    template = jax.eval_shape(jax.vmap(trainer.init), seed_keys(meta["base_seed"], meta["seeds"]))
    if not replay:
        template = template.replace(buffer=None)
    # (the restored state carries each row's own traced hparams)
    mgr = checkpoint.manager(os.path.join(run_dir, "checkpoints"))
    state, _ = checkpoint.restore(mgr, checkpoint.blank_target(template))
    if state is None:
        raise ValueError(f"no checkpoint in {run_dir}/checkpoints")
    return state
