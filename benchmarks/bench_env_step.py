"""Env steps/s of every environment at several batch sizes (compile time apart), plus the
plain ant (no walls) and, on CPU, C MuJoCo's `mujoco.rollout` on the same model.

    python benchmarks/bench_env_step.py --envs antmaze-u --batches 1 64 --out benchmarks/rows.jsonl
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from benchmarks.common import emit, random_rollout, row, timed  # noqa: E402


def bench_env(env, batch: int, steps: int, repeats: int = 2):
    reset = jax.jit(jax.vmap(env.reset))
    state = reset(jax.random.split(jax.random.key(0), batch))

    rollout = random_rollout(env, batch, steps, select=lambda s: s.obs)
    first, run, obs = timed(rollout, state, jax.random.key(1), repeats=repeats)
    assert bool(jnp.all(jnp.isfinite(obs))), "non-finite observation"
    return first - run, run, batch * steps / run


def bench_c_rollout(xml: str, nstate: int, steps: int, frame_skip: int, nu: int) -> float:
    from mujoco import rollout

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    state0 = np.zeros((nstate, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    for i in range(nstate):
        mujoco.mj_resetData(m, d)
        mujoco.mj_getState(m, d, state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.random.default_rng(0).uniform(-30, 30, (nstate, steps * frame_skip, nu))
    t0 = time.perf_counter()
    rollout.rollout(m, d, state0, ctrl)
    return nstate * steps / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--envs", nargs="+", default=["antmaze-u"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 64])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--integrator", default="RK4")
    ap.add_argument("--plain", action="store_true", help="also the ant without walls")
    ap.add_argument("--c-rollout", action="store_true", help="also C MuJoCo, one thread")
    ap.add_argument("--mjx-step", action="store_true",
                    help="step with mjx.step instead of envs.physics (its RK4 unrolled): the A/B")
    ap.add_argument("--physics", default="mjx", choices=["mjx", "mujoco"],
                    help="the MuJoCo envs' backend (mujoco: C MuJoCo through a JAX callback)")
    ap.add_argument("--max-geom-pairs", type=int, default=None,
                    help="AntMaze's wall pairs kept per geom-type pair (default: the env's 8)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rows = []
    for name in a.envs:
        kw = {"integrator": a.integrator} if name.startswith("antmaze") else {}
        if a.physics != "mjx" and name != "point-maze-u":
            kw["physics"] = a.physics
        if a.max_geom_pairs is not None and name.startswith("antmaze"):
            kw["max_geom_pairs"] = a.max_geom_pairs
        env = envs.make(name, **kw)
        variants = [env]
        if a.plain and name.startswith("antmaze"):
            variants.append(envs.make(name, walls=False, **kw))  # named <env>-no-walls
        for e in variants:
            label = e.name if e is not env else name
            if a.mjx_step and hasattr(e, "physics_step"):
                from mujoco import mjx

                e.physics_step = functools.partial(mjx.step, e.mjx_model)
            for b in a.batches:
                compile_s, run_s, sps = bench_env(e, b, a.steps)
                extra = {}
                if hasattr(e, "collision_summary"):
                    extra = e.collision_summary()
                if a.physics == "mujoco":
                    extra.update(physics="C mujoco (callback)", threads=e.physics_threads)
                else:
                    extra["physics"] = "mjx.step" if a.mjx_step else "envs.physics"
                rows.append(row("env_step", env=label, batch=b, steps=a.steps,
                                integrator=a.integrator if label != "reacher3d-wall" else "RK4",
                                jit_s=round(compile_s, 2), run_s=round(run_s, 4),
                                steps_per_s=round(sps, 1), **extra))
                emit(rows[-1:], a.out)
            if a.c_rollout and hasattr(e, "xml"):
                # The model the env steps: the C backend's (released solver budget) or MJX's.
                xml = e.c_xml if a.physics == "mujoco" else e.xml
                c_sps = bench_c_rollout(xml, 16, a.steps, getattr(e, "frame_skip", 5),
                                        e.action_size)
                rows.append(row("env_step_c_mujoco_rollout", env=label, batch=16,
                                integrator=rows[-1]["integrator"],  # the same model's XML
                                solver_iterations=int(
                                    mujoco.MjModel.from_xml_string(xml).opt.iterations),
                                threads=1, steps_per_s=round(c_sps, 1)))
                emit(rows[-1:], a.out)


if __name__ == "__main__":
    main()
