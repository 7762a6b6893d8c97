"""C MuJoCo as a physics backend for the MJX environments' models (`physics="mujoco"`).

On a CPU, C MuJoCo steps the ant maze 10-14x faster than MJX does (`benchmarks/rows_cpu.jsonl`:
`mujoco.rollout` on one thread against the jitted, vmapped MJX step on two cores), because MJX
computes every admitted collision pair and solver row densely each substep while C MuJoCo
works on the contacts that exist. This backend keeps the environment a JAX function: the env
step calls C MuJoCo through `jax.pure_callback`, so it still runs inside `jit`, `vmap` (every
batch axis becomes rows of one `mujoco.rollout` call, spread over a thread pool) and the
trainer's compiled loop. It is the released code's own simulator (C MuJoCo, float64), so the
physics is the reference one; on a GPU each env step would be a host round trip, so it is
meant for CPU runs.

Between env steps only (qpos, qvel) are kept, in float32 like the MJX state, and each env step
starts its constraint solver cold (a zero warm start: deterministic whichever thread takes a
row; the solver converges to its tolerance either way). tests/test_envs.py checks the ant
against a warm-started `mj_step` loop and the reacher against MJX. Measured on this project's
CPU (2 cores, 64 envs): AntMaze-U at 6,135 env steps/s, 1.58x `mujoco.rollout` on one thread,
against MJX's 255.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import rollout


@struct.dataclass
class MjState:
    """The C backend's pipeline state: what the next env step starts from."""

    qpos: jax.Array
    qvel: jax.Array
    ctrl: jax.Array


def make_c_step(
    mj_model: mujoco.MjModel, frame_skip: int, nthread: int | None = None
) -> Callable[[jax.Array, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]:
    """`step(qpos, qvel, ctrl) -> (qpos, qvel)`: `frame_skip` C MuJoCo substeps (mj_step) with
    `ctrl` held, for any leading batch shape, as a JAX function.

    nthread: threads of the rollout pool (None = the machine's cores); rows are spread over it.
    """
    if mj_model.na:
        raise ValueError(f"physics='mujoco' keeps (qpos, qvel) only; this model has "
                         f"activation states (na={mj_model.na})")
    nq, nv, nu = mj_model.nq, mj_model.nv, mj_model.nu
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(mj_model, spec)
    if nstate != 1 + nq + nv:  # time, qpos, qvel (no act, plugins or history)
        raise ValueError(f"physics='mujoco': unexpected full-physics state size {nstate} for "
                         f"nq={nq}, nv={nv}")
    nthread = max(1, os.cpu_count() or 1) if nthread is None else int(nthread)
    if nthread < 1:
        raise ValueError(f"nthread={nthread}; must be >= 1 or None (all cores)")
    pool = rollout.Rollout(nthread=nthread if nthread > 1 else 0)
    datas = [mujoco.MjData(mj_model) for _ in range(nthread)]
    lock = threading.Lock()  # one pool and its MjData: callbacks from several devices queue

    def host_step(qpos, qvel, ctrl):
        batch = qpos.shape[:-1]
        rows = int(np.prod(batch))
        state = np.zeros((rows, nstate))
        state[:, 1:1 + nq] = np.asarray(qpos, np.float64).reshape(rows, nq)
        state[:, 1 + nq:] = np.asarray(qvel, np.float64).reshape(rows, nv)
        control = np.asarray(ctrl, np.float64).reshape(rows, 1, nu)
        with lock:
            out, _ = pool.rollout(mj_model, datas if nthread > 1 else datas[0], state, control,
                                  nstep=frame_skip, initial_warmstart=np.zeros((rows, nv)))
        last = out[:, -1]
        return (last[:, 1:1 + nq].astype(np.float32).reshape(*batch, nq),
                last[:, 1 + nq:].astype(np.float32).reshape(*batch, nv))

    def step(qpos, qvel, ctrl):
        shapes = (jax.ShapeDtypeStruct(qpos.shape, jnp.float32),
                  jax.ShapeDtypeStruct(qvel.shape, jnp.float32))
        return jax.pure_callback(host_step, shapes, qpos, qvel, ctrl,
                                 vmap_method="broadcast_all")

    step.nthread = nthread  # what benchmarks record
    return step
