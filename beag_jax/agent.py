"""The goal-conditioned TD3 agent: state, one pure update, exploration and the planner's distances.

`make_agent(cfg, env)` returns an `Agent` of pure functions; `update(agent_state, batch, key)`
jits, vmaps over seeds and never leaves the device.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from beag_jax import losses
from beag_jax.networks import NetworkConfig, make_networks


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    networks: NetworkConfig = NetworkConfig()
    gamma: float = 0.99
    lr_actor: float = 1e-4
    lr_critic: float = 1e-3
    clip_return: float = 80.0
    """Critic targets are clipped to [-clip_return, 0]."""
    target_noise: float = 0.05
    """Target-policy noise std in action units (released: 0.05, unclipped)."""
    action_l2: float = 0.01
    actor_update_every: int = 2
    target_update_every: int = 10
    polyak: float = 0.995
    explore_noise: float = 0.1
    """Gaussian exploration std as a fraction of a_max."""
    random_action_prob: float = 0.2
    """Probability of replacing the whole action by a uniform one."""

    def validate(self) -> None:
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"agent.gamma={self.gamma}; must be in (0, 1)")
        for name in ("lr_actor", "lr_critic", "clip_return"):
            if not getattr(self, name) > 0:
                raise ValueError(f"agent.{name}={getattr(self, name)}; must be > 0")
        if not 0.0 <= self.polyak < 1.0:
            raise ValueError(f"agent.polyak={self.polyak}; must be in [0, 1)")
        if not 0.0 <= self.random_action_prob <= 1.0:
            raise ValueError(f"agent.random_action_prob={self.random_action_prob}; in [0, 1]")
        if self.actor_update_every < 1 or self.target_update_every < 1:
            raise ValueError("agent.actor_update_every and target_update_every must be >= 1")
        for name in ("target_noise", "action_l2", "explore_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"agent.{name}={getattr(self, name)}; must be >= 0")
        hidden = self.networks.hidden
        if not hidden or not all(isinstance(h, int) and h >= 1 for h in hidden):
            raise ValueError(f"agent.networks.hidden={hidden!r}; must be one or more layer "
                             "widths, each an int >= 1")
        if self.networks.compute_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"agent.networks.compute_dtype={self.networks.compute_dtype!r}; "
                             "allowed: float32, bfloat16")


@struct.dataclass
class AgentState:
    actor: dict  # actor params
    critic: dict  # twin critic params (leading ensemble axis 2)
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    steps: jax.Array  # () int32, gradient steps taken


def keep_if(ok: jax.Array, new, old):
    """`new` where `ok`, else `old` (leafwise)."""
    return jax.tree.map(lambda n, o: jnp.where(ok, n, o), new, old)


class Agent(NamedTuple):
    init: Callable[[jax.Array], AgentState]
    update: Callable  # (AgentState, Transition, key) -> (AgentState, metrics)
    act: Callable  # (params, obs, goal, key, explore: bool) -> action
    distance: Callable  # (AgentState, obs, goal) -> d(s, g) (Eq. 2), >= 0
    nets: object


def make_agent(cfg: AgentConfig, env) -> Agent:
    cfg.validate()
    a_max = float(env.action_max)
    nets = make_networks(
        cfg.networks, env.observation_size, env.goal_size, env.action_size, a_max,
        env.achieved_goal,
    )
    actor_opt = optax.adam(cfg.lr_actor)
    critic_opt = optax.adam(cfg.lr_critic)

    def init(key):
        key_a, key_c = jax.random.split(key)
        actor = nets.actor_init(key_a)
        critic = nets.critic_init(key_c)
        return AgentState(
            actor=actor, critic=critic, target_actor=actor, target_critic=critic,
            actor_opt=actor_opt.init(actor), critic_opt=critic_opt.init(critic),
            steps=jnp.zeros((), jnp.int32),
        )

    def update(state: AgentState, batch: losses.Transition, key: jax.Array,
               update_actor: bool | None = None, update_target: bool | None = None,
               guard: bool = True):
        """One TD3 step. `update_actor`: None = the delayed rule on the step count (the actor
        grads are computed every step and applied every `actor_update_every`-th, because under
        vmap the count is traced); a static True/False is decided at trace time, so False
        skips the actor's forward and backward passes entirely (see train.run_updates).
        `update_target` likewise for the Polyak step (None = every `target_update_every`-th
        step by the count; False skips it).
        `guard`: a non-finite loss leaves the state as it was. A caller that runs many updates
        in a row may pass False and guard the whole run once (train.run_updates does: under
        vmap the guard is a select over every leaf of the state, a kernel per leaf on a GPU)."""
        (c_loss, c_metrics), c_grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
            state.critic, state.target_actor, state.target_critic, batch, key, nets,
            cfg.gamma, cfg.clip_return, cfg.target_noise,
        )
        c_updates, critic_opt_state = critic_opt.update(c_grads, state.critic_opt)
        critic = optax.apply_updates(state.critic, c_updates)

        if update_actor is False:
            actor, actor_opt_state, a_loss, a_metrics = state.actor, state.actor_opt, 0.0, {}
        else:
            # Delayed actor update (every `actor_update_every` steps), on the same batch.
            (a_loss, a_metrics), a_grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
                state.actor, critic, batch, nets, cfg.gamma, cfg.action_l2, a_max
            )
            a_updates, actor_opt_state = actor_opt.update(a_grads, state.actor_opt)
            actor = optax.apply_updates(state.actor, a_updates)
            if update_actor is None:
                do_actor = (state.steps % cfg.actor_update_every) == 0
                pick = lambda new, old: jax.tree.map(  # noqa: E731
                    lambda n, o: jnp.where(do_actor, n, o), new, old
                )
                actor = pick(actor, state.actor)
                actor_opt_state = pick(actor_opt_state, state.actor_opt)

        steps = state.steps + 1
        target_actor, target_critic = state.target_actor, state.target_critic
        if update_target is not False:
            if update_target is None:
                tau = jnp.where(steps % cfg.target_update_every == 0, 1.0 - cfg.polyak, 0.0)
            else:
                tau = 1.0 - cfg.polyak
            soft = lambda t, s: jax.tree.map(lambda a, b: a + tau * (b - a), t, s)  # noqa: E731
            target_actor, target_critic = soft(target_actor, actor), soft(target_critic, critic)
        new = AgentState(
            actor=actor, critic=critic, target_actor=target_actor, target_critic=target_critic,
            actor_opt=actor_opt_state, critic_opt=critic_opt_state, steps=steps,
        )
        metrics = {**c_metrics, **a_metrics}
        finite = jnp.isfinite(c_loss) & jnp.isfinite(a_loss)
        metrics["train/nonfinite"] = (~finite).astype(jnp.float32)
        if guard:  # a non-finite loss never reaches the parameters: keep the old state
            new = keep_if(finite, new, state)
        return new, metrics

    def act(actor_params, obs, goal, key, explore):
        a = nets.actor_apply(actor_params, obs, goal)
        if not explore:
            return a
        key_n, key_r, key_u = jax.random.split(key, 3)
        a = a + cfg.explore_noise * a_max * jax.random.normal(key_n, a.shape)
        a = jnp.clip(a, -a_max, a_max)
        rand = jax.random.uniform(key_u, a.shape, minval=-a_max, maxval=a_max)
        use_rand = jax.random.uniform(key_r, a.shape[:-1] + (1,)) < cfg.random_action_prob
        return jnp.where(use_rand, rand, a)

    def distance(state: AgentState, obs, goal):
        """Eq. 2 through the distance head: max(0, min_i d_i(s, g, pi(s, g)))."""
        a = nets.actor_apply(state.actor, obs, goal)
        d = nets.critic_apply(state.critic, obs, goal, a)
        return jnp.maximum(jnp.min(d, axis=-1), 0.0)

    return Agent(init, update, act, distance, nets)
