"""Losses against hand-worked values, the distance/Q mapping, HER sampling and the ring buffer."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from beag_jax import buffer as B
from beag_jax import losses as L
from beag_jax.agent import AgentConfig, make_agent
from beag_jax.networks import NetworkConfig, Networks, TwinCritic, distance_from_q, q_from_distance


def test_distance_q_mapping_and_inverse():
    gamma = 0.99
    d = jnp.array([0.0, 1.0, 10.0, 160.0])
    q = q_from_distance(d, gamma)
    np.testing.assert_allclose(q[:2], [0.0, -1.0], atol=1e-5)  # one step costs -1
    np.testing.assert_allclose(q[2], -(1 - 0.99**10) / 0.01, rtol=1e-5)
    np.testing.assert_allclose(distance_from_q(q, gamma), d, rtol=1e-4, atol=1e-3)


def _const_nets(actor_out, critic_d):
    """Networks whose outputs are fixed numbers, for hand-worked losses."""
    return Networks(
        actor_init=None,
        actor_apply=lambda p, o, g: jnp.broadcast_to(actor_out * p["scale"], o.shape[:-1] + (1,)),
        critic_init=None,
        critic_apply=lambda p, o, g, a: jnp.broadcast_to(
            jnp.asarray(critic_d) * p["scale"], o.shape[:-1] + (2,)),
        critic1_apply=lambda p, o, g, a: jnp.broadcast_to(
            jnp.asarray(critic_d)[0] * p["scale"], o.shape[:-1]),
    )


def test_critic_loss_hand_worked_with_clipping(key):
    gamma = 0.5  # Q(d) = -(1 - 0.5^d) / 0.5
    nets = _const_nets(0.0, [1.0, 2.0])  # target Qs: -1, -1.5 -> min -1.5
    batch = L.Transition(obs=jnp.zeros((2, 1)), action=jnp.zeros((2, 1)),
                         next_obs=jnp.zeros((2, 1)), goal=jnp.zeros((2, 1)),
                         reward=jnp.array([0.0, -1.0]))
    p = {"scale": 1.0}
    loss, m = L.critic_loss(p, p, p, batch, key, nets, gamma, clip_return=1.2, target_noise=0.0)
    # y = r + 0.5 * (-1.5) = [-0.75, -1.75] -> clipped to [-0.75, -1.2]
    np.testing.assert_allclose(m["critic/q_target"], np.mean([-0.75, -1.2]), rtol=1e-6)
    q = np.array([-1.0, -1.5])  # online critics: same fixed distances
    y = np.array([-0.75, -1.2])
    want = sum(np.mean((qi - y) ** 2) for qi in q)
    np.testing.assert_allclose(loss, want, rtol=1e-6)
    # Upper clip at 0: a positive bootstrap (d < 0) is clipped.
    nets_pos = _const_nets(0.0, [-1.0, -1.0])
    _, m = L.critic_loss(p, p, p, batch._replace(reward=jnp.zeros(2)), key, nets_pos, gamma,
                         1.2, 0.0)
    assert float(m["critic/q_target"]) == 0.0


def test_actor_loss_hand_worked():
    gamma = 0.5
    nets = _const_nets(2.0, [1.0, 3.0])
    batch = L.Transition(jnp.zeros((3, 1)), jnp.zeros((3, 1)), jnp.zeros((3, 1)),
                         jnp.zeros((3, 1)), jnp.zeros(3))
    loss, m = L.actor_loss({"scale": 1.0}, {"scale": 1.0}, batch, nets, gamma, action_l2=0.1,
                           action_max=4.0)
    # -Q1 = 1, l2 = (2/4)^2 = 0.25
    np.testing.assert_allclose(loss, 1.0 + 0.1 * 0.25, rtol=1e-6)


def test_first_twin_alone_matches_the_ensemble_and_its_actor_gradient(point_env, key):
    """`critic1_apply` (what the actor's loss reads) is the ensemble's first head, and the actor's
    gradient through it equals the gradient through the whole ensemble's first output."""
    env = point_env
    agent = make_agent(AgentConfig(networks=dataclasses.replace(
        AgentConfig().networks, hidden=(32, 32))), env)
    k_a, k_c, k_b = jax.random.split(key, 3)
    actor, critic = agent.nets.actor_init(k_a), agent.nets.critic_init(k_c)
    batch = _batch(k_b, env, n=64)
    both = agent.nets.critic_apply(critic, batch.obs, batch.goal, batch.action)
    first = agent.nets.critic1_apply(critic, batch.obs, batch.goal, batch.action)
    assert first.shape == both.shape[:-1]
    np.testing.assert_allclose(first, both[..., 0], rtol=1e-5, atol=1e-6)

    def via_ensemble(actor_params):
        a = agent.nets.actor_apply(actor_params, batch.obs, batch.goal)
        return jnp.mean(agent.nets.critic_apply(critic, batch.obs, batch.goal, a)[..., 0])

    def via_first(actor_params):
        a = agent.nets.actor_apply(actor_params, batch.obs, batch.goal)
        return jnp.mean(agent.nets.critic1_apply(critic, batch.obs, batch.goal, a))

    g_ens, g_first = jax.grad(via_ensemble)(actor), jax.grad(via_first)(actor)
    jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-7), g_ens,
                 g_first)


