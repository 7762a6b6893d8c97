"""The compiled CPU route kernel (`beag_jax.native.find_route`): scipy's and the sweeps'
optimum, vmap, truncation to P slots, FindPath through it, and clear errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from scipy.sparse.csgraph import dijkstra

from beag_jax import graph as G
from beag_jax import native
from beag_jax import planner as P
from tests.test_graph import PAD_D, PAD_N, RANDOM_GRAPHS, _ctg_jit, _padded_random_graph

pytestmark = pytest.mark.skipif(
    not native.available(), reason=f"native kernel unavailable: {native.why_unavailable()}"
)
P_LEN = 8
_route_jit = jax.jit(native.find_route, static_argnums=5)


def _random_case(seed, n, d, p_edge, zero_frac):
    rng, d, neighbors, weights, nb, wt = _padded_random_graph(seed, n, d, p_edge, zero_frac)
    if seed % 2:  # edges anywhere in a row, not packed at the front
        order = np.argsort(rng.random((PAD_N, PAD_D)), axis=1)
        nb, wt = np.take_along_axis(nb, order, 1), np.take_along_axis(wt, order, 1)

    def some_nodes(p):
        x = np.full(PAD_N, np.inf, np.float32)
        x[:n] = np.where(rng.random(n) < p, rng.uniform(0, 5, n), np.inf)
        return x

    u = rng.random(PAD_N)
    entry = np.where(u < 0.5, 0.0, np.where(u < 0.9, rng.uniform(0, 3, PAD_N), np.inf))
    return n, nb, wt, some_nodes(0.15), some_nodes(0.15), entry.astype(np.float32)


def _scipy_route_cost(n, nb, wt, start_cost, goal_cost, entry):
    """The route problem as one scipy query: super-source n -> v at start_cost(v), every edge
    u -> v at w + entry(v), v -> super-sink n + 1 at goal_cost(v)."""
    m = n + 2
    dense = np.full((m, m), np.inf)
    for u in range(n):
        for j in range(PAD_D):
            v = nb[u, j]
            if v >= 0:
                dense[u, v] = min(dense[u, v], float(wt[u, j]) + float(entry[v]))
    dense[n, :n] = start_cost[:n]
    dense[:n, n + 1] = goal_cost[:n]
    r, c = np.nonzero(np.isfinite(dense))
    mat = sp.csr_matrix((dense[r, c], (r, c)), shape=(m, m))
    return dijkstra(mat, directed=True, indices=n)[n + 1]


def _route_cost(nodes, length, nb, wt, start_cost, goal_cost, entry):
    """The cost of a returned route, edge by edge (it must be a chain of real edges)."""
    nodes = [int(v) for v in nodes[:length]]
    total = float(start_cost[nodes[0]])
    for a, b in zip(nodes, nodes[1:], strict=False):
        steps = [float(wt[a, j]) for j in range(PAD_D) if nb[a, j] == b]
        assert steps, f"{a} -> {b} is not an edge"
        total += min(steps) + float(entry[b])
    return total + float(goal_cost[nodes[-1]])


@settings(max_examples=80, deadline=None)
@given(**RANDOM_GRAPHS)
def test_find_route_agrees_with_scipy_and_the_sweeps(seed, n, d, p_edge, zero_frac):
    n, nb, wt, start_cost, goal_cost, entry = _random_case(seed, n, d, p_edge, zero_frac)
    nodes, length, cost = (np.asarray(x) for x in _route_jit(
        jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(start_cost), jnp.asarray(goal_cost),
        jnp.asarray(entry), P_LEN))
    ref = _scipy_route_cost(n, nb, wt, start_cost, goal_cost, entry)
    np.testing.assert_allclose(cost, ref, rtol=1e-5, atol=1e-4)
    # The sweeps on the same problem: the same optimum.
    to_goal, _ = _ctg_jit(jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(goal_cost), 1, None, 0,
                          jnp.asarray(entry))
    np.testing.assert_allclose(cost, np.min(start_cost + np.asarray(to_goal)), rtol=1e-5,
                               atol=1e-4)
    if not np.isfinite(ref):
        assert length == 0 and np.all(nodes == -1)
        return
    assert 1 <= length <= P_LEN and np.all(nodes[length:] == -1)
    if length < P_LEN:  # the whole route came back: it costs what was claimed
        np.testing.assert_allclose(_route_cost(nodes, length, nb, wt, start_cost, goal_cost,
                                               entry), cost, rtol=1e-5, atol=1e-4)


def test_find_route_under_vmap_with_a_shared_graph():
    """Many start/goal pairs over one unbatched graph (the trainer's case: many envs, one
    graph per seed): each solved as if alone."""
    cases = [_random_case(s, 40, 5, 0.6, 0.3) for s in range(6)]
    nb, wt, entry = (jnp.asarray(cases[0][i]) for i in (1, 2, 5))
    starts = jnp.asarray(np.stack([c[3] for c in cases]))
    goals = jnp.asarray(np.stack([c[4] for c in cases]))
    batched = jax.jit(jax.vmap(native.find_route, (None, None, 0, 0, None, None)),
                      static_argnums=5)(nb, wt, starts, goals, entry, P_LEN)
    for i in range(6):
        alone = _route_jit(nb, wt, starts[i], goals[i], entry, P_LEN)
        for x, y in zip(batched, alone, strict=True):
            np.testing.assert_array_equal(x[i], y)


def test_a_batch_shared_over_threads_is_solved_as_if_each_graph_were_alone():
    """300 different graphs in one call: 300 x 40 x 6 edge slots, over the kernel's 2^16
    threshold, so on a machine of 2+ cores (CI has 2) the batch is shared out over XLA's
    thread pool. Each graph's answer must be what it gets alone."""
    cases = [_random_case(s, 40, 4, 0.5, 0.2) for s in range(300)]
    nb, wt, start_cost, goal_cost, entry = (
        jnp.asarray(np.stack([c[i] for c in cases])) for i in (1, 2, 3, 4, 5))
    assert nb.size >= 2**16
    batched = jax.jit(jax.vmap(native.find_route, (0, 0, 0, 0, 0, None)), static_argnums=5)(
        nb, wt, start_cost, goal_cost, entry, P_LEN)
    assert np.isfinite(np.asarray(batched[2])).sum() > 30  # enough reachable goals to matter
    for i in range(len(cases)):
        alone = _route_jit(nb[i], wt[i], start_cost[i], goal_cost[i], entry[i], P_LEN)
        for x, y in zip(batched, alone, strict=True):
            np.testing.assert_array_equal(x[i], y)


