"""The trainer end to end on point-maze-u with tiny configs: contracts, vmap, determinism,
config refusals, resume, checkpoint faults, a learning check and the CLI."""

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs
from beag_jax.agent import AgentConfig
from beag_jax.buffer import BufferConfig
from beag_jax.config import TrainConfig, get_preset
from beag_jax.graph import GraphConfig
from beag_jax.networks import NetworkConfig
from beag_jax.run import seed_keys, train_run
from beag_jax.train import make_train
from tests import subprocess_xla_flags

TINY_AGENT = AgentConfig(networks=NetworkConfig(hidden=(32, 32)), lr_actor=1e-3,
                         target_update_every=1, polyak=0.95)


def assert_same_metrics(a_rows, b_rows, rel=1e-5, abs=1e-6):
    """Row by row, every key but the host's clock (time/*), which no two runs share."""
    assert len(a_rows) == len(b_rows)
    for a, b in zip(a_rows, b_rows, strict=True):
        for k in a:
            if not k.startswith("time/"):
                assert a[k] == pytest.approx(b[k], rel=rel, abs=abs), (k, a.get("seed"))


def tiny(**kw) -> TrainConfig:
    env = envs.make("point-maze-u")
    cfg = get_preset("paper", "point-maze-u", env)
    base = dict(num_envs=2, episode_length=40, tau_t=15, batch_size=32, warmup_episodes=2,
                episodes_per_epoch=2, eval_episodes=2, total_env_steps=2 * 40 * 2 + 3 * 80,
                updates_per_env_step=0.5, weight_refresh_steps=20, agent=TINY_AGENT,
                graph=GraphConfig(max_nodes=64, delta0=4.0),
                buffer=BufferConfig(capacity_episodes=16, her_max_offset=20))
    base.update(kw)
    return dataclasses.replace(cfg, **base)


def _env(cfg):
    return envs.make(cfg.env, max_episode_steps=cfg.horizon(envs.make(cfg.env)))


@pytest.fixture(scope="module")
def compiled():
    cfg = tiny()
    env = envs.make("point-maze-u", max_episode_steps=40)
    tr = make_train(cfg, env)
    return cfg, tr, jax.jit(jax.vmap(tr.init)), jax.jit(jax.vmap(tr.epoch))


def test_epoch_contract_and_metrics(compiled):
    cfg, tr, init, epoch = compiled
    state = init(seed_keys(0, [0, 1]))
    shapes = jax.tree.map(lambda x: (x.shape, x.dtype), state)
    state, m = epoch(state)
    assert jax.tree.map(lambda x: (x.shape, x.dtype), state) == shapes  # fixed shapes
    for k in ("eval/success", "eval/success_strict", "train/success", "graph/nodes",
              "graph/cut", "critic/loss_q1", "actor/loss", "train/nonfinite", "train/env_steps"):
        assert m[k].shape == (2,), k
        assert np.all(np.isfinite(np.asarray(m[k]))), k
    warm = cfg.warmup_rounds * cfg.warmup_parallel * 40
    np.testing.assert_array_equal(m["train/env_steps"], warm + tr.steps_per_epoch)
    assert int(m["graph/nodes"][0]) >= 36


@pytest.mark.parametrize("warmup_envs,episodes", [(None, 6), (3, 6), (4, 8), (2, 6)])
def test_warmup_episodes_run_in_parallel_and_hand_over_the_buffer(warmup_envs, episodes):
    """However many warm-up episodes run at once, the buffer holds them all as finished
    episodes and the training envs write the slots right after them."""
    cfg = tiny(warmup_episodes=6, warmup_envs=warmup_envs)
    tr = make_train(cfg, envs.make("point-maze-u", max_episode_steps=40))
    assert tr.warmup_steps == episodes * 40
    ts = jax.jit(tr.init)(jax.random.key(0))
    buf = ts.buffer
    assert int(buf.num_finished) == episodes and int(buf.ptr) == episodes
    np.testing.assert_array_equal(buf.slots, [episodes, episodes + 1])
    assert int(ts.env_steps) == episodes * 40
    moved = np.abs(np.diff(np.asarray(buf.obs[:, :, :2]), axis=1)).sum(axis=(1, 2))
    assert np.all(moved[:episodes] > 0) and np.all(moved[episodes:] == 0)


def test_vmap_over_seeds_equals_single_seed_and_is_deterministic(compiled):
    _, tr, init, epoch = compiled
    keys = seed_keys(0, [0, 1])
    _, m2 = epoch(init(keys))
    _, m1 = epoch(init(keys[1:]))
    for k in ("eval/final_dist", "graph/nodes", "train/final_dist"):
        np.testing.assert_allclose(m2[k][1], m1[k][0], rtol=1e-4, atol=1e-4)
    _, again = epoch(init(keys))
    for k in m2:
        np.testing.assert_array_equal(m2[k], again[k])  # bitwise for a fixed key


@pytest.mark.parametrize("n_updates,target_every", [(10, 10), (4, 10), (3, 10), (4, 1)])
def test_static_update_schedules_equal_the_traced_rules(n_updates, target_every):
    """run_updates' layouts (10: actor and Polyak delays static; 4: the actor's; 3: traced;
    Polyak every update: static) give, over two vector steps, the parameters of plain TD3
    steps with the traced rules."""
    from beag_jax.agent import make_agent
    from beag_jax.losses import Transition
    from beag_jax.train import run_updates

    env = envs.make("point-maze-u")
    agent = make_agent(dataclasses.replace(TINY_AGENT, target_update_every=target_every), env)
    data = jax.random.normal(jax.random.key(1), (256, 2 * 4 + 2 + 2))

    def sample(k):
        rows = data[jax.random.randint(k, (32,), 0, 256)]
        return Transition(rows[:, :4], jnp.tanh(rows[:, 4:6]), rows[:, 6:10], rows[:, 10:],
                          -(rows[:, 0] > 0).astype(jnp.float32))

    state = ref = agent.init(jax.random.key(0))
    fast = jax.jit(lambda s, k: run_updates(agent, s, sample, k, n_updates, 2, target_every))
    step = jax.jit(agent.update)
    for key in jax.random.split(jax.random.key(2), 2):
        state, m = fast(state, key)
        for k in jax.random.split(key, n_updates):
            k_s, k_l = jax.random.split(k)
            ref, _ = step(ref, sample(k_s), k_l)
    assert int(state.steps) == int(ref.steps) == 2 * n_updates
    assert float(m["train/nonfinite"]) == 0.0
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(state), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    poisoned = jax.jit(lambda s, k: run_updates(
        agent, s, lambda k_: sample(k_)._replace(reward=jnp.full(32, jnp.nan)), k, n_updates,
        2, target_every))
    same, m = poisoned(state, jax.random.key(3))
    assert float(m["train/nonfinite"]) == 1.0
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(same), strict=True):
        np.testing.assert_array_equal(a, b)


def test_nonfinite_updates_are_discarded_and_reported(compiled):
    """Every batch of the first epoch comes from warm-up episodes; poisoned with NaN, each
    vector step's updates are thrown away: the agent leaves the epoch exactly as it entered."""
    _, _, init, epoch = compiled
    state = init(seed_keys(0, [0]))
    state = state.replace(buffer=state.buffer.replace(obs=state.buffer.obs * jnp.nan))
    before = jax.tree.leaves(state.agent)
    before = [np.asarray(x) for x in before]
    state, m = epoch(state)
    assert float(m["train/nonfinite"][0]) == 1.0
    for a, b in zip(before, jax.tree.leaves(state.agent), strict=True):
        np.testing.assert_array_equal(a, np.asarray(b))