def _filled_buffer(key, episodes=6, t_len=20, num_envs=2, capacity=6):
    buf = B.init_buffer(B.BufferConfig(capacity_episodes=capacity), num_envs, t_len, 3, 2, 1)
    for ep in range(episodes // num_envs):
        ids = jnp.arange(num_envs) + ep * num_envs
        # obs / achieved encode (episode id, t) so samples can be traced back.
        buf = B.add_first(buf, jnp.stack([ids, 0 * ids, 0 * ids], -1).astype(jnp.float32),
                          jnp.stack([ids, 0 * ids], -1).astype(jnp.float32))
        for t in range(t_len):
            tt = jnp.full(num_envs, t + 1.0)
            buf = B.add_step(buf, t, jnp.full((num_envs, 1), float(t)),
                             jnp.stack([ids, -jnp.ones(num_envs)], -1).astype(jnp.float32),
                             jnp.stack([ids, tt, 0 * tt], -1).astype(jnp.float32),
                             jnp.stack([ids, tt], -1).astype(jnp.float32))
        buf = B.end_episodes(buf)
    return buf


def test_ring_buffer_fifo_keeps_episodes_intact(key):
    buf = _filled_buffer(key, episodes=10, capacity=6)
    # 10 episodes through 6 slots, 2 being (re)written: the 4 newest finished ones remain.
    assert int(buf.num_finished) == 4
    batch = B.sample(B.BufferConfig(her_future_p=0.0), buf, key, 512, 0.5)
    ep_ids = np.asarray(batch.obs[:, 0])
    assert set(ep_ids.tolist()) == {6.0, 7.0, 8.0, 9.0}
    # Every transition is consecutive within one episode.
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.obs[:, 0])
    np.testing.assert_array_equal(batch.next_obs[:, 1], batch.obs[:, 1] + 1)
    np.testing.assert_array_equal(batch.action[:, 0], batch.obs[:, 1])


def test_her_offsets_stay_in_episode_and_follow_spec(key):
    t_len, h = 20, 5
    buf = _filled_buffer(key, episodes=6, t_len=t_len, capacity=8)
    cfg = B.BufferConfig(her_future_p=0.8, her_max_offset=h)
    batch = B.sample(cfg, buf, key, 20000, reward_threshold=0.5)
    t = np.asarray(batch.obs[:, 1])
    g = np.asarray(batch.goal)
    relabelled = g[:, 1] >= 0
    assert abs(relabelled.mean() - 0.8) < 0.02
    np.testing.assert_array_equal(g[relabelled, 0], np.asarray(batch.obs[relabelled, 0]))
    off = g[relabelled, 1] - t[relabelled]
    tr = t[relabelled]
    assert off.min() >= 1 and np.all(off <= np.minimum(t_len - tr, h))
    # Uniform over 1..min(T - t, h): check one t far from the end.
    sel = off[tr == 3]
    counts = np.bincount(sel.astype(int), minlength=h + 1)[1:]
    assert np.all(np.abs(counts / counts.sum() - 1 / h) < 0.06)
    # Reward: 0 exactly when phi(s_{t+1}) is within delta_r of the goal.
    hit = np.isclose(g[:, 1], t + 1) & relabelled
    np.testing.assert_array_equal(np.asarray(batch.reward) == 0.0, hit)


