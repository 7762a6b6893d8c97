"""Environment contracts, layouts as data, the point maze, and MJX fidelity (ant, reacher)."""

import importlib.util
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import jaxlib
import mujoco
import numpy as np
import pytest

import envs
from envs import xla_cpu
from envs.layouts import LAYOUTS

ALL = envs.list_envs()


def test_batched_like_batches_every_leaf_as_its_reference_without_changing_values():
    """Loop carries enter batched (envs.base.batched_like): under vmap a zero or a constant
    comes out batched (out_axes=None refuses it), with its value, keys and bools included;
    outside vmap it is the tree as given."""
    from envs.base import batched_like

    tree = {"zeros": jnp.zeros((2, 3)), "flag": jnp.array(True), "key": jax.random.key(3),
            "n": jnp.int32(7)}
    xs = jnp.arange(4.0)
    jax.vmap(lambda x: tree, out_axes=None)(xs)  # constants stay unbatched ...
    with pytest.raises(ValueError):
        jax.vmap(lambda x: batched_like(tree, x), out_axes=None)(xs)  # ... until batched
    for like in (xs, xs > 1, jax.random.split(jax.random.key(0), 4)):
        out = jax.vmap(lambda x: batched_like(tree, x))(like)
        assert out["zeros"].shape == (4, 2, 3) and not out["zeros"].any()
        assert out["flag"].all() and (out["n"] == 7).all()
        assert (jax.random.key_data(out["key"]) == jax.random.key_data(tree["key"])).all()
    same = batched_like(tree, jnp.float32(jnp.nan))  # any value of `like`, NaN included
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(
        jax.random.key_data(a) == jax.random.key_data(b)) if jnp.issubdtype(
            a.dtype, jax.dtypes.prng_key) else jnp.all(a == b)), same, tree))


def test_registry_lists_every_env_and_rejects_unknown_names():
    for name in ("antmaze-u", "antmaze-u-easy", "antmaze-u-moderate", "antmaze-bottleneck",
                 "antmaze-s", "antmaze-pi", "antmaze-complex", "antmaze-complex-single",
                 "reacher3d-wall", "point-maze-u"):
        assert name in ALL
    with pytest.raises(ValueError, match="valid names: .*antmaze-u"):
        envs.make("antmaze-x")
    with pytest.raises(ValueError, match="bad override"):
        envs.make("point-maze-u", speeed=2.0)
    with pytest.raises(ValueError, match="goal_setting"):
        envs.make("point-maze-u", goal_setting="sometimes")


@pytest.mark.parametrize("name,lo,hi", [
    ("u", (-4, -4), (20, 20)), ("s", (-4, -4), (36, 36)), ("pi", (-12, -4), (28, 36)),
    ("complex", (-4, -4), (52, 52)), ("bottleneck", (-4, -4), (20, 20)),
])
def test_layout_bounds_match_reference(name, lo, hi):
    lay = LAYOUTS[name]
    assert lay.goal_low == lo and lay.goal_high == hi


def test_free_space_matches_hand_checked_points():
    u = LAYOUTS["u"]
    pts = np.array([[0, 0], [0, 16], [16, 8], [4, 8], [-6, 0], [21, 0]], np.float32)
    np.testing.assert_array_equal(u.free_space(pts), [True, True, True, False, False, False])
    b = LAYOUTS["bottleneck"]
    pts = np.array([[16, 8], [13, 8], [19, 8], [16, 4]], np.float32)
    np.testing.assert_array_equal(b.free_space(pts), [True, False, False, True])
    # The released pi-maze sampler missed the wall cell at (8, 24); ours has it.
    assert not LAYOUTS["pi"].free_space(np.array([[8.0, 24.0]]))[0]
    assert LAYOUTS["pi"].free_space(np.array([[16.0, 0.0]]))[0]


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_random_goals_always_lie_in_free_space(layout, key):
    env = envs.make("point-maze-u")  # goal sampler is shared by every GoalEnv
    env.layout = LAYOUTS[layout]
    env.goal_low = np.asarray(env.layout.goal_low, np.float32)
    env.goal_high = np.asarray(env.layout.goal_high, np.float32)
    goals = jax.jit(jax.vmap(env.sample_goal))(jax.random.split(key, 4000))
    assert bool(jnp.all(env.free_space(goals)))
    assert float(jnp.std(goals[:, 0])) > 3.0  # spread over the maze, not a fallback point


