"""Grid construction, shortest paths against scipy, bookkeeping and refinement (Alg. 3, 4, 6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from beag_jax import graph as G

BOXES = {
    "u": ((-4, -4), (20, 20)),
    "s": ((-4, -4), (36, 36)),
    "pi": ((-12, -4), (28, 36)),
    "complex": ((-4, -4), (52, 52)),
}


@pytest.mark.parametrize("maze,expected", [("u", 36), ("s", 100), ("pi", 100), ("complex", 196)])
def test_initial_node_counts_match_paper(maze, expected):
    lo, hi = (np.array(b, float) for b in BOXES[maze])
    cfg = G.GraphConfig(max_nodes=256)
    gs = G.init_graph(cfg, lo, hi)
    assert int(gs.num_nodes) == expected == cfg.initial_num_nodes(lo, hi)


def test_grid_edges_are_linf_delta0_neighbours():
    lo, hi = np.array([-4.0, -4.0]), np.array([20.0, 20.0])
    gs = G.init_graph(G.GraphConfig(max_nodes=64), lo, hi)
    pos = np.asarray(gs.pos)[:36]
    nb = np.asarray(gs.neighbors)[:36]
    for i in range(36):
        got = set(nb[i][nb[i] >= 0].tolist())
        want = {
            j for j in range(36)
            if j != i and np.isclose(np.max(np.abs(pos[i] - pos[j])), 4.0)
        }
        assert got == want
    assert sorted(set(np.asarray(gs.degree)[:36].tolist())) == [3, 5, 8]
    # 3-D: 26 neighbours for an interior node; axis connectivity: 4 in 2-D.
    gs3 = G.init_graph(G.GraphConfig(max_nodes=256, delta0=0.4, max_degree=32),
                       -np.ones(3), np.ones(3))
    assert int(gs3.num_nodes) == 125 and int(jnp.max(gs3.degree)) == 26
    gs4 = G.init_graph(G.GraphConfig(max_nodes=64, connectivity="axis"), lo, hi)
    assert int(jnp.max(gs4.degree)) == 4


def test_released_odd_grid_and_random_layout(key):
    cfg = G.GraphConfig(max_nodes=256, delta0=2.0, grid_origin=(-5.0, -5.0), connectivity="axis")
    gs = G.init_graph(cfg, np.array([-4.0, -4]), np.array([22.0, 22]))
    assert int(gs.num_nodes) == 196  # arange(-5, 22, 2)^2 (released Bottleneck)
    rnd = G.GraphConfig(max_nodes=900, layout="random", num_random_nodes=800, max_degree=64)
    gr = G.init_graph(rnd, np.array([-4.0, -4]), np.array([20.0, 20]), key)
    assert int(gr.num_nodes) == 800
    p = np.asarray(gr.pos)[:800]
    assert p.min() >= -4 and p.max() <= 20


@pytest.mark.parametrize("origin, near_walls", [(None, 23), ((-2.0, -2.0), 8)])
def test_grid_origin_moves_the_u_mazes_grid_off_its_wall_faces(origin, near_walls):
    # README ("Where the refined nodes lie"): Algorithm 4's grid from L = (-4, -4) at delta0 = 4
    # runs along the U-maze's wall faces; half an interval off, only the nodes inside the
    # inner wall are near one.
    from envs import layouts

    u = layouts.LAYOUTS["u"]
    cfg = G.GraphConfig(max_nodes=64, grid_origin=origin)
    gs = G.init_graph(cfg, np.array(u.goal_low), np.array(u.goal_high))
    pos = np.asarray(gs.pos)[:int(gs.num_nodes)]
    assert len(pos) == 36
    assert int(np.sum(~u.free_space(pos, margin=1.0))) == near_walls


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"delta0": 0.0}, "delta0"),
        ({"max_nodes": 10}, "max_nodes"),
        ({"layout": "hex"}, "layout"),
        ({"connectivity": "king"}, "connectivity"),
        ({"max_degree": 4}, "max_degree"),
        ({"grid_origin": (0.0,)}, r"grid_origin=\(0.0,\); must give one coordinate per"),
        ({"grid_origin": (30.0, 30.0)}, r"grid_origin=\(30.0, 30.0\); each coordinate must "
                                        r"lie in \(L - delta0, U\)"),
        ({"grid_origin": (-8.0, 0.0)}, r"grid_origin=\(-8.0, 0.0\)"),
        ({"refine_bounds_margin": -1.0}, "refine_bounds_margin=-1.0"),
        ({"random_edge_radius": 0.0}, "random_edge_radius=0.0"),
        ({"num_random_nodes": 800}, "num_random_nodes=800; must be 0 with layout='grid'"),
        ({"num_random_nodes": -1}, "num_random_nodes=-1; must be 0"),
        ({"layout": "random"}, "num_random_nodes=0; layout='random' needs >= 1"),
    ],
)
def test_bad_config_is_refused_with_the_field_name(kw, match):
    with pytest.raises(ValueError, match=match):
        G.init_graph(G.GraphConfig(**{"max_nodes": 64, **kw}), np.array([-4.0, -4]),
                     np.array([20.0, 20]))


def _random_graph(rng, n, d, p_edge, zero_frac):
    neighbors = -np.ones((n, d), np.int32)
    weights = np.full((n, d), np.inf, np.float32)
    for i in range(n):
        cand = rng.permutation(n)[:d]
        keep = rng.random(d) < p_edge
        cols = cand[keep]
        neighbors[i, : len(cols)] = cols
        w = rng.uniform(0.0, 10.0, len(cols)).astype(np.float32)
        w[rng.random(len(cols)) < zero_frac] = 0.0
        weights[i, : len(cols)] = w
    return neighbors, weights


def _scipy_reference(neighbors, weights, source):
    n = neighbors.shape[0]
    rows, cols = np.nonzero(neighbors >= 0)
    tgt = neighbors[rows, cols]
    w = weights[rows, cols].astype(np.float64)
    dense = np.full((n, n), np.inf)
    for r, t, ww in zip(rows, tgt, w, strict=True):  # keep the cheapest of parallel edges
        dense[r, t] = min(dense[r, t], ww)
    r, c = np.nonzero(np.isfinite(dense))
    # csgraph treats explicit zeros as edges only in this form:
    mat = sp.csr_matrix((dense[r, c], (r, c)), shape=(n, n))
    return dijkstra(mat, directed=True, indices=source)


_sp_jit = jax.jit(G.shortest_paths)
_ctg_jit = jax.jit(G.costs_to_go, static_argnums=(3, 4, 5))

RANDOM_GRAPHS = dict(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 40),
    d=st.integers(1, 6),
    p_edge=st.floats(0.0, 1.0),
    zero_frac=st.sampled_from([0.0, 0.3, 1.0]),
)
PAD_N, PAD_D = 40, 6


def _padded_random_graph(seed, n, d, p_edge, zero_frac):
    """A random graph, and the same padded to (PAD_N, PAD_D) so that the kernels compile once
    (padding is part of the test)."""
    rng = np.random.default_rng(seed)
    d = min(d, n)
    neighbors, weights = _random_graph(rng, n, d, p_edge, zero_frac)
    nb = -np.ones((PAD_N, PAD_D), np.int32)
    wt = np.full((PAD_N, PAD_D), np.inf, np.float32)
    nb[:n, :d], wt[:n, :d] = neighbors, weights
    return rng, d, neighbors, weights, nb, wt


@settings(max_examples=60, deadline=None)
@given(**RANDOM_GRAPHS)
def test_shortest_paths_agree_with_scipy(seed, n, d, p_edge, zero_frac):
    rng, d, neighbors, weights, nb, wt = _padded_random_graph(seed, n, d, p_edge, zero_frac)
    source = int(rng.integers(n))
    dist, parent = _sp_jit(jnp.asarray(nb), jnp.asarray(wt), jnp.int32(source))
    dist, parent = np.asarray(dist)[:n], np.asarray(parent)[:n]
    ref = _scipy_reference(neighbors, weights, source)
    np.testing.assert_allclose(dist, ref, rtol=1e-5, atol=1e-4)
    assert parent[source] == -1
    for v in range(n):
        if v == source or not np.isfinite(ref[v]):
            assert parent[v] == -1
            continue
        u = parent[v]  # the parent edge is on a shortest path ...
        cands = [wt[u, j] for j in range(PAD_D) if nb[u, j] == v]
        assert np.isclose(dist[u] + min(cands), dist[v], rtol=1e-5, atol=1e-4)
        seen, x = set(), v  # ... and parents lead back to the source without a cycle
        while x != source:
            assert x not in seen
            seen.add(x)
            x = parent[x]


@settings(max_examples=60, deadline=None)
@given(**RANDOM_GRAPHS, sweeps=st.sampled_from([1, 3]))
def test_costs_to_go_agree_with_scipy_on_the_reversed_graph(seed, n, d, p_edge, zero_frac,
                                                             sweeps):
    rng, d, neighbors, weights, nb, wt = _padded_random_graph(seed, n, d, p_edge, zero_frac)
    exit_cost = np.where(rng.random(n) < 0.3, rng.uniform(0, 5, n), np.inf).astype(np.float32)
    ex = np.full(PAD_N, np.inf, np.float32)
    ex[:n] = exit_cost
    cost, succ = _ctg_jit(jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(ex), sweeps)
    # Grouping sweeps between convergence tests (the accelerator default) changes nothing.
    cost1, succ1 = _ctg_jit(jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(ex), 1)
    np.testing.assert_array_equal(cost, cost1)
    np.testing.assert_array_equal(succ, succ1)
    _check_costs_to_go(n, d, neighbors, weights, nb, wt, exit_cost, cost, succ)


def _check_costs_to_go(n, d, neighbors, weights, nb, wt, exit_cost, cost, succ):
    cost, succ = np.asarray(cost)[:n], np.asarray(succ)[:n]
    # Reference: reverse every edge, add a super-source n -> v priced exit_cost(v).
    rev_nb = -np.ones((n + 1, n + 1), np.int32)
    rev_w = np.full((n + 1, n + 1), np.inf, np.float32)
    fill = np.zeros(n + 1, int)
    for u in range(n):
        for j in range(d):
            v = neighbors[u, j]
            if v >= 0:
                rev_nb[v, fill[v]], rev_w[v, fill[v]] = u, weights[u, j]
                fill[v] += 1
    for v in np.nonzero(np.isfinite(exit_cost))[0]:
        rev_nb[n, fill[n]], rev_w[n, fill[n]] = v, exit_cost[v]
        fill[n] += 1
    ref = _scipy_reference(rev_nb, rev_w, n)[:n]
    np.testing.assert_allclose(cost, ref, rtol=1e-5, atol=1e-4)
    for v in range(n):
        if not np.isfinite(ref[v]):
            assert succ[v] == -1
            continue
        seen, x = set(), v  # successors are cheapest steps and end at a target, no cycle
        while succ[x] >= 0:
            assert x not in seen
            seen.add(x)
            step = min(wt[x, j] for j in range(PAD_D) if nb[x, j] == succ[x])
            assert np.isclose(step + cost[succ[x]], cost[x], rtol=1e-5, atol=1e-4)
            x = succ[x]
        assert np.isclose(exit_cost[x], cost[x], rtol=1e-5, atol=1e-4)


_ctg_reduced_jit = jax.jit(G.costs_to_go, static_argnums=(3, 4, 5))


@settings(max_examples=60, deadline=None)
@given(**RANDOM_GRAPHS, dense=st.integers(1, 5), wide=st.sampled_from([0, 2, 40]))
def test_costs_to_go_reduced_layout_gives_the_same_answer(seed, n, d, p_edge, zero_frac,
                                                          dense, wide):
    """The dense-slots + wide-rows layout: bitwise the plain sweeps' answer when the wide rows
    fit, and still the exact costs (scipy) with valid successors when they do not. Node entry
    prices (zero, positive, inf) act as if added to every edge into the node."""
    rng, d, neighbors, weights, nb, wt = _padded_random_graph(seed, n, d, p_edge, zero_frac)
    if seed % 2:  # edges anywhere in a row, not packed at the front
        order = np.argsort(rng.random((PAD_N, PAD_D)), axis=1)
        nb, wt = np.take_along_axis(nb, order, 1), np.take_along_axis(wt, order, 1)
    exit_cost = np.where(rng.random(n) < 0.3, rng.uniform(0, 5, n), np.inf).astype(np.float32)
    ex = np.full(PAD_N, np.inf, np.float32)
    ex[:n] = exit_cost
    u = rng.random(PAD_N)
    entry = np.where(u < 0.5, 0.0, np.where(u < 0.9, rng.uniform(0, 3, PAD_N), np.inf))
    entry = entry.astype(np.float32)
    args = jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(ex)
    cost, succ = _ctg_reduced_jit(*args, 1, dense, wide, jnp.asarray(entry))
    plain_cost, plain_succ = _ctg_jit(*args, 1, None, 0, jnp.asarray(entry))
    if np.sum(np.any(nb[:, dense:] >= 0, axis=1)) <= wide:
        np.testing.assert_array_equal(cost, plain_cost)
        np.testing.assert_array_equal(succ, plain_succ)
    priced = np.where(nb >= 0, wt + entry[np.maximum(nb, 0)], np.inf).astype(np.float32)
    _check_costs_to_go(n, PAD_D, nb[:n], priced[:n], nb, priced, exit_cost, cost, succ)


def test_shortest_paths_vmap_and_no_retrace():
    rng = np.random.default_rng(0)
    nbs, wts = zip(*[_random_graph(rng, 30, 5, 0.8, 0.1) for _ in range(4)], strict=True)
    nbs, wts = jnp.asarray(np.stack(nbs)), jnp.asarray(np.stack(wts))
    src = jnp.zeros(4, jnp.int32)
    traces = []

    @jax.jit
    def f(nb, wt, s):
        traces.append(1)
        return jax.vmap(G.shortest_paths)(nb, wt, s)

    dist, _ = f(nbs, wts, src)
    f(nbs, wts + 1.0, src)
    assert len(traces) == 1
    for i in range(4):
        np.testing.assert_allclose(dist[i], G.shortest_paths(nbs[i], wts[i], src[i])[0])


def test_record_outcomes_counts_and_cut_rule():
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    gs = G.init_graph(G.GraphConfig(max_nodes=64), lo, hi)
    node = jnp.array([3, 3, 5, 7], jnp.int32)
    reached = jnp.array([False, False, True, False])
    failed = jnp.array([True, True, False, False])
    gs = G.record_outcomes(gs, node, reached, failed, tau_n=3)
    assert gs.attempts[3] == 2 and gs.successes[3] == 0
    assert gs.attempts[5] == 1 and gs.successes[5] == 1
    assert gs.attempts[7] == 0 and not bool(gs.cut.any())
    gs = G.record_outcomes(gs, node[:2], reached[:2], failed[:2], tau_n=3)
    assert gs.attempts[3] == 4 and bool(gs.cut[3]) and int(gs.cut.sum()) == 1
    # A node that was reached once is never cut.
    for _ in range(3):
        gs = G.record_outcomes(gs, jnp.array([5]), jnp.array([False]), jnp.array([True]), 3)
    assert not bool(gs.cut[5])


@pytest.mark.parametrize("permanent", [False, True])
def test_a_cut_node_reached_later_leaves_v_u_by_eq5(permanent):
    """Eq. 5: w = d while n^s > 0. Parallel envs reach a node others have just cut (four time
    out together, a fifth arrives the next step): by default it leaves V_u; the released
    code keeps it cut until refined."""
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    gs = G.init_graph(G.GraphConfig(max_nodes=64), lo, hi)
    four = jnp.full(4, 3, jnp.int32)
    gs = G.record_outcomes(gs, four, jnp.zeros(4, bool), jnp.ones(4, bool), 3, permanent)
    assert bool(gs.cut[3])
    gs = G.record_outcomes(gs, jnp.array([3]), jnp.array([True]), jnp.array([False]), 3,
                           permanent)
    assert int(gs.successes[3]) == 1 and int(gs.attempts[3]) == 5
    assert bool(gs.cut[3]) == permanent and int(gs.cut.sum()) == int(permanent)
    # Reached in the very step it was failed enough to be cut: never cut.
    gs = G.record_outcomes(gs, jnp.array([9] * 5), jnp.array([False] * 4 + [True]),
                           jnp.array([True] * 4 + [False]), 3, permanent)
    assert not bool(gs.cut[9])


def _cut(gs, *idx):
    return gs.replace(cut=gs.cut.at[jnp.array(idx)].set(True),
                      attempts=gs.attempts.at[jnp.array(idx)].set(4))


def test_refinement_lattice_edges_and_counters(key):
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=128)
    gs = G.init_graph(cfg, lo, hi)
    refine = jax.jit(G.make_refine(cfg, lo, hi))
    u = 14  # node (4, 4): interior
    assert np.allclose(gs.pos[u], [4.0, 4.0])
    gs = gs.replace(successes=gs.successes.at[15].set(2), attempts=gs.attempts.at[15].set(2))
    out = refine(_cut(gs, u), key)
    assert int(out.num_refinements) == 1 and int(out.num_nodes) == 36 + 16
    new = np.asarray(out.pos)[36:52]
    expected = {(4 + 2 * i, 4 + 2 * j) for i in range(-2, 3) for j in range(-2, 3)
                if not (i % 2 == 0 and j % 2 == 0)}
    assert {tuple(p) for p in new.tolist()} == expected
    assert np.all(np.asarray(out.interval)[36:52] == 2.0)
    assert float(out.interval[u]) == 2.0 and not bool(out.cut[u])
    assert int(out.attempts[u]) == 0 and int(out.refine_count[u]) == 1
    # Existing nodes keep their counters and interval (the released dense() reset them).
    assert int(out.successes[15]) == 2 and float(out.interval[15]) == 4.0
    pos = np.asarray(out.pos)
    nb = np.asarray(out.neighbors)
    lattice = {i for i in range(52)
               if np.max(np.abs(pos[i] - pos[u])) <= 4 + 1e-6
               and np.allclose((pos[i] - pos[u]) % 2, 0)}
    assert len(lattice) == 25
    for i in lattice:
        fine = {j for j in nb[i][nb[i] >= 0] if j in lattice
                and np.isclose(np.max(np.abs(pos[i] - pos[j])), 2.0)}
        want = {j for j in lattice if j != i
                and np.isclose(np.max(np.abs(pos[i] - pos[j])), 2.0)}
        assert fine == want
        assert len(set(nb[i][nb[i] >= 0].tolist())) == int((nb[i] >= 0).sum())  # no duplicates
    # u keeps its 8 coarse edges and gains 8 fine ones.
    assert int(out.degree[u]) == 16


def test_refinement_can_restart_the_lattice_counters(key):
    """reset_lattice_counters: the existing nodes of the new lattice restart n^a and n^s (the
    reference's reading of the text after Eq. 6); those outside it keep theirs, and a cut
    lattice node stays in V_u (only u' leaves it)."""
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    u, reached, cut_nb, far = 14, 15, 8, 0  # (4, 4); (4, 8) and (0, 4) on its lattice; (-4, -4)
    assert np.allclose(G.init_graph(G.GraphConfig(), lo, hi).pos[cut_nb], [0.0, 4.0])
    for flag in (False, True):
        cfg = G.GraphConfig(max_nodes=128, reset_lattice_counters=flag)
        gs = G.init_graph(cfg, lo, hi)
        idx = jnp.array([reached, far])
        gs = gs.replace(successes=gs.successes.at[idx].set(2),
                        attempts=gs.attempts.at[idx].set(3))
        only_u = jnp.zeros(128, bool).at[u].set(True)  # the tie of u and cut_nb goes to u
        out = G.make_refine(cfg, lo, hi)(_cut(gs, u, cut_nb), key, only_u)
        assert int(out.num_refinements) == 1 and not bool(out.cut[u])
        want = (0, 0) if flag else (2, 3)
        assert (int(out.successes[reached]), int(out.attempts[reached])) == want
        assert int(out.attempts[cut_nb]) == (0 if flag else 4) and bool(out.cut[cut_nb])
        assert int(out.successes[far]) == 2 and int(out.attempts[far]) == 3


def test_refinement_skips_points_outside_the_box(key):
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=128)
    gs = G.init_graph(cfg, lo, hi)
    out = G.make_refine(cfg, lo, hi)(_cut(gs, 0), key)  # corner (-4, -4)
    new = np.asarray(out.pos)[36:int(out.num_nodes)]
    assert len(new) == 5  # 3x3 in-box quarter of the lattice minus the 4 existing nodes
    assert new.min() >= -4


def test_breadth_first_choice_order(key):
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=256)
    gs = G.init_graph(cfg, lo, hi)
    gs = _cut(gs, 14, 21)
    gs = gs.replace(interval=gs.interval.at[21].set(2.0))
    node, any_c = G.choose_refinement_node(gs, key)
    assert bool(any_c) and int(node) == 14  # larger interval first
    gs = _cut(gs.replace(interval=gs.interval.at[21].set(4.0),
                         refine_count=gs.refine_count.at[14].set(1)), 14, 21)
    assert int(G.choose_refinement_node(gs, key)[0]) == 21  # then least often refined
    gs = gs.replace(refine_count=gs.refine_count.at[14].set(0))
    picks = {int(G.choose_refinement_node(gs, k)[0]) for k in jax.random.split(key, 32)}
    assert picks == {14, 21}  # ties at random
    none = gs.replace(cut=jnp.zeros_like(gs.cut))
    assert not bool(G.choose_refinement_node(none, key)[1])