def test_running_episodes_are_sampled_up_to_their_last_written_step(key):
    """`sample_running`: the round being written joins the finished episodes, transition by
    transition uniformly, and its HER goals never look past the last step written."""
    t_len, h, written, e = 20, 5, 7, 2
    buf = _filled_buffer(key, episodes=4, t_len=t_len, num_envs=e, capacity=8)
    ids = jnp.array([4.0, 5.0])  # the running round, steps 0 .. written - 1 stored
    buf = B.add_first(buf, jnp.stack([ids, 0 * ids, 0 * ids], -1), jnp.stack([ids, 0 * ids], -1))
    for t in range(written):
        tt = jnp.full(e, t + 1.0)
        buf = B.add_step(buf, t, jnp.full((e, 1), float(t)), jnp.stack([ids, -jnp.ones(e)], -1),
                         jnp.stack([ids, tt, 0 * tt], -1), jnp.stack([ids, tt], -1))
    cfg = B.BufferConfig(her_future_p=0.8, her_max_offset=h, sample_running=True)
    batch = B.sample(cfg, buf, key, 40000, 0.5, written=written)
    ep, t, g = (np.asarray(batch.obs[:, 0]), np.asarray(batch.obs[:, 1]),
                np.asarray(batch.goal))
    running = ep >= 4
    assert set(ep[~running].tolist()) == {0.0, 1.0, 2.0, 3.0}
    # Uniform over the 4 x 20 finished and 2 x 7 running transitions.
    assert abs(running.mean() - e * written / (4 * t_len + e * written)) < 0.01
    assert set(t[running].tolist()) == set(range(written))
    np.testing.assert_array_equal(batch.next_obs[:, 1], batch.obs[:, 1] + 1)
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.obs[:, 0])
    relabelled = g[:, 1] >= 0
    np.testing.assert_array_equal(g[relabelled, 0], ep[relabelled])
    off = g[relabelled, 1] - t[relabelled]
    length = np.where(running[relabelled], written, t_len)
    assert off.min() >= 1 and np.all(off <= np.minimum(length - t[relabelled], h))
    assert np.all(g[relabelled & running, 1] <= written)  # some do reach the last step written
    assert np.any(g[relabelled & running, 1] == written)
    # Off (the released rule) the running round is never drawn, whatever `written` says.
    off_cfg = B.BufferConfig(her_future_p=0.8, her_max_offset=h)
    assert np.all(np.asarray(B.sample(off_cfg, buf, key, 4000, 0.5, written).obs[:, 0]) < 4)


def test_bad_buffer_config():
    with pytest.raises(ValueError, match="capacity_episodes"):
        B.init_buffer(B.BufferConfig(capacity_episodes=3), 2, 10, 3, 2, 1)
    with pytest.raises(ValueError, match="capacity_episodes=3000000 .* 2\\^31"):
        B.BufferConfig(capacity_episodes=3_000_000).validate(8, horizon=1000)


@pytest.fixture(scope="module")
def point_env():
    return envs.make("point-maze-u")


def _batch(key, env, n=64):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    obs = jax.random.normal(k1, (n, env.observation_size))
    return L.Transition(obs, jax.random.uniform(k2, (n, env.action_size), minval=-1, maxval=1),
                        obs + 0.1 * jax.random.normal(k3, obs.shape),
                        jax.random.normal(k4, (n, env.goal_size)), -jnp.ones(n))


