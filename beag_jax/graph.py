"""BEAG's adaptive grid graph on fixed-capacity padded arrays (paper Section 4, Algorithms 3, 4, 6).

The graph H = (V, E) lives in `max_nodes` preallocated slots. Edges are a padded neighbour list:
`neighbors[i, j]` is the j-th out-neighbour of node i (-1 = empty slot) and `base_weight[i, j]`
its weight w(i, neighbors[i, j]) from a pluggable distance function (Eq. 4). Valid neighbour
entries of a row are always packed at the front. Nodes in the cut set V_u are not deleted: their
incoming edges are priced out at plan time (Eq. 5, Algorithm 3), so refinement, or a later
success (Eq. 5, `record_counts`), can reopen them.

Capacity: refinement that would need more node slots than `max_nodes`, or more neighbour slots
than `max_degree` for any row, does nothing and increments `refine_refusals`. Nothing is ever
overwritten silently.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

DistanceFn = Callable[[jax.Array, jax.Array], jax.Array]
"""Batched d(u, v): (E, K) float32 x (E, K) float32 -> (E,) float32, non-negative."""

LAYOUTS = ("grid", "random")
CONNECTIVITIES = ("linf", "axis")


@dataclasses.dataclass(frozen=True)
class GraphConfig:
    """Static description of the graph. All fields are Python values, never traced."""

    max_nodes: int = 512
    """Node capacity N (padded slots). Refinement beyond it is refused and counted."""
    max_degree: int = 32
    """Neighbour slots D per node. Refinement that would overflow a row is refused and counted."""
    layout: str = "grid"
    """'grid' (Algorithm 4) or 'random' (uniform nodes, the paper's Figure 8d ablation)."""
    delta0: float = 4.0
    """Initial grid interval delta_0 (paper: 4 for every AntMaze)."""
    grid_origin: tuple[float, ...] | None = None
    """First grid coordinate per axis, each in (L - delta0, U); None = the goal box's lower
    bound L (Algorithm 4). On the ant mazes L lies on wall faces; half an interval up takes
    the grid off them (docs/options.md, "Where the grid starts")."""
    connectivity: str = "linf"
    """'linf': edges where ||u-v||_inf = delta (8 neighbours in 2-D, 26 in 3-D, the paper);
    'axis': only axis-aligned neighbours (4 in 2-D, 6 in 3-D, the released code)."""
    num_random_nodes: int = 0
    """Node count for layout='random'."""
    random_edge_radius: float = 2.02
    """Euclidean edge radius for layout='random' (the released U-maze uses 2.02)."""
    refine_bounds_margin: float = 0.0
    """Refined nodes may lie this far outside [goal_low, goal_high]."""
    tolerance: float = 1e-3
    """Two points closer than this (L_inf) are the same node."""
    reset_lattice_counters: bool = False
    """After a refinement, also restart n^a and n^s of the nodes already on the new lattice.
    The paper's text after Eq. 6 ("for each v, we initialize both n^a and n^s as 0") can be
    read as every lattice point (the reference's reading, and the released dense()'s); its
    Algorithm 6 joins V_r to V and leaves existing nodes as they are (False, the default).
    V_u is kept either way: only u' leaves it (Algorithm 6), so a reset cut node stays cut
    until it is reached (Eq. 5) or refined, and a reset reached node can be cut again."""

    def validate(self, goal_low: np.ndarray, goal_high: np.ndarray) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"graph.layout={self.layout!r}; allowed: {', '.join(LAYOUTS)}")
        if self.connectivity not in CONNECTIVITIES:
            raise ValueError(f"graph.connectivity={self.connectivity!r}; "
                             f"allowed: {', '.join(CONNECTIVITIES)}")
        if not self.delta0 > 0:
            raise ValueError(f"graph.delta0={self.delta0}; must be > 0")
        if self.max_degree < 1:
            raise ValueError(f"graph.max_degree={self.max_degree}; must be >= 1")
        if not isinstance(self.reset_lattice_counters, bool):
            raise ValueError(f"graph.reset_lattice_counters={self.reset_lattice_counters!r}; "
                             "must be True or False")
        if self.grid_origin is not None:
            if len(self.grid_origin) != len(goal_low):
                raise ValueError(f"graph.grid_origin={self.grid_origin}; must give one "
                                 f"coordinate per goal axis ({len(goal_low)}) or be None")
            # Within one interval below L (the released odd grids start at L - 1 with
            # delta0 = 2) and below U, so the grid covers the goal box and starts in it.
            o = np.asarray(self.grid_origin, np.float64)
            if not (np.all(o > goal_low - self.delta0) and np.all(o < goal_high)):
                raise ValueError(
                    f"graph.grid_origin={tuple(self.grid_origin)}; each coordinate must lie in "
                    f"(L - delta0, U) = ({[float(x) for x in goal_low - self.delta0]}, "
                    f"{[float(x) for x in goal_high]})")
        if not self.refine_bounds_margin >= 0:
            raise ValueError(f"graph.refine_bounds_margin={self.refine_bounds_margin}; "
                             "must be >= 0")
        if not self.random_edge_radius > 0:
            raise ValueError(f"graph.random_edge_radius={self.random_edge_radius}; must be > 0")
        if self.layout == "random" and self.num_random_nodes < 1:
            raise ValueError(
                f"graph.num_random_nodes={self.num_random_nodes}; layout='random' needs >= 1"
            )
        if self.layout == "grid" and self.num_random_nodes != 0:  # else silently a grid
            raise ValueError(
                f"graph.num_random_nodes={self.num_random_nodes}; must be 0 with layout='grid' "
                "(only layout='random' places random nodes)"
            )
        n0 = self.initial_num_nodes(goal_low, goal_high)
        if n0 > self.max_nodes:
            raise ValueError(
                f"graph.max_nodes={self.max_nodes} is smaller than the initial graph "
                f"({n0} nodes for delta0={self.delta0} over "
                f"[{[float(x) for x in goal_low]}, {[float(x) for x in goal_high]}])"
            )
        if self.layout == "grid":
            k = len(goal_low)
            need = 3**k - 1 if self.connectivity == "linf" else 2 * k
            if self.max_degree < need:
                raise ValueError(
                    f"graph.max_degree={self.max_degree} < {need}, the grid's initial degree"
                )

    def axis_values(self, goal_low: np.ndarray, goal_high: np.ndarray) -> list[np.ndarray]:
        """Algorithm 4's per-axis values: x = L, L + delta0, ... while x < U."""
        origin = goal_low if self.grid_origin is None else np.asarray(self.grid_origin)
        axes = []
        for lo, hi in zip(origin, goal_high, strict=True):
            n = int(np.floor((hi - lo) / self.delta0 - 1e-9)) + 1
            axes.append(lo + self.delta0 * np.arange(max(n, 0)))
        return axes

    def initial_num_nodes(self, goal_low: np.ndarray, goal_high: np.ndarray) -> int:
        if self.layout == "random":
            return self.num_random_nodes
        return int(np.prod([len(a) for a in self.axis_values(goal_low, goal_high)]))


