// CPU kernel for FindPath's search (beag_jax.native.find_route): the cheapest route
//   phi(s) -> v_1 -> ... -> v_n -> g,  cost = start_cost(v_1) + sum_i [w(v_i, v_i+1) + entry(v_i+1)]
//                                            + goal_cost(v_n),
// by Dijkstra forward from the nodes attached to phi(s) (non-negative costs), stopping as soon
// as no unsettled node can beat the best route found: like networkx's bidirectional search, it
// settles only the nodes nearer to phi(s) than g is. The sweeps (graph.costs_to_go) solve the
// same problem backwards from g for every node at once; the optimum is the same, summed in
// another order, so costs agree to float32 rounding. Ties: the first settled node wins.
//
// Called through jax.ffi with vmap_method="broadcast_all": every input carries the same
// leading batch dims. The graphs of a batch are independent, so a large batch is shared out
// over XLA's intra-op thread pool (see SolveBatch).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using Item = std::pair<float, int32_t>;  // (cost from phi(s), node)

struct Scratch {  // reused across calls
  std::vector<float> dist;
  std::vector<int32_t> parent;
  std::vector<Item> heap;
};

// Returns the route's cost (inf if g is unreachable); writes its first p nodes (then -1) and
// min(n_route, p) to nodes / length.
float SolveOne(int64_t n, int64_t d, const int32_t* nb, const float* w, const float* start_cost,
               const float* goal_cost, const float* entry_cost, int64_t p, int32_t* nodes,
               int32_t* length, Scratch& s) {
  s.dist.assign(start_cost, start_cost + n);
  s.parent.assign(n, -1);
  // A binary min-heap on the reused vector (std::greater: the smallest cost on top).
  std::vector<Item>& heap = s.heap;
  heap.clear();
  const auto push = [&heap](float c, int32_t v) {
    heap.emplace_back(c, v);
    std::push_heap(heap.begin(), heap.end(), std::greater<Item>());
  };
  for (int64_t v = 0; v < n; ++v) {
    if (s.dist[v] < INFINITY) push(s.dist[v], static_cast<int32_t>(v));
  }
  float best = INFINITY;
  int32_t best_last = -1;
  while (!heap.empty()) {
    const auto [c, v] = heap.front();
    if (c >= best) break;  // goal_cost >= 0: nothing unsettled can do better
    std::pop_heap(heap.begin(), heap.end(), std::greater<Item>());
    heap.pop_back();
    if (c > s.dist[v]) continue;  // a stale entry
    const float total = c + goal_cost[v];
    if (total < best) {
      best = total;
      best_last = v;
    }
    const int32_t* row = nb + v * d;
    const float* row_w = w + v * d;
    for (int64_t j = 0; j < d; ++j) {
      const int32_t u = row[j];
      if (u < 0 || u >= n) continue;
      const float cand = (c + row_w[j]) + entry_cost[u];  // inf weights never improve
      if (cand < s.dist[u]) {
        s.dist[u] = cand;
        s.parent[u] = v;
        push(cand, u);
      }
    }
  }
  // Parents change only on strict improvement, so the chain back to phi(s) has no cycle.
  int64_t route_len = 0;
  for (int32_t v = best_last; v >= 0; v = s.parent[v]) ++route_len;
  for (int64_t i = 0; i < p; ++i) nodes[i] = -1;
  int64_t i = route_len - 1;
  for (int32_t v = best_last; v >= 0; v = s.parent[v], --i) {
    if (i < p) nodes[i] = v;
  }
  *length = static_cast<int32_t>(route_len < p ? route_len : p);
  return best;
}

// Below this many edge slots in a batch, waking another thread costs more than it saves.
constexpr int64_t kMinSlotsToShare = 1 << 16;

struct Problem {  // one call's buffers: graph b's arrays start at b * (its size)
  int64_t batch, n, d, p;
  const int32_t* nb;
  const float *w, *start_cost, *goal_cost, *entry_cost;
  int32_t *nodes, *length;
  float* cost;

  void Solve(int64_t b) const {
    thread_local Scratch scratch;  // per thread: no allocation once warm
    cost[b] = SolveOne(n, d, nb + b * n * d, w + b * n * d, start_cost + b * n,
                       goal_cost + b * n, entry_cost + b * n, p, nodes + b * p, length + b,
                       scratch);
  }
};

// The calling thread and up to num_threads - 1 pool tasks take graphs from a shared counter
// until none are left; the caller then waits for the graphs still being solved. The caller
// drains the counter itself, so every graph taken is being solved by a running thread: no
// deadlock even if the pool is busy (say, with another of these calls), and a task that
// starts late finds nothing to do. The shared state outlives the call for such tasks.
void SolveBatch(const Problem& problem, ffi::ThreadPool& pool) {
  const int64_t helpers = std::min<int64_t>(pool.num_threads(), problem.batch) - 1;
  if (helpers < 1 || problem.batch * problem.n * problem.d < kMinSlotsToShare) {
    for (int64_t b = 0; b < problem.batch; ++b) problem.Solve(b);
    return;
  }
  struct Shared {
    Problem problem;
    std::atomic<int64_t> next{0}, done{0};
    std::mutex mutex;
    std::condition_variable all_done;
  };
  auto shared = std::make_shared<Shared>();
  shared->problem = problem;
  const auto work = [](Shared& s) {
    for (int64_t b; (b = s.next.fetch_add(1)) < s.problem.batch;) {
      s.problem.Solve(b);
      if (s.done.fetch_add(1) + 1 == s.problem.batch) {
        std::lock_guard<std::mutex> lock(s.mutex);
        s.all_done.notify_all();
      }
    }
  };
  for (int64_t i = 0; i < helpers; ++i) pool.Schedule([shared, work] { work(*shared); });
  work(*shared);
  std::unique_lock<std::mutex> lock(shared->mutex);
  shared->all_done.wait(lock, [&] { return shared->done.load() == problem.batch; });
}

ffi::Error FindRouteImpl(ffi::ThreadPool pool, ffi::Buffer<ffi::S32> neighbors,
                         ffi::Buffer<ffi::F32> weights, ffi::Buffer<ffi::F32> start_cost,
                         ffi::Buffer<ffi::F32> goal_cost, ffi::Buffer<ffi::F32> entry_cost,
                         ffi::ResultBuffer<ffi::S32> nodes, ffi::ResultBuffer<ffi::S32> length,
                         ffi::ResultBuffer<ffi::F32> cost) {
  const auto dims = neighbors.dimensions();
  const auto out_dims = nodes->dimensions();
  if (dims.size() < 2 || out_dims.size() < 1)
    return ffi::Error::InvalidArgument("find_route: neighbors must be (..., N, D)");
  const int64_t n = dims[dims.size() - 2], d = dims[dims.size() - 1];
  const int64_t p = out_dims[out_dims.size() - 1];
  const int64_t batch = length->element_count();
  if (neighbors.element_count() != batch * n * d || weights.element_count() != batch * n * d ||
      start_cost.element_count() != batch * n || goal_cost.element_count() != batch * n ||
      entry_cost.element_count() != batch * n || nodes->element_count() != batch * p)
    return ffi::Error::InvalidArgument("find_route: inputs disagree in batch or size");
  SolveBatch(Problem{batch, n, d, p, neighbors.typed_data(), weights.typed_data(),
                     start_cost.typed_data(), goal_cost.typed_data(), entry_cost.typed_data(),
                     nodes->typed_data(), length->typed_data(), cost->typed_data()},
             pool);
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(BeagFindRoute, FindRouteImpl,
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::ThreadPool>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>());
