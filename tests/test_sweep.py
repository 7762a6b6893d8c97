"""Hyperparameter sweeps: the grid is split into traced and per-run fields, and traced values
inside one program give what separately compiled configs give."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from beag_jax import sweep
from beag_jax.logs import epoch_clock, read_run_info
from beag_jax.run import seed_keys
from beag_jax.sweep import parse_grid, plan, replace_path
from beag_jax.train import default_hparams, make_train
from tests.test_train import _env, tiny


def test_grid_splits_traced_from_static_fields():
    cfg = tiny()
    runs = plan(cfg, parse_grid(["graph.delta0=4,8", "tau_n=1,3", "tau_t=10"]), [0, 1])
    assert [name for name, *_ in runs] == ["graph.delta0=4.0", "graph.delta0=8.0"]
    name, run_cfg, seeds, hparams, fixed = runs[1]
    assert run_cfg.graph.delta0 == 8.0 and fixed == {"graph.delta0": 8.0}
    assert seeds == [0, 1, 0, 1]  # (traced combination x seed) rows
    assert hparams == {"tau_n": [1, 1, 3, 3], "tau_t": [10, 10, 10, 10]}
    assert replace_path(cfg, "agent.lr_critic", 1e-4).agent.lr_critic == 1e-4


@pytest.mark.parametrize("spec, match", [
    (["tau_n"], "expected FIELD=V1"), (["nope=1"], "not a TrainConfig field"),
    (["tau_n=x"], "cannot be read"), (["tau_n=1", "tau_n=2"], "given twice"),
    (["env=antmaze-u,point-maze-u"], "one environment per"),
])
def test_bad_grids_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        plan(tiny(), parse_grid(spec), [0])


def test_traced_tau_n_equals_separately_compiled_configs():
    cfg = tiny(tau_n=0)
    env = _env(cfg)
    keys = seed_keys(0, [0, 0])
    tr = make_train(cfg, env)
    hp = jax.vmap(lambda t: default_hparams(cfg, env, tau_n=t))(np.array([0, 5]))
    state = jax.jit(jax.vmap(tr.init))(keys, hp)
    _, swept = jax.jit(jax.vmap(tr.epoch))(state)
    for i, tau_n in enumerate((0, 5)):
        tr_i = make_train(dataclasses.replace(cfg, tau_n=tau_n), env)
        s = jax.jit(jax.vmap(tr_i.init))(keys[:1])
        _, m = jax.jit(jax.vmap(tr_i.epoch))(s)
        for k in ("graph/cut", "eval/final_dist", "critic/loss_q1", "train/waypoint_timeouts"):
            np.testing.assert_allclose(swept[k][i], m[k][0], rtol=1e-4, atol=1e-5, err_msg=k)
    assert swept["hp/tau_n"].tolist() == [0, 5]
    assert swept["graph/cut"][0] > swept["graph/cut"][1]  # the traced value took effect


def test_summary_reports_steps_and_wall_clock_to_threshold():
    def r(epoch, seed, success, tau_n=3):
        return {"epoch": epoch, "seed": seed, "eval/success": success, "hp/tau_n": tau_n,
                "train/env_steps": 1000.0 * epoch, "graph/nodes": 36.0}

    # seed 0 solves at epoch 2, seed 1 at epoch 3, seed 2 never: median of the two = epoch 2.
    rows = [r(1, 0, 0.5), r(2, 0, 0.9), r(3, 0, 1.0),
            r(1, 1, 0.0), r(2, 1, 0.8), r(3, 1, 0.95),
            r(1, 2, 0.0), r(2, 2, 0.0), r(3, 2, 0.1)]
    rows += [dict(x, **{"hp/tau_n": 5, "eval/success": 0.0}) for x in rows]
    clock = {1: 10.0, 2: 12.5, 3: 15.0}
    out = sweep._summarise(rows, {"num_envs": 4}, ["tau_n"], clock)
    by = {o["tau_n"]: o for o in out}
    assert by[3]["seeds"] == 3 and by[3]["seeds_reaching"] == 2
    assert by[3]["env_steps_to_threshold_median"] == 2000.0
    assert by[3]["wall_s_to_threshold_median"] == 12.5
    np.testing.assert_allclose(by[3]["eval_success_mean"], (1.0 + 0.95 + 0.1) / 3)
    assert by[5]["seeds_reaching"] == 0 and by[5]["env_steps_to_threshold_median"] == ""
    assert by[3]["num_envs"] == 4
    # eval_every = 2, stopped after epoch 3: the summary is epoch 2's, the last evaluated, and
    # epoch 3's row (no eval/* keys) counts for nothing; with no evaluation at all, NaN.
    skipped = [x if x["epoch"] == 2 else {k: v for k, v in x.items() if k != "eval/success"}
               for x in rows if x["hp/tau_n"] == 3]
    (one,) = sweep._summarise(skipped, {}, ["tau_n"], clock)
    assert one["epoch"] == 2 and one["seeds_reaching"] == 1
    np.testing.assert_allclose(one["eval_success_mean"], (0.9 + 0.8 + 0.0) / 3)
    (none,) = sweep._summarise([x for x in skipped if x["epoch"] != 2], {}, ["tau_n"], clock)
    assert none["epoch"] == 3 and np.isnan(none["eval_success_mean"])
    assert none["seeds_reaching"] == 0


def test_run_sweep_writes_one_run_per_static_value_and_a_summary(tmp_path):
    """`beag sweep`'s engine: the static field gives one run directory per value, the traced one
    rows inside each run, and summary.csv one row per combination with the trade-off columns."""
    import csv

    cfg = tiny()
    path = sweep.run_sweep(cfg, str(tmp_path), parse_grid(["tau_n=1,3", "batch_size=16,32"]),
                           [0], max_epochs=1, save_checkpoints=False, progress=False)
    runs = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert runs == ["batch_size=16", "batch_size=32"]
    assert not any((tmp_path / r / "checkpoints").exists() for r in runs)  # none were asked for
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["batch_size"], r["tau_n"]) for r in rows) == [
        ("16", "1"), ("16", "3"), ("32", "1"), ("32", "3")]
    for r in rows:
        assert r["seeds"] == "1" and r["epoch"] == "1"
        assert 0.0 <= float(r["eval_success_mean"]) <= 1.0
        assert int(r["seeds_reaching"]) in (0, 1)
        assert ("wall_s_to_threshold_median" in r) and ("env_steps_to_threshold_median" in r)


def test_a_stop_request_checkpoints_the_running_run_and_starts_no_other(tmp_path):
    """SIGTERM under `beag sweep` (train_run's `stop_requested`): the run in progress ends after
    the epoch it is in, checkpointed for `--resume`; the sweep starts no further run."""
    polls = []

    def stop_requested():
        polls.append(1)
        return "test stop"

    path = sweep.run_sweep(tiny(), str(tmp_path), parse_grid(["batch_size=16,32"]), [0],
                           max_epochs=2, progress=False, stop_requested=stop_requested)
    assert path is None and polls  # (also polled while the epoch ran, to say it was heard)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["batch_size=16"]
    info = json.load(open(tmp_path / "batch_size=16" / "run_info.json"))
    assert info["epochs_done"] == 1
    assert info["stopped_early_reason"] == "interrupted (test stop) after epoch 1; checkpoint: " \
                                           "epoch 1"
    assert (tmp_path / "batch_size=16" / "checkpoints" / "1").exists()
    assert not (tmp_path / "summary.csv").exists()


def test_the_same_sweep_again_goes_on_where_it_stopped(tmp_path, monkeypatch):
    """Run again after a stop, a sweep resumes the run it stopped in and starts the rest; run
    again once finished, it trains nothing and writes the same summary; a run directory of
    another config is refused before anything trains."""
    grid, out = parse_grid(["batch_size=16,32"]), str(tmp_path)
    assert sweep.run_sweep(tiny(), out, grid, [0], progress=False,
                           stop_requested=lambda: "test stop") is None
    path = sweep.run_sweep(tiny(), out, grid, [0], progress=False)
    for name in ("batch_size=16", "batch_size=32"):
        rows = [json.loads(line) for line in open(tmp_path / name / "metrics.jsonl")]
        last = json.load(open(tmp_path / name / "config.json"))["num_epochs"]
        assert [r["epoch"] for r in rows] == list(range(1, last + 1)), name
    assert read_run_info(str(tmp_path / "batch_size=16"))["resumed"]
    assert not read_run_info(str(tmp_path / "batch_size=32"))["resumed"]
    summary = open(path).read()

    def no_training(*a, **kw):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr("beag_jax.run.train_run", no_training)
    assert open(sweep.run_sweep(tiny(), out, grid, [0], progress=False)).read() == summary
    with pytest.raises(ValueError, match=r"batch_size=16' holds a run, but not this sweep's "
                                         r"\(config differ; config: tau_t \d+ -> 14\)"):
        sweep.run_sweep(tiny(tau_t=14), out, grid, [0], progress=False)
    with pytest.raises(ValueError, match=r"\(seeds, hparams differ"):
        sweep.run_sweep(tiny(), out, parse_grid(["batch_size=16", "tau_n=1,2"]), [0, 1],
                        progress=False)


def test_the_epoch_clock_comes_from_the_rows_and_survives_a_resume(tmp_path):
    """Time to threshold of a resumed run: from the rows' time/wall_s (the slowest process of
    an epoch counts), not from run_info, whose clock restarted with the last process."""
    rows = [{"epoch": 1, "seed": 0, "time/wall_s": 10.0}, {"epoch": 1, "seed": 1,
                                                           "time/wall_s": 12.5},
            {"epoch": 2, "seed": 0, "time/wall_s": 30.0}, {"epoch": 2, "seed": 1,
                                                           "time/wall_s": 29.0}]
    with open(tmp_path / "run_info.json", "w") as f:
        json.dump({"resumed": True, "epoch_s": [5.0], "init_s_incl_compile_and_warmup": 1.0}, f)
    assert epoch_clock(rows, read_run_info(str(tmp_path))) == {1: 12.5, 2: 30.0}
    # Rows from before the clock: only a run never resumed has an honest one.
    old = [{k: v for k, v in r.items() if k != "time/wall_s"} for r in rows]
    assert epoch_clock(old, read_run_info(str(tmp_path))) == {}
    with open(tmp_path / "run_info.json", "w") as f:
        json.dump({"resumed": False, "epoch_s": [5.0, 7.0],
                   "init_s_incl_compile_and_warmup": 1.0}, f)
    assert epoch_clock(old, read_run_info(str(tmp_path))) == {1: 6.0, 2: 13.0}


def test_config_differences_name_the_fields_there_and_here():
    """Hand-made configs: nested fields dotted, a field only one side has, at most `most`."""
    there = {"tau_t": 200, "failure_rule": "per_env", "graph": {"delta0": 4.0}}
    here = {"tau_t": 200, "failure_rule": "per_step", "graph": {"delta0": 2.0}, "new": 1}
    assert sweep.config_differences(there, here) == (
        "failure_rule 'per_env' -> 'per_step', graph.delta0 4.0 -> 2.0, new '<absent>' -> 1")
    assert sweep.config_differences(there, here, most=1) == (
        "failure_rule 'per_env' -> 'per_step' and 2 more")