def test_evaluation_does_not_change_training_state(compiled):
    _, tr, init, epoch = compiled
    state = init(seed_keys(0, [0]))
    state, _ = epoch(state)
    host = lambda s: [np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(  # noqa: E731
        x.dtype, jax.dtypes.prng_key) else x) for x in jax.tree.leaves(s)]
    before = host(state)
    jax.jit(jax.vmap(tr.evaluate))(state)  # the state is not donated: it must not change
    for a, b in zip(before, host(state), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kw,field", [
    ({"tau_t": 40}, "tau_t"),
    ({"num_envs": 0}, "num_envs"),
    ({"graph": GraphConfig(max_nodes=10)}, "max_nodes"),
    ({"graph": GraphConfig(delta0=-1.0)}, "delta0"),
    ({"edge_weights": "manhattan"}, "edge_weights"),
    ({"env": "antmaze-q"}, "env"),
    ({"buffer": BufferConfig(capacity_episodes=3)}, "capacity_episodes"),
    ({"agent": AgentConfig(lr_critic=0.0)}, "lr_critic"),
    ({"integrator": "Verlet"}, "integrator"),
    ({"warmup_envs": 15}, "warmup_envs"),
    ({"failure_rule": "per_episode"}, "failure_rule"),
    ({"integrator": "Euler"}, "integrator"),  # point-maze-u has no MuJoCo model
    ({"physics": "bullet"}, "physics"),
    ({"physics": "mujoco"}, "physics"),  # nor here
    ({"physics_threads": 2}, "physics_threads"),  # C MuJoCo's pool, without C MuJoCo
    ({"max_geom_pairs": 6}, "max_geom_pairs=6: only the ant mazes"),  # no walls to pair
    ({"max_geom_pairs": 0}, r"max_geom_pairs=0; allowed: an int >= 1"),
    ({"constant_weight": -1.0}, "constant_weight=-1.0"),
    ({"permanent_cut": "no"}, "permanent_cut='no'; must be True or False"),
    ({"replan_after_refinement": 1}, "replan_after_refinement=1"),
    ({"refine_choice": "nearest"}, "refine_choice='nearest'; allowed"),
    ({"refine_choice": "on_path", "refine_trigger": "released"}, "needs refine_trigger='path'"),
])
def test_bad_configs_are_refused_before_compiling(kw, field):
    cfg = tiny(**kw)
    with pytest.raises(ValueError, match=field):
        make_train(cfg, envs.make("point-maze-u", max_episode_steps=40))


@pytest.mark.parametrize("episodes,num_envs,run", [(15, 8, 8), (16, 8, 16), (3, 8, 8),
                                                     (15, 1, 15), (128, 128, 128)])
def test_an_epoch_runs_whole_rounds_of_parallel_episodes(episodes, num_envs, run):
    cfg = tiny(episodes_per_epoch=episodes, num_envs=num_envs)
    env = envs.make("point-maze-u", max_episode_steps=40)
    assert cfg.episodes_per_epoch_run == run
    assert cfg.steps_per_epoch(env) == run * 40
    assert any("an epoch runs" in n for n in cfg.rounding_notes()) == (run != episodes)


@pytest.mark.parametrize("name,parallel,rounds", [("antmaze-u", 200, 1), ("antmaze-s", 250, 2),
                                                  ("antmaze-complex", 175, 4)])
def test_the_released_warm_ups_run_exactly_in_whole_rounds(name, parallel, rounds):
    cfg = get_preset("paper", name, envs.make(name))
    assert (cfg.warmup_parallel, cfg.warmup_rounds) == (parallel, rounds)
    assert parallel * rounds == cfg.warmup_episodes and cfg.rounding_notes()[1:] == []


def test_a_warm_up_rounded_up_to_whole_rounds_is_said():
    cfg = tiny(warmup_episodes=3, warmup_envs=2)  # 2 rounds of 2
    assert cfg.rounding_notes() == ["the warm-up runs 4 episodes (2 round(s) of 2 parallel "
                                    "envs), not warmup_episodes=3"]
    assert tiny().rounding_notes() == []


def test_env_steps_rounded_up_to_whole_epochs_are_said():
    env = envs.make("point-maze-u", max_episode_steps=40)
    assert tiny().rounding_notes(env) == []  # 80 of warm-up + 4 epochs of 80 = 400
    cfg = tiny(total_env_steps=410)
    assert cfg.num_epochs(env) == 5
    assert cfg.rounding_notes(env) == ["the run takes 480 env steps per seed (warm-up 80 + 5 "
                                       "epoch(s) of 80), not total_env_steps=410"]


def test_a_config_is_refused_with_another_environment():
    with pytest.raises(ValueError, match="env='point-maze-u', but the environment passed is "
                                         "'reacher3d-wall'"):
        make_train(tiny(), envs.make("reacher3d-wall"))


@pytest.mark.parametrize("built,cfg_kw", [
    ({"integrator": "Euler"}, {"integrator": "RK4"}),
    ({"max_geom_pairs": 6}, {"max_geom_pairs": 4}),
    ({"physics": "mujoco"}, {"physics": "mjx", "integrator": "RK4"}),
])
def test_an_env_built_with_other_physics_than_the_config_is_refused(built, cfg_kw):
    # config.json must describe the physics a run trained on: a resume rebuilds it from there.
    env = envs.make("antmaze-u", **built)
    cfg = dataclasses.replace(get_preset("paper", "antmaze-u", env), **cfg_kw)
    key = next(iter(built))
    match = (f"{key}={cfg_kw[key]!r}, but the environment passed was built with "
             f"{key}={built[key]!r}")
    with pytest.raises(ValueError, match=re.escape(match)):
        make_train(cfg, env)
    # The env's values named in the config are accepted, and so is None (the env's own).
    dataclasses.replace(cfg, **built).validate(env)
    if key != "physics":
        dataclasses.replace(cfg, **{key: None}).validate(env)


def test_the_trainer_sets_episode_length_and_goals_whatever_env_it_is_given():
    # Only physics is compared: the trainer runs cfg.horizon(env) steps and draws its goals.
    tiny(episode_length=40).validate(envs.make("point-maze-u", max_episode_steps=100,
                                               goal_setting="random"))


@pytest.mark.parametrize("kw,match", [
    ({"max_epochs": 0}, "max_epochs=0"), ({"time_budget_s": -1.0}, "time_budget_s=-1.0"),
    ({"checkpoint_every": 0}, "checkpoint_every=0"), ({"seeds": []}, "seeds=")])
def test_bad_run_arguments_are_refused_before_anything_is_written(tmp_path, kw, match):
    from beag_jax.run import train_run

    with pytest.raises(ValueError, match=match):
        train_run(tiny(), str(tmp_path / "run"), **{"seeds": 1, **kw})
    assert not (tmp_path / "run").exists()


def test_max_geom_pairs_reaches_the_mjx_model_and_is_checked():
    """The wall pairs MJX reads back from the built model are the config's; a count that
    would switch the walls off, or one C MuJoCo would ignore, is refused before any build."""
    from beag_jax.run import make_env

    name = "antmaze-u"
    paper = get_preset("paper", name, envs.make(name))
    assert make_env(paper).collision_summary()["max_geom_pairs_read"] == 8
    six = dataclasses.replace(paper, max_geom_pairs=6)
    assert make_env(six).collision_summary()["max_geom_pairs_read"] == 6
    for bad, match in [(0, "max_geom_pairs=0; allowed"), (True, "max_geom_pairs=True"),
                       (2.5, "max_geom_pairs=2.5")]:
        with pytest.raises(ValueError, match=match):
            dataclasses.replace(paper, max_geom_pairs=bad).env_kwargs()
        with pytest.raises(ValueError, match=match):
            envs.make(name, max_geom_pairs=bad)
    with pytest.raises(ValueError, match="only the ant mazes on MJX physics"):
        dataclasses.replace(six, physics="mujoco").env_kwargs()


def test_integrator_reaches_the_mujoco_model():
    from beag_jax.run import make_env

    for name in ("antmaze-u", "reacher3d-wall"):
        cfg = dataclasses.replace(get_preset("paper", name, envs.make(name)), integrator="Euler")
        assert make_env(cfg).mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        assert make_env(dataclasses.replace(cfg, integrator=None)).mj_model.opt.integrator == (
            mujoco.mjtIntegrator.mjINT_RK4)
        assert make_env(dataclasses.replace(cfg, physics="mujoco")).backend == "mujoco"
        assert make_env(dataclasses.replace(cfg, physics="mujoco", physics_threads=1)
                        ).physics_threads == 1


def test_config_json_round_trip_and_older_runs():
    from beag_jax.run import config_from_dict, config_to_dict

    cfg = dataclasses.replace(get_preset("paper", "antmaze-u", envs.make("antmaze-u")),
                              integrator="Euler", warmup_envs=64)
    d = json.loads(json.dumps(config_to_dict(cfg)))
    assert config_from_dict(d) == cfg
    del d["warmup_envs"], d["integrator"], d["failure_rule"]  # from before these fields
    old = config_from_dict(d)
    assert old.warmup_envs == old.num_envs and old.integrator is None
    assert old.failure_rule == "per_env"  # what those runs counted


def test_bad_compile_order_is_refused_before_tracing(tmp_path, monkeypatch):
    monkeypatch.setenv("BEAG_COMPILE_ORDER", "sideways")
    with pytest.raises(ValueError, match="BEAG_COMPILE_ORDER='sideways'; allowed"):
        train_run(tiny(), str(tmp_path / "run"), progress=False)
    assert not (tmp_path / "run").exists()  # refused before the run directory was made


