"""A compiled CPU kernel for FindPath's shortest path, called through `jax.ffi`.

On CPU, XLA runs the Bellman-Ford sweeps of `graph.costs_to_go` as one vector loop per sweep,
and a grid needs about its diameter in sweeps, each over every slot of every node. A heap-based
Dijkstra from phi(s) that stops once g is settled does a fraction of that work
(benchmarks/bench_planner.py). The kernel (`find_route.cc`) is compiled on first use with the
C++ compiler on PATH (`$CXX`, else `c++`) against the XLA FFI headers that jaxlib ships, and
cached under `$BEAG_JAX_CACHE` (default `~/.cache/beag_jax`), keyed by the source, jaxlib's
version and the compiler, so it builds once per machine (about 5 s). Where it cannot be built,
`available()` is False and says why; the planner's `shortest_path="auto"` then uses the sweeps.
Under `vmap` one call solves the whole batch; a batch of 2^16 edge slots or more is shared out
over XLA's intra-op thread pool (one graph per task, the calling thread taking its share).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shlex
import subprocess
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp

_SOURCE = Path(__file__).with_name("find_route.cc")
_TARGET = "beag_find_route"


def _cache_dir() -> Path:
    root = os.environ.get("BEAG_JAX_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "beag_jax"
    )
    return Path(root) / "native"


def _compiler() -> list[str]:
    return shlex.split(os.environ.get("CXX", "c++"))


def _build() -> Path:
    """Compiles the kernel into the cache (atomically: parallel processes may race) and
    returns the library's path. Raises RuntimeError with the compiler's message."""
    import jaxlib

    cxx = _compiler()
    key = hashlib.sha256(
        _SOURCE.read_bytes() + jaxlib.__version__.encode() + " ".join(cxx).encode()
    ).hexdigest()[:16]
    lib = _cache_dir() / f"find_route_{key}.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=lib.parent)
    os.close(fd)
    cmd = [*cxx, "-O2", "-std=c++17", "-shared", "-fPIC", "-isystem", jax.ffi.include_dir(),
           str(_SOURCE), "-o", tmp]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as e:
        os.unlink(tmp)
        raise RuntimeError(f"cannot run the C++ compiler {cxx!r} (set $CXX): {e}") from e
    if done.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"compiling {_SOURCE.name} failed ({shlex.join(cmd)}):\n{done.stderr}")
    os.replace(tmp, lib)
    return lib


@functools.cache
def _load() -> str | None:
    """Builds, loads and registers the kernel once per process; None on success, else why not."""
    try:
        handle = ctypes.cdll.LoadLibrary(str(_build()))
        jax.ffi.register_ffi_target(
            _TARGET, jax.ffi.pycapsule(handle.BeagFindRoute), platform="cpu"
        )
    except (RuntimeError, OSError, AttributeError) as e:
        return str(e)
    return None


def available() -> bool:
    """Whether the CPU kernel is built and registered (building it on the first call)."""
    return _load() is None


def why_unavailable() -> str | None:
    """The build or load error, or None when the kernel is available."""
    return _load()


def find_route(
    neighbors: jax.Array,
    weights: jax.Array,
    start_cost: jax.Array,
    goal_cost: jax.Array,
    entry_cost: jax.Array,
    max_len: int,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The cheapest route phi(s) -> v_1 -> ... -> v_n -> g on a padded graph (CPU only).

    Its cost is start_cost(v_1) + sum_i [weights(v_i -> v_i+1) + entry_cost(v_i+1)] +
    goal_cost(v_n): the problem FindPath hands `graph.costs_to_go`, solved forwards from phi(s).
    Costs agree with the sweeps' to float32 rounding (the same sums in another order); among
    equally cheap routes either may be returned.

    Args:
      neighbors: (N, D) int32, -1 = no edge. weights: (N, D) float32, >= 0, inf = no edge.
      start_cost, goal_cost, entry_cost: (N,) float32, >= 0; inf = not attached / not
        enterable.
      max_len: static, the waypoint slots P.

    Returns:
      nodes (P,) int32 (the route's first P nodes, then -1), length () int32 (min(n, P)) and
      cost () float32 (inf where g is unreachable, with length 0). Works under jit and vmap.
    """
    if neighbors.ndim != 2 or weights.shape != neighbors.shape:
        raise ValueError(
            f"find_route: weights {weights.shape} must match neighbors {neighbors.shape} (N, D)"
        )
    for name, x in (("start_cost", start_cost), ("goal_cost", goal_cost),
                    ("entry_cost", entry_cost)):
        if x.shape != neighbors.shape[:1]:
            raise ValueError(f"find_route: {name} {x.shape} must be ({neighbors.shape[0]},)")
    if max_len < 1:
        raise ValueError(f"find_route: max_len={max_len}; must be >= 1")
    why = _load()
    if why is not None:
        raise RuntimeError(f"the native shortest-path kernel is unavailable: {why}")
    out = (
        jax.ShapeDtypeStruct((max_len,), jnp.int32),
        jax.ShapeDtypeStruct((), jnp.int32),
        jax.ShapeDtypeStruct((), jnp.float32),
    )
    f32 = jnp.float32
    return jax.ffi.ffi_call(_TARGET, out, vmap_method="broadcast_all")(
        neighbors.astype(jnp.int32), weights.astype(f32), start_cost.astype(f32),
        goal_cost.astype(f32), entry_cost.astype(f32),
    )
