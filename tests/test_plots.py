"""Learning curves read back from a run's rows, and `beag plot --compare`, on hand-written
run directories (no training)."""

import json

import numpy as np
import pytest

from beag_jax import cli
from beag_jax.plots import compare_figure, run_label, success_series


def _run_dir(path, rows, seeds=(0, 1), num_envs=4, upe=1.0, run_info=None):
    path.mkdir()
    (path / "config.json").write_text(json.dumps({
        "config": {"env": "point-maze-u", "num_envs": num_envs,
                   "updates_per_env_step": upe}, "seeds": list(seeds), "warmup_steps": 50}))
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if run_info is not None:
        (path / "run_info.json").write_text(json.dumps(run_info))
    return str(path)


def _row(epoch, seed, steps, wall=None, success=None):
    r = {"epoch": epoch, "seed": seed, "train/env_steps": steps}
    if wall is not None:
        r["time/wall_s"] = wall
    if success is not None:  # epochs without the evaluation have no eval/* keys
        r["eval/success"] = success
    return r


@pytest.fixture
def runs(tmp_path):
    a = _run_dir(tmp_path / "paper", [
        _row(1, 0, 100, 10.0, 0.0), _row(1, 1, 100, 10.0, 0.5),
        _row(2, 0, 200, 20.0), _row(2, 1, 200, 20.0),  # not evaluated (eval_every 2)
        _row(3, 0, 300, 35.0, 1.0), _row(3, 1, 300, 35.0, 0.75)])
    # Rows from before time/wall_s, of a run resumed once: its clock is unknown.
    b = _run_dir(tmp_path / "released", [_row(1, 0, 150, success=0.25)], seeds=(0,),
                 num_envs=2, upe=0.5, run_info={"resumed": True, "epoch_s": [5.0],
                                                 "platform": "cpu", "cpu_count": 2})
    return a, b


def test_a_learning_curve_is_the_evaluated_epochs_rows(runs):
    a, b = runs
    xs, vals = success_series(a)
    np.testing.assert_array_equal(xs, [100, 300])
    np.testing.assert_array_equal(vals, [[0.0, 0.5], [1.0, 0.75]])  # (epochs, seeds)
    xs, _ = success_series(a, x="wall_s")
    np.testing.assert_array_equal(xs, [10.0, 35.0])
    # Gradient steps after the 50 warm-up steps: 4 updates per step of 4 envs in a, 1 per
    # step of 2 envs in b.
    np.testing.assert_array_equal(success_series(a, x="gradient_steps")[0], [50, 250])
    np.testing.assert_array_equal(success_series(b, x="gradient_steps")[0], [50])
    assert run_label(a) == "paper: point-maze-u, 4 envs x 1 updates/env step, 2 seeds"
    assert run_label(b) == ("released: point-maze-u, 2 envs x 0.5 updates/env step, 1 seed, "
                            "CPU (2 cores)")
    with pytest.raises(ValueError, match="its rows carry no wall-clock"):
        success_series(b, x="wall_s")
    with pytest.raises(ValueError, match=r"key='eval/nope': not in the metrics of .*"
                                         r"they have \['eval/success', 'time/wall_s'"):
        success_series(a, key="eval/nope")
    with pytest.raises(ValueError, match=r"x='steps'; must be one of \['env_steps', 'gradie"):
        success_series(a, x="steps")


