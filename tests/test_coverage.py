"""Success per region (paper Figure 6): the tiles and their goals, the episodes toward given
goals, and the refusals."""

import types

import jax
import numpy as np
import pytest

import envs
from beag_jax.coverage import check_coverage_args, make_tiles
from beag_jax.train import make_train
from tests.test_train import tiny

# The U layout's one inner wall, worked out by hand from envs/layouts.py: the cells (0, 8) and
# (8, 8), each 8 x 8, give the closed box x in [-4, 12], y in [4, 12]; the goal box is [-4, 20]^2.
U_WALL = (-4.0, 12.0, 4.0, 12.0)


def _in_u_wall(p):
    x0, x1, y0, y1 = U_WALL
    return (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)


@pytest.mark.parametrize("tile, expect_tiles, expect_skipped", [(4.0, 28, 8), (8.0, 7, 2),
                                                                 (5.0, 22, 3)])
def test_tiles_cover_the_free_goal_space_and_skip_the_wall(tile, expect_tiles, expect_skipped):
    env = envs.make("point-maze-u")
    tiles = make_tiles(env, tile, goals_per_tile=10, seed=3)
    assert len(tiles.low) == expect_tiles and tiles.skipped == expect_skipped
    assert tiles.goals.shape == (expect_tiles, 10, 2)
    g = tiles.goals
    assert not np.any(_in_u_wall(g))
    assert np.all((g >= -4.0) & (g <= 20.0))
    assert np.all((g >= tiles.low[:, None]) & (g <= tiles.high[:, None]))
    # Tiles at the box's far edge are cut to it (tile 5: 24 = 4 x 5 + 4).
    assert np.all(tiles.high <= 20.0) and np.all(tiles.high - tiles.low <= tile + 1e-6)
    for t in range(expect_tiles):  # distinct goals, spread over the tile's free part
        assert len(np.unique(g[t], axis=0)) == 10
    again = make_tiles(env, tile, goals_per_tile=10, seed=3)
    np.testing.assert_array_equal(again.goals, tiles.goals)


@pytest.mark.parametrize("tile, per_tile, match", [
    (0.0, 10, "tile=0.0"), (-2.0, 10, "tile=-2.0"), (float("nan"), 10, "tile=nan"),
    (30.0, 10, "at most the goal box's side"), (4.0, 0, "goals_per_tile=0"),
])
def test_bad_coverage_arguments_are_refused(tile, per_tile, match):
    with pytest.raises(ValueError, match=match):
        check_coverage_args(envs.make("point-maze-u"), tile, per_tile)


def test_a_3d_goal_space_is_refused_by_name():
    reacher_like = types.SimpleNamespace(name="reacher3d-wall", goal_size=3)
    with pytest.raises(ValueError, match="reacher3d-wall's goal space is 3-D"):
        check_coverage_args(reacher_like, 0.1, 10)


def test_episodes_chase_the_goals_they_are_given():
    cfg = tiny()
    env = envs.make("point-maze-u", max_episode_steps=cfg.horizon(envs.make("point-maze-u")))
    tr = make_train(cfg, env)
    state = jax.jit(jax.vmap(tr.init))(jax.random.split(jax.random.key(0), 2))
    goals = make_tiles(env, 8.0, goals_per_tile=1, seed=0).goals[:, 0]  # one per free tile
    out = jax.device_get(jax.jit(jax.vmap(tr.evaluate_goals, in_axes=(0, None)))(state, goals))
    assert out["final_dist"].shape == (2, len(goals))
    # Each episode's distance is to its own goal, not to the evaluation goal ...
    np.testing.assert_allclose(
        out["final_dist"], np.linalg.norm(out["final_achieved"] - goals[None], axis=-1),
        rtol=1e-5, atol=1e-5)
    to_fixed = np.linalg.norm(out["final_achieved"] - np.asarray(env.eval_goals[0]), axis=-1)
    assert not np.allclose(out["final_dist"], to_fixed)
    # ... and success is the env's rule on it.
    np.testing.assert_array_equal(out["success"],
                                  out["final_dist"] <= env.eval_success_threshold)
    np.testing.assert_array_equal(out["success_strict"],
                                  out["final_dist"] <= env.reward_threshold)