def test_refinement_choice_among_the_nodes_a_route_needs(key):
    """`among` breaks Algorithm 6's ties only: the coarsest, least often refined nodes of V_u
    first, then those of `among` among them, then chance (breadth-first kept)."""
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    gs = _cut(G.init_graph(G.GraphConfig(max_nodes=256), lo, hi), 3, 14, 21)
    gs = gs.replace(interval=gs.interval.at[21].set(2.0))
    keys = jax.random.split(key, 16)

    def picks(gs, *idx):
        among = jnp.zeros(256, bool).at[jnp.array(idx)].set(True)
        return {int(G.choose_refinement_node(gs, k, among)[0]) for k in keys}

    assert picks(gs, 14, 21) == {14}  # a tie of 3 and 14, broken toward the route's node
    assert picks(gs, 21, 30) == {3, 14}  # 21 is finer: coarser nodes first, ties at random
    assert picks(gs, 30) == {3, 14}  # 30 is not cut
    once = gs.replace(refine_count=gs.refine_count.at[14].set(1))
    assert picks(once, 14) == {3}  # the least often refined before the route's node


def test_capacity_exhaustion_is_refused_and_counted(key):
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=40)
    gs = G.init_graph(cfg, lo, hi)
    out = jax.jit(G.make_refine(cfg, lo, hi))(_cut(gs, 14), key)
    assert int(out.num_nodes) == 36 and int(out.refine_refusals) == 1
    assert int(out.num_refinements) == 0 and bool(out.cut[14])
    np.testing.assert_array_equal(out.neighbors, gs.neighbors)
    # Too few neighbour slots is refused the same way.
    cfg_d = G.GraphConfig(max_nodes=128, max_degree=10)
    gs_d = G.init_graph(cfg_d, lo, hi)
    out_d = G.make_refine(cfg_d, lo, hi)(_cut(gs_d, 14), key)
    assert int(out_d.refine_refusals) == 1 and int(out_d.num_nodes) == 36