def test_chained_compiles_start_when_the_one_before_is_done():
    from beag_jax.run import Compiling

    log = []

    class Lowered:
        def __init__(self, name):
            self.name = name

        def compile(self):
            log.append(("start", self.name))
            time.sleep(0.05)
            log.append(("end", self.name))
            return self.name

    a = Compiling(Lowered("a"))
    b = Compiling(Lowered("b"), after=a)
    c = Compiling(Lowered("c"), after=b)
    assert (c.result(), b.result(), a.result()) == ("c", "b", "a")
    assert log == [("start", "a"), ("end", "a"), ("start", "b"), ("end", "b"),
                   ("start", "c"), ("end", "c")]
    assert all(x.seconds >= 0.05 for x in (a, b, c))  # each its own compile, not the wait


def test_unknown_preset():
    with pytest.raises(ValueError, match="preset"):
        get_preset("fastest", "point-maze-u", envs.make("point-maze-u"))


def test_released_preset_builds_and_runs_one_epoch():
    env = envs.make("point-maze-u", max_episode_steps=40)
    rel = get_preset("released-code", "point-maze-u", env)
    assert rel.graph.layout == "random" and rel.planner.flat_penalty == 1000.0
    # Half the paper's tau_t, as released (100 vs 200); the point maze's paper tau_t is 30.
    assert rel.tau_t == 15 and rel.edge_weights == "constant"
    assert rel.permanent_cut and not get_preset("paper", "point-maze-u", env).permanent_cut
    ant = envs.make("antmaze-u")
    assert get_preset("released-code", "antmaze-u", ant).tau_t == 100
    cfg = dataclasses.replace(rel, **{k: v for k, v in dataclasses.asdict(tiny()).items()
                                      if k in ("num_envs", "episode_length", "batch_size",
                                               "warmup_episodes", "episodes_per_epoch",
                                               "eval_episodes", "weight_refresh_steps")},
                              tau_t=15, agent=TINY_AGENT,
                              graph=dataclasses.replace(rel.graph, max_nodes=900),
                              buffer=BufferConfig(capacity_episodes=16))
    tr = make_train(cfg, env)
    state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0]))
    assert int(state.graph.num_nodes[0]) == 800
    _, m = jax.jit(jax.vmap(tr.epoch))(state)
    assert np.isfinite(float(m["eval/final_dist"][0]))


def test_resume_gives_the_same_metrics_as_an_uninterrupted_run(tmp_path, monkeypatch):
    """Also: a run outlives commits made meanwhile, and run_info keeps the one it started from;
    the interrupted run compiles its programs one after the other ($BEAG_COMPILE_ORDER
    'chained'), the uninterrupted one side by side, and they learn the same."""
    cfg = tiny()
    full = train_run(cfg, str(tmp_path / "full"), seeds=[0, 1], progress=False,
                     checkpoint_every=1)
    monkeypatch.setenv("BEAG_GIT_SHA", "started-here")
    monkeypatch.setenv("BEAG_COMPILE_ORDER", "chained")

    def commit_meanwhile(epoch, rows):
        monkeypatch.setenv("BEAG_GIT_SHA", "committed-later")

    part = train_run(cfg, str(tmp_path / "part"), seeds=[0, 1], progress=False,
                     checkpoint_every=1, max_epochs=1, on_epoch=commit_meanwhile)
    assert part.epochs_done == 1 < full.epochs_done
    with open(tmp_path / "part" / "run_info.json") as f:
        info = json.load(f)
    assert info["git_sha"] == "started-here" and info["compile_order"] == "chained"
    with open(tmp_path / "full" / "run_info.json") as f:
        assert json.load(f)["compile_order"] == "side_by_side"
    resumed = train_run(cfg, str(tmp_path / "part"), seeds=[0, 1], progress=False,
                        checkpoint_every=1, resume=True)
    assert resumed.epochs_done == full.epochs_done
    a = sorted(full.rows, key=lambda r: (r["epoch"], r["seed"]))
    b = sorted(resumed.rows, key=lambda r: (r["epoch"], r["seed"]))
    assert_same_metrics(a, b)
    # The clock goes on across the resume: epoch 2 ends after epoch 1 plus the new process's
    # start, and each process's own clock restarts.
    wall = {r["epoch"]: r["time/wall_s"] for r in b}
    proc = {r["epoch"]: r["time/process_s"] for r in b}
    assert wall[1] == proc[1] and wall[2] == pytest.approx(wall[1] + proc[2], abs=2e-3)
    assert all(wall[e] < wall[e + 1] for e in range(1, full.epochs_done))
    with open(tmp_path / "part" / "run_info.json") as f:
        segments = json.load(f)["segments"]
    assert [s["epochs"] for s in segments] == [[0, 1], [1, full.epochs_done]]
    d = tmp_path / "full"
    for f in ("config.json", "metrics.jsonl", "metrics.csv", "run_info.json"):
        assert (d / f).exists(), f
    assert len(list((d / "graphs").glob("epoch_*.npz"))) == full.epochs_done + 1
    # Each snapshot holds every seed's graph: the last one's agrees with each seed's row.
    from beag_jax.plots import load_graph_snapshot

    last = str(d / "graphs" / f"epoch_{full.epochs_done:04d}.npz")
    for r in (r for r in full.rows if r["epoch"] == full.epochs_done):
        snap = load_graph_snapshot(last, r["seed"])
        n = int(snap["num_nodes"])
        assert (n, int(snap["cut"][:n].sum())) == (r["graph/nodes"], r["graph/cut"]), r["seed"]


def test_evaluating_every_third_epoch_leaves_training_as_it_was(tmp_path):
    """eval_every=3 over 4 epochs evaluates after epochs 3 and 4 (the last): the rows of 1 and
    2 have no eval/* keys, and every other number is the every-epoch run's (the evaluation
    never touches the training state). The jitted `train` says the same with NaN."""
    every = train_run(tiny(), str(tmp_path / "every"), seeds=[0], progress=False)
    third = train_run(tiny(eval_every=3), str(tmp_path / "third"), seeds=[0], progress=False)
    assert len(third.rows) == 4
    assert ["eval/success" in r for r in third.rows] == [False, False, True, True]
    assert_same_metrics(third.rows, every.rows)
    assert all("eval/success" in r for r in every.rows)
    cfg = tiny(eval_every=3)
    _, metrics = jax.jit(make_train(cfg, _env(cfg)).train)(seed_keys(0, [0])[0])
    success = np.asarray(metrics["eval/success"])
    assert np.isnan(success[:2]).all() and success[2:].tolist() == pytest.approx(
        [r["eval/success"] for r in third.rows[2:]])
    with pytest.raises(ValueError, match="eval_every=0"):
        make_train(tiny(eval_every=0), _env(cfg))


_KILL_SCRIPT = r"""
import sys, jax.numpy as jnp, numpy as np
from beag_jax import checkpoint
mgr = checkpoint.manager(sys.argv[1])
checkpoint.save(mgr, 1, {"w": jnp.arange(10.0)})
print("saved 1", flush=True)
big = {"w": jnp.asarray(np.random.default_rng(0).random((1500, 1500, 40)), jnp.float32)}
print("saving 2", flush=True)
checkpoint.save(mgr, 2, big)
print("saved 2", flush=True)
"""


def test_killed_checkpoint_write_leaves_the_last_good_one(tmp_path):
    ckpt = tmp_path / "ckpt"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(ckpt)],
                            stdout=subprocess.PIPE, text=True, env={**os.environ})
    for line in proc.stdout:
        if line.startswith("saving 2"):
            time.sleep(0.3)
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait()
    from beag_jax import checkpoint

    mgr = checkpoint.manager(str(ckpt))
    state, step = checkpoint.restore(mgr, {"w": np.zeros(10, np.float32)})
    assert step == 1
    np.testing.assert_array_equal(state["w"], np.arange(10.0))


def test_point_maze_goals_within_a_few_cells_are_learned(tmp_path):
    """Issue 4's learning check: goals one or two cells from the start, success >= 0.9."""
    env_kw = {"eval_goals": ((8.0, 0.0),)}
    cfg = tiny(num_envs=4, episode_length=40, tau_t=30, batch_size=128, warmup_episodes=8,
               episodes_per_epoch=8, eval_episodes=10, updates_per_env_step=1.0,
               agent=AgentConfig(networks=NetworkConfig(hidden=(64, 64)), lr_actor=1e-3,
                                 target_update_every=1, polyak=0.95),
               buffer=BufferConfig(capacity_episodes=256, her_max_offset=40))
    env = envs.make("point-maze-u", max_episode_steps=40, **env_kw)
    tr = make_train(cfg, env)
    init, epoch = jax.jit(jax.vmap(tr.init)), jax.jit(jax.vmap(tr.epoch))
    state = init(seed_keys(0, [0]))
    best = 0.0
    for _ in range(25):
        state, m = epoch(state)
        best = max(best, float(m["eval/success"][0]))
        if best >= 0.9:
            break
    assert best >= 0.9


