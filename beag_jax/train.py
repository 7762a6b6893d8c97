"""BEAG's training loop (paper Algorithm 1) as one jittable program per seed.

`make_train(cfg, env)` returns a `Trainer` of pure functions:

- `init(key) -> TrainState`: agent, replay, grid graph (Algorithm 4) and `warmup_episodes` of
  uniform random actions (no learning, as released; `warmup_envs` of them at a time);
- `epoch(state) -> (state, metrics)`: `episodes_per_epoch` training episodes followed by the
  deterministic evaluation; the host steps through epochs to log, plot and checkpoint;
- `train(key) -> (state, metrics)`: the whole run, `init` then a `lax.scan` over epochs.

Callers `jax.jit(jax.vmap(...))` over seed keys; nothing leaves the device inside an epoch.

Inside an episode the `num_envs` environments of a seed share one graph. Every env gets a
FindPath at episode start. Each vector step:
1. envs flagged for replanning (timeout or path slots used up first, then reached g, or with
   `replan_after_refinement` a path through V_u once a refinement landed) get a new
   FindPath (Algorithm 5) on the shared graph and their own per-episode removals H'; at most
   `max_replans_per_step` of them per step, so the planner's per-step cost does not grow with
   `num_envs` (under `vmap`, "only when needed" would otherwise mean every env every step);
   an env not served this step keeps its flag and its old target for one more step; a step
   where no env of any seed is flagged skips the search (`skip_unless`);
2. each env chases its current waypoint (or g past the path) with the exploring actor;
3. reached (within `reach_radius`) and timed-out (> tau_t steps) waypoints are summed into the
   graph's counters; cuts follow (Algorithms 1, 3); a timed-out node joins that env's H';
4. `updates_per_vector_step` gradient steps on HER batches.
Every `chunk_length` steps (a divisor of T), refinements requested by FindPath are applied
(Algorithm 6) and all edge weights are recomputed from the critic (Eq. 4). Under `vmap` a
`lax.cond` would run both branches every step, so these periodic costs sit in the scan
structure, and the conditional ones (a search, a refinement) go through `skip_unless`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from beag_jax import buffer as B
from beag_jax import graph as G
from beag_jax import planner as P
from beag_jax.agent import AgentState, keep_if, make_agent
from beag_jax.config import TrainConfig
from envs.base import batched_like


@struct.dataclass
class Tracker:
    """Per-env waypoint tracking (Algorithm 1's P, p, t_tr and H')."""

    path: P.Path  # leaves (E, ...)
    index: jax.Array  # (E,) int32, waypoint index p
    timer: jax.Array  # (E,) int32, chase time t_tr
    removed: jax.Array  # (E, N) bool, nodes removed for this episode (H')
    replan: jax.Array  # (E,) int32, replan priority before acting (0 = keep the path)
    fails: jax.Array  # (E, N) int32, times each env failed each node this episode (per_round;
    #                   (E, 0) under per_env, which never reads it)
    round_fails: jax.Array  # (N,) int32, max over envs of `fails`: what n^a got this round
    counted_at: jax.Array  # (N,) int32, step of the round at which each node's last failure
    #                        counted (per_tau_t; (0,) under the other rules)


TRACED_FIELDS = ("tau_n", "tau_t", "reach_radius")
"""TrainConfig fields read from the state, not baked into the program: rows of one vmapped
program (a sweep, beag_jax.sweep) may differ in them. Every other field fixes shapes or code."""


@struct.dataclass
class HParams:
    tau_n: jax.Array  # () int32
    tau_t: jax.Array  # () int32
    reach_radius: jax.Array  # () float32


def default_hparams(cfg: TrainConfig, env, **values) -> HParams:
    """The traced fields of `cfg` (overridden by `values`), as device scalars."""
    v = {"tau_n": cfg.tau_n, "tau_t": cfg.tau_t,
         "reach_radius": cfg.reach_radius or env.reward_threshold, **values}
    return HParams(tau_n=jnp.asarray(v["tau_n"], jnp.int32),
                   tau_t=jnp.asarray(v["tau_t"], jnp.int32),
                   reach_radius=jnp.asarray(v["reach_radius"], jnp.float32))


@struct.dataclass
class TrainState:
    agent: AgentState
    buffer: B.BufferState
    graph: G.GraphState
    node_obs: jax.Array  # (N, obs) float32, a state with phi(s) ~ node (Eq. 4's Ṽ(u|v))
    key: jax.Array
    env_steps: jax.Array  # () int32, env steps of this seed, warm-up included
    epoch: jax.Array  # () int32
    refine_pending: jax.Array  # () bool, FindPath found no path avoiding V_u
    visits: jax.Array  # (N,) int32, waypoint attempts aimed at each node (Figure 1 map)
    hparams: HParams  # tau_n, tau_t, reach radius of this row (TRACED_FIELDS)


class Trainer(NamedTuple):
    init: Callable[..., TrainState]  # (key, hparams=None)
    epoch: Callable[[TrainState], tuple[TrainState, dict]]
    train: Callable[..., tuple[TrainState, dict]]  # (key, hparams=None)
    evaluate: Callable[[TrainState], dict]
    num_epochs: int
    steps_per_epoch: int
    warmup_steps: int
    evaluate_goals: Callable[..., dict]  # (state, goals (G, K), trajectory=False) -> (G, ...)
    evaluation_goals: Callable[[TrainState], jax.Array]  # the in-loop evaluation's goals


def _carry_obs_to(env, obs: jax.Array, u: jax.Array) -> jax.Array:
    """A state whose phi is u: when phi(s) is the leading coordinates of obs (ant, point),
    write u there; otherwise (Reacher, phi = forward kinematics) keep obs as it is."""
    if env.goal_is_obs_prefix:
        return obs.at[..., : u.shape[-1]].set(u)
    return obs


def _splice(path: P.Path, new: P.Path, rows, take) -> P.Path:
    def put(a, b):
        take_b = take.reshape(take.shape + (1,) * (b.ndim - 1))
        return a.at[rows].set(jnp.where(take_b, b, a[rows]))
    return jax.tree.map(put, path, new)


def round_failures(tracker: Tracker, node: jax.Array, failed: jax.Array):
    """Failures to add to n^a under `failure_rule='per_round'` (Algorithm 1 across envs).

    The episodes of one round run in parallel with one policy, so a node's failures in the
    round count as those of its most-failing env: with one env this is Algorithm 1's count, and
    num_envs envs timing out on a node together add 1, not num_envs.

    Args: node (E,) int32, each env's waypoint; failed (E,) bool, it timed out this step.
    Returns the tracker and the (N,) int32 failures to add this step.
    """
    n = tracker.round_fails.shape[0]
    rows = jnp.arange(node.shape[0])
    at = jnp.where(failed & (node >= 0), node, n)  # n: dropped (a -1 would wrap around)
    fails = tracker.fails.at[rows, at].add(1, mode="drop")
    mine = fails[rows, jnp.clip(node, 0, n - 1)]
    round_fails = tracker.round_fails.at[at].max(mine, mode="drop")
    return (tracker.replace(fails=fails, round_fails=round_fails),
            round_fails - tracker.round_fails)


def simultaneous_failures(node: jax.Array, failed: jax.Array, n: int) -> jax.Array:
    """Failures to add to n^a under `failure_rule='per_step'` (Algorithm 1 across envs).

    Envs of one seed that time out on a node at the same step chased it with one policy from
    like states, for the same tau_t steps: one trial, as one env's timeout is. So a node gains
    at most 1 per step, however many envs fail it together; failures at other steps each
    count. With one env this is Algorithm 1's count (one env fails at most one node a step).

    Args: node (E,) int32, each env's waypoint (-1: chasing g); failed (E,) bool, it timed out
      this step; n, the graph's capacity.
    Returns the (N,) int32 failures to add this step (0 or 1 per node).
    """
    return jnp.minimum(G.count_per_node(node, failed, n), 1)


NEVER_COUNTED = -(2**30)
"""`Tracker.counted_at` of a node with no failure counted this round: any step is tau_t past it."""


def paced_failures(tracker: Tracker, node: jax.Array, failed: jax.Array, t: jax.Array,
                   tau_t: jax.Array):
    """Failures to add to n^a under `failure_rule='per_tau_t'` (Algorithm 1 across envs).

    With one env, two failures of a node are at least tau_t steps apart: each is a chase of
    tau_t steps. This rule keeps that pace for num_envs envs: a node's failure counts only
    once tau_t steps have passed since its last counted one, however many envs time out on it.
    So the tau_n + 1 failures that cut a node span at least tau_n x tau_t steps of learning, as
    in the paper, and cuts of unreachable nodes are not held back by whole rounds (per_round).
    Across rounds the pace holds without carrying state: no chase of a round can time out
    before its step tau_t.

    Args: node (E,) int32, each env's waypoint; failed (E,) bool, it timed out this step;
      t () int32, the step of the round; tau_t () int32.
    Returns the tracker and the (N,) int32 failures to add this step (0 or 1 per node).
    """
    n = tracker.counted_at.shape[0]
    due = (G.count_per_node(node, failed, n) > 0) & (t - tracker.counted_at >= tau_t)
    counted_at = jnp.where(due, t, tracker.counted_at)
    return tracker.replace(counted_at=counted_at), due.astype(jnp.int32)


def skip_unless(pred, fn, operand):
    """`fn(operand)` if `pred`, else `operand`, skipping `fn` when `pred` is false even under
    `vmap`. A `lax.cond` with a batched predicate becomes a select that runs both branches; a
    `while_loop` of at most one pass runs its body only while some row still needs it, so a
    batch of seeds pays for `fn` only on steps where at least one of them needs it."""
    def body(carry):
        _, x = carry
        return jnp.zeros((), bool), fn(x)

    pred = jnp.asarray(pred, bool)
    _, out = jax.lax.while_loop(lambda c: c[0], body, (pred, batched_like(operand, pred)))
    return out


def replan_where_needed(find_path, graph, tracker: Tracker, env_state, cap: int | None = None):
    """New FindPath (Algorithm 5) for the flagged envs, highest priority first, at most
    `cap` of them (None = all envs); the others keep their paths and flags. Returns the
    tracker and how many of the new paths need a cut node (each a refinement request). Steps
    where no env is flagged (most of them: envs replan after a timeout or at g) skip the search
    (`skip_unless`)."""
    num = tracker.replan.shape[0]
    cap = num if cap is None else min(cap, num)
    score = tracker.replan
    if cap == num:
        rows = jnp.arange(num)
    else:  # highest priority, then lowest env index (deterministic)
        _, rows = jax.lax.top_k(score * (num + 1) + (num - jnp.arange(num)), cap)
    take = score[rows] > 0

    def serve(carry):
        tracker, _ = carry
        new = jax.vmap(find_path, in_axes=(None, 0, 0, 0))(
            graph, env_state.info["achieved_goal"][rows], env_state.info["goal"][rows],
            tracker.removed[rows],
        )
        tracker = tracker.replace(
            path=_splice(tracker.path, new, rows, take),
            index=tracker.index.at[rows].set(jnp.where(take, 0, tracker.index[rows])),
            timer=tracker.timer.at[rows].set(jnp.where(take, 0, tracker.timer[rows])),
            replan=tracker.replan.at[rows].set(jnp.where(take, 0, score[rows])),
        )
        return tracker, jnp.sum(take & (new.status == P.STATUS_NEEDS_CUT), dtype=jnp.int32)

    return skip_unless(jnp.any(take), serve, (tracker, jnp.zeros((), jnp.int32)))


def replan_paths_through_cut_nodes(tracker: Tracker, refined: jax.Array) -> Tracker:
    """After a refinement (`refined`, () bool), flag for a new FindPath every env still walking
    a path that needed a cut node (Algorithm 5 searches again on the refined graph); priority
    1, below timeouts. `TrainConfig.replan_after_refinement`."""
    walking = (tracker.path.status == P.STATUS_NEEDS_CUT) & (tracker.index < tracker.path.length)
    return tracker.replace(replan=jnp.where(refined & walking, jnp.maximum(tracker.replan, 1),
                                            tracker.replan))


def run_updates(agent, agent_state: AgentState, sample: Callable, key: jax.Array,
                n_updates: int, every: int, target_every: int):
    """`n_updates` TD3 steps on batches `sample(key)`, as one vector step's learning.

    The buffer does not change between them, so all `n_updates` batches are drawn at once
    before the first step (one batched gather, not one per update in the loop: fewer, larger
    kernels), from the keys each update would have drawn its own with (the same batches).
    They are held together: n_updates x batch_size transitions per seed.

    TD3's delays are laid out at trace time when every call starts on a known step count
    (`n_updates` a multiple of the block): the actor on the first of every `every` steps and,
    when `target_every` is a multiple of `every` that divides `n_updates`, the Polyak step on
    the last of every `target_every` (every update when it is 1); skipped passes cost nothing.
    Otherwise the traced step-count rules (same result). A non-finite loss in any step
    discards all of them (the agent keeps its state from before) and is reported: one guard
    per call, not per update, since under vmap a guard is a select over every leaf of the
    state."""
    polyak_always = target_every == 1  # every update: static, no block needed
    static_target = (not polyak_always and target_every % every == 0
                     and n_updates % target_every == 0)
    block_len = target_every if static_target else (every if n_updates % every == 0 else 1)

    def target_rule(static):
        return True if polyak_always else (static if static_target else None)

    def one(state, drawn, update_actor=None, update_target=None):
        batch, key_l = drawn
        return agent.update(state, batch, key_l, update_actor, target_rule(update_target),
                            guard=False)

    def mean_of(ms):
        return {k: jnp.mean(jnp.stack([m[k] for m in ms if k in m])) for k in ms[0]}

    def actor_block(state, drawn, polyak_last=False):
        ms = []
        for j in range(every):
            state, m = one(state, jax.tree.map(lambda x, j=j: x[j], drawn), update_actor=j == 0,
                           update_target=polyak_last and j == every - 1)
            ms.append(m)
        return state, mean_of(ms)

    def target_block(state, drawn):
        # `target_every / every` actor blocks, the Polyak step in the last one's last update
        # (a scan, so the program holds two actor blocks, not `target_every` updates).
        drawn = blocks(drawn, every)
        state, m_scan = jax.lax.scan(actor_block, state, jax.tree.map(lambda x: x[:-1], drawn))
        state, m_last = actor_block(state, jax.tree.map(lambda x: x[-1], drawn),
                                    polyak_last=True)
        return state, jax.tree.map(lambda a, b: (jnp.sum(a) + b) / (a.shape[0] + 1),
                                   m_scan, m_last)

    def blocks(tree, size):  # leading axis (n, ...) -> (n / size, size, ...)
        return jax.tree.map(lambda x: x.reshape(-1, size, *x.shape[1:]), tree)

    if n_updates == 0:
        return agent_state, {}
    key_s, key_l = jnp.moveaxis(jax.vmap(jax.random.split)(jax.random.split(key, n_updates)),
                                1, 0)
    drawn = (jax.vmap(sample)(key_s), key_l)
    if block_len > 1:
        body = target_block if static_target else actor_block
        new, metrics = jax.lax.scan(body, agent_state, blocks(drawn, block_len))
    else:
        new, metrics = jax.lax.scan(one, agent_state, drawn)
    metrics = jax.tree.map(jnp.mean, metrics)
    return keep_if(metrics["train/nonfinite"] == 0, new, agent_state), metrics


MakeDistanceFn = Callable[[AgentState, G.GraphState, jax.Array], G.DistanceFn]
"""(agent_state, graph, node_obs (N, obs)) -> d(u (M, K), v (M, K)) -> (M,): the distance
behind Eq. 4's edge weights and FindPath's attach costs, rebuilt from the current state each
time the trainer prices edges or plans."""


def make_train(cfg: TrainConfig, env, make_distance_fn: MakeDistanceFn | None = None) -> Trainer:
    """The BEAG trainer for `env` (see the module docstring).

    `make_distance_fn` swaps the distance of Eq. 4 (edge weights) and of FindPath's attach
    step for your own, e.g. a maze's true geodesic for an oracle baseline or another way of
    forming the critic's state for a node; `cfg.edge_weights` is then not used. None: the
    distance `cfg.edge_weights` names (the critic's d~ in the paper preset).
    """
    cfg.validate(env)
    if make_distance_fn is not None and not callable(make_distance_fn):
        raise TypeError(f"make_distance_fn={make_distance_fn!r}; must be a callable "
                        "(agent_state, graph, node_obs) -> distance_fn, or None")
    agent = make_agent(cfg.agent, env)
    t_len = cfg.horizon(env)
    chunk = cfg.chunk_length(env)
    n_chunks = t_len // chunk
    e = cfg.num_envs
    n = cfg.graph.max_nodes
    k = env.goal_size
    lo, hi = np.asarray(env.goal_low, float), np.asarray(env.goal_high, float)
    a_max = float(env.action_max)
    refine = G.make_refine(cfg.graph, lo, hi)
    n_updates = cfg.updates_per_vector_step
    every = cfg.agent.actor_update_every
    target_every = cfg.agent.target_update_every
    num_epochs = cfg.num_epochs(env)
    goal_setting_random = cfg.goal_setting == "random"
    eval_thr = float(env.eval_success_threshold)

    # One per-env step shared by warm-up, training and evaluation: jit traces it once per
    # process, and each `vmap` of it batches that trace instead of tracing MJX again.
    env_step = jax.jit(env.step)

    def reset_envs(key, num, random_goals):
        keys = jax.random.split(key, num)
        if random_goals:
            goals = jax.vmap(env.sample_goal)(jax.random.split(keys[0], num))
        else:
            goals = jax.vmap(env.fixed_goal)(jax.random.split(keys[0], num))
        return jax.vmap(env.reset_with_goal)(keys, goals)

    # ---- distances (Eq. 4) -----------------------------------------------------------------
    def distance_fn_for(ts_agent: AgentState, graph: G.GraphState, node_obs: jax.Array):
        if make_distance_fn is not None:
            return make_distance_fn(ts_agent, graph, node_obs)
        if cfg.edge_weights == "euclidean":
            return G.euclidean_distance
        if cfg.edge_weights == "constant":
            return G.constant_distance(cfg.constant_weight)

        def critic_distance(u, v):
            # State for u: the stored state of the nearest node, carried to u.
            dist = jnp.max(jnp.abs(u[:, None, :] - graph.pos[None]), -1)
            dist = jnp.where(graph.active[None], dist, jnp.inf)
            obs = node_obs[jnp.argmin(dist, axis=1)]
            return agent.distance(ts_agent, _carry_obs_to(env, obs, u), v)

        return critic_distance

    def refresh_weights(ts: TrainState) -> TrainState:
        dist_fn = distance_fn_for(ts.agent, ts.graph, ts.node_obs)
        return ts.replace(graph=G.update_weights(ts.graph, dist_fn))

    def request_refinement(ts: TrainState, requests) -> TrainState:
        """Paths that need a cut node ask for a refinement (Algorithm 5); the requests of a
        chunk are served together by one Algorithm 6 at its end (`apply_refinements`)."""
        graph = ts.graph.replace(refine_requests=ts.graph.refine_requests + requests)
        return ts.replace(graph=graph, refine_pending=ts.refine_pending | (requests > 0))

    def apply_refinements(ts: TrainState, tracker: Tracker) -> TrainState:
        key, key_r = jax.random.split(ts.key)
        graph = ts.graph
        if cfg.refine_trigger == "path":
            # Algorithm 6, once per pending request (one per chunk); 'on_path' breaks its ties
            # toward the cut nodes of the routes now walked that needed V_u.
            def refine_pending(g):
                among = (P.cut_nodes_on_paths(tracker.path, g.cut)
                         if cfg.refine_choice == "on_path" else None)
                return refine(g, key_r, among)

            graph = skip_unless(ts.refine_pending, refine_pending, graph)
        else:
            graph = _released_expand(graph, key_r)
        return ts.replace(graph=graph, key=key, refine_pending=jnp.zeros((), bool))

    def _released_expand(graph: G.GraphState, key) -> G.GraphState:
        """Released expand(): if no edge joins an untried node and a reached node, refine every
        failed node (n^a > 0, n^s = 0) and clear V_u (up to `max_expand` per call)."""
        untried = graph.active & (graph.attempts == 0)
        reached = graph.active & (graph.attempts > 0) & (graph.successes > 0)
        failed = graph.active & (graph.attempts > 0) & (graph.successes == 0)
        nb = jnp.maximum(graph.neighbors, 0)
        valid = graph.neighbors >= 0
        frontier = jnp.any(valid & ((untried[:, None] & reached[nb])
                                    | (reached[:, None] & untried[nb])))
        fire = ~frontier & jnp.any(failed)
        max_expand = 32

        def expand(graph):
            def body(i, carry):
                g, key = carry
                key, key_i = jax.random.split(key)
                return refine(g, key_i), key

            work = graph.replace(cut=failed)
            expanded, _ = jax.lax.fori_loop(0, max_expand, body, (work, key))
            return expanded.replace(cut=jnp.zeros_like(expanded.cut))

        return skip_unless(fire, expand, graph)

    # ---- one vector step of BEAG (Algorithm 1) ------------------------------------------------
    def make_find_path(ts: TrainState):
        dist_fn = distance_fn_for(ts.agent, ts.graph, ts.node_obs)
        return P.make_find_path(cfg.planner, dist_fn)

    replan_cap = cfg.max_replans_per_step

    def current_target(tracker: Tracker):
        p_len = tracker.path.nodes.shape[-1]
        idx = jnp.minimum(tracker.index, p_len - 1)
        on_node = tracker.index < tracker.path.length
        target = jnp.take_along_axis(tracker.path.waypoints, idx[:, None, None], 1)[:, 0]
        node = jnp.where(on_node, jnp.take_along_axis(tracker.path.nodes, idx[:, None], 1)[:, 0],
                         -1)
        return target, node, on_node

    def advance_tracker(hp: HParams, tracker: Tracker, achieved, target, node, on_node,
                        replan_on_goal: bool = True):
        """Reached / timed out (Algorithm 1). Returns tracker and per-env event flags."""
        hit = jnp.linalg.norm(achieved - target, axis=-1) <= hp.reach_radius
        timer = tracker.timer + 1
        reached = hit & on_node
        timeout = ~hit & on_node & (timer > hp.tau_t)
        reached_goal = hit & ~on_node
        index = tracker.index + reached.astype(jnp.int32)
        p_len = tracker.path.nodes.shape[-1]
        out_of_slots = (index >= tracker.path.length) & (tracker.path.length == p_len)
        rows = jnp.arange(tracker.index.shape[0])
        removed = tracker.removed.at[rows, jnp.where(timeout, node, n)].set(True, mode="drop")
        tracker = tracker.replace(
            index=index,
            timer=jnp.where(reached | timeout, 0, timer),
            removed=removed,
            replan=jnp.maximum(tracker.replan, jnp.where(
                timeout | out_of_slots, 2, (reached_goal & replan_on_goal).astype(jnp.int32))),
        )
        return tracker, reached, timeout

    def learn(ts: TrainState, key, written) -> tuple[AgentState, dict]:
        def sample(key_s):
            return B.sample(cfg.buffer, ts.buffer, key_s, cfg.batch_size, env.reward_threshold,
                            written)

        return run_updates(agent, ts.agent, sample, key, n_updates, every, target_every)

    def train_step(carry, t):
        ts, env_state, tracker = carry
        key, key_act, key_learn = jax.random.split(ts.key, 3)
        ts = ts.replace(key=key)
        tracker, requests = replan_where_needed(make_find_path(ts), ts.graph, tracker,
                                                env_state, replan_cap)
        ts = request_refinement(ts, requests)
        target, node, on_node = current_target(tracker)
        action = agent.act(ts.agent.actor, env_state.obs, target, key_act, True)
        next_state = jax.vmap(env_step)(env_state, action)
        achieved = next_state.info["achieved_goal"]
        buf = B.add_step(ts.buffer, t, action, target, next_state.obs, achieved)
        attempted = tracker.timer == 0
        tracker, reached, timeout = advance_tracker(ts.hparams, tracker, achieved, target, node,
                                                    on_node)
        # A timeout is never a reach (advance_tracker), so `timeout` marks the failed chases.
        if cfg.failure_rule == "per_round":
            tracker, failed = round_failures(tracker, node, timeout)
        elif cfg.failure_rule == "per_tau_t":
            tracker, failed = paced_failures(tracker, node, timeout, t, ts.hparams.tau_t)
        elif cfg.failure_rule == "per_step":
            failed = simultaneous_failures(node, timeout, n)
        else:
            failed = G.count_per_node(node, timeout, n)
        graph = G.record_counts(ts.graph, G.count_per_node(node, reached, n), failed,
                                ts.hparams.tau_n, cfg.permanent_cut)
        # Remember a real state for each reached node (lowest env index wins, deterministic).
        who = jnp.full(n + 1, e, jnp.int32).at[jnp.where(reached, node, n)].min(jnp.arange(e))
        writer = reached & (who[jnp.maximum(node, 0)] == jnp.arange(e))
        node_obs = ts.node_obs.at[jnp.where(writer, node, n)].set(next_state.obs, mode="drop")
        visits = ts.visits.at[jnp.where(attempted & on_node, node, n)].add(1, mode="drop")
        ts = ts.replace(
            buffer=buf, graph=graph, node_obs=node_obs, visits=visits,
            env_steps=ts.env_steps + e,
        )
        agent_state, metrics = learn(ts, key_learn, t + 1)  # steps 0..t of this episode stored
        ts = ts.replace(agent=agent_state)
        dist = jnp.linalg.norm(achieved - next_state.info["goal"], axis=-1)
        # How far the timed-out chases ended from their waypoints: near (about the reach
        # radius) means waypoints nearly reached, far means agents stuck or lost.
        gap = jnp.linalg.norm(achieved - target, axis=-1)
        step_metrics = {"train/final_dist": dist, "train/reached": reached.sum(),
                        "train/timeouts": timeout.sum(),
                        "train/timeout_gap": jnp.where(timeout, gap, 0.0).sum()}
        return (ts, next_state, tracker), (metrics, step_metrics)

    n_fails = n if cfg.failure_rule == "per_round" else 0
    n_paced = n if cfg.failure_rule == "per_tau_t" else 0

    def fresh_tracker(num):
        p = cfg.planner.max_path_len
        empty = P.Path(
            nodes=jnp.full((num, p), -1, jnp.int32), waypoints=jnp.zeros((num, p, k)),
            length=jnp.zeros(num, jnp.int32), cost=jnp.zeros(num), status=jnp.zeros(num, jnp.int32),
        )
        return Tracker(path=empty, index=jnp.zeros(num, jnp.int32), timer=jnp.zeros(num, jnp.int32),
                       removed=jnp.zeros((num, n), bool), replan=jnp.ones(num, jnp.int32),
                       fails=jnp.zeros((num, n_fails), jnp.int32),
                       round_fails=jnp.zeros(n_fails, jnp.int32),
                       counted_at=jnp.full(n_paced, NEVER_COUNTED, jnp.int32))

    def train_episode(ts: TrainState, _):
        key, key_reset = jax.random.split(ts.key)
        env_state = reset_envs(key_reset, e, goal_setting_random)
        buf = B.add_first(ts.buffer, env_state.obs, env_state.info["achieved_goal"])
        tracker, requests = replan_where_needed(make_find_path(ts), ts.graph, fresh_tracker(e),
                                                env_state)
        ts = request_refinement(ts.replace(key=key, buffer=buf), requests)

        def run_chunk(carry, c):
            ts, env_state, tracker = carry
            refinements = ts.graph.num_refinements
            ts = refresh_weights(apply_refinements(ts, tracker))
            if cfg.replan_after_refinement:
                tracker = replan_paths_through_cut_nodes(
                    tracker, ts.graph.num_refinements > refinements)
            carry, (m, sm) = jax.lax.scan(
                train_step, batched_like((ts, env_state, tracker), ts.key),
                c * chunk + jnp.arange(chunk))
            return carry, (m, sm)

        (ts, env_state, tracker), (m, sm) = jax.lax.scan(
            run_chunk, batched_like((ts, env_state, tracker), ts.key), jnp.arange(n_chunks))
        ts = ts.replace(buffer=B.end_episodes(ts.buffer))
        final = sm["train/final_dist"][-1, -1]
        metrics = jax.tree.map(jnp.mean, m)
        metrics.update({
            "train/success": jnp.mean(final <= eval_thr),
            "train/final_dist": jnp.mean(final),
            "train/waypoints_reached": jnp.sum(sm["train/reached"]),
            "train/waypoint_timeouts": jnp.sum(sm["train/timeouts"]),
            # 0 when no chase timed out (waypoint_timeouts tells which).
            "train/timeout_gap": jnp.sum(sm["train/timeout_gap"])
            / jnp.maximum(jnp.sum(sm["train/timeouts"]), 1),
            "train/upside_down": jnp.mean(~env.upright(env_state.obs)),
        })
        return ts, metrics

    # ---- evaluation: deterministic, planner in the loop, training state untouched ----------
    def evaluate_goals(ts: TrainState, goals: jax.Array, trajectory: bool = False) -> dict:
        """One deterministic episode toward each of `goals` (G, K) from the start, planner in
        the loop, on the graph and critic as they are (nothing is written back). Per episode
        (G,): the final distance to its goal, success by the env's rule and within delta_r,
        and (G, K) where it ended. Goals are the env's to check (`env.free_space`).
        With `trajectory` (a Python bool), also "trajectory" (T + 1, G, K), phi(s) from the
        reset on, and "target" (T, G, K), the waypoint (or g) each step chased."""
        key = jax.random.fold_in(ts.key, 7)
        env_state = jax.vmap(env.reset_with_goal)(jax.random.split(key, goals.shape[0]), goals)
        find_path = make_find_path(ts)
        graph = ts.graph
        tracker, _ = replan_where_needed(find_path, graph, fresh_tracker(goals.shape[0]),
                                         env_state)

        def step(carry, _):
            env_state, tracker = carry
            tracker, _ = replan_where_needed(find_path, graph, tracker, env_state, replan_cap)
            target, node, on_node = current_target(tracker)
            action = agent.act(ts.agent.actor, env_state.obs, target, None, False)
            env_state = jax.vmap(env_step)(env_state, action)
            # As released, evaluation keeps chasing g once there (no replan on reaching it).
            tracker, _, _ = advance_tracker(ts.hparams, tracker, env_state.info["achieved_goal"],
                                            target, node, on_node, replan_on_goal=False)
            seen = (env_state.info["achieved_goal"], target) if trajectory else None
            return (env_state, tracker), seen

        start = env_state.info["achieved_goal"]
        (env_state, _), seen = jax.lax.scan(step, batched_like((env_state, tracker), ts.key),
                                            None, length=t_len)
        achieved = env_state.info["achieved_goal"]
        dist = jnp.linalg.norm(achieved - env_state.info["goal"], axis=-1)
        out = {"final_dist": dist, "success": dist <= eval_thr,
               "success_strict": dist <= env.reward_threshold, "final_achieved": achieved,
               "upside_down": ~env.upright(env_state.obs)}
        if trajectory:
            out["trajectory"] = jnp.concatenate([start[None], seen[0]])
            out["target"] = seen[1]
        return out

    def evaluation_goals(ts: TrainState) -> jax.Array:
        """The in-loop evaluation's `eval_episodes` goals (E, K): the env's fixed (evaluation)
        goal, whatever the training goal setting (Complex's set of 4 draws among them)."""
        num = cfg.eval_episodes
        keys = jax.random.split(jax.random.fold_in(ts.key, 7), num)
        return jax.vmap(env.fixed_goal)(jax.random.split(keys[0], num))

    def evaluate(ts: TrainState) -> dict:
        """The in-loop evaluation: an episode toward each of `evaluation_goals(ts)`."""
        per = evaluate_goals(ts, evaluation_goals(ts))
        return {
            "eval/success": jnp.mean(per["success"]),
            "eval/success_strict": jnp.mean(per["success_strict"]),
            "eval/final_dist": jnp.mean(per["final_dist"]),
            "eval/upside_down": jnp.mean(per["upside_down"]),
        }

    # ---- warm-up and init ---------------------------------------------------------------------
    w = cfg.warmup_parallel

    def warmup_episode(ts: TrainState, _):
        key, key_reset, key_goal, key_steps = jax.random.split(ts.key, 4)
        env_state = reset_envs(key_reset, w, goal_setting_random)
        # Released warm-up stores a random subgoal in the goal box as the chased goal.
        sub = jax.random.uniform(key_goal, (w, k), minval=jnp.asarray(lo, jnp.float32),
                                 maxval=jnp.asarray(hi, jnp.float32))
        buf = B.add_first(ts.buffer, env_state.obs, env_state.info["achieved_goal"])

        def step(carry, inp):
            env_state, buf = carry
            t, key_t = inp
            a = jax.random.uniform(key_t, (w, env.action_size), minval=-a_max, maxval=a_max)
            env_state = jax.vmap(env_step)(env_state, a)
            buf = B.add_step(buf, t, a, sub, env_state.obs, env_state.info["achieved_goal"])
            return (env_state, buf), None

        (env_state, buf), _ = jax.lax.scan(
            step, batched_like((env_state, buf), ts.key),
            (jnp.arange(t_len), jax.random.split(key_steps, t_len)))
        return ts.replace(key=key, buffer=B.end_episodes(buf), env_steps=ts.env_steps + w * t_len
                          ), None

    def warmup(ts: TrainState) -> TrainState:
        """`warmup_episodes` random episodes, `w` at a time: the buffer writes `w` slots per
        round, then hands the next `e` slots to the training envs."""
        c = cfg.buffer.capacity_episodes
        buf = ts.buffer.replace(slots=jnp.arange(w, dtype=jnp.int32))
        ts, _ = jax.lax.scan(warmup_episode, batched_like(ts.replace(buffer=buf), ts.key), None,
                             length=cfg.warmup_rounds)
        buf = ts.buffer
        return ts.replace(buffer=buf.replace(
            slots=(buf.ptr + jnp.arange(e, dtype=jnp.int32)) % c,
            num_finished=jnp.minimum(cfg.warmup_rounds * w, c - e).astype(jnp.int32)))

    def init(key: jax.Array, hparams: HParams | None = None) -> TrainState:
        key, key_agent, key_graph, key_ref = jax.random.split(key, 4)
        agent_state = agent.init(key_agent)
        buf = B.init_buffer(cfg.buffer, e, t_len, env.observation_size, k, env.action_size)
        if cfg.graph.layout == "grid":
            graph = G.init_graph(cfg.graph, lo, hi)
        else:  # the random node set (Figure 8d ablation) is drawn per seed, on device
            graph = G.init_random_graph(cfg.graph, lo, hi, key_graph)
        ref = env.reset(key_ref).obs
        node_obs = _carry_obs_to(env, jnp.broadcast_to(ref, (n, ref.shape[-1])), graph.pos)
        ts = TrainState(
            agent=agent_state, buffer=buf, graph=graph, node_obs=node_obs, key=key,
            env_steps=jnp.zeros((), jnp.int32), epoch=jnp.zeros((), jnp.int32),
            refine_pending=jnp.zeros((), bool), visits=jnp.zeros(n, jnp.int32),
            hparams=default_hparams(cfg, env) if hparams is None else hparams,
        )
        return warmup(ts)

    def skip_evaluation(ts: TrainState) -> dict:
        return jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), jax.eval_shape(evaluate, ts))

    def epoch(ts: TrainState, evaluate_now: bool | jax.Array = True):
        """One epoch: `rounds_per_epoch` rounds of training episodes, then the evaluation
        unless `evaluate_now` is False (its metrics are then NaN). A traced `evaluate_now`
        must be the same for every vmapped row (`in_axes=None`): a batched one would run the
        evaluation in every row anyway (vmap turns lax.cond into a select)."""
        if ts.buffer is None:
            raise ValueError("this TrainState has no replay buffers (load_run(run_dir) leaves "
                             "them on disk); training on needs load_run(run_dir, replay=True)")
        ts, m = jax.lax.scan(train_episode, batched_like(ts, ts.key), None,
                             length=cfg.rounds_per_epoch)
        metrics = jax.tree.map(jnp.mean, m)
        if isinstance(evaluate_now, bool):
            metrics.update(evaluate(ts) if evaluate_now else skip_evaluation(ts))
        else:
            metrics.update(jax.lax.cond(evaluate_now, evaluate, skip_evaluation, ts))
        g = ts.graph
        metrics.update({
            "graph/nodes": g.num_nodes,
            "graph/cut": jnp.sum(g.cut & g.active),
            "graph/reached_nodes": jnp.sum(g.active & (g.successes > 0)),
            "graph/refinements": g.num_refinements,
            "graph/refine_refusals": g.refine_refusals,
            "graph/refine_requests": g.refine_requests,
            "graph/min_interval": jnp.min(jnp.where(g.active, g.interval, jnp.inf)),
        })
        ts = ts.replace(epoch=ts.epoch + 1)
        metrics["train/env_steps"] = ts.env_steps
        metrics["train/epoch"] = ts.epoch
        metrics.update({f"hp/{f}": getattr(ts.hparams, f) for f in TRACED_FIELDS})
        return ts, metrics

    def train(key, hparams: HParams | None = None):
        ts = init(key, hparams)
        if cfg.eval_every == 1:
            return jax.lax.scan(lambda s, _: epoch(s), batched_like(ts, ts.key), None,
                                length=num_epochs)
        # (the epoch index is the scan's, not vmapped: the skipped evaluations are not run)
        return jax.lax.scan(lambda s, i: epoch(s, cfg.evaluates_after(i + 1, num_epochs)),
                            batched_like(ts, ts.key), jnp.arange(num_epochs))

    return Trainer(init, epoch, train, evaluate, num_epochs, cfg.steps_per_epoch(env),
                   cfg.warmup_steps(env), evaluate_goals, evaluation_goals)


__all__ = ["TRACED_FIELDS", "HParams", "MakeDistanceFn", "TrainState", "Trainer", "Tracker",
           "default_hparams", "make_train", "replan_paths_through_cut_nodes", "run_updates"]
