"""Seed sweeps over several processes (hosts) on JAX's own distributed runtime.

One process per host (or several per host, e.g. one per GPU), joined by
`jax.distributed.initialize`. Seeds never talk to each other, so the sweep is split, not
synchronised: the global seed list is cut into contiguous blocks, process p trains block p on
its local devices (sharded over them as in a one-process run) and writes only its own
`RUN_DIR/process_PPP/` (metrics, graphs, checkpoints). At the end the processes meet at a
barrier of the distributed runtime and process 0 writes the merged view of every seed into
`RUN_DIR` itself (metrics.jsonl/csv, every seed's graphs, sweep.json, plots). Seed i uses
key fold_in(key(base_seed), i) wherever it runs, so its result does not depend on the number of
processes or devices (up to float reassociation across batch sizes; tests/test_distributed.py).

Where the coordinator and ranks come from, first match wins:
1. flags: `--coordinator-address HOST:PORT --num-processes N --process-id P`;
2. environment: `JAX_COORDINATOR_ADDRESS`, `BEAG_NUM_PROCESSES`, `BEAG_PROCESS_ID`;
3. JAX's cluster auto-detection (SLURM, Open MPI, ...) when only `--distributed` is given.

A process that dies leaves the other processes' finished epochs and checkpoints on disk; the
runtime's heartbeat then stops the rest. Relaunch every process with `--resume RUN_DIR` (same
process count) and each continues from its own last checkpoint.
"""

from __future__ import annotations

import itertools
import json
import os

import jax
import numpy as np

_barrier_ids = itertools.count()


def resolve(coordinator_address: str | None = None, num_processes: int | None = None,
            process_id: int | None = None) -> dict:
    """Flags, then environment variables; None fields are left to JAX's cluster detection."""
    env = os.environ
    coordinator_address = coordinator_address or env.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and env.get("BEAG_NUM_PROCESSES"):
        num_processes = _as_int("BEAG_NUM_PROCESSES", env["BEAG_NUM_PROCESSES"])
    if process_id is None and env.get("BEAG_PROCESS_ID"):
        process_id = _as_int("BEAG_PROCESS_ID", env["BEAG_PROCESS_ID"])
    if num_processes is not None and num_processes < 1:
        raise ValueError(f"num_processes={num_processes}; must be >= 1")
    if process_id is not None and num_processes is not None and not (
            0 <= process_id < num_processes):
        raise ValueError(f"process_id={process_id}; must be in [0, num_processes={num_processes})")
    if coordinator_address is not None and ":" not in coordinator_address:
        raise ValueError(f"coordinator_address={coordinator_address!r}; expected HOST:PORT")
    return {"coordinator_address": coordinator_address, "num_processes": num_processes,
            "process_id": process_id}


def _as_int(name: str, value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"{name}={value!r}; must be an integer") from None


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, heartbeat_timeout_s: int = 100) -> None:
    """Join the distributed runtime (before any other JAX call of this process)."""
    where = resolve(coordinator_address, num_processes, process_id)
    try:
        jax.distributed.initialize(**where, heartbeat_timeout_seconds=heartbeat_timeout_s)
    except ValueError as e:  # JAX found no cluster to fill in what was not given
        missing = [k for k, v in where.items() if v is None]
        raise ValueError(
            f"{e} ({', '.join(missing)} not given and no SLURM or Open MPI cluster found: pass "
            "--coordinator-address HOST:PORT --num-processes N --process-id I, or set "
            "JAX_COORDINATOR_ADDRESS, BEAG_NUM_PROCESSES and BEAG_PROCESS_ID)"
        ) from None


def process_seeds(seeds: list[int], process_id: int, num_processes: int) -> list[int]:
    """Process p's contiguous block of the seed list (block sizes differ by at most one)."""
    q, r = divmod(len(seeds), num_processes)
    start = process_id * q + min(process_id, r)
    return list(seeds[start:start + q + (process_id < r)])


def process_dir(run_dir: str, process_id: int) -> str:
    return os.path.join(run_dir, f"process_{process_id:03d}")


def barrier(name: str, timeout_s: float = 24 * 3600) -> None:
    """Wait until every process got here (a no-op in a one-process run)."""
    from jax._src import distributed as _dist

    client = _dist.global_state.client
    if client is None or jax.process_count() == 1:
        return
    client.wait_at_barrier(f"beag-{name}-{next(_barrier_ids)}", int(timeout_s * 1000))


def _merge_graph_snapshots(run_dir: str, num_processes: int) -> None:
    """RUN_DIR/graphs/epoch_EEEE.npz with every process's seeds (each process's snapshot holds
    its own), rows in seed order, for each epoch that process 0 snapshotted."""
    first = os.path.join(process_dir(run_dir, 0), "graphs")
    if not os.path.isdir(first):
        return
    os.makedirs(os.path.join(run_dir, "graphs"), exist_ok=True)
    for name in sorted(os.listdir(first)):
        parts = [dict(np.load(path)) for p in range(num_processes)
                 if os.path.exists(path := os.path.join(process_dir(run_dir, p), "graphs", name))]
        order = np.argsort(np.concatenate([q["seeds"] for q in parts]), kind="stable")
        merged = {k: np.concatenate([q[k] for q in parts])[order]
                  for k in parts[0] if k != "epoch"}
        np.savez_compressed(os.path.join(run_dir, "graphs", name), **merged,
                            epoch=parts[0]["epoch"])


def merge(run_dir: str, num_processes: int) -> list[dict]:
    """Write RUN_DIR's merged view of every process's seeds; returns the merged rows."""
    from beag_jax.logs import read_rows, write_rows

    rows, infos = [], []
    for p in range(num_processes):
        d = process_dir(run_dir, p)
        rows += read_rows(d)
        info_path = os.path.join(d, "run_info.json")
        if os.path.exists(info_path):
            with open(info_path) as f:
                infos.append({"process_id": p, **json.load(f)})
    rows.sort(key=lambda r: (r["epoch"], r["seed"]))
    write_rows(run_dir, rows)
    _merge_graph_snapshots(run_dir, num_processes)
    with open(os.path.join(run_dir, "run_info.json"), "w") as f:
        json.dump({"num_processes": num_processes, "processes": infos,
                   "wall_s": max((i["wall_s"] for i in infos), default=0.0)}, f, indent=2)
    return rows


__all__ = ["barrier", "initialize", "merge", "process_dir", "process_seeds", "resolve"]
