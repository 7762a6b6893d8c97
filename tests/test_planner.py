"""FindPath (Algorithm 5) and the oracle-driven BEAG planner on the U and Bottleneck layouts."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from beag_jax import graph as G
from beag_jax import native
from beag_jax import oracle as O
from beag_jax import planner as P
from envs.layouts import LAYOUTS

LO, HI = np.array([-4.0, -4.0]), np.array([20.0, 20.0])
NOT_REMOVED = np.zeros(128, bool)  # H' empty


@pytest.fixture(scope="module")
def grid():
    cfg = G.GraphConfig(max_nodes=128)
    return cfg, G.init_graph(cfg, LO, HI)


@pytest.fixture(params=["native", "sweeps"])
def kernel(request):
    """FindPath's two searches (`planner.shortest_path`); 'native' needs a C++ compiler."""
    if request.param == "native" and not native.available():
        pytest.skip(f"native kernel unavailable: {native.why_unavailable()}")
    return request.param


def _find(cfg=None, kernel="auto"):
    cfg = dataclasses.replace(cfg or P.PlannerConfig(direct_radius=4.0), shortest_path=kernel)
    return jax.jit(P.make_find_path(cfg, G.euclidean_distance))


def test_path_is_padded_and_starts_next_to_phi_s(grid, kernel):
    _, gs = grid
    path = _find(kernel=kernel)(gs, jnp.array([0.0, 0.0]), jnp.array([16.0, 16.0]), NOT_REMOVED)
    n = int(path.length)
    assert int(path.status) == P.STATUS_CLEAN and 0 < n < 64
    wp = np.asarray(path.waypoints)
    assert np.max(np.abs(wp[0])) <= 4.0  # first waypoint is a neighbour of phi(s)
    assert np.all(wp[n:] == [16.0, 16.0]) and np.all(np.asarray(path.nodes)[n:] == -1)
    pts = np.concatenate([[[0.0, 0.0]], wp[:n], [[16.0, 16.0]]])
    assert np.isclose(float(path.cost), O.path_length(pts), rtol=1e-5)
    assert np.isclose(float(path.cost), 16 * np.sqrt(2), rtol=1e-5)  # the diagonal


def test_direct_edge_when_goal_is_close(grid, kernel):
    _, gs = grid
    path = _find(kernel=kernel)(gs, jnp.array([1.0, 1.0]), jnp.array([2.0, 3.0]), NOT_REMOVED)
    assert int(path.length) == 0 and np.isclose(float(path.cost), np.sqrt(5.0))


def test_tiers_removed_then_cut(grid, kernel):
    _, gs = grid
    start, goal = jnp.array([0.0, 0.0]), jnp.array([16.0, 16.0])
    # Wall off the goal by removing every node in the column x = 12 for this episode ...
    col = np.nonzero(np.isclose(np.asarray(gs.pos)[:, 0], 12.0) & np.asarray(gs.active))[0]
    removed = jnp.zeros(128, bool).at[col].set(True)
    path = _find(kernel=kernel)(gs, start, goal, removed)
    assert int(path.status) == P.STATUS_RETRIES_REMOVED
    # ... or cutting it for good: no path avoids V_u.
    cut = gs.replace(cut=gs.cut.at[col].set(True))
    path = _find(kernel=kernel)(cut, start, goal, NOT_REMOVED)
    assert int(path.status) == P.STATUS_NEEDS_CUT
    nodes = np.asarray(path.nodes)[: int(path.length)]
    assert np.sum(np.isin(nodes, col)) == 1  # fallback crosses the fewest cut nodes
    # Cut nodes elsewhere do not matter.
    other = gs.replace(cut=gs.cut.at[0].set(True))
    assert int(_find(kernel=kernel)(other, start, goal, NOT_REMOVED).status) == P.STATUS_CLEAN


def test_released_preset_radius_attach_and_flat_penalty(grid, kernel):
    _, gs = grid
    cfg = P.PlannerConfig(attach_rule="radius", attach_radius=2.0, flat_penalty=1000.0)
    gs_c = gs.replace(base_weight=jnp.where(gs.neighbors >= 0, 2.0, jnp.inf))
    path = _find(cfg, kernel)(gs_c, jnp.array([0.5, 0.0]), jnp.array([16.0, 16.0]),
                      NOT_REMOVED)
    # start attaches to (0, 0) at weight 1; 4 diagonal hops of 2; goal node (16, 16) -> g: 1.
    assert np.isclose(float(path.cost), 1 + 4 * 2 + 1)
    cut = gs_c.replace(cut=gs_c.cut.at[jnp.arange(36)].set(True))
    path = _find(cfg, kernel)(cut, jnp.array([0.5, 0.0]), jnp.array([16.0, 16.0]),
                      NOT_REMOVED)
    assert float(path.cost) >= 1000 and int(path.status) == P.STATUS_RETRIES_REMOVED


