"""A saved run back in Python (`load_run`) and its evaluation episodes recorded
(`trajectories_run`, `beag eval --trajectories`), checked against the run's own rows."""

import functools

import jax
import numpy as np
import pytest

from beag_jax.evaluate import check_goals, evaluate_run, load_run, trajectories_run
from beag_jax.logs import read_rows
from beag_jax.run import train_run
from tests.test_train import _cli_refuses, tiny


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("evaluate") / "run")
    train_run(tiny(), run_dir, seeds=2, max_epochs=1, progress=False)
    return run_dir, {r["seed"]: r for r in read_rows(run_dir) if r["epoch"] == 1}


def test_load_run_gives_back_each_seed_as_its_last_epoch_left_it(saved):
    run_dir, rows = saved
    run = load_run(run_dir)
    assert run.seeds == [0, 1] and run.epoch == 1
    assert run.env_steps == rows[0]["train/env_steps"] and run.env.name == "point-maze-u"
    assert run.config == tiny()
    # The evaluation is deterministic and never writes the state back, so the restored state
    # evaluates as the epoch's own evaluation did, seed by seed.
    again = jax.device_get(jax.jit(jax.vmap(run.trainer.evaluate))(run.state))
    for i, seed in enumerate(run.seeds):
        for k in ("eval/success", "eval/final_dist"):
            np.testing.assert_allclose(again[k][i], rows[seed][k], rtol=1e-5, err_msg=k)
    with pytest.raises(ValueError, match="run_dir='/nowhere': no config.json"):
        load_run("/nowhere")


def test_load_run_reads_the_replay_buffers_only_when_asked(saved):
    run_dir, _ = saved
    run, full = load_run(run_dir), load_run(run_dir, replay=True)
    assert run.state.buffer is None
    # With replay: the run's buffers, 2 warm-up and 2 training episodes finished per seed
    # (the evaluation writes none), each begun at the maze's start ...
    buf = full.state.buffer
    np.testing.assert_array_equal(buf.num_finished, [4, 4])
    start = np.asarray(buf.achieved[:, :4, 0])
    assert np.abs(start - np.asarray(run.env.layout.start)).max() <= run.env.reset_noise + 1e-6
    assert not np.any(np.asarray(buf.achieved[:, 4:]))  # slots never written
    # ... and everything else as without it.
    def leaves(state):
        return [(jax.tree_util.keystr(k), jax.random.key_data(x) if jax.dtypes.issubdtype(
            x.dtype, jax.dtypes.prng_key) else x)
            for k, x in jax.tree_util.tree_flatten_with_path(state)[0]]

    without, rest = leaves(run.state), leaves(full.state.replace(buffer=None))
    assert [k for k, _ in without] == [k for k, _ in rest]
    for (k, a), (_, b) in zip(without, rest, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=k)
    # Training on needs the buffers: said at trace time, before anything compiles.
    with pytest.raises(ValueError, match=r"no replay buffers .* load_run\(run_dir, replay=True"):
        jax.eval_shape(jax.vmap(run.trainer.epoch), run.state)
    jax.eval_shape(jax.vmap(full.trainer.epoch), full.state)
    with pytest.raises(TypeError, match="replay='yes'; must be True or False"):
        load_run(run_dir, replay="yes")


