"""Where an MJX env step's time goes: each stage of MuJoCo's forward dynamics timed alone,
vmapped over a batch of mid-rollout states (compile apart), beside one whole forward pass, one
substep and one env step.

Issue 2 asks, where the faithful RK4 ant is far from its GPU target, for the split between
collision, constraint solver and integrator. An env step is `frame_skip` substeps; an RK4
substep is four forward passes (envs/physics.py) plus the position integration, an Euler
substep one. A forward pass is, in MJX 3.17's order (mujoco.mjx._src.forward):

- `smooth`: kinematics, com, crb, mass-matrix factor (the position stage without collision);
- `collision`: collision_driver.collision (broadphase culling to max_geom_pairs, narrowphase);
- `constraint`: constraint.make_constraint (contact and limit rows: Jacobians, impedance);
- `velocity`: com velocity, passive forces, rne (the velocity stage);
- `actuation+acceleration`: actuator forces, unconstrained qacc;
- `solver`: solver.solve (the Newton/CG iterations on the constraint rows).

Each stage gets the state the stages before it produced (the same batch), so its inputs are
real. The stage functions are MJX internals, pinned with mujoco-mjx in pyproject.toml. Each
stage runs as a program of its own, so the stages' sum (`stages_sum_ms`) exceeds one whole
forward pass (`forward_ms`, also in the row): a stage alone reads and writes the whole
`mjx.Data`, and XLA cannot fuse across programs (on this project's CPU, 16 ants: 12.8 against
6.1 ms). Read the `share_*` columns as each stage's part of that sum: which stages dominate,
not the milliseconds they take inside a forward pass. Rows: `physics_parts`, one per env and
batch.

    python benchmarks/bench_physics_parts.py --envs antmaze-u --batches 64 --out rows.jsonl
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
from benchmarks.common import emit, random_rollout, row, timed  # noqa: E402


def stages(m):
    """(name, fn(d) -> d) in forward's order; running them in turn is one forward pass."""
    from mujoco.mjx._src import collision_driver, constraint, forward, sensor, smooth, solver

    def smooth_part(d):
        for f in (smooth.kinematics, smooth.com_pos, smooth.camlight, smooth.tendon, smooth.crb,
                  smooth.tendon_armature, smooth.factor_m):
            d = f(m, d)
        return d

    def constraint_part(d):
        return smooth.transmission(m, constraint.make_constraint(m, d))

    def velocity_part(d):
        return sensor.sensor_vel(m, forward.fwd_velocity(m, sensor.sensor_pos(m, d)))

    def acceleration_part(d):
        return forward.fwd_acceleration(m, forward.fwd_actuation(m, d))

    def solver_part(d):
        if d._impl.efc_J.size == 0:  # no constraint rows: forward skips the solver
            return d.replace(qacc=d.qacc_smooth)
        return sensor.sensor_acc(m, solver.solve(m, d))

    return [("smooth", smooth_part), ("collision", lambda d: collision_driver.collision(m, d)),
            ("constraint", constraint_part), ("velocity", velocity_part),
            ("actuation+acceleration", acceleration_part), ("solver", solver_part)]


def mid_rollout_batch(env, batch: int, steps: int):
    """`batch` env states after `steps` random-action env steps from resets: contacts with
    the floor (and walls) as a rollout has them."""
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch))
    return random_rollout(env, batch, steps)(state, jax.random.key(1))


def bench(env, batch: int, warm_steps: int, repeats: int) -> dict:
    from mujoco import mjx

    m = env.mjx_model
    state = mid_rollout_batch(env, batch, warm_steps)
    d = state.pipeline_state
    out, total = {}, 0.0
    for name, fn in stages(m):
        f = jax.jit(jax.vmap(fn))
        first, run, d_next = timed(f, d, repeats=repeats)
        out[f"{name}_ms"] = round(run * 1e3, 3)
        out[f"{name}_jit_s"] = round(first - run, 2)
        total += run
        d = d_next
    _, fwd, _ = timed(jax.jit(jax.vmap(lambda x: mjx.forward(m, x))), state.pipeline_state,
                      repeats=repeats)
    _, sub, _ = timed(jax.jit(jax.vmap(env.physics_step)), state.pipeline_state,
                      repeats=repeats)
    action = jnp.zeros((batch, env.action_size))
    _, step, _ = timed(jax.jit(jax.vmap(env.step)), state, action, repeats=repeats)
    out.update({
        "stages_sum_ms": round(total * 1e3, 3), "forward_ms": round(fwd * 1e3, 3),
        "substep_ms": round(sub * 1e3, 3), "env_step_ms": round(step * 1e3, 3),
        "frame_skip": env.frame_skip,
        "contacts_allocated": int(state.pipeline_state._impl.contact.dist.shape[-1]),
        "efc_rows": int(state.pipeline_state._impl.efc_J.shape[-2]),
    })
    out.update({f"share_{k[:-3]}": round(v / (total * 1e3), 3) for k, v in list(out.items())
                if k.endswith("_ms") and not k.startswith(("stages", "forward", "substep",
                                                           "env_step"))})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--envs", nargs="+", default=["antmaze-u"],
                    help="MJX envs (`envs.list_envs()`; not point-maze-u), or antmaze-u-no-walls")
    ap.add_argument("--batches", nargs="+", type=int, default=[64])
    ap.add_argument("--warm-steps", type=int, default=20,
                    help="random-action env steps before timing, so that contacts exist")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--integrator", default=None, help="the env's integrator (None: its own)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    for b in a.batches:
        if b < 1:
            ap.error(f"--batches {b}: must be >= 1")
    made = []
    for name in a.envs:  # refuse a bad name before compiling anything
        kw = {} if a.integrator is None else {"integrator": a.integrator}
        if name == "antmaze-u-no-walls":
            env = envs.make("antmaze-u", walls=False, **kw)
        else:
            env = envs.make(name, **kw)
        if not hasattr(env, "mjx_model") or getattr(env, "physics", "mjx") != "mjx":
            ap.error(f"--envs {name}: not an MJX env (its physics has no MJX stages)")
        made.append((name, env))
    for name, env in made:
        for b in a.batches:
            parts = bench(env, b, a.warm_steps, a.repeats)
            emit([row("physics_parts", env=name, batch=b,
                      integrator=a.integrator or "env default", **parts)], a.out)


if __name__ == "__main__":
    main()
