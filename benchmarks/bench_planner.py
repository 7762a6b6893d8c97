"""FindPath speed: jitted Bellman-Ford FindPath (alone, and with weight recomputation through a
3x256 MLP distance plus one refinement) at several capacities, batched over seeds, against
networkx's shortest_path (the released code's) and scipy's dijkstra on the same graphs.

    python benchmarks/bench_planner.py --caps 256 1024 4096 --seeds 1 64 --out benchmarks/rows.jsonl
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from beag_jax import graph as G  # noqa: E402
from beag_jax import planner as P  # noqa: E402
from beag_jax.networks import MLP  # noqa: E402
from benchmarks.common import emit, row, timed  # noqa: E402


def grid_for_capacity(cap: int, max_degree: int = 32):
    side = int(np.floor(np.sqrt(cap * 0.9)))  # leave room for one refinement
    lo, hi = np.zeros(2), np.full(2, float(side))
    cfg = G.GraphConfig(max_nodes=cap, delta0=1.0, max_degree=max_degree)
    return cfg, lo, hi, G.init_graph(cfg, lo, hi)


def copies(gs, seeds: int):
    """`seeds` copies of a graph stacked on a leading axis: one per seed, for vmap."""
    return jax.tree.map(lambda x: jnp.stack([x] * seeds), gs)


def wall_with_refined_gap(cfg, lo, hi, gs):
    """The case the wide rows are for: a wall of cut nodes across the grid (column x = side/2)
    and one refinement of a wall node, itself cut again, so that every route crosses the wall
    through the new half-interval nodes, entering them by the old nodes' extra (wide) edges."""
    pos, n0 = np.asarray(gs.pos), int(gs.num_nodes)
    x = float(np.floor(hi[0] / 2))
    wall = np.nonzero((np.abs(pos[:, 0] - x) < 1e-6) & (np.arange(len(pos)) < n0))[0]
    gap = int(wall[len(wall) // 3])
    gs = gs.replace(cut=gs.cut.at[wall].set(True),
                    refine_count=gs.refine_count.at[wall].set(1).at[gap].set(0))
    gs = G.make_refine(cfg, lo, hi)(gs, jax.random.key(0))
    return gs.replace(cut=gs.cut.at[gap].set(True))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--caps", nargs="+", type=int, default=[256, 1024])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 64])
    ap.add_argument("--sweeps", nargs="+", type=int, default=[0],
                    help="PlannerConfig.sweeps_per_check values (0 = auto for the backend)")
    ap.add_argument("--reference", action="store_true", help="networkx and scipy rows (CPU)")
    ap.add_argument("--max-degree", type=int, default=32,
                    help="edge slots per node (32 = the trainer's 2-D default; the 8-neighbour "
                         "grid uses 8, refinements more)")
    ap.add_argument("--dense-slots", type=int, default=0,
                    help="PlannerConfig.dense_slots (0 = the planner's default, 3^K - 1; "
                         ">= max-degree = plain sweeps over every slot)")
    ap.add_argument("--wall-gap", action="store_true",
                    help="also time FindPath across a wall of cut nodes through one refined "
                         "gap, with 0 wide rows, the default and plain sweeps")
    ap.add_argument("--shortest-path", default="auto", choices=P.SHORTEST_PATH_KERNELS,
                    help="PlannerConfig.shortest_path (auto = native on CPU where it builds)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--dispatch", default="async", choices=["async", "sync"],
                    help="JAX's CPU dispatch: async (the default) hands every call to another "
                         "thread and waits for it, which on a small VM can cost more than a "
                         "lone FindPath; sync (jax_cpu_enable_async_dispatch=False) runs it on "
                         "the calling thread. Set before the backend starts, so one per run")
    a = ap.parse_args()
    jax.config.update("jax_cpu_enable_async_dispatch", a.dispatch == "async")
    mlp = MLP((256, 256, 256), 1)
    params = mlp.init(jax.random.key(0), jnp.zeros((1, 4)))

    def mlp_distance(u, v):
        return jnp.abs(mlp.apply(params, jnp.concatenate([u, v], -1))[..., 0]) + 1.0

    rows = []
    for cap in a.caps:
        cfg, lo, hi, gs = grid_for_capacity(cap, a.max_degree)
        n0 = int(gs.num_nodes)
        start, goal = jnp.asarray(lo + 0.3), jnp.asarray(hi - 1.3)
        refine = G.make_refine(cfg, lo, hi)
        gs = gs.replace(cut=gs.cut.at[n0 // 2].set(True))
        dense = a.dense_slots or None
        resolved = dense or 3**2 - 1  # the planner's default for a 2-D graph
        kernel = P.PlannerConfig(shortest_path=a.shortest_path).resolved_shortest_path()
        layout = (dict(shortest_path=kernel, dense_slots="-") if kernel == "native"
                  else dict(shortest_path=kernel, dense_slots="all") if resolved >= a.max_degree
                  else dict(shortest_path=kernel, dense_slots=resolved, wide_rows=cap // 8))
        fp_auto = P.make_find_path(P.PlannerConfig(direct_radius=1.0, dense_slots=dense,
                                                 shortest_path=a.shortest_path),
                                   G.euclidean_distance)

        def find_only_1(g, fp=fp_auto):
            return fp(g, start, goal, jnp.zeros(cap, bool)).cost

        for sweeps, s in itertools.product(a.sweeps, a.seeds):
            pcfg = P.PlannerConfig(direct_radius=1.0, sweeps_per_check=sweeps or None,
                                   dense_slots=dense, shortest_path=a.shortest_path)
            fp_euc = P.make_find_path(pcfg, G.euclidean_distance)
            fp_mlp = P.make_find_path(pcfg, mlp_distance)

            def find_only(g, fp_euc=fp_euc):
                return fp_euc(g, start, goal, jnp.zeros(cap, bool)).cost

            def full(g, key, fp_mlp=fp_mlp):
                g = G.update_weights(refine(g, key), mlp_distance)
                return fp_mlp(g, start, goal, jnp.zeros(cap, bool)).cost

            graphs = copies(gs, s)
            keys = jax.random.split(jax.random.key(1), s)
            f1 = jax.jit(jax.vmap(find_only))
            c1, r1, _ = timed(f1, graphs, repeats=5)
            f2 = jax.jit(jax.vmap(full))
            c2, r2, _ = timed(f2, graphs, keys, repeats=5)
            sw = pcfg.resolved_sweeps()
            rows.append(row("find_path", capacity=cap, nodes=n0, seeds=s, sweeps_per_check=sw,
                            max_degree=a.max_degree, **layout,
                            jit_s=round(c1 - r1, 3), run_ms=round(r1 * 1e3, 3)))
            rows.append(row("find_path_with_weights_and_refine", capacity=cap, nodes=n0,
                            max_degree=a.max_degree, **layout,
                            seeds=s, sweeps_per_check=sw,
                            edges=int(np.sum(np.asarray(gs.neighbors) >= 0)),
                            jit_s=round(c2 - r2, 3), run_ms=round(r2 * 1e3, 3)))
            emit(rows[-2:], a.out)
        if a.wall_gap:
            wg = wall_with_refined_gap(cfg, lo, hi, gs)
            wide = int(jnp.sum(jnp.any(wg.neighbors[:, 8:] >= 0, axis=1)))  # beyond 3^2 - 1
            # The layouts are the sweeps'; the native search has none, so it runs once.
            layouts = ([(None, None)] if kernel == "native"
                       else [(None, 0), (None, None), (a.max_degree, None)])
            for s, (dense_w, wide_w) in itertools.product(a.seeds, layouts):
                fp = P.make_find_path(P.PlannerConfig(direct_radius=1.0, dense_slots=dense_w,
                                                      wide_rows=wide_w,
                                                      shortest_path=a.shortest_path),
                                      G.euclidean_distance)
                f = jax.jit(jax.vmap(lambda g, fp=fp: fp(g, start, goal, jnp.zeros(cap, bool))))
                c, r, path = timed(f, copies(wg, s), repeats=5)
                plain = dense_w is not None
                rows.append(row(
                    "find_path_wall_gap", capacity=cap, nodes=int(wg.num_nodes), seeds=s,
                    shortest_path=kernel,
                    max_degree=a.max_degree, wide_nodes=wide,
                    dense_slots="-" if kernel == "native" else "all" if plain else 8,
                    wide_rows="-" if plain or kernel == "native"
                    else (cap // 8 if wide_w is None else wide_w),
                    path_status=int(path.status[0]), path_len=int(path.length[0]),
                    jit_s=round(c - r, 3), run_ms=round(r * 1e3, 3)))
                emit(rows[-1:], a.out)
        if a.reference:
            import networkx as nx
            import scipy.sparse as sp
            from scipy.sparse.csgraph import dijkstra

            nb, w = np.asarray(gs.neighbors), np.asarray(gs.base_weight)
            rr, cc = np.nonzero(nb >= 0)
            graph = nx.DiGraph()
            graph.add_weighted_edges_from(zip(rr.tolist(), nb[rr, cc].tolist(),
                                              w[rr, cc].tolist(), strict=True))
            src, dst = 0, n0 - 1
            mat = sp.csr_matrix((w[rr, cc], (rr, nb[rr, cc])), shape=(cap, cap))
            pos = np.asarray(gs.pos)[:n0]
            start_np, goal_np = np.asarray(start), np.asarray(goal)

            def released_query():
                # One FindPath as the released code runs it (reference §4.3 steps 1, 4, 5, 9):
                # copy H, attach 'start' and 'goal' within radius 2 (vectorised here, which
                # flatters it), then networkx's bidirectional Dijkstra.
                h = graph.copy()
                near_s = np.nonzero(np.linalg.norm(pos - start_np, axis=-1) < 2.0)[0]
                near_g = np.nonzero(np.linalg.norm(pos - goal_np, axis=-1) < 2.0)[0]
                h.add_weighted_edges_from(("start", int(i), 1.0) for i in near_s)
                h.add_weighted_edges_from((int(i), "goal", 1.0) for i in near_g)
                return nx.shortest_path(h, "start", "goal", weight="weight")

            # This CPU's speed drifts by up to 2x over minutes, so the calls are timed in
            # alternating blocks of 20 (each warm, as in a loop of queries), 15 rounds, and
            # each row carries the ratio from the same window: the median over all calls.
            # FindPath is timed alone and as one vmapped call for the largest seed count
            # (per query: that call's time over its seeds), the trainer's way of calling it.
            one = jax.jit(find_only_1)
            jax.block_until_ready(one(gs))
            batch = max(a.seeds)
            many, graphs = jax.jit(jax.vmap(find_only_1)), copies(gs, batch)
            jax.block_until_ready(many(graphs))
            calls = {
                "jax": lambda: jax.block_until_ready(one(gs)),
                "batch": lambda: jax.block_until_ready(many(graphs)),
                "nx": lambda: nx.shortest_path(graph, src, dst, weight="weight"),
                "sp": lambda: dijkstra(mat, directed=True, indices=src),
                "rel": released_query,
            }
            times = {k: [] for k in calls}
            for _ in range(15):
                for k, call in calls.items():
                    for _ in range(20):
                        t0 = time.perf_counter()
                        call()
                        times[k].append(time.perf_counter() - t0)
            ms = {k: float(np.median(t)) * 1e3 for k, t in times.items()}
            jax_ms = ms["jax"]
            same = dict(capacity=cap, nodes=n0, seeds=1, max_degree=a.max_degree, **layout,
                        timing="blocks", find_path_ms_same_window=round(jax_ms, 3))
            per_query = ms["batch"] / batch
            rows.append(row("find_path_networkx", **same, run_ms=round(ms["nx"], 3),
                            networkx_over_find_path=round(ms["nx"] / jax_ms, 2),
                            batched_seeds=batch,
                            batched_per_query_ms_same_window=round(per_query, 3),
                            networkx_over_batched_per_query=round(ms["nx"] / per_query, 2)))
            rows.append(row("find_path_scipy_dijkstra", **same, run_ms=round(ms["sp"], 3),
                            scipy_over_find_path=round(ms["sp"] / jax_ms, 2)))
            rows.append(row("find_path_networkx_released_query", **same,
                            run_ms=round(ms["rel"], 3),
                            released_query_over_find_path=round(ms["rel"] / jax_ms, 2)))
            emit(rows[-3:], a.out)


if __name__ == "__main__":
    main()