def test_beag_plot_compare_draws_every_run_or_refuses(runs, tmp_path, capsys):
    a, b = runs
    out = tmp_path / "cmp.png"
    cli.main(["plot", a, "--compare", str(out), b])  # run dirs on either side of --compare
    assert capsys.readouterr().out.strip() == str(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Refused before anything is drawn, naming what is wrong.
    for argv, says in (([a, b, "--compare", str(tmp_path / "w.png"), "--x", "wall_s"],
                        "no wall-clock"),
                       ([a, "--x", "wall_s"], "--x and --key go with --compare"),
                       ([a, str(tmp_path), "--compare", "c.png"], "no config.json there"),
                       ([a, "--compare", "c.png", "--x", "clock"], "invalid choice: 'clock'"),
                       ([a, "--compare", str(tmp_path / "w.txt")], "name an image file")):
        with pytest.raises(SystemExit):
            cli.main(["plot", *argv])
        assert says in capsys.readouterr().err, argv
    assert not (tmp_path / "w.png").exists() and not (tmp_path / "w.txt").exists()
    with pytest.raises(ValueError, match="give at least one run directory"):
        compare_figure([], str(out))


def _snapshot_file(path, seeds, cut_node_of_seed, old_format=False):
    """A graphs/epoch_0001.npz as `run.save_graph_snapshot` writes it (seed axis, `seeds`),
    or as it wrote it before (the first seed only): each seed cuts a different node."""
    from beag_jax import graph as G
    from beag_jax.config import GraphConfig

    gs = G.init_graph(GraphConfig(max_nodes=64), np.array([-4.0, -4.0]), np.array([20.0, 20.0]))
    one = dict(pos=gs.pos, neighbors=gs.neighbors, successes=gs.successes, attempts=gs.attempts,
               interval=gs.interval, num_nodes=gs.num_nodes, visits=np.zeros(64))
    snaps = [{**one, "cut": np.arange(64) == cut_node_of_seed[s], "env_steps": 800}
             for s in seeds]
    path.mkdir(parents=True, exist_ok=True)
    if old_format:
        np.savez(path / "epoch_0001.npz", **snaps[0], epoch=1)
    else:
        np.savez(path / "epoch_0001.npz", **{k: np.stack([np.asarray(s[k]) for s in snaps])
                                             for k in snaps[0]}, seeds=np.asarray(seeds), epoch=1)
    return str(path / "epoch_0001.npz")


def test_graph_snapshots_hold_every_seed_and_beag_plot_draws_any(runs, tmp_path, capsys):
    import envs
    from beag_jax.config import get_preset
    from beag_jax.plots import load_graph_snapshot
    from beag_jax.run import config_to_dict

    run = tmp_path / "three_and_seven"
    _run_dir(run, [_row(1, 3, 100, 1.0, 0.0), _row(1, 7, 100, 1.0, 1.0)], seeds=(3, 7))
    (run / "config.json").write_text(json.dumps(  # `beag plot` builds the env (its walls)
        {"config": config_to_dict(get_preset("paper", "point-maze-u", envs.make("point-maze-u"))),
         "seeds": [3, 7]}))
    f = _snapshot_file(run / "graphs", [3, 7], {3: 5, 7: 11})
    for seed, cut in ((None, 5), (3, 5), (7, 11)):
        snap = load_graph_snapshot(f, seed)
        assert np.flatnonzero(snap["cut"]).tolist() == [cut] and snap["pos"].ndim == 2, seed
        assert int(snap["epoch"]) == 1 and snap["seed"] == (3 if seed is None else seed)
    with pytest.raises(ValueError, match=r"seed=4: .* holds seeds \[3, 7\]"):
        load_graph_snapshot(f, 4)
    cli.main(["plot", str(run), "--seed", "7"])
    drawn = capsys.readouterr().out.split()
    assert [d.rsplit("/", 1)[-1] for d in drawn] == [
        "success.png", "graph_seed7.png", "attempts_seed7.png", "graph_seeds.png"], drawn
    for argv, says in (([str(run), "--seed", "4"], "--seed 4: " + str(run) + " trained seeds "
                        "[3, 7]"),
                       ([str(run), runs[0], "--seed", "3", "--compare", "c.png"],
                        "it does not go with --compare")):
        with pytest.raises(SystemExit):
            cli.main(["plot", *argv])
        assert says in capsys.readouterr().err, argv
    # A snapshot from before every seed was kept: the first seed, and no other, refused
    # before anything is drawn.
    old_run = tmp_path / "old"
    old_run.mkdir()
    for f in ("config.json", "metrics.jsonl"):
        (old_run / f).write_text((run / f).read_text())
    old = _snapshot_file(old_run / "graphs", [3, 7], {3: 5, 7: 11}, old_format=True)
    assert np.flatnonzero(load_graph_snapshot(old)["cut"]).tolist() == [5]
    with pytest.raises(ValueError, match="holds only the run's first seed"):
        load_graph_snapshot(old, 7)
    with pytest.raises(SystemExit):
        cli.main(["plot", str(old_run), "--seed", "7"])
    assert "holds only the run's first seed" in capsys.readouterr().err
    assert not list(old_run.glob("*.png"))


def test_refined_between_names_algorithm_6s_choices_from_snapshots():
    import jax
    import jax.numpy as jnp

    from beag_jax import graph as G
    from beag_jax.plots import refined_between

    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=128)
    refine = jax.jit(G.make_refine(cfg, lo, hi))
    key = jax.random.key(0)

    def cut(gs, *idx):
        return gs.replace(cut=gs.cut.at[jnp.array(idx)].set(True))

    def snap(gs, counts=True):
        keys = ("pos", "interval", "num_nodes") + (("refine_count",) if counts else ())
        return {k: np.asarray(getattr(gs, k)) for k in keys}

    a = G.init_graph(cfg, lo, hi)
    b = refine(cut(a, 14), key)  # node 14 = (4, 4); its lattice's new nodes are slots 36-51
    # Both cut at interval 2: the new node 40, never refined, goes first (Algorithm 6's
    # breadth-first order), then node 14 a second time.
    c = refine(refine(cut(b, 14, 40), key), key)
    assert int(c.num_refinements) == 3
    u40 = tuple(float(x) for x in np.asarray(b.pos[40]))
    assert refined_between(snap(a), snap(b)) == [((4.0, 4.0), 1)]
    assert refined_between(snap(b), snap(c)) == [((4.0, 4.0), 1), (u40, 1)]
    assert refined_between(snap(a), snap(c)) == [((4.0, 4.0), 2), (u40, 1)]
    # Older snapshots (no refine_count): read from the halved intervals of the nodes that
    # existed, so node 40, made and refined in the same span, is missed, as documented.
    assert refined_between(snap(b, False), snap(c, False)) == [((4.0, 4.0), 1), (u40, 1)]
    assert refined_between(snap(a, False), snap(c, False)) == [((4.0, 4.0), 2)]


@pytest.mark.parametrize("seeds,lines", [(1, 1), (5, 1 + 5 + 1), (17, 1)])
def test_the_success_curve_draws_each_seed_up_to_sixteen(seeds, lines):
    """The mean, then one thin line per seed and a legend entry for them (2 to 16 seeds):
    one seed at 0 beside others at 1 shows; one seed, or many, shows the mean alone."""
    import matplotlib.pyplot as plt

    from beag_jax.plots import success_axes

    vals = np.tile(np.linspace(0, 1, 3)[:, None], (1, seeds))
    fig, ax = success_axes(np.array([100, 200, 300]), vals)
    drawn = ax.get_lines()
    assert len(drawn) == lines
    np.testing.assert_allclose(drawn[0].get_ydata(), vals.mean(1))
    if lines > 1:
        np.testing.assert_allclose(drawn[1].get_ydata(), vals[:, 0])
        assert ax.get_legend_handles_labels()[1][-1] == "each seed"
    plt.close(fig)
