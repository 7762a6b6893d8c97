"""The MJX environments' physics step: MuJoCo's RK4 with all four stages in one rolled loop.

`mjx.step` with RK4 (MJX 3.17) runs `mjx.forward` once and then its three remaining stages
unrolled, so XLA compiles four copies of forward dynamics per substep. `make_physics_step`
evaluates the same four stages as iterations of one `lax.scan`, so it compiles one copy. The
method is MuJoCo's mj_RungeKutta: the classic 4-stage tableau, each stage's state built from
the start state and the previous stage's slopes, positions integrated on the joint manifold
(quaternions of free and ball joints rotated by the angular velocity, then normalised), and
the next step's solver warm start taken from the last stage. tests/test_envs.py checks it
against `mjx.step` and C MuJoCo. Like C MuJoCo's mj_step, and unlike `mjx.step` (whose first
forward pass writes a normalised quaternion back into qpos), it integrates from qpos as given:
the ant's reset noise leaves its quaternion off unit length, as in the released code, and the
first step's integration normalises it.

Measured on this project's CPU (2 cores) against `mjx.step`, a 50-step rollout of 16 vmapped
envs: compile 38.8 -> 13.0 s (AntMaze-U), 52.4 -> 17.1 s (Reacher3D-wall); speed the same or
better: 219.7 -> 221.7 (ant) and 622.1 -> 631.5 (reacher) env steps/s at batch 64, 131.8 ->
145.7 and 396.9 -> 530.6 at batch 1. After 1 env step the two agree to 5e-7 in qpos/qvel
(float rounding), as close as float32 allows. Not yet measured on a GPU.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs.base import INTEGRATORS, GoalEnv, batched_like

# Butcher tableau of classic RK4. Stage i is evaluated at the start state advanced by
# A[i] times stage i-1's slopes, at time t0 + C[i] dt; the step sums the slopes with weights B.
_A = np.array([0.0, 0.5, 0.5, 1.0])
_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


def make_physics_step(mj_model: mujoco.MjModel, mjx_model) -> Callable[[mjx.Data], mjx.Data]:
    """One substep `data -> data` for the model's integrator: `mjx.step` unless it is RK4."""
    if mj_model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        return lambda d: mjx.step(mjx_model, d)
    if mj_model.na:
        raise ValueError(f"make_physics_step: RK4 for a model with activation states "
                         f"(na={mj_model.na}) is not implemented; use mjx.step")
    integrate = make_integrate_pos(mj_model)
    dt = float(mj_model.opt.timestep)
    # Row i: this stage's weight B[i], then how the next stage's state is built (A, C).
    tableau = jnp.asarray(np.stack([_B, np.append(_A[1:], 0.0), np.append(_A[1:], 1.0)], 1),
                          jnp.float32)

    def step(d: mjx.Data) -> mjx.Data:
        q0, v0, t0 = d.qpos, d.qvel, d.time

        def stage(carry, row):
            vel_sum, acc_sum, d = carry
            b, a_next, c_next = row
            d = mjx.forward(mjx_model, d)  # this stage's slopes: d.qvel and d.qacc
            vel_sum = vel_sum + b * d.qvel
            acc_sum = acc_sum + b * d.qacc
            nxt = d.replace(qpos=integrate(q0, a_next * d.qvel, dt),
                            qvel=v0 + (a_next * d.qacc) * dt, time=t0 + c_next * dt)
            return (vel_sum, acc_sum, nxt), None

        zero = jnp.zeros_like(v0)
        (vel_sum, acc_sum, d), _ = jax.lax.scan(stage, batched_like((zero, zero, d), v0), tableau)
        # `d` carries the last stage's forward quantities (qacc included): the warm start.
        return d.replace(qpos=integrate(q0, vel_sum, dt), qvel=v0 + acc_sum * dt,
                         time=t0 + dt, qacc_warmstart=d.qacc)

    return step


def make_integrate_pos(mj_model: mujoco.MjModel) -> Callable:
    """`integrate(qpos, qvel, dt)`: positions advanced by velocities for `dt` on the joints'
    manifold (MuJoCo's mj_integratePos): linear for slide and hinge joints and a free joint's
    position, a quaternion rotated by the angular velocity (in the joint's local frame) for
    free and ball joints."""
    lin_q, lin_v, quat_q, quat_v = [], [], [], []
    for j in range(mj_model.njnt):
        qa, va, kind = mj_model.jnt_qposadr[j], mj_model.jnt_dofadr[j], mj_model.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            lin_q += range(qa, qa + 3)
            lin_v += range(va, va + 3)
            quat_q.append(range(qa + 3, qa + 7))
            quat_v.append(range(va + 3, va + 6))
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            quat_q.append(range(qa, qa + 4))
            quat_v.append(range(va, va + 3))
        else:  # hinge, slide
            lin_q.append(qa)
            lin_v.append(va)
    lin_q, lin_v = np.asarray(lin_q, int), np.asarray(lin_v, int)
    quat_q = np.asarray(quat_q, int).reshape(-1, 4)
    quat_v = np.asarray(quat_v, int).reshape(-1, 3)

    def integrate(qpos: jax.Array, qvel: jax.Array, dt: float) -> jax.Array:
        qpos = qpos.at[lin_q].set(qpos[lin_q] + dt * qvel[lin_v])
        if len(quat_q):
            qpos = qpos.at[quat_q].set(
                jax.vmap(_quat_integrate, (0, 0, None))(qpos[quat_q], qvel[quat_v], dt))
        return qpos

    return integrate


