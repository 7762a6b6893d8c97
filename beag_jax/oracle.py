"""An oracle agent on a 2-D wall map, to exercise BEAG's planner without any learning.

Moving from u to v succeeds iff the segment u-v keeps `clearance` away from every wall (and
stays in the goal box). Driving Algorithm 1's bookkeeping, FindPath and refinement with it
shows what the planner alone does: detours, cuts, and breadth-first refinement until a path
exists (tests/test_planner.py, experiments/oracle_figure2.py).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from beag_jax import graph as G
from beag_jax import planner as P
from envs.layouts import Layout


def segment_free(layout: Layout, u: np.ndarray, v: np.ndarray, clearance: float) -> bool:
    ts = np.linspace(0.0, 1.0, 64)[:, None]
    pts = u[None] * (1 - ts) + v[None] * ts
    return bool(np.all(layout.free_space(pts, margin=clearance)))


def make_geodesic_distance(layout: Layout, resolution: float = 1.0,
                           clearance: float = 0.0) -> G.DistanceFn:
    """The maze's true shortest-path length between goal points, as a DistanceFn: a perfect
    d~(u, v) for Eq. 4, to separate what BEAG's planner does from the critic's errors.

    The goal box is sampled every `resolution`; lattice points `clearance` away from every wall
    are joined to their 8 neighbours (Euclidean length) where the segment between them is free,
    and all-pairs lengths come from scipy's Dijkstra, once, here. `d(u, v)` (batched, (M, K))
    looks up the lattice points nearest to u and v: inf if either lies in a wall (or too close
    to one) or no free route joins them. Exact on the lattice; off it, within about one
    `resolution` of the true length. The table holds P^2 float32 for P lattice points (the U
    maze at resolution 1: 625 points, 1.6 MB), so keep P small.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    if not resolution > 0:
        raise ValueError(f"resolution={resolution}; must be > 0")
    lo, hi = np.asarray(layout.goal_low, float), np.asarray(layout.goal_high, float)
    shape = np.floor((hi - lo) / resolution + 1e-9).astype(int) + 1
    axes = [lo[i] + resolution * np.arange(shape[i]) for i in range(2)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    free = layout.free_space(pts, margin=clearance)
    rows, cols, lengths = [], [], []
    i, j = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):  # each undirected lattice edge once
        i2, j2 = i + di, j + dj
        inside = (i2 >= 0) & (i2 < shape[0]) & (j2 >= 0) & (j2 < shape[1])
        a = i[inside] * shape[1] + j[inside]
        b = i2[inside] * shape[1] + j2[inside]
        ok = free[a] & free[b]
        ok[ok] = [segment_free(layout, pts[p], pts[q], clearance)
                  for p, q in zip(a[ok], b[ok], strict=True)]
        step = resolution * float(np.hypot(di, dj))
        rows += [a[ok], b[ok]]
        cols += [b[ok], a[ok]]
        lengths += [np.full(2 * int(ok.sum()), step)]
    n = len(pts)
    adj = coo_matrix((np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))),
                     shape=(n, n)).tocsr()
    table = dijkstra(adj, directed=False).astype(np.float32)
    table[~free] = np.inf
    table[:, ~free] = np.inf
    table = jnp.asarray(table)
    lo_j, shape_j = jnp.asarray(lo, jnp.float32), jnp.asarray(shape)

    def nearest(x):
        ij = jnp.clip(jnp.round((x - lo_j) / resolution).astype(jnp.int32), 0, shape_j - 1)
        return ij[..., 0] * shape[1] + ij[..., 1]

    def distance(u, v):
        return table[nearest(u), nearest(v)]

    return distance


@dataclasses.dataclass
class OracleRun:
    graph: G.GraphState
    snapshots: list  # (episode index, GraphState) after selected episodes
    success_episode: int | None  # first episode that reached g, or None
    final_path: np.ndarray | None  # (n + 2, 2): phi(s0), waypoints, g of the successful episode
    refinements_before_success: int


def run_oracle(
    layout: Layout,
    start,
    goal,
    graph_cfg: G.GraphConfig,
    planner_cfg: P.PlannerConfig,
    tau_n: int = 3,
    clearance: float = 0.5,
    episodes: int = 200,
    max_moves: int = 200,
    key: jax.Array | None = None,
    snapshot_every: int = 0,
    refine_on_path: bool = False,
) -> OracleRun:
    """Episodes of Algorithm 1 with the oracle mover, until g is reached or `episodes` run out.

    With `snapshot_every` > 0 the graph is kept after every refinement and every
    `snapshot_every` episodes (for pictures). `refine_on_path`: Algorithm 6 breaks its ties toward
    the cut nodes of the route that needed V_u (`TrainConfig.refine_choice = 'on_path'`)."""
    key = jax.random.key(0) if key is None else key
    lo, hi = np.asarray(layout.goal_low, float), np.asarray(layout.goal_high, float)
    gs = G.init_graph(graph_cfg, lo, hi)
    find_path = P.make_find_path(planner_cfg, G.euclidean_distance)
    refine = G.make_refine(graph_cfg, lo, hi)
    plan = jax.jit(
        P.make_plan_with_refinement(
            find_path, refine, lambda g: G.update_weights(g, G.euclidean_distance), 1,
            refine_on_path,
        )
    )
    record = jax.jit(G.record_outcomes, static_argnums=4)
    start = np.asarray(start, np.float32)
    goal = np.asarray(goal, np.float32)
    snapshots = [(0, gs)]
    n = graph_cfg.max_nodes
    for ep in range(episodes):
        removed = jnp.zeros(n, bool)
        pos = start.copy()
        trail = [pos.copy()]
        replan = True
        for _ in range(max_moves):
            if replan:
                key, key_plan = jax.random.split(key)
                before = int(gs.num_refinements)
                gs, path = plan(gs, jnp.asarray(pos), jnp.asarray(goal), removed, key_plan)
                if snapshot_every and int(gs.num_refinements) > before:
                    snapshots.append((ep, gs))
                p = 0
                replan = False
            length = int(path.length)
            target = np.asarray(path.waypoints[min(p, path.waypoints.shape[0] - 1)])
            node = int(path.nodes[p]) if p < length else -1
            ok = segment_free(layout, pos, target, clearance)
            if node >= 0:
                gs = record(gs, jnp.array([node]), jnp.array([ok]), jnp.array([not ok]), tau_n)
            if ok:
                pos = target
                trail.append(pos.copy())
                if node < 0:  # reached g
                    run = OracleRun(gs, snapshots + [(ep, gs)], ep, np.array(trail),
                                    int(gs.num_refinements))
                    return run
                p += 1
                if p >= length and length == path.waypoints.shape[0]:
                    replan = True  # ran past the padded path: plan the rest
            else:
                # A failed waypoint leaves H' for this episode (Algorithm 1); failing to reach
                # g from the last node removes that node for the episode too.
                last = node if node >= 0 else (int(path.nodes[length - 1]) if length else -1)
                if last >= 0:
                    removed = removed.at[last].set(True)
                replan = True
        if snapshot_every and (ep + 1) % snapshot_every == 0:
            snapshots.append((ep + 1, gs))
    return OracleRun(gs, snapshots, None, None, int(gs.num_refinements))


def path_length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=-1)))


def theorem_5_4_bound(length: float, delta0: float, k: int) -> float:
    """Theorem 5.4 (ii): a grid path is at most (ceil(l / delta0) + 1) * delta0 * sqrt(K) long."""
    return (np.ceil(length / delta0) + 1) * delta0 * np.sqrt(k)