def test_long_paths_keep_their_first_nodes(grid, kernel):
    _, gs = grid
    cfg = P.PlannerConfig(max_path_len=2, direct_radius=4.0)
    full = _find(kernel=kernel)(gs, jnp.array([0.0, 0.0]), jnp.array([16.0, 16.0]), NOT_REMOVED)
    short = _find(cfg, kernel)(gs, jnp.array([0.0, 0.0]), jnp.array([16.0, 16.0]), NOT_REMOVED)
    assert int(short.length) == 2
    np.testing.assert_array_equal(short.nodes, full.nodes[:2])


def test_phi_s_outside_every_interval_attaches_to_the_nearest_node(grid, kernel):
    """The interval rule's fallback: an end that no node's interval covers (here phi(s) far
    outside the goal box) still attaches, to the nearest node, priced by the distance."""
    _, gs = grid
    start, goal = jnp.array([-30.0, -4.0]), jnp.array([16.0, -4.0])
    path = _find(kernel=kernel)(gs, start, goal, NOT_REMOVED)
    assert int(path.status) == P.STATUS_CLEAN and int(path.length) > 0
    np.testing.assert_allclose(path.waypoints[0], [-4.0, -4.0])
    np.testing.assert_allclose(float(path.cost), 26.0 + 20.0, rtol=1e-6)


def test_find_path_vmaps_over_seeds_and_envs(grid):
    _, gs = grid
    fp = P.make_find_path(P.PlannerConfig(direct_radius=4.0), G.euclidean_distance)
    graphs = jax.tree.map(lambda x: jnp.stack([x] * 3), gs)
    starts = jnp.array([[0.0, 0.0], [16.0, 0.0], [8.0, 16.0]])
    goal = jnp.array([0.0, 16.0])
    batched = jax.jit(jax.vmap(fp, in_axes=(0, 0, None, None)))(
        graphs, starts, goal, NOT_REMOVED)
    for i in range(3):
        single = fp(gs, starts[i], goal, NOT_REMOVED)
        np.testing.assert_array_equal(batched.nodes[i], single.nodes)


def test_cut_nodes_on_paths_keeps_only_cut_nodes_of_paths_that_needed_them():
    cut = jnp.zeros(10, bool).at[jnp.array([1, 5, 7])].set(True)
    batch = P.Path(
        nodes=jnp.array([[3, 5, 1, -1], [7, 8, -1, -1]]), waypoints=jnp.zeros((2, 4, 2)),
        length=jnp.array([3, 2]), cost=jnp.zeros(2),
        status=jnp.array([P.STATUS_NEEDS_CUT, P.STATUS_CLEAN]),
    )
    # 3 is not cut; 7 is cut but its path did not need V_u; the -1 padding is no node.
    assert np.flatnonzero(np.asarray(P.cut_nodes_on_paths(batch, cut))).tolist() == [1, 5]
    one = jax.tree.map(lambda x: x[0], batch)
    assert np.flatnonzero(np.asarray(P.cut_nodes_on_paths(one, cut))).tolist() == [1, 5]


def test_on_path_refinement_refines_the_cut_node_the_route_needs(grid):
    """Algorithm 5 with on_path: of V_u (a wall column x = 12 plus two cut nodes no route
    needs), Algorithm 6 refines the one cut node the fewest-cut route crosses; Algorithm 6 as
    written (on_path=False) draws from all of them."""
    cfg, gs = grid
    start, goal = jnp.array([0.0, 0.0]), jnp.array([16.0, 16.0])
    pos = np.asarray(gs.pos)
    col = np.nonzero(np.isclose(pos[:, 0], 12.0) & np.asarray(gs.active))[0]
    far = [int(np.argmin(np.abs(pos - q).sum(1))) for q in ([-4.0, 20.0], [0.0, 20.0])]
    gs = gs.replace(cut=gs.cut.at[np.r_[col, far]].set(True))
    find_path = P.make_find_path(P.PlannerConfig(direct_radius=4.0), G.euclidean_distance)
    route = find_path(gs, start, goal, NOT_REMOVED)
    needed = np.flatnonzero(np.asarray(P.cut_nodes_on_paths(route, gs.cut)))
    assert int(route.status) == P.STATUS_NEEDS_CUT and len(needed) == 1 and needed[0] in col
    refine = G.make_refine(cfg, LO, HI)

    def refined_nodes(on_path):
        plan = jax.jit(P.make_plan_with_refinement(
            find_path, refine, lambda g: G.update_weights(g, G.euclidean_distance), 1, on_path))
        picks = set()
        for k in jax.random.split(jax.random.key(3), 24):
            out, _ = plan(gs, start, goal, NOT_REMOVED, k)
            picks |= set(np.flatnonzero(np.asarray(out.refine_count)).tolist())
        return picks

    assert refined_nodes(True) == {int(needed[0])}
    assert len(refined_nodes(False)) > 2