@struct.dataclass
class GraphState:
    pos: jax.Array  # (N, K) float32, node coordinates in goal space
    active: jax.Array  # (N,) bool, slot in use
    interval: jax.Array  # (N,) float32, local grid interval delta_v
    attempts: jax.Array  # (N,) int32, n_v^a
    successes: jax.Array  # (N,) int32, n_v^s
    cut: jax.Array  # (N,) bool, unattained set V_u (Algorithm 3 removal)
    refine_count: jax.Array  # (N,) int32, times chosen for refinement (breadth-first order)
    neighbors: jax.Array  # (N, D) int32, out-neighbours, -1 = empty, packed at the front
    base_weight: jax.Array  # (N, D) float32, d(u, v) per edge; inf where empty
    num_nodes: jax.Array  # () int32, next free slot
    num_refinements: jax.Array  # () int32, successful refinements
    refine_refusals: jax.Array  # () int32, refinements refused for lack of capacity
    refine_requests: jax.Array  # () int32, FindPath calls that found no path avoiding V_u

    @property
    def degree(self) -> jax.Array:
        return jnp.sum(self.neighbors >= 0, axis=-1)


def euclidean_distance(u: jax.Array, v: jax.Array) -> jax.Array:
    """The released code's edge weight: ||u - v||_2."""
    return jnp.linalg.norm(u - v, axis=-1)


def constant_distance(value: float) -> DistanceFn:
    """The released code's U-maze weight: a constant per edge (2.0 there)."""
    return lambda u, v: jnp.full(u.shape[:-1], value, jnp.float32)


