"""experiments/make_results.py: the README's Results section and benchmarks/RESULTS.md are
what the script makes of the committed results/ and benchmark rows (so nothing in them was
typed by hand or left stale), and the targets table reads rows as documented, checked on
hand-made rows."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))
import make_results as M  # noqa: E402


def test_committed_results_are_what_make_results_writes(tmp_path):
    body, speed = M.render(figure_dir=str(tmp_path))
    readme = open(os.path.join(ROOT, "README.md")).read()
    block = M.RESULTS_BLOCK.search(readme)
    assert block, "README.md lost its <!-- results:begin/end --> markers"
    assert block.group(1) == body, "README Results are stale: run experiments/make_results.py"
    assert speed == open(os.path.join(ROOT, M.SPEED_FILE)).read(), \
        f"{M.SPEED_FILE} is stale: run experiments/make_results.py"
    # The comparison figures went where asked, and the README links results/compared/.
    assert sorted(os.listdir(tmp_path)), "no comparison figure drawn"
    assert "](results/compared/" in body


def _learner_row(card, matmul_tf, achieved_tf, seeds=64, sha="abc1234", dtype="float32"):
    return dict(name="agent_update", device_kind=card, seeds=seeds, dtype=dtype,
                precision="default", schedule="static", updates_per_s=300.0,
                matmul_tflops_f32=matmul_tf, achieved_tflops=achieved_tf,
                fraction_of_matmul=round(achieved_tf / matmul_tf, 3), git_sha=sha)


def test_gpu_learner_rows_divide_by_the_cards_best_matmul_rate():
    rows = [_learner_row("NVIDIA H200", 270.0, 54.0, sha="one"),
            _learner_row("NVIDIA H200", 120.0, 60.0, sha="two"),  # a slow reference timing
            _learner_row("NVIDIA H200", 200.0, 20.0, dtype="bfloat16"),  # its own dtype's best
            _learner_row("cpu (2 cores, x86_64)", 0.2, 0.1)]
    M.card_matmul_fraction(rows)
    assert [r.get("fraction_of_card_matmul") for r in rows] == [0.2, 0.222, 0.1, None]
    # The targets table takes the card's fraction: the slow timing's 0.5 does not count.
    line = next(x for x in M.targets_table(rows, {}) if "40% of the measured matmul" in x
                and "H200" in x)
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[3:5] == ["3", "0.222"] and cells[6:] == ["0.1", "no"], cells


@pytest.mark.parametrize("card, met", [("NVIDIA H100 80GB HBM3", "yes"), ("NVIDIA H200", "no")])
def test_a_target_named_for_an_h100_is_met_only_by_an_h100(card, met):
    rows = [_learner_row(card, 270.0, 54.0) | {"updates_per_s": u} for u in (240.0, 260.0)]
    line = next(x for x in M.targets_table(rows, {}) if ">= 250 updates/s" in x)
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[2:5] == [card, "2", "260"] and cells[6:] == ["240", met], cells


def _env_row(env, steps_per_s, pairs):
    return dict(name="env_step", device_kind="NVIDIA H100 80GB HBM3", git_sha="abc1234",
                env=env, integrator="RK4", physics="envs.physics", batch=4096,
                steps_per_s=steps_per_s, max_geom_pairs_read=pairs)


def test_walls_target_counts_only_rows_that_keep_the_trainers_wall_pairs():
    # 4 pairs (1.2x, drops contacts) is measured, but the target reads the 8-pair pair (1.36x).
    rows = [_env_row("antmaze-u", 65000.0, 4), _env_row("antmaze-u-no-walls", 78000.0, 4),
            _env_row("antmaze-u", 57000.0, 8), _env_row("antmaze-u-no-walls", 77520.0, 8)]
    line = next(x for x in M.targets_table(rows, {}) if "walls cost" in x)
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[3:5] == ["1", "1.36"] and cells[-1] == "no", cells
    assert "max_geom_pairs_read 8" in cells[5], cells
    # Both pairs stay in RESULTS.md's walls table.
    assert len(M.walls_cost_pairs(rows)) == 2


def _snapshot(run_dir, epoch, pos, cut, seeds=None):
    """A graphs/epoch_EEEE.npz as run.save_graph_snapshot writes it (every seed, a leading
    seed axis) or, with seeds=None, as older runs did (the first seed's graph only)."""
    import numpy as np

    os.makedirs(os.path.join(run_dir, "graphs"), exist_ok=True)
    g = {"pos": np.asarray(pos, np.float32), "cut": np.asarray(cut, bool),
         "num_nodes": np.asarray(len(pos))}
    if seeds is not None:
        g = {k: np.stack([v] * len(seeds)) for k, v in g.items()}
        g["seeds"] = np.asarray(seeds)
    np.savez(os.path.join(run_dir, "graphs", f"epoch_{epoch:04d}.npz"), epoch=epoch, **g)


def test_first_open_space_cut_tells_cuts_in_the_open_from_cuts_at_walls(tmp_path):
    import envs

    layout = envs.make("point-maze-u").layout  # the U: central wall x in [-4, 12], y in [4, 12]
    pos = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [16.0, 16.0]]
    new, old = str(tmp_path / "new"), str(tmp_path / "old")
    for d, seeds in ((new, [3, 4]), (old, None)):
        _snapshot(d, 0, pos, [False] * 4, seeds)
        _snapshot(d, 1, pos, [False, False, True, False], seeds)  # (4, 4): on the wall face
        _snapshot(d, 2, pos, [False, True, True, False], seeds)  # (4, 0): open corridor
    assert M.first_open_space_cut(new, 4, 3, layout) == 2
    assert M.first_open_space_cut(old, 3, 3, layout) == 2  # the one seed old files hold
    assert M.first_open_space_cut(old, 4, 3, layout) == "-"
    assert M.first_open_space_cut(new, 3, 3, None) == "-"  # no maze layout (the reacher)
    only_wall = str(tmp_path / "wall")
    _snapshot(only_wall, 1, pos, [False, False, True, False], [0])
    assert M.first_open_space_cut(only_wall, 0, 0, layout) is None