def test_find_route_keeps_the_first_nodes_of_a_long_route():
    """A 1-D chain 0 -> 1 -> ... -> 19: P = 8 slots hold the 8 nodes nearest phi(s)."""
    n = 20
    nb = -np.ones((n, 2), np.int32)
    nb[:-1, 0] = np.arange(1, n)
    wt = np.where(nb >= 0, 1.0, np.inf).astype(np.float32)
    start = np.full(n, np.inf, np.float32)
    start[0] = 0.5
    goal = np.full(n, np.inf, np.float32)
    goal[-1] = 0.25
    nodes, length, cost = _route_jit(jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(start),
                                     jnp.asarray(goal), jnp.zeros(n), P_LEN)
    np.testing.assert_array_equal(nodes, np.arange(P_LEN))
    assert int(length) == P_LEN and float(cost) == 0.5 + 19 + 0.25


def test_find_path_native_and_sweeps_agree_across_a_wall():
    """FindPath through either kernel: the same cost and status, each path a chain of edges
    whose weights sum to that cost."""
    cfg = G.GraphConfig(max_nodes=256, delta0=1.0)
    lo, hi = np.zeros(2), np.full(2, 12.0)
    gs = G.update_weights(G.init_graph(cfg, lo, hi), G.euclidean_distance)
    pos = np.asarray(gs.pos)
    on_wall = (pos[:, 0] == 6.0) & np.asarray(gs.active)
    gs = gs.replace(cut=jnp.asarray(on_wall & (pos[:, 1] < 9.0)))
    removed = jnp.asarray(on_wall & (pos[:, 1] >= 9.0))  # the gap, removed for this episode
    start, goal = jnp.array([1.2, 1.1]), jnp.array([10.8, 1.3])
    paths = {}
    for kernel in ("native", "sweeps"):
        fp = P.make_find_path(P.PlannerConfig(direct_radius=1.0, shortest_path=kernel),
                              G.euclidean_distance)
        paths[kernel] = jax.jit(fp)(gs, start, goal, removed)
    a, b = paths["native"], paths["sweeps"]
    assert int(a.status) == int(b.status) == P.STATUS_RETRIES_REMOVED
    np.testing.assert_allclose(float(a.cost), float(b.cost), rtol=1e-6)
    for path in (a, b):
        nodes = np.asarray(path.nodes)[: int(path.length)]
        assert not np.any(np.asarray(gs.cut)[nodes])
        steps = np.linalg.norm(np.diff(np.asarray(gs.pos)[nodes], axis=0), axis=1)
        assert np.all(steps < 1.5)  # grid edges only


def test_bad_kernel_name_and_unbuildable_kernel_are_clear_errors(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="shortest_path='dijkstra'.*allowed"):
        P.PlannerConfig(shortest_path="dijkstra").validate()
    monkeypatch.setenv("BEAG_JAX_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "no-such-compiler-beag")
    with pytest.raises(RuntimeError, match="no-such-compiler-beag"):
        native._build()
    monkeypatch.setattr(native, "_load", lambda: "no compiler")
    with pytest.raises(ValueError, match="shortest_path='native'.*no compiler"):
        P.PlannerConfig(shortest_path="native").validate()
    assert P.PlannerConfig().resolved_shortest_path() == "sweeps"


def test_planner_auto_uses_native_on_cpu():
    assert jax.default_backend() == "cpu"
    assert P.PlannerConfig().resolved_shortest_path() == "native"


def test_kernel_rejects_inconsistent_shapes_before_tracing():
    nb, x = jnp.zeros((4, 2), jnp.int32), jnp.zeros(4)
    with pytest.raises(ValueError, match=r"weights.*\(4, 3\).*\(4, 2\)"):
        native.find_route(nb, jnp.zeros((4, 3)), x, x, x, 8)
    with pytest.raises(ValueError, match=r"entry_cost.*\(5,\)"):
        native.find_route(nb, jnp.zeros((4, 2)), x, x, jnp.zeros(5), 8)
    with pytest.raises(ValueError, match="max_len=0"):
        native.find_route(nb, jnp.zeros((4, 2)), x, x, x, 0)
