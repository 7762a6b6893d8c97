"""Goal-conditioned environment base on brax's Env/State API.

Every environment keeps the goal out of `state.obs`: `state.info["achieved_goal"]` is phi(s),
`state.info["goal"]` the desired goal g, and `achieved_goal(obs)` recomputes phi from an
observation alone (used by hindsight relabelling). Episodes have a fixed length; `state.done`
turns 1 at `max_episode_steps` and the caller resets (BEAG's loop runs every episode for exactly
T steps, as the released code does).
"""

from __future__ import annotations

import abc

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

GOAL_SETTINGS = ("fixed", "random")
INTEGRATORS = ("RK4", "Euler", "implicitfast")
"""MuJoCo integrators the MJX models accept (RK4 is the released one)."""


def check_max_geom_pairs(max_geom_pairs, none_means: str = "every pair") -> None:
    """None or an int >= 1: MJX keeps the nearest k pairs per geom-type pair, and k = 0 would
    drop every wall contact, switching the walls off without an error (the traps in
    mjx_notes.md). `none_means` says what None does where it is checked."""
    if max_geom_pairs is None:
        return
    if isinstance(max_geom_pairs, bool) or not isinstance(max_geom_pairs, int | np.integer) \
            or max_geom_pairs < 1:
        raise ValueError(f"max_geom_pairs={max_geom_pairs!r}; allowed: an int >= 1 (the wall "
                         f"pairs MJX keeps per geom-type pair, default 8) or None ({none_means})")


def batched_like(tree, like: jax.Array):
    """`tree`, unchanged in value, made batched wherever `like` is (under `vmap`).

    A loop's batching rule batches its body again each time a carry leaf that went in
    unbatched (zeros, a constant) comes out batched, and loops inside the body repeat theirs on
    every such pass, so carries that start partly unbatched multiply the tracing of a scan
    over an MJX step several times. Entering the loop with every leaf batched makes it one
    pass. (A select of a leaf with itself: XLA folds it away.)"""
    if jnp.issubdtype(like.dtype, jax.dtypes.prng_key):
        like = jax.random.key_data(like)
    same = jnp.ravel(like)[0] == 0  # any predicate computed from `like`: batched as it is

    def batch(x):
        return jax.lax.select(jnp.broadcast_to(same, x.shape), x, x)

    return jax.tree.map(batch, tree)


