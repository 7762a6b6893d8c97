"""TD3-style losses of the released low-level learner (beag_official_code.md Section 3.3).

The reward is Eq. 1's sparse -1[||phi(s') - g|| > delta_r]; Q comes from the critic's distance
head (networks.q_from_distance); every transition bootstraps (time-limit-only episodes).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from beag_jax.networks import Networks, q_from_distance


class Transition(NamedTuple):
    obs: jax.Array  # (B, obs) s_t
    action: jax.Array  # (B, A) a_t
    next_obs: jax.Array  # (B, obs) s_{t+1}
    goal: jax.Array  # (B, K) g (relabelled or chased)
    reward: jax.Array  # (B,) Eq. 1


def critic_loss(
    critic_params,
    target_actor_params,
    target_critic_params,
    batch: Transition,
    key: jax.Array,
    nets: Networks,
    gamma: float,
    clip_return: float,
    target_noise: float,
):
    """Twin TD loss: y = clip(r + gamma * min_i Q_i'(s', g, pi'(s', g) + eps), -clip_return, 0),
    L = sum_i mean (Q_i(s, g, a) - y)^2, eps ~ N(0, target_noise^2) in action units (released:
    0.05, not clipped). One noise draw is shared by both critics."""
    next_a = nets.actor_apply(target_actor_params, batch.next_obs, batch.goal)
    next_a = next_a + target_noise * jax.random.normal(key, next_a.shape)
    next_q = q_from_distance(
        nets.critic_apply(target_critic_params, batch.next_obs, batch.goal, next_a), gamma
    )
    y = batch.reward + gamma * jnp.min(next_q, axis=-1)
    y = jax.lax.stop_gradient(jnp.clip(y, -clip_return, 0.0))
    d = nets.critic_apply(critic_params, batch.obs, batch.goal, batch.action)
    q = q_from_distance(d, gamma)
    per_critic = jnp.mean((q - y[:, None]) ** 2, axis=0)
    loss = jnp.sum(per_critic)
    return loss, {"critic/loss_q1": per_critic[0], "critic/loss_q2": per_critic[1],
                  "critic/q_target": jnp.mean(y), "critic/q": jnp.mean(q)}


def actor_loss(
    actor_params, critic_params, batch: Transition, nets: Networks, gamma: float,
    action_l2: float, action_max: float,
):
    """L_pi = -mean Q_1(s, g, pi(s, g)) + action_l2 * mean (pi(s, g) / a_max)^2."""
    a = nets.actor_apply(actor_params, batch.obs, batch.goal)
    q1 = q_from_distance(nets.critic1_apply(critic_params, batch.obs, batch.goal, a), gamma)
    l2 = jnp.mean((a / action_max) ** 2)
    loss = -jnp.mean(q1) + action_l2 * l2
    return loss, {"actor/loss": loss, "actor/action_l2": l2, "actor/q_pi": jnp.mean(q1)}