def test_the_cli_compilation_cache_is_jaxs_then_beags_then_the_users_cache(monkeypatch):
    from beag_jax import cli

    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_compilation_cache_max_size)
    try:
        monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "/x/jax")
        monkeypatch.setenv("BEAG_COMPILATION_CACHE", "/x/beag")
        assert cli.use_compilation_cache() == "/x/jax"
        assert jax.config.jax_compilation_cache_max_size == before[1]  # JAX's: left to JAX
        monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
        assert cli.use_compilation_cache() == "/x/beag" == jax.config.jax_compilation_cache_dir
        assert jax.config.jax_compilation_cache_max_size == 4 << 30  # ours: evicted past 4 GiB
        monkeypatch.delenv("BEAG_COMPILATION_CACHE")
        monkeypatch.setenv("XDG_CACHE_HOME", "/x/xdg")
        assert cli.use_compilation_cache() == "/x/xdg/beag_jax/xla"
        monkeypatch.setenv("BEAG_COMPILATION_CACHE", "None")
        jax.config.update("jax_compilation_cache_dir", before[0])
        assert cli.use_compilation_cache() is None
        assert jax.config.jax_compilation_cache_dir == before[0]  # left as it was
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_compilation_cache_max_size", before[1])


_COMPILE_ONE = """
import sys, jax, jax.numpy as jnp
if sys.argv[1] == "capped":
    from beag_jax.cli import use_compilation_cache
    use_compilation_cache()
jax.jit(lambda x: x * float(sys.argv[2]))(jnp.ones(3)).block_until_ready()
"""