def test_eval_goals_and_starts_match_reference():
    expect = {"antmaze-u": [(0, 16)], "antmaze-bottleneck": [(0, 16)], "antmaze-s": [(32, 32)],
              "antmaze-pi": [(16, 0)], "antmaze-u-easy": [(16, 0)],
              "antmaze-u-moderate": [(16, 16)],
              "antmaze-complex": [(40, 8), (16, 48), (40, 48), (16, 32)]}
    from envs.ant_maze import ANT_MAZES

    for name, goals in expect.items():
        layout = {"antmaze-u-easy": "u", "antmaze-u-moderate": "u"}.get(
            name, name.removeprefix("antmaze-"))
        registered = envs._REGISTRY[name].keywords.get("eval_goals", ANT_MAZES[layout])
        np.testing.assert_allclose(registered, goals)
        assert LAYOUTS[layout].start == (0.0, 0.0)


def test_point_maze_contract_and_walls(key):
    env = envs.make("point-maze-u", goal_setting="random")
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    s = reset(jax.random.split(key, 256))
    assert s.obs.shape == (256, env.observation_size) and s.obs.dtype == jnp.float32
    assert s.info["goal"].shape == (256, 2)
    np.testing.assert_array_equal(env.achieved_goal(s.obs), s.info["achieved_goal"])
    # Random and wall-seeking actions never take the point into a wall.
    for t in range(300):
        k = jax.random.fold_in(key, t)
        toward_wall = jnp.broadcast_to(jnp.array([0.0, 1.0]), (256, 2))
        a = jnp.where(t % 3 == 0, toward_wall, jax.random.uniform(k, (256, 2), minval=-1,
                                                                  maxval=1))
        s = step(s, a)
        assert bool(jnp.all(env.free_space(s.info["achieved_goal"])))
    assert bool(jnp.all(jnp.isfinite(s.obs)))
    assert int(s.info["steps"][0]) == 300 and float(s.done[0]) == 1.0
    again = reset(jax.random.split(key, 256))  # deterministic for a key
    np.testing.assert_array_equal(again.obs, reset(jax.random.split(key, 256)).obs)


def test_reward_is_eq1():
    env = envs.make("point-maze-u")
    s = env.reset_with_goal(jax.random.key(0), jnp.array([0.3, 0.0]))
    s = env.step(s, jnp.zeros(2))
    d = float(jnp.linalg.norm(s.info["achieved_goal"] - s.info["goal"]))
    assert float(s.reward) == (0.0 if d <= 0.5 else -1.0)


def test_reacher_forward_kinematics_matches_mujoco():
    from envs.reacher import REACHER_XML, end_effector

    m = mujoco.MjModel.from_xml_string(REACHER_XML)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, 7)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(end_effector(jnp.asarray(q, jnp.float32)), d.site_xpos[site],
                                   atol=1e-5)
    np.testing.assert_allclose(end_effector(jnp.zeros(7)), [0.98928, -0.188, 0.0], atol=1e-5)


def test_ant_model_matches_reference():
    from envs.ant_maze import AntMaze

    env = AntMaze("u")
    m = env.mj_model
    assert m.opt.timestep == 0.02 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.nu == 8 and np.all(m.actuator_ctrlrange == [-30, 30])
    assert np.all(m.actuator_gear[:, 0] == 1)
    np.testing.assert_allclose(m.qpos0[:3], [0, 0, 0.75])
    assert np.all(m.qpos0[7:] == 0)
    assert env.observation_size == 29 and env.frame_skip == 5
    # The numeric MJX reads comes first in <custom> (mjx_notes trap 2), and is what we set.
    assert env.collision_summary()["max_geom_pairs_read"] == 8


