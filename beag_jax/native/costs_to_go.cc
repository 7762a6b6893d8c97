// CPU kernel for beag_jax.graph.costs_to_go: the same fixpoint as the Bellman-Ford sweeps,
//   C(v) = min(exit(v), min_j w[v, j] + (P(u) + C(u))),  u = neighbors[v, j],
// solved by one multi-target Dijkstra run on the reversed graph (non-negative weights), so a
// query costs O(E log N) work instead of O(diameter * N * D). Sums are float32 in the sweeps'
// order, w + (P(u) + C(u)), and float32 addition of non-negative terms is monotone, so the
// costs are bitwise the sweeps' costs. The successor of v is the first finalised node that
// attains its cost (ties between equal-cost nodes: the smaller index is finalised first).
//
// Called through jax.ffi with vmap_method="broadcast_all": every input carries the same
// leading batch dims, and each graph of the batch is solved in turn.
#include <cmath>
#include <cstdint>
#include <functional>
#include <queue>
#include <utility>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

struct Edge {
  int32_t tail, head;  // tail -> head
  float weight;
};

struct InEdge {
  int32_t tail;
  float weight;
};

struct Scratch {
  std::vector<Edge> edges;
  std::vector<int32_t> in_start, fill;
  std::vector<InEdge> in_edges;
  std::vector<char> done;
};

void SolveOne(int64_t n, int64_t d, const int32_t* nb, const float* w, const float* exit_cost,
              const float* entry_cost, float* cost, int32_t* succ, Scratch& s) {
  // The edges, then their in-edge lists (CSR over heads). Most of the N x D slots are padding,
  // so one pass over the slots compacts them and the second runs over the real edges alone.
  // Branch-free compaction (a slot's validity is data, so a branch would mispredict often):
  // every slot is written, the cursor advances over valid ones, padding counts into row n + 1.
  if (s.edges.size() < static_cast<size_t>(n * d)) s.edges.resize(n * d);
  s.in_start.assign(n + 2, 0);
  int64_t num_edges = 0;
  for (int64_t v = 0; v < n; ++v) {
    for (int64_t j = 0; j < d; ++j) {
      const int32_t u = nb[v * d + j];
      const float wt = w[v * d + j];
      const bool valid = (u >= 0) & (u < n) & (wt < INFINITY);
      s.edges[num_edges] = Edge{static_cast<int32_t>(v), u, wt};
      num_edges += valid;
      ++s.in_start[valid ? u + 1 : n + 1];
    }
  }
  for (int64_t u = 0; u < n; ++u) s.in_start[u + 1] += s.in_start[u];
  s.in_edges.resize(num_edges);
  s.fill.assign(s.in_start.begin(), s.in_start.begin() + n);
  for (int64_t k = 0; k < num_edges; ++k) {
    const Edge& e = s.edges[k];
    s.in_edges[s.fill[e.head]++] = InEdge{e.tail, e.weight};
  }

  using Item = std::pair<float, int32_t>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
  s.done.assign(n, 0);
  for (int64_t v = 0; v < n; ++v) {
    cost[v] = exit_cost[v];
    succ[v] = -1;
    if (cost[v] < INFINITY) heap.emplace(cost[v], static_cast<int32_t>(v));
  }
  while (!heap.empty()) {
    const auto [c, u] = heap.top();
    heap.pop();
    if (s.done[u] || c > cost[u]) continue;
    s.done[u] = 1;
    const float entered = entry_cost[u] + cost[u];
    if (!(entered < INFINITY)) continue;
    for (int32_t k = s.in_start[u]; k < s.in_start[u + 1]; ++k) {
      const InEdge edge = s.in_edges[k];
      const float cand = edge.weight + entered;
      if (cand < cost[edge.tail]) {
        cost[edge.tail] = cand;
        succ[edge.tail] = u;
        heap.emplace(cand, edge.tail);
      }
    }
  }
}

ffi::Error CostsToGoImpl(ffi::Buffer<ffi::S32> neighbors, ffi::Buffer<ffi::F32> weights,
                         ffi::Buffer<ffi::F32> exit_cost, ffi::Buffer<ffi::F32> entry_cost,
                         ffi::ResultBuffer<ffi::F32> cost, ffi::ResultBuffer<ffi::S32> succ) {
  const auto dims = neighbors.dimensions();
  if (dims.size() < 2) return ffi::Error::InvalidArgument("neighbors must be (..., N, D)");
  const int64_t n = dims[dims.size() - 2], d = dims[dims.size() - 1];
  if (n == 0) return ffi::Error::Success();
  const int64_t batch = neighbors.element_count() / (n * d);
  if (weights.element_count() != batch * n * d || exit_cost.element_count() != batch * n ||
      entry_cost.element_count() != batch * n)
    return ffi::Error::InvalidArgument("costs_to_go: inputs disagree in batch or size");
  thread_local Scratch scratch;
  for (int64_t b = 0; b < batch; ++b) {
    SolveOne(n, d, neighbors.typed_data() + b * n * d, weights.typed_data() + b * n * d,
             exit_cost.typed_data() + b * n, entry_cost.typed_data() + b * n,
             cost->typed_data() + b * n, succ->typed_data() + b * n, scratch);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(BeagCostsToGo, CostsToGoImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>());