def test_a_capped_cache_keeps_writing_after_an_uncapped_process_wrote_to_it(tmp_path):
    """An entry written without a size cap has no access-time file, and JAX 0.10.2 then fails
    every write of a capped process (jax-ml/jax#39880): `beag`'s own cache adopts such
    entries first, so it goes on caching."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(BEAG_COMPILATION_CACHE=str(tmp_path), JAX_PLATFORMS="cpu",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")

    def compile_one(mode, factor):
        args = [sys.executable, "-c", _COMPILE_ONE, mode, factor]
        if mode == "uncapped":
            env_run = {**env, "JAX_COMPILATION_CACHE_DIR": str(tmp_path)}
        else:
            env_run = env
        res = subprocess.run(args, env=env_run, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]
        return res.stderr

    compile_one("uncapped", "2.0")
    orphans = {p.name for p in tmp_path.glob("*-cache")}
    assert orphans and not list(tmp_path.glob("*-atime"))
    err = compile_one("capped", "3.0")
    assert "Error writing persistent compilation cache" not in err, err[-2000:]
    new = {p.name for p in tmp_path.glob("*-cache")} - orphans
    assert new, "the capped process wrote nothing"
    atimes = {p.name[: -len("-atime")] for p in tmp_path.glob("*-atime")}
    assert atimes == {p[: -len("-cache")] for p in orphans | new}


def test_cli_train_writes_config_metrics_and_plots(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "beag_jax.cli", "train", "--env", "point-maze-u",
           "--out", str(out), "--seeds", "1", "--max-epochs", "1",
           "--config.num-envs", "2", "--config.episode-length", "40", "--config.tau-t", "15",
           "--config.batch-size", "32", "--config.warmup-episodes", "2",
           "--config.episodes-per-epoch", "2", "--config.eval-episodes", "2",
           "--config.graph.max-nodes", "64", "--config.buffer.capacity-episodes", "16",
           "--config.agent.networks.hidden", "32", "32"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "eval success" in res.stdout and "(1 seed)" in res.stdout
    for f in ("config.json", "metrics.csv", "success.png", "graph.png", "attempts.png"):
        assert (out / f).exists(), f
    meta = json.load(open(out / "config.json"))
    assert meta["config"]["num_envs"] == 2
    # --resume continues from the checkpoint for as long as its own --max-epochs says ...
    resume = [sys.executable, "-m", "beag_jax.cli", "train", "--resume", str(out)]
    res = subprocess.run(resume + ["--max-epochs", "1"], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    epochs = [json.loads(line)["epoch"] for line in open(out / "metrics.jsonl")]
    assert epochs == [1, 2], epochs  # epoch 0 is the warm-up
    # ... loading the epoch from the compilation cache the first run wrote (conftest's); init
    # is not run at all (its one new program is the zeros it restores into)
    info = json.load(open(out / "run_info.json"))
    cache = info["compilation_cache"]
    assert cache["dir"] == os.environ["JAX_COMPILATION_CACHE_DIR"] and cache["hits"] >= 1, cache
    assert cache["misses"] <= 1, cache
    assert 0 <= info["epoch_compile_s"] <= info["startup_s"] < info["wall_s"], info
    # SIGTERM (a scheduler's stop) ends a run after the epoch in progress, checkpointed: exit
    # 130, the rows kept and run_info.json saying why, with every process of the run and a
    # clock that went on. (no checkpoint is due otherwise, so the stop's is the only one)
    proc = subprocess.Popen(resume + ["--checkpoint-every", "1000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while len(open(out / "metrics.jsonl").readlines()) < 3 and time.time() - t0 < 600:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    info = json.load(open(out / "run_info.json"))
    stopped_at = info["epochs_done"]
    assert stopped_at >= 3 and info["stopped_early_reason"] == (
        f"interrupted (SIGTERM) after epoch {stopped_at}; checkpoint: epoch {stopped_at}"), info
    assert [seg["epochs"][0] for seg in info["segments"]] == [0, 1, 2], info["segments"]
    rows = [json.loads(line) for line in open(out / "metrics.jsonl")]
    assert [r["epoch"] for r in rows[:3]] == [1, 2, 3]
    wall = [r["time/wall_s"] for r in rows]
    assert wall == sorted(wall) and rows[2]["time/process_s"] < wall[2]
    # ... and refuses what config.json fixes, naming what it allows (a refusal exits the
    # process: the first as a user meets it, the rest in this one, saving a Python start each).
    bad = subprocess.run(resume + ["--seeds", "4"], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--time-budget-s" in (bad.stderr + bad.stdout)
    _cli_refuses(["train", "--env", "nope"], "valid names", capsys, monkeypatch)
    _cli_refuses(["train", "--config.env", "antmaze-u"], "differs from --env 'point-maze-u'",
                 capsys, monkeypatch)
    # `beag eval --coverage` maps success per tile from the last checkpoint (Figure 6), and
    # --trajectories records the evaluation episodes (tests/test_evaluate.py checks them).
    ev = [sys.executable, "-m", "beag_jax.cli", "eval", str(out)]
    res = subprocess.run(ev + ["--coverage", "--tile", "8", "--goals-per-tile", "2",
                               "--trajectories"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == [str(out / f) for f in (
        "coverage.json", "coverage.png", "trajectories.npz", "trajectories.png")], res.stdout
    assert int(np.load(out / "trajectories.npz")["epoch"]) == stopped_at
    cov = json.load(open(out / "coverage.json"))
    assert len(cov["tiles"]) == 7 and cov["tiles_skipped"] == 2 and cov["seeds"] == [0]
    # (the last checkpoint: the one the stop wrote)
    assert cov["epoch"] == stopped_at and (out / "coverage.png").exists()
    assert all(0.0 <= t["success"][0] <= 1.0 for t in cov["tiles"])
    for args, says in ((["--tile", "8"], "go with --coverage"),
                       (["--coverage", "--goals-per-tile", "0"], "goals_per_tile=0")):
        _cli_refuses(["eval", str(out), *args], says, capsys, monkeypatch)
    for cmd in ("eval", "plot"):
        _cli_refuses([cmd, str(tmp_path)], "no config.json there", capsys, monkeypatch)


def test_cli_lists_its_commands_and_refuses_an_unknown_one(capsys, monkeypatch):
    from beag_jax import cli

    cli.main(["--help"])
    said = capsys.readouterr().out
    for name in ("train", "sweep", "eval", "plot"):
        assert f"\n  {name} " in said, said
    _cli_refuses(["trian"], "unknown command 'trian'; allowed: train, sweep, eval, plot",
                 capsys, monkeypatch)
    _cli_refuses([], "no command given", capsys, monkeypatch)


def test_cli_help_texts_read_as_paragraphs():
    """`beag train --help` shows each field's docstring as one paragraph: a line break only
    before a list item naming an allowed value ('axis': ...). Checks the docstrings and the
    tyro workaround (`cli._dedent_field_docstrings`) together, on every field shown."""
    from tyro import _docstrings

    from beag_jax import cli

    cli._dedent_field_docstrings()
    seen, shown = set(), 0

    def walk(cls):
        nonlocal shown
        if cls in seen:
            return
        seen.add(cls)
        for f in dataclasses.fields(cls):
            text = _docstrings.get_field_docstring(cls, f.name, ())
            if text:
                shown += 1
                for line in text.split("\n")[1:]:
                    assert line.startswith("'"), (cls.__name__, f.name, text)
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING \
                else f.default
            if dataclasses.is_dataclass(default):
                walk(type(default))

    walk(cli.SweepArgs)
    assert shown > 60, shown


def _cli_refuses(argv, says, capsys, monkeypatch):
    """`beag ARGV` exits non-zero, its message (SystemExit's or argparse's on stderr) saying
    `says`; run in this process, its compilation-cache setup left out (the suite's is set)."""
    from beag_jax import cli

    monkeypatch.setattr(cli, "use_compilation_cache", lambda: None)
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    said = f"{exc.value.code} {capsys.readouterr().err}"
    assert exc.value.code not in (0, None) and says in said, said[-1000:]


_SHARD_SCRIPT = r"""
import json, sys
import jax
from tests.test_train import tiny
from beag_jax.run import train_run
assert jax.device_count() == int(sys.argv[2]), jax.devices()
res = train_run(tiny(), sys.argv[1], seeds=[0, 1], progress=False, max_epochs=1)
print(json.dumps(res.rows))
"""


def test_seeds_sharded_over_forced_host_devices_equal_unsharded(tmp_path):
    from beag_jax.run import train_run

    # Unsharded: here, on this process's one device; sharded: a process with two.
    assert jax.device_count() == 1
    one = train_run(tiny(), str(tmp_path / "d1"), seeds=[0, 1], progress=False, max_epochs=1)
    env = {**os.environ, "XLA_FLAGS": subprocess_xla_flags(devices=2), "JAX_PLATFORMS": "cpu"}
    res = subprocess.run([sys.executable, "-c", _SHARD_SCRIPT, str(tmp_path / "d2"), "2"],
                         capture_output=True, text=True, env=env, timeout=900,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert res.returncode == 0, res.stderr[-2000:]
    two = json.loads(res.stdout.strip().splitlines()[-1])
    assert_same_metrics(json.loads(json.dumps(one.rows)), two, rel=1e-4, abs=1e-5)


_STUCK_SCRIPT = r"""
import sys
import jax, jax.numpy as jnp
from tests.test_train import tiny
from beag_jax import cli, run

real_make_train = run.make_train


def stuck_from_the_second_epoch(cfg, env, make_distance_fn=None):
    trainer = real_make_train(cfg, env, make_distance_fn)

    def epoch(state, evaluate_now=True):  # a loop that never ends, heavy enough for XLA not
        x = jax.lax.while_loop(lambda c: (state.epoch >= 1) & (c[0] >= 0),  # to run it inline
                               lambda c: (c[0] + 1.0, jnp.tanh(c[1] @ c[1])),
                               (0.0, jnp.ones((128, 128))))[1]
        state, metrics = trainer.epoch(state, evaluate_now)
        metrics["eval/success"] = metrics["eval/success"] + jnp.where(x[0, 0] > 2, 1.0, 0.0)
        return state, metrics

    return trainer._replace(epoch=epoch)


run.make_train = stuck_from_the_second_epoch
cli._train_and_report(lambda stop: run.train_run(tiny(), sys.argv[1], checkpoint_every=1,
                                                 progress=False, stop_requested=stop))
"""


def test_a_second_sigterm_stops_a_stuck_epoch_and_keeps_the_first(tmp_path):
    """An epoch that never ends (a hung planner loop, say): the first SIGTERM is heard and
    answered while it runs, the second exits 130 at once, keeping epoch 1's row and
    checkpoint. (Before, the second was heard but the process never exited: the interpreter's
    exit waited for the epoch.)"""
    out = tmp_path / "stuck"
    proc = subprocess.Popen([sys.executable, "-c", _STUCK_SCRIPT, str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        t0 = time.time()
        while not (out / "checkpoints" / "1").exists() and time.time() - t0 < 600:
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.2)
        time.sleep(2.0)  # into epoch 2, which spins
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        time.sleep(1.0)
        assert proc.poll() is None  # the first asks for a stop after the epoch: it goes on
        proc.send_signal(signal.SIGTERM)
        t_stop = time.time()
        out_text, err = proc.communicate(timeout=60)
        stop_s = time.time() - t_stop
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err[-2000:]
    assert stop_s < 30, stop_s
    assert "SIGTERM: stopping after epoch 2, which is running" in out_text, out_text
    assert f"`beag plot {out}`" in out_text, out_text
    info = json.load(open(out / "run_info.json"))
    assert info["epochs_done"] == 1 and info["stopped_early_reason"] == (
        "interrupted (second SIGTERM) after epoch 1; checkpoint: epoch 1"), info
    assert [json.loads(line)["epoch"] for line in open(out / "metrics.jsonl")] == [1]


def test_bounded_replanning_serves_highest_priority_first():
    """replan_where_needed with a cap: timeouts (2) before envs at g (1), lower index first;
    unserved envs keep their flags and paths; served ones get the new path and reset timers."""
    import jax.numpy as jnp

    from beag_jax import planner as P
    from beag_jax.train import Tracker, replan_where_needed

    e, p, k, n = 5, 3, 2, 4
    old = P.Path(nodes=jnp.full((e, p), 7, jnp.int32), waypoints=jnp.zeros((e, p, k)),
                 length=jnp.ones(e, jnp.int32), cost=jnp.zeros(e), status=jnp.zeros(e, jnp.int32))
    tracker = Tracker(path=old, index=jnp.full(e, 1, jnp.int32), timer=jnp.full(e, 9, jnp.int32),
                      removed=jnp.zeros((e, n), bool),
                      replan=jnp.array([1, 0, 2, 1, 2], jnp.int32),
                      fails=jnp.zeros((e, n), jnp.int32), round_fails=jnp.zeros(n, jnp.int32),
                      counted_at=jnp.zeros(0, jnp.int32))

    def find_path(graph, start, goal, removed):  # marks the env it served by its start x
        i = start[0].astype(jnp.int32)
        return P.Path(nodes=jnp.full(p, i, jnp.int32), waypoints=jnp.zeros((p, k)),
                      length=jnp.int32(2), cost=jnp.float32(0.0),
                      status=jnp.where(i == 4, P.STATUS_NEEDS_CUT, P.STATUS_CLEAN))

    class S:  # an env state's info is all the planner reads
        info = {"achieved_goal": jnp.stack([jnp.arange(e, dtype=jnp.float32)] * k, 1),
                "goal": jnp.zeros((e, k))}

    out, requests = replan_where_needed(find_path, None, tracker, S, cap=3)
    np.testing.assert_array_equal(out.replan, [0, 0, 0, 1, 0])  # env 3 (at g) waits
    np.testing.assert_array_equal(out.path.nodes[:, 0], [0, 7, 2, 7, 4])
    np.testing.assert_array_equal(out.timer, [0, 9, 0, 9, 0])
    np.testing.assert_array_equal(out.index, [0, 1, 0, 1, 0])
    assert int(requests) == 1  # env 4's path needs a cut node
    full, requests = replan_where_needed(find_path, None, tracker, S)
    assert int(requests) == 1
    np.testing.assert_array_equal(full.replan, 0)
    np.testing.assert_array_equal(full.path.nodes[:, 0], [0, 7, 2, 3, 4])


def test_a_swapped_distance_prices_every_edge_and_the_plans():
    """make_train(..., make_distance_fn): the user's distance, not the critic, gives every edge
    weight (Eq. 4) and the planner's attach costs; a non-callable is refused up front."""
    from beag_jax import graph as G

    cfg = tiny()
    env = _env(cfg)
    seen = []

    def make_distance_fn(agent_state, graph, node_obs):
        seen.append(node_obs.shape)
        return G.constant_distance(7.0)

    tr = make_train(cfg, env, make_distance_fn)
    ts, m = jax.jit(tr.epoch)(jax.jit(tr.init)(jax.random.key(0)))
    g = ts.graph
    w = np.asarray(g.base_weight)[np.asarray(g.neighbors) >= 0]
    assert w.size > 0 and np.all(w == 7.0)
    assert seen and seen[0] == (cfg.graph.max_nodes, env.observation_size)
    assert np.isfinite(float(m["eval/final_dist"]))
    with pytest.raises(TypeError, match="make_distance_fn=3"):
        make_train(cfg, env, 3)


def _constant_seven(agent_state, graph, node_obs):
    from beag_jax import graph as G

    return G.constant_distance(7.0)


def test_a_run_with_a_swapped_distance_records_it_and_needs_it_to_resume(tmp_path):
    """train_run records the swapped distance's name; resuming or evaluating the run without
    it is refused (the CLI cannot rebuild a function), with it both work."""
    from beag_jax.evaluate import evaluate_run, load_run

    cfg, run = tiny(), str(tmp_path / "run")
    train_run(cfg, run, seeds=1, max_epochs=1, progress=False, make_distance_fn=_constant_seven)
    assert json.load(open(os.path.join(run, "config.json")))["make_distance_fn"].endswith(
        "_constant_seven")
    with pytest.raises(ValueError, match="make_distance_fn=.*_constant_seven"):
        train_run(cfg, run, seeds=1, resume=True, max_epochs=1, progress=False)
    with pytest.raises(ValueError, match="evaluate it from Python"):
        evaluate_run(run)
    with pytest.raises(ValueError, match="load it from Python"):
        load_run(run)
    res = train_run(cfg, run, seeds=1, resume=True, max_epochs=1, progress=False,
                    make_distance_fn=_constant_seven)
    assert res.epochs_done == 2
    assert set(evaluate_run(run, make_distance_fn=_constant_seven)) == {0}
    assert load_run(run, make_distance_fn=_constant_seven).epoch == 2


def test_skip_unless_runs_fn_only_when_some_row_needs_it():
    """skip_unless is `where(pred, fn(x), x)` row by row under vmap, and runs fn not at all
    when no row's predicate holds (a lax.cond under vmap would run it every time)."""
    import jax
    import jax.numpy as jnp

    from beag_jax.train import skip_unless

    calls = []

    def fn(x):
        jax.debug.callback(lambda v: calls.append(1), x)
        return 2 * x + 1

    batched = jax.jit(jax.vmap(lambda p, x: skip_unless(p, fn, x)))
    x = jnp.arange(4.0)
    np.testing.assert_array_equal(batched(jnp.array([True, False, True, False]), x), [1, 1, 5, 3])
    assert calls
    calls.clear()
    np.testing.assert_array_equal(batched(jnp.zeros(4, bool), x), x)
    assert not calls
    assert float(jax.jit(lambda p: skip_unless(p, fn, jnp.float32(3)))(True)) == 7.0


def test_replanning_skips_the_search_when_no_env_is_flagged():
    import jax
    import jax.numpy as jnp

    from beag_jax import planner as P
    from beag_jax.train import Tracker, replan_where_needed

    e, p, k, n = 3, 2, 2, 4
    old = P.Path(nodes=jnp.full((e, p), 7, jnp.int32), waypoints=jnp.zeros((e, p, k)),
                 length=jnp.ones(e, jnp.int32), cost=jnp.zeros(e), status=jnp.zeros(e, jnp.int32))
    tracker = Tracker(path=old, index=jnp.ones(e, jnp.int32), timer=jnp.full(e, 9, jnp.int32),
                      removed=jnp.zeros((e, n), bool), replan=jnp.zeros(e, jnp.int32),
                      fails=jnp.zeros((e, n), jnp.int32), round_fails=jnp.zeros(n, jnp.int32),
                      counted_at=jnp.zeros(0, jnp.int32))
    calls = []

    def find_path(graph, start, goal, removed):
        jax.debug.callback(lambda s: calls.append(1), start)
        return P.Path(nodes=jnp.zeros(p, jnp.int32), waypoints=jnp.zeros((p, k)),
                      length=jnp.int32(1), cost=jnp.float32(0.0), status=jnp.int32(P.STATUS_CLEAN))

    class S:
        info = {"achieved_goal": jnp.zeros((e, k)), "goal": jnp.zeros((e, k))}

    run = jax.jit(lambda t: replan_where_needed(find_path, None, t, S, cap=2))
    out, requests = run(tracker)
    assert not calls and int(requests) == 0
    jax.tree.map(np.testing.assert_array_equal, out, tracker)
    out, _ = run(tracker.replace(replan=jnp.array([0, 2, 0], jnp.int32)))
    assert calls
    np.testing.assert_array_equal(out.path.nodes[:, 0], [7, 0, 7])


def test_capped_replanning_trains(compiled):
    """A cap below num_envs compiles, keeps shapes and gives finite metrics; with 2 updates per
    vector step the learner runs in static actor/critic blocks (train.py's `learn`)."""
    cfg = tiny(num_envs=4, episodes_per_epoch=4, max_replans_per_step=1)
    assert cfg.updates_per_vector_step % cfg.agent.actor_update_every == 0
    tr = make_train(cfg, _env(cfg))
    state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0]))
    new, m = jax.jit(jax.vmap(tr.epoch))(state)
    done = int(new.agent.steps[0]) - int(state.agent.steps[0])
    assert done == tr.steps_per_epoch // cfg.num_envs * cfg.updates_per_vector_step
    actor_before, actor_after = (jax.tree.leaves(x.agent.actor)[0] for x in (state, new))
    assert not np.allclose(actor_before, actor_after)
    assert np.isfinite(np.asarray(m["actor/loss"])).all()
    assert np.isfinite(np.asarray(m["eval/final_dist"])).all()
    assert int(m["train/waypoints_reached"][0]) + int(m["train/waypoint_timeouts"][0]) > 0
    # A chase times out only outside the reach radius, so its gap is beyond it (one round).
    radius = cfg.reach_radius or _env(cfg).reward_threshold
    timeouts, gap = (np.asarray(m[k]) for k in ("train/waypoint_timeouts", "train/timeout_gap"))
    assert timeouts.sum() > 0
    np.testing.assert_array_equal(np.where(timeouts > 0, gap > radius, gap == 0), True)