def _quat_integrate(q: jax.Array, omega: jax.Array, dt: float) -> jax.Array:
    """q rotated by the local angular velocity omega for dt, renormalised."""
    speed = jnp.linalg.norm(omega)
    axis = omega / (speed + 1e-6 * (speed == 0.0))
    half = 0.5 * dt * speed
    r = jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * axis])
    w1, x1, y1, z1 = q
    w2, x2, y2, z2 = r
    out = jnp.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])
    norm = jnp.linalg.norm(out)
    return out / (norm + 1e-6 * (norm == 0.0))


PHYSICS = ("mjx", "mujoco")
"""Physics backends of the MuJoCo environments: MJX (default; any device) and C MuJoCo through
a JAX callback (`envs/mujoco_c.py`; faster on CPU)."""


def check_physics_threads(physics: str, physics_threads: int | None) -> None:
    """physics_threads sizes C MuJoCo's pool: None or >= 1, and only with physics='mujoco'."""
    if physics_threads is None:
        return
    if isinstance(physics_threads, bool) or not isinstance(physics_threads, int) or (
            physics_threads < 1):
        raise ValueError(f"physics_threads={physics_threads!r}; must be an int >= 1 or None "
                         "(every core)")
    if physics != "mujoco":
        raise ValueError(f"physics_threads={physics_threads} sizes C MuJoCo's thread pool; "
                         f"it needs physics='mujoco', got physics={physics!r}")


class MujocoGoalEnv(GoalEnv):
    """A GoalEnv whose robot is one MuJoCo model, stepped by the chosen backend."""

    frame_skip: int
    physics: str

    def _init_physics(self, xml: str, frame_skip: int, physics: str,
                      c_xml: str | None = None, physics_threads: int | None = None) -> None:
        """c_xml: the model C MuJoCo steps, if not `xml` (the ant's MJX XML caps the solver at
        4 iterations; C MuJoCo gets the released default budget). physics_threads: C MuJoCo's
        thread pool (None = every core; give each process its share when several run)."""
        if physics not in PHYSICS:
            raise ValueError(f"physics={physics!r}; allowed: {', '.join(PHYSICS)}")
        check_physics_threads(physics, physics_threads)
        self.xml, self.frame_skip, self.physics = xml, int(frame_skip), physics
        self.c_xml = c_xml or xml
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self.mjx_model = mjx.put_model(self.mj_model)
        self.physics_step = make_physics_step(self.mj_model, self.mjx_model)
        self._c_step = None
        if physics == "mujoco":
            from envs.mujoco_c import make_c_step

            c_model = mujoco.MjModel.from_xml_string(self.c_xml)
            self._c_step = make_c_step(c_model, self.frame_skip, nthread=physics_threads)

    def physics_settings(self) -> dict:
        # The integrator as the model has it, not as asked for: the model is what steps.
        mj_name = mujoco.mjtIntegrator(self.mj_model.opt.integrator).name.removeprefix("mjINT_")
        integrator = next((i for i in INTEGRATORS if i.upper() == mj_name), mj_name)
        return {"integrator": integrator, "physics": self.physics}

    @property
    def backend(self) -> str:
        return self.physics

    @property
    def physics_threads(self) -> int | None:
        """Threads C MuJoCo steps a batch on; None under MJX."""
        return None if self._c_step is None else self._c_step.nthread

    def _initial_data(self, qpos: jax.Array, qvel: jax.Array):
        """The pipeline state at a reset: mjx.Data for MJX, (qpos, qvel, ctrl) for C MuJoCo.
        No forward pass: see GoalEnv.reset_with_goal (the step starts with one)."""
        if self._c_step is not None:
            from envs.mujoco_c import MjState

            return MjState(qpos=qpos, qvel=qvel, ctrl=jnp.zeros(self.mj_model.nu, jnp.float32))
        return mjx.make_data(self.mjx_model).replace(qpos=qpos, qvel=qvel)

    def _advance(self, data, ctrl: jax.Array):
        """`frame_skip` substeps with `ctrl` held."""
        if self._c_step is not None:
            qpos, qvel = self._c_step(data.qpos, data.qvel, ctrl)
            return data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        data = batched_like(data.replace(ctrl=ctrl), ctrl)  # (a reset's zeros: batched)
        return jax.lax.fori_loop(0, self.frame_skip, lambda _, d: self.physics_step(d), data)
