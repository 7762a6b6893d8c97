"""A pure-jnp point mass in a maze layout: fast tests of everything above the physics.

Observation (4-D): position (x, y) and the last velocity. Action (2-D) in [-1, 1]: the velocity
in units per step, scaled by `speed`. A move that would enter a wall (grown by `radius`) is
resolved one axis at a time, going as far as it can (to 1/32 of the step), so the point slides
along walls, comes up to their faces and never enters one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import GoalEnv
from envs.layouts import LAYOUTS, Layout


class PointMaze(GoalEnv):
    def __init__(
        self,
        layout: str = "u",
        goal_setting: str = "fixed",
        eval_goals=((0.0, 16.0),),
        max_episode_steps: int = 100,
        speed: float = 1.0,
        radius: float = 0.25,
        reset_noise: float = 0.1,
        reward_threshold: float = 0.5,
        eval_success_threshold: float = 5.0,
    ):
        self._check_goal_setting(goal_setting)
        if layout not in LAYOUTS:
            raise ValueError(f"layout={layout!r}; allowed: {', '.join(sorted(LAYOUTS))}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps={max_episode_steps}; must be >= 1")
        self.layout: Layout = LAYOUTS[layout]
        self.name = f"point-maze-{layout}"
        self.goal_setting = goal_setting
        self.eval_goals = np.asarray(eval_goals, np.float32).reshape(-1, 2)
        self.max_episode_steps = int(max_episode_steps)
        self.goal_size = 2
        self.goal_low = np.asarray(self.layout.goal_low, np.float32)
        self.goal_high = np.asarray(self.layout.goal_high, np.float32)
        self.reward_threshold = reward_threshold
        self.eval_success_threshold = eval_success_threshold
        self.speed = speed
        self.radius = radius
        self.reset_noise = reset_noise

    @property
    def observation_size(self) -> int:
        return 4

    @property
    def action_size(self) -> int:
        return 2

    @property
    def action_max(self) -> float:
        return 1.0

    @property
    def backend(self) -> str:
        return "jnp"

    def achieved_goal(self, obs):
        return obs[..., :2]

    def free_space(self, points, margin: float = 0.0):
        return self.layout.free_space(points, margin=margin, xp=jnp)

    def reset_with_goal(self, key, goal):
        start = jnp.asarray(self.layout.start, jnp.float32)
        pos = start + jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0) * self.reset_noise
        obs = jnp.concatenate([pos, jnp.zeros(2)])
        return self._new_state(pos, obs, jnp.asarray(goal, jnp.float32))

    def step(self, state, action):
        pos = state.pipeline_state
        vel = jnp.clip(action, -1.0, 1.0) * self.speed
        fractions = jnp.array([1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.0])
        new_pos = pos
        for axis in (0, 1):
            tries = jnp.broadcast_to(new_pos, (fractions.shape[0], 2))
            tries = tries.at[:, axis].add(fractions * vel[axis])
            ok = self.free_space(tries, margin=self.radius)
            new_pos = tries[jnp.argmax(ok)]  # the longest free move; fraction 0 always is
        obs = jnp.concatenate([new_pos, new_pos - state.pipeline_state])
        return self._finish_step(state, new_pos, obs)