def _tracker_for_counting(e, n):
    import jax.numpy as jnp

    from beag_jax import planner as P
    from beag_jax.train import NEVER_COUNTED, Tracker

    path = P.Path(nodes=jnp.full((e, 1), -1, jnp.int32), waypoints=jnp.zeros((e, 1, 2)),
                  length=jnp.zeros(e, jnp.int32), cost=jnp.zeros(e), status=jnp.zeros(e, jnp.int32))
    return Tracker(path=path, index=jnp.zeros(e, jnp.int32), timer=jnp.zeros(e, jnp.int32),
                   removed=jnp.zeros((e, n), bool), replan=jnp.zeros(e, jnp.int32),
                   fails=jnp.zeros((e, n), jnp.int32), round_fails=jnp.zeros(n, jnp.int32),
                   counted_at=jnp.full(n, NEVER_COUNTED, jnp.int32))


def test_the_trainer_counts_the_refinements_its_paths_request():
    """Every refinement in training answers a path that needed a cut node (Algorithm 5), and
    `graph/refine_requests` counts those paths. With tau_t = 3 and tau_n = 0 a fresh policy
    cuts nodes at once, so paths need them within the first epoch."""
    cfg = tiny(tau_t=3, tau_n=0)
    tr = make_train(cfg, _env(cfg))
    init, epoch = jax.jit(jax.vmap(tr.init)), jax.jit(jax.vmap(tr.epoch))
    state = init(seed_keys(0, [0, 1]))
    before = np.zeros(2)
    for _ in range(2):
        state, m = epoch(state)
        requests, refinements = (np.asarray(m[f"graph/{k}"]) for k in ("refine_requests",
                                                                        "refinements"))
        assert np.all(requests >= before)
        assert np.all(refinements <= requests)
        before = requests
    assert np.all(requests > 0) and np.any(refinements > 0)
    assert np.all(np.asarray(m["graph/nodes"])[refinements > 0] > 36)


def test_after_a_refinement_envs_walking_a_path_through_v_u_replan():
    """Hand-made tracker of 4 envs: env 0 walks a path that needed a cut node, env 1 had one but
    has walked past its last node (it chases g), env 2 a clean path, env 3 a path through V_u
    with a timeout already flagged (priority 2 stays). Only a refinement flags, and only env 0."""
    import jax.numpy as jnp

    from beag_jax import planner as P
    from beag_jax.train import replan_paths_through_cut_nodes

    tr = _tracker_for_counting(4, 3)
    needs, clean = P.STATUS_NEEDS_CUT, P.STATUS_CLEAN
    tr = tr.replace(
        path=tr.path._replace(status=jnp.array([needs, needs, clean, needs], jnp.int32),
                             length=jnp.array([1, 1, 1, 1], jnp.int32)),
        index=jnp.array([0, 1, 0, 0], jnp.int32), replan=jnp.array([0, 0, 0, 2], jnp.int32))
    np.testing.assert_array_equal(
        replan_paths_through_cut_nodes(tr, jnp.array(False)).replan, [0, 0, 0, 2])
    np.testing.assert_array_equal(
        replan_paths_through_cut_nodes(tr, jnp.array(True)).replan, [1, 0, 0, 2])