def test_vmap_update_equals_per_seed_updates(point_env, key):
    cfg = AgentConfig(networks=dataclasses.replace(AgentConfig().networks, hidden=(32, 32)))
    agent = make_agent(cfg, point_env)
    keys = jax.random.split(key, 3)
    states = jax.vmap(agent.init)(keys)
    batches = jax.vmap(lambda k: _batch(k, point_env))(keys)
    upd_keys = jax.random.split(jax.random.key(1), 3)
    traces = []

    def upd(s, b, k):
        traces.append(1)
        return agent.update(s, b, k)

    vupd = jax.jit(jax.vmap(upd))
    out, m = vupd(states, batches, upd_keys)
    out, m = vupd(out, batches, upd_keys)
    assert len(traces) == 1  # no retracing
    single = jax.jit(agent.update)
    for i in range(3):
        s_i = jax.tree.map(lambda x: x[i], states)
        b_i = jax.tree.map(lambda x: x[i], batches)
        s_i, _ = single(s_i, b_i, upd_keys[i])
        s_i, _ = single(s_i, b_i, upd_keys[i])
        for a, b in zip(jax.tree.leaves(s_i), jax.tree.leaves(jax.tree.map(lambda x: x[i], out)),
                        strict=True):
            np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-5)
    assert int(out.steps[0]) == 2


def test_static_actor_schedule_equals_the_delayed_rule(point_env, key):
    """train.py's blocks (actor on the first of every 2 steps, decided at trace time) give the
    same parameters as the traced `steps % actor_update_every` rule, and a skipped actor step
    leaves the actor and its optimiser untouched."""
    cfg = AgentConfig(networks=dataclasses.replace(AgentConfig().networks, hidden=(32, 32)))
    agent = make_agent(cfg, point_env)
    batches = [_batch(k, point_env) for k in jax.random.split(key, 4)]
    keys = jax.random.split(jax.random.key(2), 4)
    rule = static = agent.init(key)
    for i in range(4):
        rule, _ = jax.jit(agent.update)(rule, batches[i], keys[i])
        before = static
        static, m = jax.jit(agent.update, static_argnums=3)(static, batches[i], keys[i],
                                                             i % 2 == 0)
        if i % 2:
            assert "actor/loss" not in m
            for a, b in zip(jax.tree.leaves((before.actor, before.actor_opt)),
                            jax.tree.leaves((static.actor, static.actor_opt)), strict=True):
                np.testing.assert_array_equal(a, b)
    for a, b in zip(jax.tree.leaves(rule), jax.tree.leaves(static), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert int(static.steps) == 4


def test_nonfinite_loss_is_reported_and_not_applied(point_env, key):
    agent = make_agent(AgentConfig(), point_env)
    s = agent.init(key)
    bad = _batch(key, point_env)._replace(reward=jnp.full(64, jnp.nan))
    s2, m = jax.jit(agent.update)(s, bad, key)
    assert float(m["train/nonfinite"]) == 1.0
    for a, b in zip(jax.tree.leaves(s.critic), jax.tree.leaves(s2.critic), strict=True):
        np.testing.assert_array_equal(a, b)


def test_exploration_noise_and_random_actions(point_env, key):
    agent = make_agent(AgentConfig(random_action_prob=1.0), point_env)
    s = agent.init(key)
    obs = jnp.zeros((4096, 4))
    a = agent.act(s.actor, obs, jnp.zeros((4096, 2)), key, True)
    assert float(jnp.max(jnp.abs(a))) <= 1.0
    assert abs(float(jnp.std(a)) - 1 / np.sqrt(3)) < 0.03  # uniform on [-1, 1]
    det = agent.act(s.actor, obs, jnp.zeros((4096, 2)), key, False)
    np.testing.assert_array_equal(det, det[0][None].repeat(4096, 0))
    d = agent.distance(s, obs[:3], jnp.ones((3, 2)))
    assert d.shape == (3,) and bool(jnp.all(d >= 0))


@pytest.mark.parametrize("kw,match", [
    ({"gamma": 1.0}, "gamma=1.0"),
    ({"explore_noise": -0.1}, "explore_noise=-0.1"),
    ({"target_noise": -1.0}, "target_noise=-1.0"),
    ({"networks": NetworkConfig(hidden=(0,))}, r"hidden=\(0,\)"),
    ({"networks": NetworkConfig(hidden=())}, r"hidden=\(\)"),
])
def test_bad_agent_config(point_env, kw, match):
    with pytest.raises(ValueError, match=match):
        make_agent(AgentConfig(**kw), point_env)


def test_bfloat16_compute_keeps_float32_params_and_tracks_float32_losses(point_env, key):
    """networks.compute_dtype='bfloat16': matmuls in bf16, parameters/outputs/losses in f32,
    losses within bf16 rounding of the float32 agent's on the same batch."""
    out = {}
    for dtype in ("float32", "bfloat16"):
        cfg = AgentConfig(networks=NetworkConfig(hidden=(64, 64), compute_dtype=dtype))
        agent = make_agent(cfg, point_env)
        s = agent.init(key)  # same key: same float32 parameters
        s2, m = jax.jit(agent.update)(s, _batch(key, point_env), key)
        assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(s2.critic))
        assert agent.distance(s2, jnp.zeros((3, 4)), jnp.ones((3, 2))).dtype == jnp.float32
        out[dtype] = m
    for k in ("critic/loss_q1", "actor/loss"):
        assert float(out["bfloat16"][k]) == pytest.approx(float(out["float32"][k]), rel=0.05), k
    with pytest.raises(ValueError, match="compute_dtype='float16'"):
        make_agent(AgentConfig(networks=NetworkConfig(compute_dtype="float16")), point_env)