def test_training_end_line_lists_each_seeds_timeouts_gap_and_flips():
    """Hand-worked: seeds in order whatever the rows' order; the upside-down share only when
    the rows carry it."""
    rows = [{"seed": 1, "train/success": 0.5, "train/waypoint_timeouts": 12.0,
             "train/timeout_gap": 2.345, "train/upside_down": 0.125},
            {"seed": 0, "train/success": 1.0, "train/waypoint_timeouts": 3.0,
             "train/timeout_gap": 0.0, "train/upside_down": 0.0}]
    assert M._training_end_text(rows) == (
        "- last epoch's training episodes (per seed): success 1.00, 0.50; waypoint timeouts 3, "
        "12; mean distance to the waypoint at a timeout 0.00, 2.35; share ended upside down "
        "0.00, 0.12")
    for r in rows:
        del r["train/upside_down"]
    assert M._training_end_text(rows).endswith("at a timeout 0.00, 2.35")


def test_refined_nodes_are_listed_per_seed_and_counted_at_walls(tmp_path):
    import numpy as np

    run = tmp_path / "run"
    (run / "graphs").mkdir(parents=True)
    pos = np.array([[-4.0, 4.0], [8.0, 0.0], [16.0, 8.0]], np.float32)  # a wall face, 2 free

    def write(epoch, counts):  # two seeds; seed 1 refines nothing
        c = np.array([counts, [0, 0, 0]], np.int32)
        np.savez(run / "graphs" / f"epoch_{epoch:04d}.npz", epoch=epoch, seeds=np.array([0, 1]),
                 pos=np.stack([pos] * 2), interval=np.full((2, 3), 4.0, np.float32),
                 refine_count=c, num_nodes=np.array([3, 3]))

    write(0, [0, 0, 0])
    write(1, [1, 0, 0])
    write(2, [1, 2, 0])
    assert M.refinement_order(str(run), [0, 1]) == {
        0: [(1, (-4.0, 4.0), 1), (2, (8.0, 0.0), 2)], 1: []}
    layout = M._layout("point-maze-u")  # the U layout
    assert M._refined_at_walls(str(run), [0, 1], layout) == "1 of 2"
    text = M._refinement_order_text(str(run), [0, 1], {0: 3.0, 1: 0.0})[0]
    assert "seed 0: (-4, 4) by epoch 1, (8, 0) x2 by epoch 2" in text and "seed 1: none" in text
    # A count the snapshots do not add up to is said, not hidden.
    assert "(the snapshots show 3 of 4)" in M._refinement_order_text(str(run), [0, 1],
                                                                     {0: 4.0, 1: 0.0})[0]


def test_run_sections_say_how_the_steps_run_compare_with_the_budget():
    """A run to its budget (whole epochs may overshoot it a little) reads 'of the N budget'; a
    `--steps 1` run, rounded up to the warm-up and one epoch, says so; each seed's final
    distance to the goal is listed in seed order."""
    assert M._budget_text(1_020_000, 1_041_600) == "of the 1,020,000 budget"
    assert M._budget_text(1_920_000, 580_800) == "of the 1,920,000 budget"
    assert M._budget_text(1, 196_800) == "(asked for 1, rounded up to the warm-up and whole epochs)"
    final = [{"seed": 1, "eval/final_dist": 0.15}, {"seed": 0, "eval/final_dist": 0.4}]
    assert M._final_dist_text(final) == "; final distance to the goal per seed: 0.40, 0.15"
    assert M._final_dist_text([{"seed": 0}]) == ""


