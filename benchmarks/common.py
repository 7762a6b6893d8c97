"""Shared helpers for benchmark rows: device, versions, commit; timing with compile apart."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time

import jax


def versions() -> dict:
    out = {"jax": jax.__version__, "python": platform.python_version()}
    for mod in ("mujoco", "flax", "optax"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional in some rows
            pass
    return out


def git_sha() -> str:
    sha = os.environ.get("BEAG_GIT_SHA")
    if sha:
        return sha
    try:
        sha = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"],
                                      stderr=subprocess.DEVNULL).decode().strip()
    except Exception:  # noqa: BLE001
        return "unknown"
    # A row measured on uncommitted code must not pass for the commit's (rows and results
    # files being written do not count).
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "*.py", "*.cc", "*.sh",
                            "*.toml"], stderr=subprocess.DEVNULL)
    return sha + ("-dirty" if dirty.returncode else "")


def cpu_model() -> str:
    """The host CPU's model name: `device_kind` names cores, not which CPU, and the CPUs of
    this project's machines have differed between sessions."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_kind() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"cpu ({os.cpu_count()} cores, {platform.processor() or platform.machine()})"
    return d.device_kind


def row(name: str, **fields) -> dict:
    r = {"name": name, "device_kind": device_kind(), "num_devices": jax.device_count(),
         **versions(), "git_sha": git_sha(), "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
         "xla_flags": os.environ.get("XLA_FLAGS", ""), "cpu_model": cpu_model(),
         # CPU only: whether each call is handed to another thread (JAX's default) or run on
         # the caller's (jax_cpu_enable_async_dispatch=False); lone small calls feel it.
         "dispatch": ("-" if jax.default_backend() != "cpu"
                      else "async" if jax.config.values.get("jax_cpu_enable_async_dispatch", True)
                      else "sync")}
    r.update(fields)
    return r


def timed(fn, *args, repeats: int = 3):
    """(compile+first-run seconds, median run seconds, output)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    times.sort()
    return first, times[len(times) // 2], out


def random_rollout(env, batch: int, steps: int, select=lambda state: state):
    """A jitted (state, key) -> select(state after `steps` env steps of uniform random
    actions), for a batch of `batch` env states."""
    @jax.jit
    def run(state, key):
        def f(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-env.action_max,
                                   maxval=env.action_max)
            return jax.vmap(env.step)(s, a), None

        return select(jax.lax.scan(f, state, jax.random.split(key, steps))[0])

    return run


def emit(rows: list[dict], path: str | None):
    for r in rows:
        print(json.dumps(r), flush=True)
    if path:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "a") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")


_NOT_KERNELS = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "while",
                "conditional", "call", "after-all", "opt-barrier", "partition-id", "replica-id"}


def count_kernels(hlo_text: str) -> dict:
    """Instructions that launch work in an optimised HLO module (fusions, library calls,
    unfused ops) per execution: counted in the entry computation and the control flow it
    reaches, loop bodies weighted by their known trip counts, the larger branch of a
    conditional; nothing inside fused or reduction computations. On a GPU a latency-bound
    program costs roughly this many launches; it is an estimate, not a trace."""
    import re

    comps, name, entry = {}, None, None
    for line in hlo_text.splitlines():
        head = re.match(r"^(ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head and not line.startswith(" "):
            name = head.group(2)
            comps[name] = []
            entry = name if head.group(1) else entry
        elif name and line.startswith("  ") and "=" in line:
            comps[name].append(line)

    def callee(ins, key):
        m = re.search(key + r"=%?([\w.\-]+)", ins)
        return m.group(1) if m else None

    def add(into, other, times=1):
        for k, v in other.items():
            into[k] = into.get(k, 0) + v * times

    memo: dict[str, dict] = {}

    def count(c):
        if c in memo:
            return memo[c]
        memo[c] = {}
        out: dict[str, int] = {}
        for ins in comps.get(c, []):
            op = re.search(r"=.*?\s([a-z][\w\-]*)\(", ins)
            if not op:
                continue
            op = op.group(1)
            if op == "while":
                trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', ins)
                n = int(trips.group(1)) if trips else 1
                add(out, count(callee(ins, "body")), n)
                add(out, count(callee(ins, "condition")), n)
            elif op == "call":
                add(out, count(callee(ins, "to_apply")))
            elif op == "conditional":
                m = re.search(r"branch_computations=\{([^}]*)\}", ins)
                names = ([x.strip().lstrip("%") for x in m.group(1).split(",")] if m else
                         [callee(ins, "true_computation"), callee(ins, "false_computation")])
                add(out, max((count(b) for b in names), key=lambda d: sum(d.values()),
                             default={}))
            elif op not in _NOT_KERNELS:
                out[op] = out.get(op, 0) + 1
        memo[c] = out
        return out

    counts = dict(count(entry))
    counts["total"] = sum(counts.values())
    return counts
