"""The compiled CPU shortest-path kernel (`beag_jax.native`): scipy's answers, the sweeps'
costs bitwise, vmap, FindPath through it, and a clear error where it cannot be built."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from beag_jax import graph as G
from beag_jax import native
from beag_jax import planner as P
from tests.test_graph import (
    PAD_D,
    PAD_N,
    RANDOM_GRAPHS,
    _check_costs_to_go,
    _ctg_jit,
    _padded_random_graph,
)

pytestmark = pytest.mark.skipif(
    not native.available(), reason=f"native kernel unavailable: {native.why_unavailable()}"
)
_native_jit = jax.jit(native.costs_to_go)


def _random_case(seed, n, d, p_edge, zero_frac):
    rng, d, neighbors, weights, nb, wt = _padded_random_graph(seed, n, d, p_edge, zero_frac)
    if seed % 2:  # edges anywhere in a row, not packed at the front
        order = np.argsort(rng.random((PAD_N, PAD_D)), axis=1)
        nb, wt = np.take_along_axis(nb, order, 1), np.take_along_axis(wt, order, 1)
    ex = np.full(PAD_N, np.inf, np.float32)
    ex[:n] = np.where(rng.random(n) < 0.3, rng.uniform(0, 5, n), np.inf)
    u = rng.random(PAD_N)
    entry = np.where(u < 0.5, 0.0, np.where(u < 0.9, rng.uniform(0, 3, PAD_N), np.inf))
    return n, nb, wt, ex, entry.astype(np.float32)


@settings(max_examples=80, deadline=None)
@given(**RANDOM_GRAPHS)
def test_native_agrees_with_scipy_and_has_the_sweeps_costs_bitwise(seed, n, d, p_edge,
                                                                    zero_frac):
    n, nb, wt, ex, entry = _random_case(seed, n, d, p_edge, zero_frac)
    args = jnp.asarray(nb), jnp.asarray(wt), jnp.asarray(ex)
    cost, succ = _native_jit(*args, jnp.asarray(entry))
    sweep_cost, _ = _ctg_jit(*args, 1, None, 0, jnp.asarray(entry))
    np.testing.assert_array_equal(cost, sweep_cost)
    priced = np.where(nb >= 0, wt + entry[np.maximum(nb, 0)], np.inf).astype(np.float32)
    _check_costs_to_go(n, PAD_D, nb[:n], priced[:n], nb, priced, ex[:n], cost, succ)


def test_native_under_vmap_with_a_shared_graph():
    """A batch of targets over one unbatched graph (the trainer's case: many envs, one graph
    per seed) solves each row as if alone."""
    cases = [_random_case(s, 40, 5, 0.6, 0.3) for s in range(5)]
    nb, wt = jnp.asarray(cases[0][1]), jnp.asarray(cases[0][2])
    ex = jnp.asarray(np.stack([c[3] for c in cases]))
    entry = jnp.asarray(cases[0][4])
    cost, succ = jax.jit(jax.vmap(native.costs_to_go, (None, None, 0, None)))(nb, wt, ex, entry)
    for i in range(5):
        c1, s1 = _native_jit(nb, wt, ex[i], entry)
        np.testing.assert_array_equal(cost[i], c1)
        np.testing.assert_array_equal(succ[i], s1)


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
    nb = jnp.zeros((4, 2), jnp.int32)
    with pytest.raises(ValueError, match=r"weights.*\(4, 3\).*\(4, 2\)"):
        native.costs_to_go(nb, jnp.zeros((4, 3)), jnp.zeros(4), jnp.zeros(4))
    with pytest.raises(ValueError, match=r"entry_cost.*\(5,\)"):
        native.costs_to_go(nb, jnp.zeros((4, 2)), jnp.zeros(4), jnp.zeros(5))