def test_replanning_after_a_refinement_reaches_the_trainer():
    """tau_t = 3, tau_n = 0 (the refinement test's setting): with the flag on, the envs walking
    paths through V_u when the first refinement lands replan, so the runs part in the second
    epoch (the first refinement lands at its first chunk's end); off is the default."""
    assert not tiny().replan_after_refinement

    def two_epochs(flag):
        cfg = tiny(tau_t=3, tau_n=0, replan_after_refinement=flag)
        tr = make_train(cfg, _env(cfg))
        state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0]))
        epoch = jax.jit(jax.vmap(tr.epoch))
        state, m = epoch(state)
        assert np.asarray(m["graph/refinements"])[0] > 0
        return epoch(state)[0]

    off, on = two_epochs(False), two_epochs(True)
    assert not np.array_equal(np.asarray(off.graph.attempts), np.asarray(on.graph.attempts))


def test_refine_choice_reaches_the_trainer():
    """tau_t = 3, tau_n = 0, seeds 0-2, two epochs: both choices refine as often, but seed 0's
    second refinement takes another node when drawn from the routes' cut nodes ('on_path')
    than from all of V_u ('any', the default); the planner test checks which node."""
    assert tiny().refine_choice == "any"

    def refined(choice):
        cfg = tiny(tau_t=3, tau_n=0, refine_choice=choice)
        tr = make_train(cfg, _env(cfg))
        state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0, 1, 2]))
        epoch = jax.jit(jax.vmap(tr.epoch))
        for _ in range(2):
            state, m = epoch(state)
        return np.asarray(m["graph/refinements"]), np.asarray(state.graph.refine_count)

    (n_any, any_), (n_on, on) = refined("any"), refined("on_path")
    np.testing.assert_array_equal(n_any, n_on)
    assert n_any.sum() > 0 and not np.array_equal(any_, on)


def test_round_failures_count_the_most_failing_env_per_node():
    """failure_rule='per_round', hand-worked: three envs failing node 2 together add 1; a second
    failure by one env adds 1 more; another env's second failure of it then adds nothing."""
    import jax.numpy as jnp

    from beag_jax.train import round_failures

    tr = _tracker_for_counting(3, 4)
    steps = [  # (waypoint per env, timed out per env) -> failures added per node
        ([2, 2, 2], [True, True, True], [0, 0, 1, 0]),
        ([2, 1, 0], [True, True, False], [0, 1, 1, 0]),
        ([3, 3, 2], [False, False, True], [0, 0, 0, 0]),
        ([-1, 0, 0], [False, True, True], [1, 0, 0, 0]),
    ]
    for node, failed, want in steps:
        tr, added = round_failures(tr, jnp.array(node, jnp.int32), jnp.array(failed))
        np.testing.assert_array_equal(added, want)
    np.testing.assert_array_equal(tr.round_fails, [1, 1, 2, 0])


def test_round_failures_with_one_env_is_algorithm_1s_count():
    """With num_envs = 1 the rule adds exactly the env's failures (Algorithm 1), so both
    failure rules agree; over random event streams."""
    import jax.numpy as jnp

    from beag_jax.train import round_failures

    rng = np.random.default_rng(0)
    tr = _tracker_for_counting(1, 6)
    for _ in range(200):
        node = rng.integers(-1, 6, size=1)
        failed = rng.random(1) < 0.5
        tr, added = round_failures(tr, jnp.array(node, jnp.int32), jnp.array(failed))
        want = np.zeros(6, int)
        if failed[0] and node[0] >= 0:
            want[node[0]] = 1
        np.testing.assert_array_equal(added, want)


def test_paced_failures_count_a_node_once_per_tau_t_steps():
    """failure_rule='per_tau_t', hand-worked with tau_t = 3: three envs failing node 2 at step
    3 add 1; node 2 again at steps 4 and 5 adds nothing (under tau_t since step 3), at step 6
    adds 1; node 1's first failure counts at once (step 4), its next only at step 7."""
    import jax.numpy as jnp

    from beag_jax.train import NEVER_COUNTED, paced_failures

    tr = _tracker_for_counting(3, 4)
    steps = [  # (step, waypoint per env, timed out per env) -> failures added per node
        (3, [2, 2, 2], [True, True, True], [0, 0, 1, 0]),
        (4, [2, 1, 0], [True, True, False], [0, 1, 0, 0]),
        (5, [2, 1, 3], [True, True, False], [0, 0, 0, 0]),
        (6, [-1, 2, 2], [True, True, True], [0, 0, 1, 0]),
        (7, [1, 0, 3], [True, False, True], [0, 1, 0, 1]),
    ]
    for t, node, failed, want in steps:
        tr, added = paced_failures(tr, jnp.array(node, jnp.int32), jnp.array(failed),
                                   jnp.int32(t), jnp.int32(3))
        np.testing.assert_array_equal(added, want)
    np.testing.assert_array_equal(tr.counted_at, [NEVER_COUNTED, 7, 6, 7])


def test_paced_failures_with_one_env_is_algorithm_1s_count():
    """With one env, failures of a node come at least tau_t + 1 steps apart (each is a chase
    of more than tau_t steps, Algorithm 1's t_tr > tau_t), and then every one counts."""
    import jax.numpy as jnp

    from beag_jax.train import paced_failures

    rng = np.random.default_rng(0)
    tau_t = t = 4
    tr = _tracker_for_counting(1, 6)
    for _ in range(200):
        node = rng.integers(-1, 6, size=1)
        tr, added = paced_failures(tr, jnp.array(node, jnp.int32), jnp.array([True]),
                                   jnp.int32(t), jnp.int32(tau_t))
        want = np.zeros(6, int)
        if node[0] >= 0:
            want[node[0]] = 1
        np.testing.assert_array_equal(added, want)
        t += tau_t + 1 + int(rng.integers(0, 3))


def test_simultaneous_failures_count_a_node_once_per_step():
    """failure_rule='per_step', hand-worked: three envs failing node 2 at one step add 1 to it,
    one env failing node 1 adds 1, an env chasing g (-1) or not timed out adds nothing; the
    next step's failures count again."""
    import jax.numpy as jnp

    from beag_jax.train import simultaneous_failures

    steps = [  # (waypoint per env, timed out per env) -> failures added per node
        ([2, 2, 2, 1, -1, 0], [True, True, True, True, True, False], [0, 1, 1, 0]),
        ([2, 3, 3, 1, 0, 0], [True, True, True, False, False, False], [0, 0, 1, 1]),
    ]
    for node, failed, want in steps:
        added = simultaneous_failures(jnp.array(node, jnp.int32), jnp.array(failed), 4)
        np.testing.assert_array_equal(added, want)


def _first_epoch(rule, num_envs):
    cfg = tiny(failure_rule=rule, num_envs=num_envs, episodes_per_epoch=num_envs, tau_t=5,
               warmup_envs=num_envs)
    tr = make_train(cfg, _env(cfg))
    state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0]))
    return jax.jit(jax.vmap(tr.epoch))(state)[0]


def test_failure_rule_reaches_the_trainer():
    """Four envs from the same start, whose timeouts on shared waypoints coincide: 'per_env'
    counts more attempts in total than 'per_round', 'per_tau_t' and 'per_step', which still
    count some."""
    a_env = np.asarray(_first_epoch("per_env", 4).graph.attempts)
    for rule in ("per_round", "per_tau_t", "per_step"):
        a_rule = np.asarray(_first_epoch(rule, 4).graph.attempts)
        assert a_env.sum() > a_rule.sum() > 0, rule


@pytest.mark.slow
def test_failure_rules_agree_with_one_env():
    """One env: every failure rule gives the same run bitwise (each is Algorithm 1's count)."""
    one_env = _first_epoch("per_env", 1)
    for rule in ("per_round", "per_tau_t", "per_step"):
        one_rule = _first_epoch(rule, 1)
        for a, b in zip(jax.tree.leaves(one_rule), jax.tree.leaves(one_env), strict=True):
            if not jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
                np.testing.assert_array_equal(a, b, err_msg=rule)