def test_upright_is_the_sign_of_the_torsos_z_axis_height_in_mujoco():
    """AntMaze.upright against C MuJoCo's torso frame (xmat's zz entry after mj_forward) for
    random, unnormalised quaternions (a reset's noise leaves them so), the hand-worked
    standing and flipped ones; robots that cannot fall over are always upright."""
    from envs.ant_maze import AntMaze

    env = AntMaze("u")
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    rng = np.random.default_rng(0)
    quats = np.concatenate([[[1, 0, 0, 0], [0, 1, 0, 0], [0.5, 0, 0.866, 0],
                             [0.866, 0, 0.5, 0]], rng.normal(size=(64, 4)) * 1.3])
    obs = np.zeros((len(quats), env.observation_size), np.float32)
    want = []
    for i, q in enumerate(quats):
        d.qpos[:] = m.qpos0
        d.qpos[3:7] = q
        mujoco.mj_forward(m, d)  # normalises the quaternion it reads, as MJX does
        want.append(d.xmat[torso].reshape(3, 3)[2, 2] > 0)
        obs[i, 3:7] = q
    got = np.asarray(env.upright(jnp.asarray(obs)))
    np.testing.assert_array_equal(got[:4], [True, False, False, True])
    np.testing.assert_array_equal(got, want)
    state = jax.jit(env.reset)(jax.random.key(0))
    assert bool(env.upright(state.obs))
    for name in ("point-maze-u", "reacher3d-wall"):
        other = envs.make(name)
        assert np.asarray(other.upright(jnp.zeros((3, other.observation_size)))).tolist() == [
            True] * 3


def test_ant_without_walls_is_the_same_ant_on_an_open_floor():
    """walls=False (the speed baseline of the walls-cost target) drops the wall geoms and
    nothing else: same bodies, joints, actuators and options; every goal-box point is free."""
    from envs.ant_maze import AntMaze

    walled, open_ = envs.make("antmaze-u"), envs.make("antmaze-u", walls=False)
    a, b = walled.mj_model, open_.mj_model
    assert a.ngeom - b.ngeom == len(walled.layout.walls) > 0
    assert (a.nbody, a.njnt, a.nu, a.nq) == (b.nbody, b.njnt, b.nu, b.nq)
    np.testing.assert_array_equal(a.qpos0, b.qpos0)
    assert open_.collision_summary()["walls"] == 0 and open_.name == "antmaze-u-no-walls"
    np.testing.assert_array_equal(open_.goal_low, walled.goal_low)
    inside_wall = np.array([[8.0, 8.0]])  # the U's central wall
    assert not bool(walled.free_space(inside_wall)[0]) and bool(open_.free_space(inside_wall)[0])
    assert isinstance(open_, AntMaze)


def _c_mujoco_rollout(xml, qpos, qvel, actions, frame_skip, iterations=None):
    m = mujoco.MjModel.from_xml_string(xml)
    if iterations is not None:
        m.opt.iterations = iterations
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    out = []
    for a in actions:
        d.ctrl[:] = a
        for _ in range(frame_skip):
            mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


# Each compile of the RK4 ant's rollout costs CI about half a minute, so the MJX tests share one:
# 16 ants, 40 steps per call, actions given (the gait test drives 16 copies of one ant).
ANTS, CHUNK = 16, 40
# Long physics rollouts cost more to run than to compile: they are compiled at XLA's own LLVM
# level (3), not the suite's 0 (conftest.py). On this project's CPU the torso-in-wall test
# took 87 s with its rollout at level 0 and 27 s at level 3.
ROLLOUT_OPTIONS = {"xla_backend_optimization_level": 3}


def _compiled_rollout(env):
    """A jitted scan of vmapped env steps: (state, actions (T, B, nu)) -> (qpos, xy) per step."""
    def one_step(s, a):
        s = jax.vmap(env.step)(s, a)
        return s, (s.pipeline_state.qpos, s.info["achieved_goal"])

    return jax.jit(lambda s, a: jax.lax.scan(one_step, s, a), compiler_options=ROLLOUT_OPTIONS)


