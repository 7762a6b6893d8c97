"""FindPath (paper Algorithm 5): attach phi(s) and g to the grid, shortest path, padded waypoints.

The search (`PlannerConfig.shortest_path`) is either a compiled Dijkstra forwards from phi(s)
(`native.find_route`, CPU) or Bellman-Ford backwards from g (`graph.costs_to_go`: every node's
cost to reach g, then the successor chain from the best node attached to phi(s)). Removed nodes
are priced in tiers instead of with a literal infinity, so one search answers three questions
at once (Eq. 5 semantics):

- a path of cost < `removed_penalty` avoids both V_u and this episode's removals H' (status 0);
- a path of cost < `cut_penalty` avoids V_u but must retry a node removed this episode (status 1);
- otherwise every route needs a node of V_u (status 2): FindPath asks for a refinement
  (Algorithm 6) and, until one lands, returns the route through the fewest cut nodes, which is
  what a shortest-path search over infinite weights returns in the paper.

The released-code preset instead prices removed and cut nodes at a flat 1000 (`flat_penalty`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from beag_jax import native
from beag_jax.graph import DistanceFn, GraphState, costs_to_go

ATTACH_RULES = ("interval", "radius")
SHORTEST_PATH_KERNELS = ("auto", "sweeps", "native")

STATUS_CLEAN = 0
STATUS_RETRIES_REMOVED = 1
STATUS_NEEDS_CUT = 2


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    max_path_len: int = 64
    """Waypoint slots, at least 2; a longer path keeps its first `max_path_len` nodes (the
    agent replans when it runs out). The new path usually starts at the node just reached,
    where phi(s) attaches at a distance of about 0, and is reached again at once, so a single
    slot would never move on."""
    attach_rule: str = "interval"
    """'interval': phi(s) links to nodes v with ||phi(s) - v||_inf <= delta_v, g from nodes
    v with ||v - g||_inf <= delta_v (Definition 5.3's ||g0 - g1||_inf <= delta), weights from
    the distance function, plus a direct phi(s) -> g edge when ||phi(s) - g||_inf <= delta0.
    'radius': the released code, Euclidean radius `attach_radius`, weight `attach_weight`."""
    attach_radius: float = 2.0
    attach_weight: float = 1.0
    direct_radius: float = 0.0
    """For 'interval': the direct-edge L_inf radius (set to delta0 by presets)."""
    removed_penalty: float = 1e4
    """Added to an edge into a node removed for this episode (H')."""
    cut_penalty: float = 1e7
    """Added to an edge into a node of V_u; a path at or above it 'needs V_u'."""
    attach_candidates: int = 32
    """phi(s) and g attach to at most this many nearest qualifying nodes, so a learned
    distance is evaluated 2 x attach_candidates times per FindPath, not 2 x N."""
    flat_penalty: float | None = None
    """If set (released code: 1000), removed and cut nodes both cost this flat weight and no
    refinement is ever requested by FindPath."""
    sweeps_per_check: int | None = None
    """Bellman-Ford sweeps between convergence tests; None = 1 on CPU, 4 on accelerators,
    where each test is a device-to-host round trip (see benchmarks/bench_planner.py)."""

    dense_slots: int | None = None
    """Bellman-Ford reads this many edge slots of every node, plus all slots of the nodes that
    use more (refined nodes, at most `wide_rows` of them); a speed layout only, never a change
    in the answer (see `graph.costs_to_go`). None = 3^K - 1, a full L_inf grid row."""
    wide_rows: int | None = None
    """See `dense_slots`. None = max_nodes // 8. If more nodes are wide, plain sweeps finish."""

    shortest_path: str = "auto"
    """The search under FindPath: 'sweeps' = `graph.costs_to_go`'s Bellman-Ford sweeps
    backwards from g (any backend); 'native' = `beag_jax.native.find_route`, a compiled
    Dijkstra forwards from phi(s) that stops once g is settled (CPU only; the same optimum,
    summed in another order, so costs agree to float32 rounding, and among equally cheap
    routes it may pick another); 'auto' = 'native' where the backend is CPU and the kernel
    builds, else 'sweeps'."""

    def resolved_shortest_path(self) -> str:
        if self.shortest_path != "auto":
            return self.shortest_path
        return "native" if jax.default_backend() == "cpu" and native.available() else "sweeps"

    def resolved_sweeps(self) -> int:
        if self.sweeps_per_check is not None:
            return self.sweeps_per_check
        return 1 if jax.default_backend() == "cpu" else 4

    def validate(self) -> None:
        if self.attach_rule not in ATTACH_RULES:
            raise ValueError(f"planner.attach_rule={self.attach_rule!r}; "
                             f"allowed: {', '.join(ATTACH_RULES)}")
        if self.max_path_len < 2:
            raise ValueError(
                f"planner.max_path_len={self.max_path_len}; must be >= 2 (a path replanned "
                "from the node just reached starts at that node)"
            )
        if not 0 < self.removed_penalty < self.cut_penalty:
            raise ValueError(
                "planner penalties must satisfy 0 < removed_penalty < cut_penalty; got "
                f"{self.removed_penalty}, {self.cut_penalty}"
            )
        for name, ok, allowed in (
                ("attach_radius", self.attach_radius > 0, "> 0"),
                ("attach_weight", self.attach_weight >= 0, ">= 0 (a distance)"),
                ("direct_radius", self.direct_radius >= 0, ">= 0"),
                ("attach_candidates", self.attach_candidates >= 1, ">= 1"),
                ("flat_penalty", self.flat_penalty is None or self.flat_penalty > 0,
                 "> 0 or None")):
            if not ok:
                raise ValueError(f"planner.{name}={getattr(self, name)}; must be {allowed}")
        if self.dense_slots is not None and self.dense_slots < 1:
            raise ValueError(f"planner.dense_slots={self.dense_slots}; must be >= 1 or None")
        if self.wide_rows is not None and self.wide_rows < 0:
            raise ValueError(f"planner.wide_rows={self.wide_rows}; must be >= 0 or None")
        if self.shortest_path not in SHORTEST_PATH_KERNELS:
            raise ValueError(
                f"planner.shortest_path={self.shortest_path!r}; "
                f"allowed: {', '.join(SHORTEST_PATH_KERNELS)}"
            )
        if self.shortest_path == "native":
            if jax.default_backend() != "cpu":
                raise ValueError(
                    "planner.shortest_path='native' runs on CPU only; the default backend is "
                    f"{jax.default_backend()!r} (use 'auto' or 'sweeps')"
                )
            if not native.available():
                raise ValueError(
                    "planner.shortest_path='native' but the kernel cannot be built: "
                    f"{native.why_unavailable()}"
                )
        if self.sweeps_per_check is not None and self.sweeps_per_check < 1:
            raise ValueError(
                f"planner.sweeps_per_check={self.sweeps_per_check}; must be >= 1 or None (auto)"
            )


class Path(NamedTuple):
    nodes: jax.Array  # (P,) int32, v_1..v_n then -1
    waypoints: jax.Array  # (P, K) float32, node positions, then g repeated
    length: jax.Array  # () int32, n (nodes before g)
    cost: jax.Array  # () float32, total path cost including penalties
    status: jax.Array  # () int32, STATUS_* above


def node_penalty(cfg: PlannerConfig, gs: GraphState, removed: jax.Array) -> jax.Array:
    """Eq. 5 with Algorithm 3's removal: (N,) float32 price for entering each node, the
    tiered penalty for V_u and H' (module docstring); inf for empty slots. An edge u -> v costs
    w(u, v) + node_penalty(v)."""
    if cfg.flat_penalty is not None:
        pen = jnp.where(gs.cut | removed, cfg.flat_penalty, 0.0)
    else:
        pen = jnp.where(gs.cut, cfg.cut_penalty, jnp.where(removed, cfg.removed_penalty, 0.0))
    return jnp.where(gs.active, pen, jnp.inf)


def _norm_2(x: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis, unrolled: K is 2 or 3, and XLA on CPU hands a
    reduction over so short an axis to a library kernel that costs more than the arithmetic
    (FindPath's attach step ran 2x slower)."""
    return jnp.sqrt(sum(x[..., i] ** 2 for i in range(x.shape[-1])))


def _norm_inf(x: jax.Array) -> jax.Array:
    """L_inf norm over the last axis, unrolled (see `_norm_2`)."""
    return functools.reduce(jnp.maximum, [jnp.abs(x[..., i]) for i in range(x.shape[-1])])


def _attach(cfg, gs, start, goal, distance_fn):
    """Start->node and node->goal edge costs (N,), and the direct start->goal cost ().

    Both ends are handled as one (2, N) batch and the learned distance runs once, on at most
    `attach_candidates` nodes per end plus the direct pair: on CPU each separate small op
    costs more than its arithmetic.
    """
    n = gs.active.shape[0]
    m = min(cfg.attach_candidates, n)
    ends = jnp.stack([start, goal])  # (2, K)
    offset = gs.pos[None] - ends[:, None]  # (2, N, K)
    gap = _norm_2(offset)
    if cfg.attach_rule == "interval":
        near = _norm_inf(offset) <= gs.interval + 1e-6
        direct_ok = _norm_inf(goal - start) <= cfg.direct_radius
    else:
        near = gap < cfg.attach_radius
        direct_ok = _norm_2(goal - start) < cfg.attach_radius
    near = near & gs.active
    # Fallback so that phi(s) and g always attach: the nearest active node.
    far = jnp.where(gs.active, gap, jnp.inf)
    near = jnp.where(jnp.any(near, -1, keepdims=True), near,
                     far <= jnp.min(far, -1, keepdims=True))
    if cfg.attach_rule == "interval":
        _, idx = jax.lax.top_k(-jnp.where(near, gap, jnp.inf), m)  # (2, m) nearest first
        cand = gs.pos[idx]
        k = ends.shape[-1]
        d = distance_fn(
            jnp.concatenate([jnp.broadcast_to(start, (m, k)), cand[1], start[None]]),
            jnp.concatenate([cand[0], jnp.broadcast_to(goal, (m, k)), goal[None]]),
        ).astype(jnp.float32)
        d_ends = jnp.full((2, n), jnp.inf, jnp.float32).at[jnp.arange(2)[:, None], idx].set(
            jnp.where(jnp.take_along_axis(near, idx, -1), d[:-1].reshape(2, m), jnp.inf)
        )
        d_direct = d[-1]
    else:
        d_ends = jnp.full((2, n), cfg.attach_weight, jnp.float32)
        d_direct = jnp.asarray(cfg.attach_weight, jnp.float32)
    d_ends = jnp.where(near, jnp.maximum(d_ends, 0.0), jnp.inf)
    d_direct = jnp.where(direct_ok, jnp.maximum(d_direct, 0.0), jnp.inf)
    return d_ends[0], d_ends[1], d_direct


def make_find_path(
    cfg: PlannerConfig, distance_fn: DistanceFn
) -> Callable[[GraphState, jax.Array, jax.Array, jax.Array], Path]:
    """Builds `find_path(gs, start, goal, removed) -> Path` (Algorithm 5 without the refine
    loop; the caller refines on STATUS_NEEDS_CUT, see `make_plan_with_refinement`).

    Args of find_path: start (K,) = phi(s); goal (K,) = g; removed (N,) bool = this episode's H'.
    """
    cfg.validate()
    sweeps = cfg.resolved_sweeps()
    use_native = cfg.resolved_shortest_path() == "native"

    def find_path(gs: GraphState, start: jax.Array, goal: jax.Array, removed: jax.Array) -> Path:
        p = cfg.max_path_len
        penalty = node_penalty(cfg, gs, removed)
        d_s, d_g, d_direct = _attach(cfg, gs, start, goal, distance_fn)
        start_cost = d_s + penalty  # phi(s) -> v, entering v
        if use_native:
            nodes, length, best = native.find_route(
                gs.neighbors, gs.base_weight, start_cost, d_g, penalty, p
            )
        else:
            nodes, length, best = _route_by_sweeps(cfg, gs, start_cost, d_g, penalty, sweeps)
        use_direct = d_direct <= best
        cost = jnp.minimum(best, d_direct)
        keep = ~use_direct & jnp.isfinite(cost)
        nodes = jnp.where(keep, nodes, -1)
        length = jnp.where(keep, length, 0)
        in_path = jnp.arange(p) < length
        waypoints = jnp.where(in_path[:, None], gs.pos[jnp.maximum(nodes, 0)], goal[None, :])
        if cfg.flat_penalty is not None:
            status = jnp.where(cost >= cfg.flat_penalty, STATUS_RETRIES_REMOVED, STATUS_CLEAN)
        else:
            status = jnp.where(
                cost >= cfg.cut_penalty,
                STATUS_NEEDS_CUT,
                jnp.where(cost >= cfg.removed_penalty, STATUS_RETRIES_REMOVED, STATUS_CLEAN),
            )
        return Path(nodes, waypoints, length, cost, status.astype(jnp.int32))

    return find_path


def _route_by_sweeps(cfg, gs, start_cost, goal_cost, penalty, sweeps):
    """FindPath's route by `graph.costs_to_go`: every node's cost to g, then the successor
    chain from the cheapest node attached to phi(s), its first P nodes kept."""
    n, k = gs.pos.shape
    p = cfg.max_path_len
    to_goal, succ = costs_to_go(
        gs.neighbors, gs.base_weight, goal_cost, sweeps,
        dense_slots=cfg.dense_slots or 3**k - 1,
        wide_rows=n // 8 if cfg.wide_rows is None else cfg.wide_rows,
        entry_cost=penalty,
    )
    through = start_cost + to_goal  # phi(s) -> v (entering v) -> ... -> g
    first = jnp.argmin(through).astype(jnp.int32)
    best = through[first]

    def body(carry):
        node, i, nodes = carry
        return succ[node], i + 1, nodes.at[i].set(node)

    def cond(carry):
        return (carry[0] >= 0) & (carry[1] < p)

    first = jnp.where(jnp.isfinite(best), first, -1)
    _, length, nodes = jax.lax.while_loop(
        cond, body, (first, jnp.int32(0), jnp.full(p, -1, jnp.int32))
    )
    return nodes, length, best


def cut_nodes_on_paths(path: Path, cut: jax.Array) -> jax.Array:
    """(N,) bool: the nodes of V_u (`cut`) on those of the paths (one `Path` or a batch) that
    needed V_u: Algorithm 5's v in P with v in V_u, toward which the 'on_path' refinement choice
    breaks Algorithm 6's ties (`graph.choose_refinement_node`)."""
    n = cut.shape[0]
    nodes = path.nodes.reshape(-1, path.nodes.shape[-1])
    needs = (path.status.reshape(-1, 1) == STATUS_NEEDS_CUT) & (nodes >= 0)
    hit = jnp.zeros(n + 1, bool).at[jnp.where(needs, nodes, n)].set(True)
    return hit[:n] & cut


def make_plan_with_refinement(
    find_path: Callable[..., Path],
    refine: Callable[..., GraphState],
    update_weights_fn: Callable[[GraphState], GraphState],
    max_refinements: int,
    on_path: bool = False,
) -> Callable[[GraphState, jax.Array, jax.Array, jax.Array, jax.Array], tuple[GraphState, Path]]:
    """Algorithm 5 in full: while every route needs V_u, refine (Algorithm 6), recompute the
    weights and search again, at most `max_refinements` times per call. With `on_path`,
    Algorithm 6 breaks its ties toward the cut nodes of the route found (`cut_nodes_on_paths`)."""

    def plan(gs, start, goal, removed, key):
        def cond(carry):
            gs, path, i, _ = carry
            return (path.status == STATUS_NEEDS_CUT) & (i < max_refinements) & jnp.any(gs.cut)

        def body(carry):
            gs, path, i, key = carry
            key, key_refine = jax.random.split(key)
            before = gs.num_refinements
            among = cut_nodes_on_paths(path, gs.cut) if on_path else None
            gs = update_weights_fn(refine(gs, key_refine, among))
            path = find_path(gs, start, goal, removed)
            # A refused refinement cannot change the answer: stop instead of looping.
            i = jnp.where(gs.num_refinements > before, i + 1, max_refinements)
            return gs, path, i, key

        path = find_path(gs, start, goal, removed)
        gs = gs.replace(
            refine_requests=gs.refine_requests + (path.status == STATUS_NEEDS_CUT).astype(
                jnp.int32
            )
        )
        gs, path, _, _ = jax.lax.while_loop(cond, body, (gs, path, jnp.int32(0), key))
        return gs, path

    return plan
