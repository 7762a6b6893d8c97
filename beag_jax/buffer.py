"""On-device episodic replay with hindsight relabelling (paper Algorithm 2, released LowReplay).

All `num_envs` environments of a seed run synchronous T-step episodes. Each owns one episode
slot while its episode is being written; a step writes one row per env (`add_step`, donated by
the jitted caller, so no full-buffer copy). When the episodes end, `end_episodes` moves the ring
pointer on: the buffer is FIFO over whole episodes once full (the released code overwrote random
episodes; FIFO keeps the newest data and is deterministic). As released, only finished
episodes are sampled; `sample_running` adds the steps written so far of the episodes being
written (see `BufferConfig.sample_running`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from beag_jax.losses import Transition


@dataclasses.dataclass(frozen=True)
class BufferConfig:
    capacity_episodes: int = 4166
    """Episode slots (released: 2.5M transitions / T). Must be >= 2 x num_envs."""
    her_future_p: float = 0.8
    """Probability of relabelling the goal with a future achieved goal."""
    her_max_offset: int = 150
    """h_max: the relabelled goal lies 1 .. min(T - t, h_max) steps ahead."""
    sample_running: bool = False
    """Also sample the episodes being written: their steps so far, with HER's future goals
    capped at the latest step written. The released code stores an episode when it ends, so
    with one env a batch misses at most the current episode; with E envs per seed it misses
    the E episodes of the current round, i.e. every update of a round learns only from earlier
    rounds. False = released (finished episodes only). On the point maze it did not speed
    learning at 16 or 64 envs (README, sweep `sample_running_point_maze_u`)."""

    def validate(self, num_envs: int, horizon: int | None = None) -> None:
        if self.capacity_episodes < 2 * num_envs:
            raise ValueError(
                f"buffer.capacity_episodes={self.capacity_episodes}; must be >= 2 x num_envs "
                f"= {2 * num_envs}"
            )
        # Transitions are counted in int32 (`_draw_with_running`).
        if horizon is not None and self.capacity_episodes * (horizon + 1) >= 2**31:
            raise ValueError(
                f"buffer.capacity_episodes={self.capacity_episodes} episodes of T + 1 = "
                f"{horizon + 1} steps: must stay below 2^31 stored steps"
            )
        if not 0.0 <= self.her_future_p <= 1.0:
            raise ValueError(f"buffer.her_future_p={self.her_future_p}; must be in [0, 1]")
        if self.her_max_offset < 1:
            raise ValueError(f"buffer.her_max_offset={self.her_max_offset}; must be >= 1")


@struct.dataclass
class BufferState:
    obs: jax.Array  # (C, T + 1, obs) float32
    achieved: jax.Array  # (C, T + 1, K) float32, phi(s_t)
    goal: jax.Array  # (C, T, K) float32, the goal (waypoint) actually chased at step t
    action: jax.Array  # (C, T, A) float32
    slots: jax.Array  # (E,) int32, the slot each env is writing
    ptr: jax.Array  # () int32, first slot of the episodes being written
    num_finished: jax.Array  # () int32, finished episodes stored (<= C - E)


def init_buffer(cfg: BufferConfig, num_envs: int, horizon: int, obs_size: int, goal_size: int,
                action_size: int) -> BufferState:
    cfg.validate(num_envs, horizon)
    c, t = cfg.capacity_episodes, horizon
    return BufferState(
        obs=jnp.zeros((c, t + 1, obs_size), jnp.float32),
        achieved=jnp.zeros((c, t + 1, goal_size), jnp.float32),
        goal=jnp.zeros((c, t, goal_size), jnp.float32),
        action=jnp.zeros((c, t, action_size), jnp.float32),
        slots=jnp.arange(num_envs, dtype=jnp.int32),
        ptr=jnp.zeros((), jnp.int32),
        num_finished=jnp.zeros((), jnp.int32),
    )


def add_first(buf: BufferState, obs: jax.Array, achieved: jax.Array) -> BufferState:
    """Row t = 0 of the episodes being written: (E, obs), (E, K)."""
    return buf.replace(obs=buf.obs.at[buf.slots, 0].set(obs),
                       achieved=buf.achieved.at[buf.slots, 0].set(achieved))


def add_step(buf: BufferState, t: jax.Array, action, goal, next_obs, next_achieved):
    """Step t of every env: a_t, the chased goal g_t, s_{t+1}, phi(s_{t+1}); each (E, .)."""
    s = buf.slots
    return buf.replace(
        action=buf.action.at[s, t].set(action),
        goal=buf.goal.at[s, t].set(goal),
        obs=buf.obs.at[s, t + 1].set(next_obs),
        achieved=buf.achieved.at[s, t + 1].set(next_achieved),
    )


def end_episodes(buf: BufferState) -> BufferState:
    c = buf.obs.shape[0]
    e = buf.slots.shape[0]
    ptr = (buf.ptr + e) % c
    return buf.replace(
        ptr=ptr,
        slots=(ptr + jnp.arange(e, dtype=jnp.int32)) % c,
        num_finished=jnp.minimum(buf.num_finished + e, c - e),
    )


def sample(cfg: BufferConfig, buf: BufferState, key: jax.Array, batch_size: int,
           reward_threshold: float, written: jax.Array | int = 0) -> Transition:
    """Algorithm 2: a stored transition (episode, t) uniformly; with prob. her_future_p the goal
    becomes phi(s_{t+1+k}), k ~ floor(U * min(L - t, h_max)) for an episode of L steps; reward
    -1[||phi(s_{t+1}) - g|| > delta_r]. Finished episodes have L = T. Under
    `cfg.sample_running`, the episodes being written join them with L = `written` (the steps
    they hold so far, the same for every env). Call only when some transition is stored."""
    c, t_len = buf.goal.shape[:2]
    key_e, key_t, key_h, key_k = jax.random.split(key, 4)
    if cfg.sample_running:
        ep, t, length = _draw_with_running(buf, key_e, batch_size, written)
    else:  # finished episodes only, each of T steps: episode, then t, uniform
        back = jax.random.randint(key_e, (batch_size,), 0, jnp.maximum(buf.num_finished, 1))
        ep = (buf.ptr - 1 - back) % c  # newest finished episodes sit just before ptr
        t = jax.random.randint(key_t, (batch_size,), 0, t_len)
        length = t_len
    horizon = jnp.minimum(length - t, cfg.her_max_offset)
    k = jnp.floor(jax.random.uniform(key_k, (batch_size,)) * horizon).astype(jnp.int32)
    future = jnp.minimum(t + 1 + k, length)
    relabel = jax.random.uniform(key_h, (batch_size,)) < cfg.her_future_p
    goal = jnp.where(relabel[:, None], buf.achieved[ep, future], buf.goal[ep, t])
    next_ach = buf.achieved[ep, t + 1]
    reward = -(jnp.linalg.norm(next_ach - goal, axis=-1) > reward_threshold).astype(jnp.float32)
    return Transition(buf.obs[ep, t], buf.action[ep, t], buf.obs[ep, t + 1], goal, reward)


def _draw_with_running(buf: BufferState, key: jax.Array, batch_size: int, written):
    """(episode slot, t, episode length) of `batch_size` transitions drawn uniformly from the
    finished episodes (T steps each) and the running ones (`written` steps each)."""
    c, t_len = buf.goal.shape[:2]
    e = buf.slots.shape[0]
    written = jnp.asarray(written, jnp.int32)
    finished = buf.num_finished * t_len
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(finished + e * written, 1))
    in_finished = idx < finished
    running = jnp.maximum(idx - finished, 0)
    per_env = jnp.maximum(written, 1)
    ep = jnp.where(in_finished, (buf.ptr - 1 - idx // t_len) % c, buf.slots[running // per_env])
    t = jnp.where(in_finished, idx % t_len, running % per_env)
    return ep, t, jnp.where(in_finished, t_len, written)
