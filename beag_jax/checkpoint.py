"""Orbax checkpoints of the whole (seed-batched) TrainState, plus the config as JSON.

Orbax writes each step into a temporary folder and renames it when complete, so a process
killed mid-save leaves the previous checkpoint as the latest usable one (tests/test_run.py).
PRNG keys are stored as raw key data and re-wrapped on restore.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp


def _to_saveable(state):
    return jax.tree.map(
        lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x,
        state,
    )


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def manager(directory: str, max_to_keep: int = 2) -> ocp.CheckpointManager:
    return ocp.CheckpointManager(
        os.path.abspath(directory),
        options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True),
    )


def save(mgr: ocp.CheckpointManager, step: int, state) -> None:
    mgr.save(step, args=ocp.args.StandardSave(_to_saveable(state)))
    mgr.wait_until_finished()


def restore(mgr: ocp.CheckpointManager, template, step: int | None = None):
    """Restore into the structure of `template` (e.g. a fresh `init` output). Returns
    (state, step) or (None, None) when there is no checkpoint."""
    step = mgr.latest_step() if step is None else step
    if step is None:
        return None, None
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _to_saveable(template))
    raw = mgr.restore(step, args=ocp.args.StandardRestore(abstract))
    state = jax.tree.map(
        lambda t, r: jax.random.wrap_key_data(r) if _is_key(t) else r, template, raw,
        is_leaf=_is_key,
    )
    return state, step