def test_recorded_episodes_are_the_evaluations_and_end_where_it_measured(saved):
    run_dir, rows = saved
    paths = trajectories_run(run_dir)
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["trajectories.npz", "trajectories.png"]
    rec = dict(np.load(paths[0]))
    run = load_run(run_dir)
    t, e = run.config.horizon(run.env), run.config.eval_episodes
    assert rec["trajectory"].shape == (2, t + 1, e, 2) and rec["target"].shape == (2, t, e, 2)
    # Each path ends where the evaluation measured its final distance, at its own goal ...
    end = rec["trajectory"][:, -1]
    np.testing.assert_allclose(rec["final_dist"], np.linalg.norm(end - rec["goal"], axis=-1),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(rec["success"],
                                  rec["final_dist"] <= run.env.eval_success_threshold)
    # ... the episodes are the in-loop evaluation's (its success rate per seed) ...
    for i, seed in enumerate(rec["seeds"]):
        assert rec["success"][i].mean() == pytest.approx(rows[int(seed)]["eval/success"])
    # ... starting at the maze's start (within the reset noise) and moving at most the point
    # mass's speed per axis and step; every waypoint chased is a node of that seed's graph or
    # the goal.
    start = rec["trajectory"][:, 0]
    assert np.abs(start - np.asarray(run.env.layout.start)).max() <= run.env.reset_noise + 1e-6
    assert len(np.unique(start.reshape(-1, 2), axis=0)) > 1  # each episode its own reset
    assert np.abs(np.diff(rec["trajectory"], axis=1)).max() <= run.env.speed + 1e-5
    for i in range(2):
        nodes = rec["graph_pos"][i, : int(rec["graph_num_nodes"][i])]
        ok = np.concatenate([nodes, rec["goal"][i]])
        chased = rec["target"][i].reshape(-1, 2)
        gap = np.min(np.linalg.norm(chased[:, None] - ok[None], axis=-1), axis=1)
        assert gap.max() < 1e-5
    np.testing.assert_array_equal(rec["graph_pos"], np.asarray(run.state.graph.pos))


def test_recording_leaves_the_episodes_as_they_were(saved):
    run = load_run(saved[0])
    goals = jax.vmap(run.trainer.evaluation_goals)(run.state)
    plain, recorded = (jax.device_get(jax.jit(jax.vmap(functools.partial(
        run.trainer.evaluate_goals, trajectory=rec))))(run.state, goals) for rec in (False,
                                                                                     True))
    assert set(recorded) - set(plain) == {"trajectory", "target"}
    for k, v in plain.items():
        np.testing.assert_array_equal(recorded[k], v, err_msg=k)
    np.testing.assert_array_equal(recorded["trajectory"][:, -1], plain["final_achieved"])


def test_evaluating_toward_given_goals(saved, capsys, monkeypatch):
    run_dir, rows = saved
    # Toward the fixed goal alone, the episodes are the in-loop evaluation's ...
    fixed = evaluate_run(run_dir, goals=[[0.0, 16.0]])
    for seed, m in fixed.items():
        assert m["goal(0,16)/success"] == pytest.approx(rows[seed]["eval/success"])
        assert m["goal(0,16)/final_dist"] == pytest.approx(rows[seed]["eval/final_dist"],
                                                           rel=1e-5)
    # ... and toward several, each gets eval_episodes episodes of its own.
    paths = trajectories_run(run_dir, goals=[[16.0, 0.0], [0.0, 16.0]])
    rec = dict(np.load(paths[0]))
    assert rec["goal"].shape == (2, 4, 2)
    np.testing.assert_array_equal(rec["goal"][0], [[16, 0], [16, 0], [0, 16], [0, 16]])
    np.testing.assert_allclose(rec["final_dist"], np.linalg.norm(
        rec["trajectory"][:, -1] - rec["goal"], axis=-1), rtol=1e-5, atol=1e-5)
    # Goals that cannot be evaluated are refused by value, before anything is restored.
    env = load_run(run_dir).env
    for goals, says in (([[4.0, 8.0]], r"goal \[4.0, 8.0\]: inside a wall of point-maze-u"),
                        ([[30.0, 0.0]], r"goal \[30.0, 0.0\]: outside point-maze-u's goal box"),
                        ([[1.0, 2.0, 3.0]], "wants one 2-D point per goal"),
                        ([[1.0, 2.0], [3.0]], "wants one 2-D point per goal"),
                        ([], "at least one goal")):
        with pytest.raises(ValueError, match=says):
            check_goals(env, goals)
    # `beag eval --goal` prints a line per seed and goal.
    from beag_jax import cli

    monkeypatch.setattr(cli, "use_compilation_cache", lambda: None)
    capsys.readouterr()
    cli.main(["eval", run_dir, "--goal", "0,16"])
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("seed")]
    assert [ln.split(":")[0] for ln in lines] == ["seed 0, goal(0,16)", "seed 1, goal(0,16)"]
    assert lines[0].endswith(f"final_dist {fixed[0]['goal(0,16)/final_dist']:.3f}")
    _cli_refuses(["eval", run_dir, "--goal", "16,zero"], "--goal '16,zero'", capsys, monkeypatch)
    _cli_refuses(["eval", run_dir, "--goal", "16,0", "--coverage"], "--goal goes with",
                 capsys, monkeypatch)
    _cli_refuses(["eval", run_dir, "--goal", "4,8"], "inside a wall", capsys, monkeypatch)