def _linf(a: np.ndarray) -> np.ndarray:
    return np.max(np.abs(a), axis=-1)


def _is_neighbour_offset(
    diff: np.ndarray, step: float, connectivity: str, tol: float
) -> np.ndarray:
    """Lattice adjacency at interval `step`: ||diff||_inf = step (linf) or one axis only (axis)."""
    on_lattice = np.all(np.abs(np.round(diff / step) * step - diff) < tol, axis=-1)
    linf_ok = np.abs(_linf(diff) - step) < tol
    if connectivity == "axis":
        linf_ok &= np.sum(np.abs(diff) > tol, axis=-1) == 1
    return on_lattice & linf_ok


def init_graph(
    cfg: GraphConfig, goal_low: np.ndarray, goal_high: np.ndarray, key: jax.Array | None = None
) -> GraphState:
    """Algorithm 4 (grid) or a uniformly random node set (Figure 8d), built host-side once.

    The construction is static given the config (the random layout only needs `key`), so it is
    built with numpy and returned as device arrays; weights start Euclidean until the first
    `update_weights`.
    """
    goal_low = np.asarray(goal_low, np.float64)
    goal_high = np.asarray(goal_high, np.float64)
    cfg.validate(goal_low, goal_high)
    k = len(goal_low)
    n, d = cfg.max_nodes, cfg.max_degree
    if cfg.layout == "grid":
        axes = cfg.axis_values(goal_low, goal_high)
        pts = np.array(list(itertools.product(*axes)), np.float64).reshape(-1, k)
        diff = pts[None, :, :] - pts[:, None, :]
        adj = _is_neighbour_offset(diff, cfg.delta0, cfg.connectivity, cfg.tolerance)
    else:
        if key is None:
            raise ValueError("layout='random' needs a PRNG key")
        return init_random_graph(cfg, goal_low, goal_high, key)
    n0 = len(pts)
    degree = adj.sum(1)
    if degree.max(initial=0) > d:
        raise ValueError(
            f"graph.max_degree={d} < {int(degree.max())}, the initial graph's largest degree"
        )
    neighbors = -np.ones((n, d), np.int32)
    for i in range(n0):
        nb = np.nonzero(adj[i])[0]
        neighbors[i, : len(nb)] = nb
    pos = np.zeros((n, k), np.float32)
    pos[:n0] = pts
    active = np.zeros(n, bool)
    active[:n0] = True
    interval = np.zeros(n, np.float32)
    interval[:n0] = cfg.delta0 if cfg.layout == "grid" else cfg.random_edge_radius
    return _fresh_graph(pos, active, interval, neighbors, n0)


def _fresh_graph(pos, active, interval, neighbors, num_nodes) -> GraphState:
    """A graph with the given nodes and edges, every counter at 0, Euclidean weights."""
    n, d = neighbors.shape
    gs = GraphState(
        pos=jnp.asarray(pos, jnp.float32),
        active=jnp.asarray(active),
        interval=jnp.asarray(interval, jnp.float32),
        attempts=jnp.zeros(n, jnp.int32),
        successes=jnp.zeros(n, jnp.int32),
        cut=jnp.zeros(n, bool),
        refine_count=jnp.zeros(n, jnp.int32),
        neighbors=jnp.asarray(neighbors, jnp.int32),
        base_weight=jnp.full((n, d), jnp.inf, jnp.float32),
        num_nodes=jnp.asarray(num_nodes, jnp.int32),
        num_refinements=jnp.zeros((), jnp.int32),
        refine_refusals=jnp.zeros((), jnp.int32),
        refine_requests=jnp.zeros((), jnp.int32),
    )
    return update_weights(gs, euclidean_distance)