def test_refinement_is_deterministic_for_a_key(key):
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=256)
    gs = _cut(G.init_graph(cfg, lo, hi), 7, 14, 21, 28)
    refine = jax.jit(G.make_refine(cfg, lo, hi))
    a, b = refine(gs, key), refine(gs, key)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_update_weights_uses_distance_fn_per_directed_edge():
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    gs = G.init_graph(G.GraphConfig(max_nodes=64), lo, hi)
    gs = G.update_weights(gs, lambda u, v: v[:, 0] - u[:, 0] + 10.0)  # asymmetric
    nb = np.asarray(gs.neighbors)
    w = np.asarray(gs.base_weight)
    pos = np.asarray(gs.pos)
    i, j = 14, 0
    t = nb[i, j]
    assert np.isclose(w[i, j], pos[t, 0] - pos[i, 0] + 10.0)
    assert np.all(np.isinf(w[nb < 0]))


@pytest.mark.parametrize("chunk", [9, 1024])
def test_update_weights_prices_every_edge_in_chunks(chunk):
    """Edges are priced chunk by chunk (several chunks, a last partial one, and one chunk
    larger than all edges): every edge as the distance says, empty slots inf, and what the
    padding of the last chunk evaluates (NaN here) never lands."""
    lo, hi = np.array([-4.0, -4]), np.array([20.0, 20])
    cfg = G.GraphConfig(max_nodes=64)
    gs = G.init_graph(cfg, lo, hi)
    gs = G.make_refine(cfg, lo, hi)(gs.replace(cut=gs.cut.at[14].set(True)), jax.random.key(0))
    assert int(gs.num_nodes) < cfg.max_nodes
    gs = gs.replace(pos=gs.pos.at[-1].set(999.0))  # an empty slot, where the padding reads
    nb, pos = np.asarray(gs.neighbors), np.asarray(gs.pos)
    assert (nb >= 0).sum() % 9 != 0  # the last chunk is partial

    def dist(u, v):
        d = 3.0 * v[:, 0] - u[:, 0] + 0.5 * u[:, 1] + 100.0
        return jnp.where(u[:, 0] > 500.0, jnp.nan, d)

    w = np.asarray(jax.jit(lambda g: G.update_weights(g, dist, chunk))(gs).base_weight)
    r, c = np.nonzero(nb >= 0)
    t = nb[r, c]
    want = 3.0 * pos[t, 0] - pos[r, 0] + 0.5 * pos[r, 1] + 100.0
    np.testing.assert_allclose(w[r, c], want, rtol=1e-6)
    assert np.all(np.isinf(w[nb < 0]))


def test_count_per_node_drops_events_on_no_node():
    """Hand-worked: events on node -1 (an env with no waypoint) are dropped, not added to the
    last node, as a negative index would be by a scatter; unflagged events count nowhere."""
    node = jnp.array([2, -1, 2, 0, -1], jnp.int32)
    flag = jnp.array([True, True, True, False, True])
    np.testing.assert_array_equal(G.count_per_node(node, flag, 4), [0, 0, 2, 0])