@pytest.fixture(scope="module")
def ant_rk4():
    from envs.ant_maze import AntMaze

    env = AntMaze("u")
    # reset jitted too: run eagerly, MJX's forward pass dispatches op by op (about a minute).
    return env, jax.jit(jax.vmap(env.reset)), _compiled_rollout(env)


@pytest.fixture(scope="module")
def ant_euler():
    """The Euler option's rollout (`ant_rk4`'s reset serves it: the integrator acts in step)."""
    from envs.ant_maze import AntMaze

    env = AntMaze("u", integrator="Euler")
    return env, _compiled_rollout(env)


def _roll(roll, state, actions):
    """Chunks of CHUNK steps through the shared compiled rollout: (qpos, xy) per step."""
    qpos, xy = [], []
    for c in range(0, len(actions), CHUNK):
        state, (q, g) = roll(state, jnp.asarray(actions[c:c + CHUNK]))
        qpos.append(np.asarray(q))
        xy.append(np.asarray(g))
    return np.concatenate(qpos), np.concatenate(xy)


def test_mjx_ant_agrees_with_c_mujoco_short_horizon(ant_rk4):
    env, reset, roll = ant_rk4
    s = reset(jax.random.split(jax.random.key(3), ANTS))
    actions = np.random.default_rng(0).uniform(-30, 30, (CHUNK, ANTS, 8)).astype(np.float32)
    mjx_q, _ = _roll(roll, s, actions)
    q0, v0 = (np.asarray(s.pipeline_state.qpos[0]), np.asarray(s.pipeline_state.qvel[0]))
    ref = _c_mujoco_rollout(env.xml, q0, v0, actions[:10, 0], 5)
    # Released fidelity: C MuJoCo's default 100 solver iterations vs our 4.
    ref100 = _c_mujoco_rollout(env.xml, q0, v0, actions[:10, 0], 5, iterations=100)
    np.testing.assert_allclose(mjx_q[:10, 0, :3], ref[:, :3], atol=0.05)
    np.testing.assert_allclose(ref[:, :3], ref100[:, :3], atol=0.05)


def _c_backend_rollout(env, keys, actions):
    """qpos per step of envs reset from `keys` (any batch shape) and stepped by `actions`
    (steps, *batch, nu), jitted and vmapped over every batch axis."""
    def one(k, a):
        def body(s, a):
            s = env.step(s, a)
            return s, s.pipeline_state.qpos
        return jax.lax.scan(body, env.reset(k), a)[1]

    f = one
    for _ in range(keys.ndim):
        f = jax.vmap(f, (0, 1))
    return np.asarray(jax.jit(f)(keys, actions))


def test_c_mujoco_backend_is_mj_step_under_jit_and_vmap():
    """physics='mujoco': 2 x 3 ants (two vmap levels, rows spread over the thread pool) in a
    jitted scan end where a warm-started mj_step loop with the released solver puts them,
    to float32 rounding, after 10 env steps; one ant stepped alone is bitwise its batch row."""
    env = envs.make("antmaze-u", physics="mujoco")
    assert env.backend == "mujoco"
    keys = jax.random.split(jax.random.key(3), 6).reshape(2, 3)
    actions = np.random.default_rng(0).uniform(-30, 30, (10, 2, 3, 8)).astype(np.float32)
    q = _c_backend_rollout(env, keys, actions)
    assert q.shape == (2, 3, 10, 15)
    starts = jax.vmap(jax.vmap(env.reset))(keys).pipeline_state
    for i, j in ((0, 0), (1, 2)):
        ref = _c_mujoco_rollout(env.xml, np.asarray(starts.qpos[i, j]),
                                np.asarray(starts.qvel[i, j]), actions[:, i, j], 5,
                                iterations=100)
        np.testing.assert_allclose(q[i, j], ref, atol=2e-5)
    alone = _c_backend_rollout(env, keys[1, 2][None], actions[:, 1, 2][:, None])
    np.testing.assert_array_equal(alone[0], q[1, 2])