def _mlp64(layers: dict, x: np.ndarray) -> np.ndarray:
    """A flax MLP's forward pass in float64 numpy (ReLU between Dense_0 ... Dense_L)."""
    names = sorted(layers, key=lambda s: int(s.split("_")[1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(
            layers[name]["bias"], np.float64)
        if i < len(names) - 1:
            x = np.maximum(x, 0.0)
    return x


@pytest.mark.parametrize("precision, rtol", [("highest", 1e-5), ("default", 2e-2)])
def test_losses_of_real_networks_match_a_float64_reference(point_env, key, precision, rtol):
    """The TD3 losses of real (random) networks against a float64 numpy re-implementation, at
    JAX's default matmul precision and at 'highest' (what JAX_DEFAULT_MATMUL_PRECISION sets).
    On this CPU both are float32 matmuls; on a GPU 'default' may be TF32, ~1e-3 relative
    error per matmul, hence its tolerance."""
    env, gamma, a_max = point_env, 0.98, float(point_env.action_max)
    agent = make_agent(AgentConfig(networks=dataclasses.replace(
        AgentConfig().networks, hidden=(64, 64))), env)
    k_a, k_c, k_t, k_b = jax.random.split(key, 4)
    actor = agent.nets.actor_init(k_a)
    critic, target_critic = agent.nets.critic_init(k_c), agent.nets.critic_init(k_t)
    batch = _batch(k_b, env, n=256)
    with jax.default_matmul_precision(precision):
        c_loss, _ = jax.jit(L.critic_loss, static_argnums=(5, 6, 7, 8))(
            critic, actor, target_critic, batch, key, agent.nets, gamma, 60.0, 0.0)
        a_loss, _ = jax.jit(L.actor_loss, static_argnums=(3, 4, 5, 6))(
            actor, critic, batch, agent.nets, gamma, 0.05, a_max)

    b = jax.tree.map(lambda x: np.asarray(x, np.float64), batch)

    def act(obs, goal):  # relative goal: phi(s) is the point's position, obs[:, :2]
        return a_max * np.tanh(_mlp64(actor["params"], np.concatenate([obs, goal - obs[:, :2]],
                                                                       -1)))

    def dists(params, obs, goal, a):  # (B, 2): the two heads of the ensemble
        x = np.concatenate([obs, goal, a / a_max], -1)
        ens = params["params"][TwinCritic.TWINS]
        return np.concatenate([_mlp64(jax.tree.map(lambda p, i=i: p[i], ens), x)
                               for i in range(2)], -1)

    def q(d):
        return -(1 - gamma ** d) / (1 - gamma)

    y = b.reward + gamma * q(dists(target_critic, b.next_obs, b.goal,
                                   act(b.next_obs, b.goal))).min(-1)
    y = np.clip(y, -60.0, 0.0)
    want_c = ((q(dists(critic, b.obs, b.goal, b.action)) - y[:, None]) ** 2).mean(0).sum()
    pi = act(b.obs, b.goal)
    want_a = -q(dists(critic, b.obs, b.goal, pi))[:, 0].mean() + 0.05 * ((pi / a_max) ** 2).mean()
    np.testing.assert_allclose(float(c_loss), want_c, rtol=rtol)
    np.testing.assert_allclose(float(a_loss), want_a, rtol=rtol)