@pytest.mark.parametrize("physics", ["mjx", "mujoco"])
def test_antmaze_smoke_epoch(physics):
    """A short AntMaze-U run of 2 seeds through the whole loop on the MJX ant (Euler: the same
    model and contacts; a 16-ant rollout compiles in 9.9 s against RK4's 25.1 s on this
    project's CPU) and on C MuJoCo (RK4, the callback inside the compiled loop): the paper's
    36-node grid, every stored position outside the walls, the env-step count, finite losses,
    metrics in range."""
    from beag_jax.run import make_env

    paper = get_preset("paper", "antmaze-u", envs.make("antmaze-u"))
    cfg = dataclasses.replace(
        paper, integrator="Euler" if physics == "mjx" else None, physics=physics, num_envs=2,
        episode_length=30, tau_t=10, batch_size=32,
        warmup_episodes=2, episodes_per_epoch=2, eval_episodes=2, total_env_steps=2 * 30 * 3,
        weight_refresh_steps=15, agent=TINY_AGENT,
        graph=dataclasses.replace(paper.graph, max_nodes=64),
        buffer=BufferConfig(capacity_episodes=8, her_max_offset=20))
    env = make_env(cfg)
    assert env.backend == physics
    tr = make_train(cfg, env)
    state = jax.jit(jax.vmap(tr.init))(seed_keys(0, [0, 1]))
    assert np.all(np.asarray(state.graph.num_nodes) == 36)  # Section 4: 36 nodes for U
    state, m = jax.jit(jax.vmap(tr.epoch))(state)
    np.testing.assert_array_equal(m["train/env_steps"], 2 * 30 + 2 * 30)  # warm-up + epoch
    for name in ("critic/loss_q1", "actor/loss", "eval/final_dist"):
        assert np.all(np.isfinite(np.asarray(m[name]))), name
    for name in ("eval/success", "eval/upside_down", "train/upside_down"):
        assert np.all((np.asarray(m[name]) >= 0) & (np.asarray(m[name]) <= 1)), name
    np.testing.assert_array_equal(m["train/nonfinite"], 0.0)
    stored = np.asarray(state.buffer.achieved[:, :4]).reshape(-1, 2)  # 4 finished episodes
    assert np.all(env.free_space(stored)) and np.abs(stored).max() > 0.0
    # The seeds explored differently (the callback kept each row's own state).
    assert not np.allclose(np.asarray(state.buffer.achieved[0, :4]),
                           np.asarray(state.buffer.achieved[1, :4]))


def test_plots_draw_a_3d_goal_space(tmp_path):
    """The reacher's grid (3-D goals) is drawn from above; a 3-D snapshot once crashed the
    end-of-run plots (a third coordinate passed as scatter's size)."""
    from beag_jax import graph as G
    from beag_jax.plots import plot_run

    cfg = GraphConfig(max_nodes=256, delta0=0.4, max_degree=64)
    gs = G.init_graph(cfg, np.full(3, -1.0), np.full(3, 1.0))
    graphs = tmp_path / "graphs"
    graphs.mkdir()
    n = int(gs.num_nodes)
    np.savez(graphs / "epoch_0001.npz", pos=gs.pos, neighbors=gs.neighbors,
             cut=np.arange(256) == 0,
             successes=(np.arange(256) == 1).astype(np.int32), interval=gs.interval,
             num_nodes=n, visits=np.arange(256), epoch=1, env_steps=800)
    with open(tmp_path / "metrics.jsonl", "w") as f:
        for seed in (0, 1):
            f.write(json.dumps({"epoch": 1, "seed": seed, "train/env_steps": 800,
                                "eval/success": float(seed)}) + "\n")
    outs = plot_run(str(tmp_path))
    assert [os.path.basename(p) for p in outs] == ["success.png", "graph.png", "attempts.png"]
    assert all(os.path.getsize(p) > 0 for p in outs)


def test_the_progress_bar_shows_env_steps_speed_eta_and_success(tmp_path, capsys):
    """Issue 5's progress bar: env steps per seed (written out in full: tqdm shortens numbers
    it is given, 20000 to 2e+4), steps/s, the ETA and the latest evaluation success."""
    cfg = tiny(total_env_steps=2 * 40 * 2 + 12 * 80)
    res = train_run(cfg, str(tmp_path / "bar"), seeds=[0], progress=True, save_checkpoints=False)
    err = capsys.readouterr().err
    last = err.replace("\r", "\n").strip().splitlines()[-1]
    steps = int(res.rows[-1]["train/env_steps"])
    assert steps >= 1000 and f"env_steps={steps:,}," in last, last
    assert re.search(r"steps/s=\d+, success=\d\.\d\d", last), last
    assert re.search(rf"{res.epochs_done}/{res.epochs_done} \[\d\d:\d\d<\d\d:\d\d", last), last


def test_a_time_budget_stops_before_an_epoch_but_never_calls_a_finished_run_early(tmp_path):
    """time_budget_s stops a run between epochs and says so in run_info.json; a run whose last
    epoch used the budget up finished, and says nothing (it once reported a budget stop)."""
    budget = 1e-3  # used up by the first epoch
    three = train_run(tiny(total_env_steps=80 + 3 * 80), str(tmp_path / "three"), seeds=[0],
                      progress=False, save_checkpoints=False, time_budget_s=budget)
    info = json.load(open(tmp_path / "three" / "run_info.json"))
    assert three.epochs_done == info["epochs_done"] == 1 < 3
    assert info["stopped_early_reason"] == "time budget of 0 s (time_budget_s)", info
    one = train_run(tiny(total_env_steps=80 + 80), str(tmp_path / "one"), seeds=[0],
                    progress=False, save_checkpoints=False, time_budget_s=budget)
    info = json.load(open(tmp_path / "one" / "run_info.json"))
    assert one.epochs_done == info["epochs_done"] == 1
    assert info["stopped_early_reason"] is None, info
    # The epoch a budget stops after is evaluated, whether or not eval_every asked for it.
    sparse = train_run(tiny(total_env_steps=80 + 3 * 80, eval_every=5), str(tmp_path / "sparse"),
                       seeds=[0], progress=False, save_checkpoints=False, time_budget_s=budget)
    assert sparse.epochs_done == 1 and "eval/success" in sparse.rows[-1]
    assert len(json.load(open(tmp_path / "sparse" / "run_info.json"))["eval_s"]) == 1


def test_resuming_a_run_without_checkpoints_is_refused_before_compiling(tmp_path, monkeypatch):
    from beag_jax import run as run_mod

    run_dir = str(tmp_path / "run")
    train_run(tiny(), run_dir, seeds=[0], progress=False, save_checkpoints=False, max_epochs=1)

    def no_compiling(lowered):
        raise AssertionError("compiled before the missing checkpoint was said")

    monkeypatch.setattr(run_mod, "Compiling", no_compiling)
    with pytest.raises(ValueError, match="no checkpoint found"):
        train_run(tiny(), run_dir, seeds=[0], progress=False, resume=True)


def test_a_fresh_run_into_a_run_directory_is_refused_and_leaves_it_alone(tmp_path, monkeypatch):
    """Before this was refused, a second `beag train --out DIR` overwrote DIR's config and
    metrics, kept its newer checkpoints (orbax skips an older step), and --resume then
    restored the first run under the second's config."""
    from beag_jax import run as run_mod

    run_dir = tmp_path / "run"
    run_mod.check_run_dir(str(run_dir / "below"))  # not there yet: made when training starts
    run_dir.mkdir()
    (run_dir / "notes.txt").write_text("mine")
    run_mod.check_run_dir(str(run_dir))  # a directory without a run is fine
    for path in (run_dir / "notes.txt", run_dir / "notes.txt" / "below"):
        with pytest.raises(ValueError, match="notes.txt' is a file"):
            run_mod.check_run_dir(str(path))
    assert not (run_dir / "below").exists()
    train_run(tiny(), str(run_dir), seeds=[0], progress=False, max_epochs=1)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}

    def no_compiling(lowered):
        raise AssertionError("compiled before the existing run was said")

    monkeypatch.setattr(run_mod, "Compiling", no_compiling)
    with pytest.raises(ValueError, match=r"already holds a run \(config.json, metrics.jsonl, "
                                         r"checkpoints\).*--resume"):
        train_run(tiny(tau_n=1), str(run_dir), seeds=[0], progress=False)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before


def test_compiling_in_background_returns_the_program_or_its_error():
    from beag_jax.run import Compiling

    x = jnp.arange(3.0)
    job = Compiling(jax.jit(lambda v: 2 * v).lower(x))
    np.testing.assert_array_equal(job.result()(x), 2 * x)
    assert job.seconds >= 0

    class Broken:
        def compile(self):
            raise RuntimeError("XLA says no")

    with pytest.raises(RuntimeError, match="XLA says no"):
        Compiling(Broken()).result()


def test_a_cpu_run_on_mjx_is_told_of_c_mujoco():
    """Only a MuJoCo env on MJX physics on a CPU backend gets the note; the jnp point maze,
    a GPU and C MuJoCo itself get none."""
    from beag_jax.run import backend_notes

    ant = envs.make("antmaze-u")
    cfg = get_preset("paper", "antmaze-u", ant)
    assert "--config.physics mujoco" in backend_notes(cfg, ant, "cpu")[0]
    assert backend_notes(cfg, ant, "gpu") == []
    assert backend_notes(dataclasses.replace(cfg, physics="mujoco"), ant, "cpu") == []
    point = envs.make("point-maze-u")
    assert backend_notes(get_preset("paper", "point-maze-u", point), point, "cpu") == []