def test_c_backends_wall_bodies_are_the_same_walls():
    """The C backend's ant model puts each wall in a static body (a cheaper broadphase,
    `ant_maze_xml(wall_bodies=...)`): 16 ants shot at the walls hit them, and end where they
    end with the walls in the world body, to the contacts' order."""
    from envs.ant_maze import C_SOLVER, ant_maze_xml

    env = envs.make("antmaze-u", physics="mujoco")
    world = ant_maze_xml(env.layout.walls_array, **C_SOLVER)
    assert env.c_xml != world and env.c_xml.count("<body name=\"wall_") == len(env.layout.walls)
    ang = np.linspace(0, 2 * np.pi, ANTS, endpoint=False)
    ctrl = np.random.default_rng(1).uniform(-30, 30, (ANTS, 100 * env.frame_skip, 8))
    finals, wall_contacts = [], 0
    for xml in (world, env.c_xml):
        m = mujoco.MjModel.from_xml_string(xml)
        state = np.zeros((ANTS, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        state[:, 1:1 + m.nq] = m.qpos0
        state[:, 1 + m.nq:3 + m.nq] = 6 * np.stack([np.cos(ang), np.sin(ang)], -1)
        out, _ = mujoco.rollout.rollout(m, mujoco.MjData(m), state, ctrl)
        finals.append(out[:, -1])
        walls = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wall_{k}")
                 for k in range(len(env.layout.walls))}
        d = mujoco.MjData(m)
        back = ANTS // 2  # shot along -x, at the outer wall 4 units behind the start
        mujoco.mj_setState(m, d, state[back], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for a in ctrl[back]:
            d.ctrl[:] = a
            mujoco.mj_step(m, d)
            wall_contacts += sum(int(c.geom1 in walls or c.geom2 in walls)
                                 for c in d.contact[:d.ncon])
    assert wall_contacts > 20  # that ant did press on a wall (counted over both models)
    np.testing.assert_allclose(finals[1], finals[0], atol=1e-6)


def test_c_mujoco_backend_reacher_agrees_with_mjx():
    """No contacts and the released solver settings in both: the arm's two backends agree."""
    mjx_env, c_env = envs.make("reacher3d-wall"), envs.make("reacher3d-wall", physics="mujoco")
    keys = jax.random.split(jax.random.key(0), 4)
    actions = np.random.default_rng(1).uniform(-20, 20, (10, 4, 7)).astype(np.float32)
    np.testing.assert_allclose(_c_backend_rollout(c_env, keys, actions),
                               _c_backend_rollout(mjx_env, keys, actions), atol=1e-4)


def test_physics_backend_names_are_checked():
    with pytest.raises(ValueError, match="physics='bullet'; allowed: mjx, mujoco"):
        envs.make("antmaze-u", physics="bullet")
    with pytest.raises(ValueError, match="physics_threads=0; must be an int >= 1"):
        envs.make("antmaze-u", physics="mujoco", physics_threads=0)
    with pytest.raises(ValueError, match="physics_threads=2 .* needs physics='mujoco'"):
        envs.make("reacher3d-wall", physics_threads=2)


def test_c_mujoco_pool_size_does_not_change_the_physics():
    """Each row's solver starts cold, so one thread and a pool give bitwise the same ants."""
    one = envs.make("antmaze-u", physics="mujoco", physics_threads=1)
    pool = envs.make("antmaze-u", physics="mujoco", physics_threads=3)
    assert (one.physics_threads, pool.physics_threads) == (1, 3)
    keys = jax.random.split(jax.random.key(5), 6)
    actions = np.random.default_rng(2).uniform(-30, 30, (4, 6, 8)).astype(np.float32)
    np.testing.assert_array_equal(_c_backend_rollout(one, keys, actions),
                                  _c_backend_rollout(pool, keys, actions))


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_ant_torso_never_enters_a_wall(ant_rk4, ant_euler, integrator, key):
    """Also for the Euler option: its ant stops at the walls as the faithful one does."""
    _, reset, roll = ant_rk4
    if integrator == "Euler":
        roll = ant_euler[1]
    s = reset(jax.random.split(key, ANTS))
    # Shoot the ant at the walls: a torso velocity of 12 units/s in 16 directions. (At 6
    # units/s most ants stopped 0.4-2.8 units short of every wall on this project's CPU.)
    ang = jnp.linspace(0, 2 * np.pi, ANTS, endpoint=False)
    qvel = s.pipeline_state.qvel.at[:, 0].set(12 * jnp.cos(ang)).at[:, 1].set(12 * jnp.sin(ang))
    s = s.replace(pipeline_state=s.pipeline_state.replace(qvel=qvel))
    actions = np.random.default_rng(1).uniform(-30, 30, (4 * CHUNK, ANTS, 8)).astype(np.float32)
    _, xy = _roll(roll, s, actions)  # (T, ANTS, 2)
    assert np.all(np.isfinite(xy))
    w = LAYOUTS["u"].walls_array
    inside = ((xy[..., None, 0] > w[:, 0] + 0.05) & (xy[..., None, 0] < w[:, 1] - 0.05)
              & (xy[..., None, 1] > w[:, 2] + 0.05) & (xy[..., None, 1] < w[:, 3] - 0.05))
    assert not inside.any()
    # They did meet the walls: the torso (radius 0.25) came within 0.5 of a wall for most ants
    # (measured: 14 and 13 of 16, RK4 and Euler, closest 0.23-0.25; at 6 units/s, 1 of 16).
    met_wall = ~LAYOUTS["u"].free_space(xy, margin=0.5).all(axis=0)  # per ant, over steps
    assert met_wall.sum() >= ANTS // 2, met_wall


def test_euler_option_keeps_the_ants_gait_close_to_rk4(ant_rk4, ant_euler):
    """The faster integrator option: under a fixed open-loop gait the torso covers about as
    much ground (path length, 16 ants from the same 16 reset-noise starts) as with the faithful
    RK4 model. Where it ends up is not compared: the net displacement of one gait is chaotic
    (contacts; a change of XLA flags alone moved one ant's by a metre), and over these 16 ants
    Euler's mean net displacement is 2.36 against RK4's 1.47, in another direction, as is RK4's
    own at half the timestep (1.83); the path lengths are 9.46, 10.56 and 9.85."""

    t = jnp.arange(3 * CHUNK) * 0.1
    phase = jnp.array([0, 0.5, 1, 1.5, 1, 1.5, 0, 0.5]) * np.pi
    gait = np.asarray(30 * jnp.sin(2 * np.pi * 1.0 * t[:, None] + phase[None]))
    gait = np.repeat(gait[:, None], ANTS, axis=1)
    _, reset, roll_rk4 = ant_rk4
    roll_eul = ant_euler[1]
    # The Euler model's reset is the RK4 one's (the integrator acts in step only).
    start = reset(jax.random.split(jax.random.key(0), ANTS))
    covered = {}
    for integ, roll in (("RK4", roll_rk4), ("Euler", roll_eul)):
        _, xy = _roll(roll, start, gait)
        assert np.all(np.isfinite(xy)), integ
        covered[integ] = np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum(0).mean()
    assert covered["RK4"] > 2.0, covered  # the gait does move the ant
    assert abs(covered["Euler"] - covered["RK4"]) <= 0.25 * covered["RK4"], covered


def _python(code: str, xla_flags: str | None, **extra_env) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", xla_cpu.KEEP_DEFAULTS)} | extra_env
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120, check=True)


@pytest.mark.skipif(not jaxlib.__version__.startswith(xla_cpu.CHECKED_JAXLIB),
                    reason="the XLA CPU flags are only set on checked jaxlib versions")
def test_importing_envs_sets_the_xla_cpu_flags_unless_told_otherwise():
    show = "import os, {mod}; print('XLA_FLAGS=' + os.environ.get('XLA_FLAGS', ''))"

    def flags(mod, xla_flags=None, **env):
        out = _python(show.format(mod=mod), xla_flags, **env).stdout
        return out.split("XLA_FLAGS=")[-1].split()

    ours = [f"{k}={v}" for k, v in xla_cpu.FLAGS.items()]
    for mod in ("envs", "beag_jax"):
        assert flags(mod) == ours
    emitters, ynn = xla_cpu.FLAGS
    kept = flags("envs", f"{emitters}=true --xla_cpu_enable_fast_math")
    assert kept == [f"{emitters}=true", "--xla_cpu_enable_fast_math", f"{ynn}="]
    assert flags("envs", **{xla_cpu.KEEP_DEFAULTS: "1"}) == []
    late = _python("import jax; jax.numpy.zeros(1).block_until_ready(); import envs", None)
    assert " ".join(ours) + " could not be set" in late.stderr


def test_importing_envs_prints_nothing_about_the_warp_backend():
    """MJX prints `Failed to import warp: ...` on stdout when Warp is absent (as here and in
    CI); `envs` swallows exactly those lines, so the CLI's output starts with its own."""
    show = "import {mod}; print('ready')"
    for mod in ("envs", "beag_jax"):
        assert _python(show.format(mod=mod), None).stdout == "ready\n", mod
    if importlib.util.find_spec("warp") is None:  # the notice itself, straight from MJX
        assert "Failed to import warp" in _python(show.format(mod="brax.envs.base"), None).stdout


# Every joint type on one chain that falls onto a floor (contacts, a joint limit, a motor).
_JOINTS_XML = """
<mujoco>
  <option timestep="0.01" integrator="RK4"/>
  <worldbody>
    <geom type="plane" size="5 5 0.1"/>
    <body pos="0 0 0.4">
      <freejoint/>
      <geom type="box" size="0.1 0.2 0.05" mass="1"/>
      <body pos="0.2 0 0">
        <joint name="ball" type="ball" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04"/>
        <body pos="0.3 0 0">
          <joint name="hinge" type="hinge" axis="0 1 0" range="-60 60" limited="true"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03"/>
          <body pos="0.2 0 0">
            <joint name="slide" type="slide" axis="1 0 0" damping="1"/>
            <geom type="sphere" size="0.05"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="hinge" gear="2"/></actuator>
</mujoco>
"""


def _random_state(model, rng):
    qpos = model.qpos0.copy()
    qpos[:3] += rng.uniform(-0.1, 0.1, 3)
    for adr in (3, 7):  # the free joint's and the ball's quaternions
        q = rng.normal(size=4)
        qpos[adr:adr + 4] = q / np.linalg.norm(q)
    qpos[11:] = rng.uniform(-0.5, 0.5, 2)
    return qpos, rng.normal(0.0, 2.0, model.nv)


def test_integrate_pos_matches_mujoco():
    from envs.physics import make_integrate_pos

    model = mujoco.MjModel.from_xml_string(_JOINTS_XML)
    integrate = jax.jit(make_integrate_pos(model), static_argnums=2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        qpos, qvel = _random_state(model, rng)
        want = qpos.copy()
        mujoco.mj_integratePos(model, want, qvel, 0.013)
        got = integrate(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), 0.013)
        np.testing.assert_allclose(got, want, atol=2e-6)


def test_rolled_rk4_matches_mjx_step():
    """The envs' physics step (RK4's stages in one rolled loop) against mjx.step, 40 substeps
    through a fall onto the floor, with a motor pushing."""
    from mujoco import mjx

    from envs.physics import make_physics_step

    model = mujoco.MjModel.from_xml_string(_JOINTS_XML)
    m = mjx.put_model(model)
    qpos, qvel = _random_state(model, np.random.default_rng(1))
    d = mjx.make_data(m).replace(qpos=jnp.asarray(qpos, jnp.float32),
                                 qvel=jnp.asarray(qvel, jnp.float32),
                                 ctrl=jnp.ones(1, jnp.float32))
    ours, ref = make_physics_step(model, m), lambda x: mjx.step(m, x)

    def roll(step):
        return jax.jit(lambda d: jax.lax.scan(lambda x, _: (step(x), (x.qpos, x.qvel)), d,
                                              None, length=40)[1])

    (q1, v1), (q2, v2) = roll(ours)(d), roll(ref)(d)
    assert float(jnp.min(q2[:, 2])) < 0.3  # it did fall onto the floor
    np.testing.assert_allclose(q1, q2, atol=1e-4)
    np.testing.assert_allclose(v1, v2, atol=1e-3)