def test_learned_table_counts_the_seeds_still_learning_at_the_end(tmp_path):
    """Hand-made run of 3 seeds: seed 0 reaches 0.9 at epoch 1 and ends at training success
    0.9, seed 1 never succeeds, seed 2 trains at 0.5; a config from before `failure_rule`
    and `permanent_cut` reads as what those runs did (per_env, cuts permanent). Runs of fewer
    seeds are left out."""
    import json

    def run(name, seeds, config):
        d = tmp_path / name
        d.mkdir()
        (d / "config.json").write_text(json.dumps(
            {"config": {"env": "point-maze-u", "num_envs": 4, "updates_per_env_step": 1.0,
                        "batch_size": 256, **config}, "seeds": seeds, "base_seed": 7}))
        (d / "run_info.json").write_text("{}")
        train = {0: [0.2, 0.9], 1: [0.0, 0.0], 2: [0.1, 0.5]}
        evals = {0: [0.9, 1.0], 1: [0.0, 0.0], 2: [0.3, 0.6]}
        with open(d / "metrics.jsonl", "w") as f:
            for epoch in (1, 2):
                for s in seeds:
                    f.write(json.dumps({"epoch": epoch, "seed": s, "train/env_steps": 100 * epoch,
                                        "train/success": train[s][epoch - 1],
                                        "eval/success": evals[s][epoch - 1]}) + "\n")
        return str(d)

    old = run("old", [0, 1, 2], {})
    new = run("new", [0, 1, 2], {"failure_rule": "per_step", "refine_choice": "on_path",
                                 "permanent_cut": False})
    small = run("small", [0, 1], {"failure_rule": "per_step"})
    lines = M.learned_table([old, new, small])
    rows = [x for x in lines if x.startswith("| old") or x.startswith("| new")
            or x.startswith("| small")]
    assert rows == [
        "| old | per_env | any | yes (before the option) | 7 | 200 | 1/3 | 0.53 | 0.90, 0.00, "
        "0.50 | 1 | 1 |",
        "| new | per_step | on_path | no | 7 | 200 | 1/3 | 0.53 | 0.90, 0.00, 0.50 | 1 | 1 |",
    ]


def test_headline_table_counts_seeds_at_0p9_within_1m_and_names_preset_changes(tmp_path):
    """Hand-made 5-seed AntMaze-U runs: a seed counts only if an evaluation at or before
    1,000,000 env steps reached 0.9; the changes from today's paper preset are the config's
    own (schedule fields aside), a config from before `failure_rule` and `permanent_cut`
    reading as what those runs did. Random-goal runs and other envs are left out."""
    import json

    def run(name, config, first_hit, env="antmaze-u", goal_setting="fixed"):
        d = tmp_path / name
        d.mkdir()
        (d / "config.json").write_text(json.dumps(
            {"config": {"env": env, "goal_setting": goal_setting, "num_envs": 128,
                        "updates_per_env_step": 0.5, "episodes_per_epoch": 128, **config},
             "seeds": list(range(5))}))
        (d / "run_info.json").write_text(json.dumps(
            {"platform": "gpu", "device": "NVIDIA H100 80GB HBM3", "wall_s": 600.0}))
        steps = {1: 600_000, 2: 1_000_000, 3: 1_040_000}
        with open(d / "metrics.jsonl", "w") as f:
            for epoch in (1, 2, 3):
                for s in range(5):
                    hit = first_hit[s] is not None and epoch >= first_hit[s]
                    f.write(json.dumps({"epoch": epoch, "seed": s,
                                        "train/env_steps": steps[epoch], "train/success": 0.5,
                                        "eval/success": 0.9 if hit else 0.3}) + "\n")
        return str(d)

    new = run("new", {"failure_rule": "per_step", "permanent_cut": False, "tau_t": 200,
                      "eval_every": 1}, [1, 1, 2, 3, None])
    old = run("old", {"tau_t": 100, "eval_every": 3}, [1, 1, 1, 2, None])
    random_goal = run("random", {}, [1] * 5, goal_setting="random")
    point = run("point", {}, [1] * 5, env="point-maze-u")
    rows = [x for x in M.headline_table([new, old, random_goal, point]) if x.startswith("| ")]
    assert rows[1:] == [
        "| new | NVIDIA H100 80GB HBM3 | 5 | 1,040,000 | none | 128 x 0.5 | 1 | 3/5 | 600,000, "
        "600,000, 1,000,000, 1,040,000, - | 600 s | no |",
        "| old | NVIDIA H100 80GB HBM3 | 5 | 1,040,000 | failure_rule per_env, permanent_cut "
        "True, tau_t 100 | 128 x 0.5 | 3 | 4/5 | 600,000, 600,000, 600,000, 1,000,000, - | 600 s "
        "| yes |",
    ]
