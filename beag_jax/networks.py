"""Goal-conditioned actor and twin distance critics (DHRL/BEAG low level, flax linen).

The actor sees [obs, g - phi(obs)] (relative goal, the released AntMaze setting) or [obs, g];
the critics see [obs, g, a / a_max] with the absolute goal. A critic's head is a distance d, and
Q = -(1 - gamma^d) / (1 - gamma) (the distance parameterisation behind Eq. 2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    dtype: str = "float32"  # compute dtype; parameters and the output stay float32

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.relu(nn.Dense(h, dtype=self.dtype)(x))
        return nn.Dense(self.out, dtype=self.dtype)(x).astype(jnp.float32)


class TwinCritic(nn.Module):
    """Two independent distance heads evaluated as one batched ensemble: (..., 2)."""

    # flax's name for the vmapped MLP: params["params"][TWINS] holds both twins' layers
    # stacked on a leading axis of 2.
    TWINS = "VmapMLP_0"

    hidden: Sequence[int]
    dtype: str = "float32"

    @nn.compact
    def __call__(self, x):
        ens = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=2,
        )(self.hidden, 1, self.dtype)
        return ens(x)[..., 0, :]


def q_from_distance(d: jax.Array, gamma: float) -> jax.Array:
    """Q = -(1 - gamma^d) / (1 - gamma)."""
    return -(1.0 - jnp.exp(d * jnp.log(gamma))) / (1.0 - gamma)


def distance_from_q(q: jax.Array, gamma: float) -> jax.Array:
    """Eq. 2: d = log_gamma(1 + (1 - gamma) Q), for Q in (-1 / (1 - gamma), 0]."""
    return jnp.log1p((1.0 - gamma) * q) / jnp.log(gamma)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of actor and critics (released: 3 x 256 ReLU)."""
    relative_goal: bool = True
    """Actor input g - phi(s) (released AntMaze) instead of g (released Reacher)."""
    compute_dtype: str = "float32"
    """Matmul dtype of actor and critics: 'float32' or 'bfloat16' (parameters, losses and
    optimiser stay float32; benchmarks/bench_update.py --dtype measures the speed)."""


class Networks(NamedTuple):
    actor_init: Callable
    actor_apply: Callable  # (params, obs, goal) -> action in [-a_max, a_max]
    critic_init: Callable
    critic_apply: Callable  # (params, obs, goal, action) -> (..., 2) distances
    critic1_apply: Callable  # (params, obs, goal, action) -> (...,) the first twin's distance


def make_networks(
    cfg: NetworkConfig,
    obs_size: int,
    goal_size: int,
    action_size: int,
    action_max: float,
    achieved_goal: Callable[[jax.Array], jax.Array],
) -> Networks:
    actor = MLP(cfg.hidden, action_size, cfg.compute_dtype)
    critic = TwinCritic(cfg.hidden, cfg.compute_dtype)
    twin = MLP(cfg.hidden, 1, cfg.compute_dtype)

    def actor_input(obs, goal):
        g = goal - achieved_goal(obs) if cfg.relative_goal else goal
        return jnp.concatenate([obs, g], -1)

    def actor_apply(params, obs, goal):
        return action_max * jnp.tanh(actor.apply(params, actor_input(obs, goal)))

    def critic_input(obs, goal, action):
        return jnp.concatenate([obs, goal, action / action_max], -1)

    def critic_apply(params, obs, goal, action):
        return critic.apply(params, critic_input(obs, goal, action))

    def critic1_apply(params, obs, goal, action):
        # TD3's actor loss reads Q_1 only: evaluating the twins as one ensemble there would
        # run (and back-propagate through) the second twin for a zero cotangent.
        first = jax.tree.map(lambda p: p[0], params["params"][TwinCritic.TWINS])
        return twin.apply({"params": first}, critic_input(obs, goal, action))[..., 0]

    def actor_init(key):
        return actor.init(key, jnp.zeros((1, obs_size + goal_size)))

    def critic_init(key):
        return critic.init(key, jnp.zeros((1, obs_size + goal_size + action_size)))

    return Networks(actor_init, actor_apply, critic_init, critic_apply, critic1_apply)
