"""A compiled CPU kernel for the planner's shortest paths, called through `jax.ffi`.

On CPU, XLA runs the Bellman-Ford sweeps of `graph.costs_to_go` as one vector loop per sweep,
and a grid needs about its diameter in sweeps; a heap-based Dijkstra over the same arrays does
the job in O(E log N), several times faster at 1,024 nodes (benchmarks/bench_planner.py). The
kernel (`costs_to_go.cc`) is compiled on first use with the C++ compiler on PATH (`$CXX`, else
`c++`) against the XLA FFI headers that jaxlib ships, and cached under
`$BEAG_JAX_CACHE` (default `~/.cache/beag_jax`), keyed by the source, jaxlib's version and the
compiler, so it builds once per machine (about 4 s). Where it cannot be built, `available()`
is False and says why; the planner's `shortest_path="auto"` then uses the sweeps, which give
the same costs on every backend.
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

_SOURCE = Path(__file__).with_name("costs_to_go.cc")
_TARGET = "beag_costs_to_go"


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
    lib = _cache_dir() / f"costs_to_go_{key}.so"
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
            _TARGET, jax.ffi.pycapsule(handle.BeagCostsToGo), platform="cpu"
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


def costs_to_go(
    neighbors: jax.Array, weights: jax.Array, exit_cost: jax.Array, entry_cost: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """`graph.costs_to_go` by one multi-target Dijkstra on the reversed graph (CPU only).

    Same arguments and costs (bitwise: float32 sums in the sweeps' order); `succ` may pick a
    different node among equally cheap ones (the first finalised), and is acyclic likewise.
    Works under jit and vmap (each graph of a batch is solved in turn).
    """
    if neighbors.ndim != 2 or weights.shape != neighbors.shape:
        raise ValueError(
            f"costs_to_go: weights {weights.shape} must match neighbors {neighbors.shape} (N, D)"
        )
    for name, x in (("exit_cost", exit_cost), ("entry_cost", entry_cost)):
        if x.shape != neighbors.shape[:1]:
            raise ValueError(f"costs_to_go: {name} {x.shape} must be ({neighbors.shape[0]},)")
    why = _load()
    if why is not None:
        raise RuntimeError(f"the native shortest-path kernel is unavailable: {why}")
    out = (
        jax.ShapeDtypeStruct(exit_cost.shape, jnp.float32),
        jax.ShapeDtypeStruct(exit_cost.shape, jnp.int32),
    )
    return jax.ffi.ffi_call(_TARGET, out, vmap_method="broadcast_all")(
        neighbors.astype(jnp.int32),
        weights.astype(jnp.float32),
        exit_cost.astype(jnp.float32),
        entry_cost.astype(jnp.float32),
    )