def init_random_graph(
    cfg: GraphConfig, goal_low: np.ndarray, goal_high: np.ndarray, key: jax.Array
) -> GraphState:
    """`num_random_nodes` uniform nodes joined within `random_edge_radius` (the paper's
    Figure 8d ablation, the released U-maze graph). Jittable: `key` may be traced. Each node
    keeps its `max_degree` nearest admissible neighbours."""
    cfg.validate(np.asarray(goal_low, float), np.asarray(goal_high, float))
    n, d, m, k = cfg.max_nodes, cfg.max_degree, cfg.num_random_nodes, len(goal_low)
    pts = jax.random.uniform(key, (m, k), minval=jnp.asarray(goal_low, jnp.float32),
                             maxval=jnp.asarray(goal_high, jnp.float32))
    dist = jnp.linalg.norm(pts[:, None] - pts[None], axis=-1)
    score = jnp.where((dist <= cfg.random_edge_radius) & ~jnp.eye(m, dtype=bool), dist, jnp.inf)
    order = jnp.argsort(score, axis=1)[:, :d]
    ok = jnp.take_along_axis(score, order, 1) < jnp.inf
    active = jnp.arange(n) < m
    return _fresh_graph(
        pos=jnp.zeros((n, k), jnp.float32).at[:m].set(pts),
        active=active,
        interval=jnp.where(active, cfg.random_edge_radius, 0.0),
        neighbors=jnp.full((n, d), -1, jnp.int32).at[:m].set(jnp.where(ok, order, -1)),
        num_nodes=m,
    )


