"""Orbax checkpoints of the whole (seed-batched) TrainState, plus the config as JSON.

Orbax writes each step into a temporary folder and renames it when complete, so a process
killed mid-save leaves the previous checkpoint as the latest usable one (tests/test_train.py,
`test_killed_checkpoint_write_leaves_the_last_good_one`).
PRNG keys are stored as raw key data and re-wrapped on restore.
"""

from __future__ import annotations

import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization


def _to_saveable(state):
    return jax.tree.map(
        lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x,
        state,
    )


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


class LocalCheckpoints:
    """One process's own checkpoints in a multi-process sweep (beag_jax.distributed).

    Orbax writes numpy leaves from process 0 only and refuses arrays that live on one
    process's devices, so each process of a sweep writes `STEP/state.npz` itself: into a
    temporary folder, renamed when complete (a process killed mid-save leaves the previous
    step as the latest usable one, as with orbax)."""

    def __init__(self, directory: str, max_to_keep: int = 2):
        self.directory = os.path.abspath(directory)
        self.max_to_keep = max_to_keep
        os.makedirs(self.directory, exist_ok=True)

    def all_steps(self) -> list[int]:
        return sorted(int(d) for d in os.listdir(self.directory) if d.isdigit())

    def latest_step(self) -> int | None:
        steps = self.all_steps()
        return steps[-1] if steps else None

    def save(self, step: int, state) -> None:
        leaves, _ = jax.tree_util.tree_flatten_with_path(jax.device_get(state))
        tmp = os.path.join(self.directory, f"{step}.tmp-{os.getpid()}")
        os.makedirs(tmp, exist_ok=True)
        np.savez(os.path.join(tmp, "state.npz"),
                 **{jax.tree_util.keystr(k): np.asarray(v) for k, v in leaves})
        os.replace(tmp, os.path.join(self.directory, str(step)))
        for old in self.all_steps()[:-self.max_to_keep]:
            shutil.rmtree(os.path.join(self.directory, str(old)), ignore_errors=True)

    def restore(self, step: int, template):
        with np.load(os.path.join(self.directory, str(step), "state.npz")) as data:
            return jax.tree_util.tree_map_with_path(
                lambda k, _: data[jax.tree_util.keystr(k)], template)

    def close(self) -> None:
        pass


def _written_by_a_sweep_process(directory: str) -> bool:
    return os.path.isdir(directory) and any(
        os.path.exists(os.path.join(directory, d, "state.npz")) for d in os.listdir(directory))


def manager(directory: str, max_to_keep: int = 2):
    """Orbax's manager; a sweep process's own format when several processes run or when the
    folder was written by one (e.g. `beag eval` of a sweep in a single process)."""
    if jax.process_count() > 1 or _written_by_a_sweep_process(directory):
        return LocalCheckpoints(directory, max_to_keep)
    return ocp.CheckpointManager(
        os.path.abspath(directory),
        options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True),
    )


def save(mgr, step: int, state) -> None:
    state = serialization.to_state_dict(_to_saveable(state))
    if isinstance(mgr, LocalCheckpoints):
        mgr.save(step, state)
        return
    mgr.save(step, args=ocp.args.StandardSave(state))
    mgr.wait_until_finished()


def blank_target(spec, placement=None):
    """Zeros (PRNG keys from zero key data) shaped like `spec`, a pytree of ShapeDtypeStructs
    such as `jax.eval_shape(init, ...)` gives, made on `placement` (a Sharding; default the
    first local device): a `restore` template that costs no run of `init`."""
    def leaf(s):
        if jax.dtypes.issubdtype(s.dtype, jax.dtypes.prng_key):
            return jax.random.split(jax.random.key(0), s.shape)
        return jnp.zeros(s.shape, s.dtype)

    placement = placement or jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    return jax.jit(lambda: jax.tree.map(leaf, spec), out_shardings=placement)()


def restore(mgr, template, step: int | None = None):
    """Restore into the structure of `template` (e.g. a fresh `init` output). Returns
    (state, step) or (None, None) when there is no checkpoint. A top-level field of `template`
    that is None is left unread and stays None: `template.replace(buffer=None)` restores a run
    for evaluation without reading its replay buffers (98% of an AntMaze state)."""
    step = mgr.latest_step() if step is None else step
    if step is None:
        return None, None
    saveable = _to_saveable(template)
    abstract = serialization.to_state_dict(
        jax.tree.map(ocp.utils.to_shape_dtype_struct, saveable))
    skipped = [k for k, v in abstract.items() if v is None]
    wanted = {k: v for k, v in abstract.items() if v is not None}
    if isinstance(mgr, LocalCheckpoints):
        raw = mgr.restore(step, wanted)  # npz members are read only when asked for
    elif skipped:
        raw = mgr.restore(step, args=ocp.args.PyTreeRestore(
            wanted, restore_args=ocp.checkpoint_utils.construct_restore_args(wanted),
            partial_restore=True))
    else:
        raw = mgr.restore(step, args=ocp.args.StandardRestore(wanted))
    raw = serialization.from_state_dict(saveable, {**raw, **dict.fromkeys(skipped)})
    state = jax.tree.map(
        lambda t, r: jax.random.wrap_key_data(r) if _is_key(t) else r, template, raw,
        is_leaf=_is_key,
    )
    return state, step