class GoalEnv(Env, abc.ABC):
    """Fields every BEAG environment exposes. Subclasses set them in __init__."""

    name: str
    goal_size: int
    max_episode_steps: int
    goal_low: np.ndarray  # (K,) the goal-space box L used to build the grid
    goal_high: np.ndarray  # (K,) the box U
    reward_threshold: float
    """delta_r of Eq. 1: the sparse reward is -1[||phi(s') - g|| > delta_r]."""
    eval_success_threshold: float
    """The released evaluation rule: an episode succeeds if ||phi(s_T) - g|| <= this at the end."""
    goal_setting: str
    eval_goals: np.ndarray  # (G, K); the fixed goal(s); one is drawn per episode if G > 1
    goal_is_obs_prefix: bool = True
    """phi(s) = obs[:K] (ant, point). False for Reacher, where phi is forward kinematics."""

    def physics_settings(self) -> dict:
        """The constructor keywords that set this env's physics and that a `TrainConfig` can
        set too (`TrainConfig.env_kwargs`), as the env was built. `TrainConfig.validate`
        refuses an env whose values differ from the config's, so that a run's config.json
        describes the physics it trained on. (Episode length and goal setting are the
        trainer's: it runs `cfg.horizon(env)` steps and draws goals itself.)"""
        return {}

    def _check_goal_setting(self, goal_setting: str) -> None:
        if goal_setting not in GOAL_SETTINGS:
            raise ValueError(f"goal_setting={goal_setting!r}; allowed: {', '.join(GOAL_SETTINGS)}")

    @staticmethod
    def _check_integrator(integrator: str) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator={integrator!r}; allowed: {', '.join(INTEGRATORS)}")

    @abc.abstractmethod
    def achieved_goal(self, obs: jax.Array) -> jax.Array:
        """phi(s): (..., obs_size) -> (..., goal_size)."""

    @abc.abstractmethod
    def free_space(self, points: jax.Array) -> jax.Array:
        """(..., K) goal points -> (...,) bool: reachable region (outside every wall)."""

    def upright(self, obs: jax.Array) -> jax.Array:
        """(..., obs_size) -> (...,) bool: the robot stands so that it can move on. Always True
        here, for robots that cannot fall over (the point mass, the fixed-base reacher)."""
        return jnp.ones(obs.shape[:-1], bool)

    @abc.abstractmethod
    def reset_with_goal(self, key: jax.Array, goal: jax.Array) -> State:
        """Reset the robot and chase `goal` (K,) this episode.

        For the MJX envs, `pipeline_state` after a reset holds the start state (qpos, qvel)
        but not what forward dynamics derives from it (body poses, contacts): the next step
        starts with that forward pass anyway, so a reset skips it, and every compiled reset
        site (the trainer has four) saves a copy of forward dynamics (docs/environments.md,
        "Compile time").
        Call `mjx.forward(env.mjx_model, data)` to read those quantities at a reset.
        """

    def fixed_goal(self, key: jax.Array) -> jax.Array:
        """The evaluation goal (one of `eval_goals`, uniformly, if there are several)."""
        goals = jnp.asarray(self.eval_goals, jnp.float32)
        return goals[jax.random.randint(key, (), 0, goals.shape[0])]

    def sample_goal(self, key: jax.Array, num_candidates: int = 64) -> jax.Array:
        """A goal uniform over the free goal space (rejection sampling on `free_space`)."""
        lo = jnp.asarray(self.goal_low, jnp.float32)
        hi = jnp.asarray(self.goal_high, jnp.float32)
        key_c, key_f = jax.random.split(key)
        cand = jax.random.uniform(key_c, (num_candidates, self.goal_size), minval=lo, maxval=hi)
        ok = self.free_space(cand)
        # The fallback (all candidates in walls, probability < 1e-20 for these mazes) is the
        # always-free evaluation goal, never a point inside a wall.
        return jnp.where(jnp.any(ok), cand[jnp.argmax(ok)], self.fixed_goal(key_f))

    def reset(self, rng: jax.Array) -> State:
        key_goal, key_reset = jax.random.split(rng)
        if self.goal_setting == "fixed":
            goal = self.fixed_goal(key_goal)
        else:
            goal = self.sample_goal(key_goal)
        return self.reset_with_goal(key_reset, goal)

    def goal_distance(self, achieved: jax.Array, goal: jax.Array) -> jax.Array:
        return jnp.linalg.norm(achieved - goal, axis=-1)

    def _goal_info(self, obs: jax.Array, goal: jax.Array, steps: jax.Array) -> dict:
        return {"achieved_goal": self.achieved_goal(obs), "goal": goal, "steps": steps}

    def _finish_step(self, state: State, pipeline_state, obs: jax.Array) -> State:
        steps = state.info["steps"] + 1
        info = {**state.info, **self._goal_info(obs, state.info["goal"], steps)}
        dist = self.goal_distance(info["achieved_goal"], info["goal"])
        reward = -(dist > self.reward_threshold).astype(jnp.float32)
        done = (steps >= self.max_episode_steps).astype(jnp.float32)
        return state.replace(
            pipeline_state=pipeline_state, obs=obs, reward=reward, done=done, info=info
        )

    def _new_state(self, pipeline_state, obs: jax.Array, goal: jax.Array) -> State:
        info = self._goal_info(obs, goal, jnp.zeros((), jnp.int32))
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state, obs, zero, zero, {}, info)