def update_weights(
    gs: GraphState, distance_fn: DistanceFn, chunk_edges: int = 1024
) -> GraphState:
    """Eq. 4: w(u, v) = d~(u, v) for every edge.

    Only existing edges are priced: they are gathered into chunks of `chunk_edges` (static)
    and `distance_fn` runs once per chunk, as many times as the edges need. A grid that has
    filled a few of its N x D slots (AntMaze-U starts with 36 nodes in 1024 slots) thus costs
    a few critic calls, not N x D evaluations. Under `vmap` the loop runs as long as the
    largest graph of the batch needs.

    Algorithm 5 recomputes all weights at each FindPath; the trainer calls this on a fixed
    schedule instead (see `TrainConfig.weight_refresh_steps`), since under `vmap` an on-demand
    call would run every step.
    """
    n, d = gs.neighbors.shape
    flat_nb = gs.neighbors.reshape(-1)
    valid = flat_nb >= 0
    num_edges = jnp.sum(valid)
    # Edge ids (row-major), padded with n * d (out of range: dropped by the scatter below).
    edges = jnp.nonzero(valid, size=n * d + chunk_edges, fill_value=n * d)[0]

    def body(carry):
        w, start = carry
        idx = jax.lax.dynamic_slice_in_dim(edges, start, chunk_edges)
        safe = jnp.minimum(idx, n * d - 1)
        u, v = gs.pos[safe // d], gs.pos[jnp.maximum(flat_nb[safe], 0)]
        dist = jnp.maximum(distance_fn(u, v).astype(jnp.float32), 0.0)
        return w.at[idx].set(dist, mode="drop"), start + chunk_edges

    w, _ = jax.lax.while_loop(
        lambda c: c[1] < num_edges,
        body,
        (jnp.full(n * d, jnp.inf, jnp.float32), jnp.array(0, jnp.int32)),
    )
    return gs.replace(base_weight=w.reshape(n, d))


def record_outcomes(
    gs: GraphState, node: jax.Array, reached: jax.Array, failed: jax.Array, tau_n: jax.Array | int,
    permanent_cut: bool = False,
) -> GraphState:
    """Algorithm 1's counters and Algorithm 3's cut, for a batch of events of one step.

    Args:
      node: (B,) int32, the waypoint each event is about (ignored where neither flag is set).
      reached: (B,) bool, the waypoint was reached within the reach radius: n^a, n^s += 1.
      failed: (B,) bool, it was not reached within tau_t steps: n^a += 1.
      tau_n: failure-count threshold; a node is cut (V_u) once n^a > tau_n with n^s = 0.
      permanent_cut: see `record_counts`.

    Events of the B parallel environments are summed, then the cut rule is applied once, so the
    result does not depend on the order of the environments.
    """
    n = gs.active.shape[0]
    return record_counts(gs, count_per_node(node, reached, n),
                         count_per_node(node, failed & ~reached, n), tau_n, permanent_cut)


def count_per_node(node: jax.Array, flag: jax.Array, n: int) -> jax.Array:
    """(N,) int32: how many of the events (node (B,), flag (B,) bool) fall on each node; an
    event on no node (node -1) is dropped, not wrapped around to node N - 1."""
    return jnp.zeros(n, jnp.int32).at[jnp.where(flag & (node >= 0), node, n)].add(1, mode="drop")


def record_counts(
    gs: GraphState, reached: jax.Array, failed: jax.Array, tau_n: jax.Array | int,
    permanent_cut: bool = False,
) -> GraphState:
    """`record_outcomes` with the events already counted per node: reached, failed (N,) int32.

    n^a += reached + failed, n^s += reached, then the cut rule (Algorithm 3) once.

    Eq. 5 prices a node by its counts: w = d while n^s > 0 or n^a <= tau_n, infinite
    otherwise. So by default a cut node that is then reached leaves V_u. With one env that
    never happens (a cut node is never a waypoint again), but parallel envs can reach a node
    after others cut it: envs timing out on it together cut it while others are still on
    their way, and until a refinement lands FindPath routes through V_u. `permanent_cut`
    (released code) keeps such a node cut until it is refined.
    """
    attempts = gs.attempts + reached + failed
    successes = gs.successes + reached
    cut = gs.cut | (gs.active & (attempts > tau_n) & (successes == 0))
    if not permanent_cut:
        cut &= successes == 0
    return gs.replace(attempts=attempts, successes=successes, cut=cut)


def _lattice_offsets(k: int) -> np.ndarray:
    """Eq. 6's 5^K lattice offsets in units of the new interval: {-2, -1, 0, 1, 2}^K."""
    return np.array(list(itertools.product(range(-2, 3), repeat=k)), np.float32)


def choose_refinement_node(
    gs: GraphState, key: jax.Array, among: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """Algorithm 6's choice: among V_u, the largest interval, then least often refined, ties at
    random (breadth-first: coarsest, least-tried first). Returns (node, any_candidate).

    `among` (N,) bool, the cut nodes on the routes that asked for the refinement
    (`TrainConfig.refine_choice = 'on_path'`), breaks the ties instead of chance where it meets
    them: after the interval and the refinement count, so that the choice stays breadth-first.
    Narrowing V_u to `among` first would be depth-first: the route's cut node refined, its
    new nodes in the wall cut, the next route through them refined again (the oracle on the
    Bottleneck then never gets through: docs/options.md, 'Which node is refined')."""
    cand = gs.cut & gs.active
    big = jnp.max(jnp.where(cand, gs.interval, -jnp.inf))
    cand &= gs.interval >= big
    fewest = jnp.min(jnp.where(cand, gs.refine_count, jnp.iinfo(jnp.int32).max))
    cand &= gs.refine_count == fewest
    if among is not None:
        focus = cand & among
        cand = jnp.where(jnp.any(focus), focus, cand)
    noise = jax.random.uniform(key, cand.shape)
    node = jnp.argmax(jnp.where(cand, noise, -1.0)).astype(jnp.int32)
    return node, jnp.any(cand)


def make_refine(
    cfg: GraphConfig, goal_low: np.ndarray, goal_high: np.ndarray
) -> Callable[..., GraphState]:
    """Builds Algorithm 6 (adaptive grid refinement, Eq. 6) as a pure `refine(gs, key, among)`.

    The chosen node u' leaves V_u, its interval halves (delta' = delta/2) and its counters
    restart at 0. The 5^K lattice u' + delta' * {-2..2}^K is added, skipping points that already
    exist (within `cfg.tolerance`) or lie outside the goal box; every pair of lattice points at
    L_inf distance delta' (axis-aligned only for 'axis' connectivity) is joined in both
    directions unless already joined, existing nodes included. New nodes get delta', counters 0;
    existing ones keep theirs unless `cfg.reset_lattice_counters`.
    New edges get Euclidean weights until the next `update_weights`. If the new nodes or edges
    do not fit the capacity, nothing changes and `refine_refusals` counts it. `among` (N,)
    bool, optional: see `choose_refinement_node`.
    """
    k = len(goal_low)
    offsets = _lattice_offsets(k)  # (M, K)
    m = offsets.shape[0]
    lat_adj = _is_neighbour_offset(
        offsets[None, :, :] - offsets[:, None, :], 1.0, cfg.connectivity, 1e-6
    )  # (M, M) static lattice adjacency
    lo = jnp.asarray(goal_low, jnp.float32) - cfg.refine_bounds_margin
    hi = jnp.asarray(goal_high, jnp.float32) + cfg.refine_bounds_margin
    tol = cfg.tolerance
    offsets_j = jnp.asarray(offsets)
    lat_adj_j = jnp.asarray(lat_adj)

    def refine(gs: GraphState, key: jax.Array, among: jax.Array | None = None) -> GraphState:
        n, d = gs.neighbors.shape
        u, has_candidate = choose_refinement_node(gs, key, among)
        new_delta = gs.interval[u] / 2
        pts = gs.pos[u] + new_delta * offsets_j  # (M, K)

        close = jnp.all(jnp.abs(pts[:, None, :] - gs.pos[None, :, :]) < tol, -1) & gs.active
        exists = jnp.any(close, axis=1)
        existing_idx = jnp.argmax(close, axis=1).astype(jnp.int32)
        inside = jnp.all((pts >= lo - tol) & (pts <= hi + tol), axis=-1)
        is_new = ~exists & inside
        valid = exists | is_new
        new_rank = jnp.cumsum(is_new) - 1
        slot = jnp.where(exists, existing_idx, gs.num_nodes + new_rank).astype(jnp.int32)
        num_new = jnp.sum(is_new)
        fits_nodes = gs.num_nodes + num_new <= n

        # Candidate edges a -> b inside the lattice, minus those already present.
        safe_slot = jnp.where(valid, jnp.minimum(slot, n - 1), 0)
        rows = jnp.where(exists[:, None], gs.neighbors[safe_slot], -1)  # (M, D) current nbrs
        present = jnp.any(rows[:, None, :] == slot[None, :, None], axis=-1)  # (M, M)
        want = lat_adj_j & valid[:, None] & valid[None, :] & ~present
        deg = jnp.where(exists, jnp.sum(rows >= 0, -1), 0)
        add_rank = jnp.cumsum(want, axis=1) - 1
        col = deg[:, None] + add_rank
        fits_degree = jnp.all(jnp.where(want, col < d, True))
        ok = has_candidate & fits_nodes & fits_degree

        row_idx = jnp.where(want & ok, safe_slot[:, None], n)  # n -> dropped
        neighbors = gs.neighbors.at[row_idx, jnp.minimum(col, d - 1)].set(
            jnp.broadcast_to(slot[None, :], (m, m)), mode="drop"
        )
        edge_len = jnp.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        base_weight = gs.base_weight.at[row_idx, jnp.minimum(col, d - 1)].set(
            edge_len, mode="drop"
        )
        new_idx = jnp.where(is_new & ok, slot, n)
        pos = gs.pos.at[new_idx].set(pts, mode="drop")
        active = gs.active.at[new_idx].set(True, mode="drop")
        interval = gs.interval.at[new_idx].set(new_delta, mode="drop")
        attempts = gs.attempts.at[new_idx].set(0, mode="drop")
        successes = gs.successes.at[new_idx].set(0, mode="drop")
        cut = gs.cut.at[new_idx].set(False, mode="drop")
        refine_count = gs.refine_count.at[new_idx].set(0, mode="drop")
        if cfg.reset_lattice_counters:
            old_idx = jnp.where(exists & ok, existing_idx, n)
            attempts = attempts.at[old_idx].set(0, mode="drop")
            successes = successes.at[old_idx].set(0, mode="drop")
        # u' itself: out of V_u, interval halved, counters restarted, chosen once more.
        u_idx = jnp.where(ok, u, n)
        interval = interval.at[u_idx].set(new_delta, mode="drop")
        attempts = attempts.at[u_idx].set(0, mode="drop")
        successes = successes.at[u_idx].set(0, mode="drop")
        cut = cut.at[u_idx].set(False, mode="drop")
        refine_count = refine_count.at[u_idx].add(1, mode="drop")
        return gs.replace(
            pos=pos,
            active=active,
            interval=interval,
            attempts=attempts,
            successes=successes,
            cut=cut,
            refine_count=refine_count,
            neighbors=neighbors,
            base_weight=base_weight,
            num_nodes=jnp.where(ok, gs.num_nodes + num_new, gs.num_nodes).astype(jnp.int32),
            num_refinements=gs.num_refinements + ok.astype(jnp.int32),
            refine_refusals=gs.refine_refusals + (has_candidate & ~ok).astype(jnp.int32),
        )

    return refine


def bellman_ford(
    neighbors: jax.Array, weights: jax.Array, init_dist: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Multi-source Bellman-Ford on a padded out-neighbour list (push form: scatter-min).

    General: any directed graph given by out-lists, in-degrees unbounded. The planner uses the
    faster pull form `costs_to_go` instead, which reads each row's own out-edges.

    Args:
      neighbors: (N, D) int32, -1 = no edge.
      weights: (N, D) float32, non-negative; inf = no edge.
      init_dist: (N,) float32, the cost of starting at each node (inf = not a source).

    Returns:
      dist (N,) float32, parent (N,) int32 (-1 at sources and where unreachable) and hops (N,)
      int32 (edges from the source). Parents change only on strict improvement, so the parent
      graph is a tree even with zero-weight cycles.
    """
    n = neighbors.shape[0]
    valid = (neighbors >= 0) & jnp.isfinite(weights)
    target = jnp.where(valid, neighbors, n)  # n = sink row, dropped
    src = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None], neighbors.shape)

    def relax(carry):
        dist, parent, hops, _, it = carry
        cand = jnp.where(valid, dist[:, None] + weights, jnp.inf)
        best = jnp.full(n + 1, jnp.inf, dist.dtype).at[target].min(cand)[:n]
        improved = best < dist
        # Smallest source index among the edges achieving the new minimum (deterministic).
        achieves = valid & (cand == best[jnp.minimum(target, n - 1)]) & improved[
            jnp.minimum(target, n - 1)
        ]
        who = jnp.full(n + 1, n, jnp.int32).at[jnp.where(achieves, target, n)].min(src)[:n]
        who_safe = jnp.minimum(who, n - 1)
        parent = jnp.where(improved, who_safe, parent)
        hops = jnp.where(improved, hops[who_safe] + 1, hops)
        dist = jnp.where(improved, best, dist)
        return dist, parent, hops, jnp.any(improved), it + 1

    def cond(carry):
        return carry[3] & (carry[4] < n)

    init = (
        init_dist.astype(jnp.float32),
        jnp.full(n, -1, jnp.int32),
        jnp.zeros(n, jnp.int32),
        jnp.array(True),
        jnp.array(0, jnp.int32),
    )
    dist, parent, hops, _, _ = jax.lax.while_loop(cond, relax, init)
    return dist, parent, hops


def costs_to_go(
    neighbors: jax.Array,
    weights: jax.Array,
    exit_cost: jax.Array,
    sweeps_per_check: int = 1,
    dense_slots: int | None = None,
    wide_rows: int = 0,
    entry_cost: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Multi-target Bellman-Ford backwards (pull form): FindPath's search off CPU.

    Solves C(v) = min(exit_cost(v), min_j weights[v, j] + P(u) + C(u)) with u = neighbors[v, j]
    and P = entry_cost, the cheapest
    cost from v to leave the graph (for FindPath: to reach g). Each sweep only gathers along
    v's own out-edges, so no in-edge index and no scatter are needed; on CPU that is several
    times faster than the push form, and walking `succ` from the start yields the path in order.

    Args:
      neighbors: (N, D) int32, -1 = no edge.
      weights: (N, D) float32, non-negative; inf = no edge.
      exit_cost: (N,) float32, cost of leaving from each node (inf = not a target).
      sweeps_per_check: Jacobi sweeps between convergence tests (static). More sweeps cost a
        few wasted sweeps but fewer loop round trips, which pays on GPU.
      dense_slots, wide_rows: a faster layout for graphs whose rows mostly use few slots (the
        grid: 8 neighbours in 2-D, a refined node up to D). Sweeps then read the first
        `dense_slots` slots of every row plus every slot of up to `wide_rows` rows with an edge
        beyond them (static sizes). The answer does not depend on them: it is bitwise the one of the
        plain sweeps when the wide rows fit, and if more rows are wide, plain sweeps run on from
        the reduced layout's fixpoint until nothing improves (Bellman-Ford converges from any
        upper bound). None = plain sweeps over all D slots.
      entry_cost: (N,) float32 or None (= 0), a price for entering each node. FindPath's
        penalties for V_u and H' (Eq. 5) are node prices: passing them here instead of adding
        them to every edge saves an (N, D) gather per call.

    Returns:
      cost (N,) float32 (inf where no target is reachable) and succ (N,) int32, the next node
      on a cheapest route (-1 where leaving is cheapest or nothing is reachable). `succ` changes
      only on strict improvement, so it never forms a cycle, zero-weight cycles included.
    """
    n, d = neighbors.shape
    valid = neighbors >= 0
    # Slot-major (D, N): the min over slots is a reduction over the leading axis, and the
    # chosen slot (the first attaining the min: deterministic ties) an elementwise select chain
    # that XLA fuses into one vector loop; about 2x faster on CPU than argmin over (N, D).
    nbs = jnp.maximum(neighbors, 0).T
    weights = jnp.where(valid, weights, jnp.inf).T

    def relax(cost, succ, best, step):
        improved = best < cost
        return jnp.where(improved, best, cost), jnp.where(improved, step, succ)

    def priced(cost):
        return cost if entry_cost is None else cost + entry_cost

    def plain_sweep(cost, succ):
        best, step = _cheapest_slot(weights + priced(cost)[nbs], nbs)
        return relax(cost, succ, best, step)

    def run(sweep, cost, succ, go):
        def body(carry):
            cost, succ, _, it = carry
            new_cost, new_succ = cost, succ
            for _ in range(sweeps_per_check):
                new_cost, new_succ = sweep(new_cost, new_succ)
            return new_cost, new_succ, jnp.any(new_cost < cost), it + sweeps_per_check

        cost, succ, _, _ = jax.lax.while_loop(
            lambda c: c[2] & (c[3] < n), body, (cost, succ, go, jnp.array(0, jnp.int32))
        )
        return cost, succ

    cost = exit_cost.astype(jnp.float32)
    succ = jnp.full(n, -1, jnp.int32)
    if dense_slots is None or dense_slots >= d:
        return run(plain_sweep, cost, succ, jnp.array(True))

    is_wide = jnp.any(valid[:, dense_slots:], axis=1)
    rows = jnp.nonzero(is_wide, size=wide_rows, fill_value=n)[0]  # n = padding, dropped
    rows_safe = jnp.minimum(rows, n - 1)
    nbs_d, w_d = nbs[:dense_slots], weights[:dense_slots]
    nbs_w = nbs[dense_slots:, rows_safe]
    w_w = jnp.where(rows < n, weights[dense_slots:, rows_safe], jnp.inf)

    def reduced_sweep(cost, succ):
        entered = priced(cost)
        best, step = _cheapest_slot(w_d + entered[nbs_d], nbs_d)
        best_w, step_w = _cheapest_slot(w_w + entered[nbs_w], nbs_w)
        # The wide part's slots come after the dense ones: it wins ties only if strictly better.
        better = best_w < best[rows_safe]
        best = best.at[rows].set(jnp.where(better, best_w, best[rows_safe]), mode="drop")
        step = step.at[rows].set(jnp.where(better, step_w, step[rows_safe]), mode="drop")
        return relax(cost, succ, best, step)

    cost, succ = run(reduced_sweep, cost, succ, jnp.array(True))
    # Rows beyond `wide_rows` saw only their dense slots: finish with plain sweeps. Under vmap
    # this loop runs only while some graph of the batch needs it.
    return run(plain_sweep, cost, succ, jnp.sum(is_wide) > wide_rows)


def _cheapest_slot(cand: jax.Array, nbs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Min over the slot axis of cand (S, R), and the node in the first slot attaining it."""
    best = jnp.min(cand, axis=0)
    step = nbs[-1]
    for j in range(cand.shape[0] - 2, -1, -1):
        step = jnp.where(cand[j] == best, nbs[j], step)
    return best, step


def shortest_paths(
    neighbors: jax.Array, weights: jax.Array, source: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Single-source shortest paths (the planner's kernel; agrees with scipy's dijkstra).

    Args:
      neighbors: (N, D) int32; edge i -> neighbors[i, j]; -1 = no edge.
      weights: (N, D) float32; cost of that edge; inf = no edge. Must be >= 0.
      source: () int32.

    Returns:
      dist: (N,) float32, inf where unreachable. parent: (N,) int32, -1 at the source and where
      unreachable. Works under jit and vmap.
    """
    n = neighbors.shape[0]
    init = jnp.full(n, jnp.inf, jnp.float32).at[source].set(0.0)
    dist, parent, _ = bellman_ford(neighbors, weights, init)
    return dist, parent