@pytest.mark.parametrize("kw,match", [
    ({"attach_rule": "nearest"}, "attach_rule"), ({"removed_penalty": 1e8}, "removed_penalty"),
    ({"attach_radius": 0.0}, "attach_radius=0.0"), ({"attach_weight": -1.0}, "attach_weight=-1"),
    ({"direct_radius": -1.0}, "direct_radius=-1.0"),
    ({"attach_candidates": 0}, "attach_candidates=0"), ({"flat_penalty": 0.0}, "flat_penalty=0"),
    ({"max_path_len": 1}, "max_path_len=1; must be >= 2")])
def test_bad_planner_config(kw, match):
    with pytest.raises(ValueError, match=match):
        P.make_find_path(P.PlannerConfig(**kw), G.euclidean_distance)


# ---- Oracle runs (no learning): the planner's own behaviour -------------------------------


def test_oracle_routes_around_the_u_wall_without_refining():
    layout = LAYOUTS["u"]
    run = O.run_oracle(layout, (0, 0), (0, 16), G.GraphConfig(max_nodes=256),
                       P.PlannerConfig(direct_radius=4.0), clearance=0.5, episodes=20)
    assert run.success_episode is not None
    assert run.refinements_before_success == 0  # never refines when it is not needed
    pts = run.final_path
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        assert O.segment_free(layout, a, b, 0.5)
    assert O.path_length(pts) <= O.theorem_5_4_bound(48.0, 4.0, 2)  # centre-line path: 48


def test_oracle_refines_through_the_bottleneck_only_when_needed():
    layout = LAYOUTS["bottleneck"]
    gcfg = G.GraphConfig(max_nodes=512, delta0=8.0)
    run = O.run_oracle(layout, (0, 0), (0, 16), gcfg, P.PlannerConfig(direct_radius=8.0),
                       clearance=0.5, episodes=50)
    assert run.success_episode is not None
    gs = run.graph
    assert int(gs.num_refinements) > 0
    assert int(gs.refine_requests) >= int(gs.num_refinements)  # each one answered a request
    assert float(jnp.min(jnp.where(gs.active, gs.interval, jnp.inf))) < 8.0
    pts = run.final_path
    crossing = [p for p in pts if 6.0 < p[1] < 10.0 and p[0] > 10.0]
    assert crossing and all(15.0 <= p[0] <= 17.0 for p in crossing)  # through the gap
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        assert O.segment_free(layout, a, b, 0.5)
    assert O.path_length(pts) <= O.theorem_5_4_bound(48.0, 8.0, 2)


def test_geodesic_distance_matches_hand_worked_routes():
    """The U maze at resolution 1 with closed walls: around the wall from (0, 0) to (0, 16) the
    lattice route hugs it, (3, 3), (12, 3), (13, 4), (13, 12), (12, 13), (3, 13): 26 straight
    and 8 diagonal steps. Line of sight gives the Euclidean length; wall points are inf."""
    d = O.make_geodesic_distance(LAYOUTS["u"], resolution=1.0)
    u = jnp.array([[0.0, 0.0], [0.0, 16.0], [0.0, 0.0], [16.0, 0.0], [8.0, 8.0], [0.2, -0.3]])
    v = jnp.array([[0.0, 16.0], [0.0, 0.0], [3.0, 3.0], [16.0, 16.0], [0.0, 0.0], [8.1, 0.4]])
    np.testing.assert_allclose(np.asarray(d(u, v)),
                               [26 + 8 * np.sqrt(2), 26 + 8 * np.sqrt(2), 3 * np.sqrt(2), 16.0,
                                np.inf, 8.0], rtol=1e-6)
    with pytest.raises(ValueError, match="resolution=0"):
        O.make_geodesic_distance(LAYOUTS["u"], resolution=0)
