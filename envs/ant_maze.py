"""MJX AntMaze family: the rllab/HIRO ant of the released code in 8-unit-cell mazes.

Fidelity (beag_official_code.md Section 2.1): timestep 0.02, RK4, frame skip 5, 8 motors in
[-30, 30] with gear 1, joint armature 1 / damping 1, geom friction (1, 0.5, 0.5), torso at
z = 0.75 with every hinge at 0 (qpos0, outside the ankle limits, as released), reset noise
U(-0.1, 0.1) on all 15 qpos entries (quaternion not renormalised) and N(0, 0.1^2) on qvel.
Observation = qpos[:15] ++ qvel[:14] (29-D), phi(s) = torso (x, y).

Departures, for speed under MJX (which computes every admitted collision pair each substep):
- Walls are one 8x8x4 box per wall cell, and only cells touching a free cell are simulated.
- Only the torso sphere and the four lower-leg capsules collide with walls (every ant geom still
  collides with the floor). Thighs and hip capsules may graze a wall; the torso never enters one
  (tests/test_envs.py shoots the ant at the walls and checks it, against C MuJoCo too).
- MJX keeps the `max_geom_pairs` nearest wall pairs per geom-type pair (bounding spheres; per-cell
  boxes keep that ranking sound). The numeric is written first in <custom>, where MJX 3.17
  reads it (mjx_notes.md trap 2), and `collision_summary()` reports what MJX actually uses.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs.base import check_max_geom_pairs
from envs.layouts import LAYOUTS, Layout
from envs.physics import MujocoGoalEnv

# Leg geometry (rllab ant.xml): per leg the hip offset direction, hip/ankle joint axes, ranges.
_LEGS = (
    ("front_left_leg", 1, (1, 1), "-1 1 0", "30 70"),
    ("front_right_leg", 2, (-1, 1), "1 1 0", "-70 -30"),
    ("back_leg", 3, (-1, -1), "-1 1 0", "-70 -30"),
    ("right_back_leg", 4, (1, -1), "1 1 0", "30 70"),
)
_ACTUATED = ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")

WALL_CONTYPE = 2  # bit shared by walls (conaffinity) and the geoms allowed to touch them


def _leg_xml(name, i, sign, ankle_axis, ankle_range, wall_bits):
    sx, sy = sign
    a = f"{0.2 * sx:.1f} {0.2 * sy:.1f} 0.0"
    s = f"{0.4 * sx:.1f} {0.4 * sy:.1f} 0.0"
    return f"""
      <body name="{name}" pos="0 0 0">
        <geom fromto="0.0 0.0 0.0 {a}" name="aux_{i}_geom" size="0.08" type="capsule"/>
        <body name="aux_{i}" pos="{a}">
          <joint axis="0 0 1" name="hip_{i}" pos="0.0 0.0 0.0" range="-30 30" type="hinge"/>
          <geom fromto="0.0 0.0 0.0 {a}" name="leg_{i}_geom" size="0.08" type="capsule"/>
          <body pos="{a}">
            <joint axis="{ankle_axis}" name="ankle_{i}" pos="0.0 0.0 0.0" range="{ankle_range}"
                   type="hinge"/>
            <geom contype="{1 | wall_bits}" fromto="0.0 0.0 0.0 {s}" name="ankle_{i}_geom"
                  size="0.08" type="capsule"/>
          </body>
        </body>
      </body>"""


def ant_maze_xml(
    walls: np.ndarray,
    wall_height: float = 4.0,
    max_geom_pairs: int | None = 8,
    integrator: str = "RK4",
    wall_friction: str = "1 0.5 0.5",
    solver_iterations: int = 4,
    ls_iterations: int = 8,
    wall_bodies: bool = False,
) -> str:
    """The ant plus one box per wall rectangle (x_min, x_max, y_min, y_max).

    wall_bodies: put each box in a static body of its own instead of in the world body. The
    walls and the physics are the same (16 ants shot at the walls, 1,162 wall contacts: the
    two models' states agree to 2.4e-9 after 150 env steps, the contacts' order aside); what
    changes is C MuJoCo's collision cost. Its broadphase prunes by body bounding boxes and
    then tests every geom of a body pair, so with the walls in the world body every wall is
    tested against every ant body each substep, and with a body each only walls near the ant
    are. AntMaze-U, 64 envs, one thread: 1.2x over the ant without walls instead of 1.3-1.6x.
    MJX pairs geoms, not bodies, so its model keeps them in the world (bodies would only add
    kinematics work).
    """
    check_max_geom_pairs(max_geom_pairs)
    custom = ""
    if max_geom_pairs is not None:
        # MJX 3.17 reads these from the first numerics of <custom>: keep them first.
        custom = f"""
  <custom>
    <numeric data="{int(max_geom_pairs)}" name="max_geom_pairs"/>
  </custom>"""
    bits = WALL_CONTYPE if len(walls) else 0
    legs = "".join(_leg_xml(*leg, bits) for leg in _LEGS)
    def box(k, x0, x1, y0, y1):
        pos = f"{(x0 + x1) / 2} {(y0 + y1) / 2} {wall_height / 2}"
        geom_pos = "" if wall_bodies else f'pos="{pos}" '
        geom = (f'<geom name="wall_{k}" type="box" {geom_pos}'
                f'size="{(x1 - x0) / 2} {(y1 - y0) / 2} {wall_height / 2}" contype="0" '
                f'conaffinity="{WALL_CONTYPE}" friction="{wall_friction}" rgba="0.4 0.4 0.4 1"/>')
        return f'<body name="wall_{k}_body" pos="{pos}">{geom}</body>' if wall_bodies else geom

    boxes = "".join(f"\n    {box(k, *w)}"
                    for k, w in enumerate(np.asarray(walls).reshape(-1, 4)))
    motors = "".join(
        f'\n    <motor ctrllimited="true" ctrlrange="-30.0 30.0" joint="{j}" gear="1"/>'
        for j in _ACTUATED
    )
    return f"""<mujoco model="ant_maze">{custom}
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option integrator="{integrator}" timestep="0.02" iterations="{solver_iterations}"
          ls_iterations="{ls_iterations}"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01"
          rgba="0.8 0.6 0.4 1" solimp=".8 .8 .01" solref=".02 1"/>
  </default>
  <worldbody>
    <geom conaffinity="1" condim="3" name="floor" pos="0 0 0" size="40 40 40" type="plane"
          rgba="0.9 0.9 0.9 1"/>{boxes}
    <body name="torso" pos="0 0 0.75">
      <geom contype="{1 | bits}" name="torso_geom" pos="0 0 0" size="0.25" type="sphere"/>
      <joint armature="0" damping="0" limited="false" margin="0.01" name="root" pos="0 0 0"
             type="free"/>{legs}
    </body>
  </worldbody>
  <actuator>{motors}
  </actuator>
</mujoco>
"""


# The solver budget of the C backend's ant model (why: AntMaze.__init__).
C_SOLVER = {"solver_iterations": 100, "ls_iterations": 50}

# (layout, eval goals, episode length) per registered maze; see envs/__init__.py for the names.
ANT_MAZES = {
    "u": ((0.0, 16.0),),
    "bottleneck": ((0.0, 16.0),),
    "s": ((32.0, 32.0),),
    "pi": ((16.0, 0.0),),
    "complex": ((40.0, 8.0), (16.0, 48.0), (40.0, 48.0), (16.0, 32.0)),
}


class AntMaze(MujocoGoalEnv):
    """The ant in one of `envs.layouts.LAYOUTS`, stepped by MJX or C MuJoCo (`physics`)."""

    def __init__(
        self,
        layout: str = "u",
        goal_setting: str = "fixed",
        eval_goals=None,
        max_episode_steps: int = 600,
        frame_skip: int = 5,
        integrator: str = "RK4",
        max_geom_pairs: int | None = 8,
        reset_noise: float = 0.1,
        exact_start: bool = False,
        walls: bool = True,
        name: str | None = None,
        physics: str = "mjx",
        physics_threads: int | None = None,
    ):
        """`walls=False` keeps the layout's goal box, start and goals but builds no wall geoms:
        the same ant on an open floor, the baseline of "walls cost at most 1.3x".
        `physics`: 'mjx' or 'mujoco' (C MuJoCo through a callback, faster on CPU:
        envs/mujoco_c.py); `physics_threads`: C MuJoCo's thread pool (None = every core)."""
        self._check_goal_setting(goal_setting)
        if layout not in LAYOUTS:
            raise ValueError(f"layout={layout!r}; allowed: {', '.join(sorted(LAYOUTS))}")
        self._check_integrator(integrator)
        if frame_skip < 1 or max_episode_steps < 1:
            raise ValueError(
                f"frame_skip={frame_skip}, max_episode_steps={max_episode_steps}; both must be >= 1"
            )
        self.layout: Layout = LAYOUTS[layout]
        self.name = (name or f"antmaze-{layout}") + ("" if walls else "-no-walls")
        if not walls:
            self.layout = dataclasses.replace(self.layout, name=f"{layout}-no-walls", walls=())
        self.goal_setting = goal_setting
        goals = ANT_MAZES[layout] if eval_goals is None else eval_goals
        self.eval_goals = np.asarray(goals, np.float32).reshape(-1, 2)
        if not np.all(self.layout.free_space(self.eval_goals)):
            raise ValueError(f"eval_goals={goals} include a point inside a wall of {layout!r}")
        self.max_episode_steps = int(max_episode_steps)
        self.goal_size = 2
        self.goal_low = np.asarray(self.layout.goal_low, np.float32)
        self.goal_high = np.asarray(self.layout.goal_high, np.float32)
        self.reward_threshold = 0.5
        self.eval_success_threshold = 5.0
        self.reset_noise = reset_noise
        self.exact_start = exact_start  # Bottleneck writes the start xy after the noise
        wall_friction = "2 0.1 0.002" if layout == "bottleneck" else "1 0.5 0.5"
        def xml(**solver):
            return ant_maze_xml(self.layout.walls_array, max_geom_pairs=max_geom_pairs,
                                integrator=integrator, wall_friction=wall_friction, **solver)

        # C MuJoCo stops at its tolerance, so it keeps the released (default) solver budget at
        # no measurable cost; with MJX's 4 iterations and a cold start each env step the torso
        # drifts 0.1 from a warm-started mj_step loop in 10 steps, with 100 it stays within 2e-7.
        self._init_physics(xml(), frame_skip, physics,
                           c_xml=xml(**C_SOLVER, wall_bodies=True),
                           physics_threads=physics_threads)

    @property
    def observation_size(self) -> int:
        return 29

    @property
    def action_size(self) -> int:
        return 8

    @property
    def action_max(self) -> float:
        return 30.0

    def physics_settings(self) -> dict:
        return {**super().physics_settings(),
                "max_geom_pairs": _read_numeric(self.mj_model, "max_geom_pairs")}

    def collision_summary(self) -> dict:
        """What MJX will compute each substep: admitted pairs and contacts actually allocated."""
        d = mjx.make_data(self.mjx_model)
        return {
            "walls": int(len(self.layout.walls)),
            "contacts_allocated": int(d._impl.contact.dist.shape[0])
            if hasattr(d, "_impl")
            else int(d.contact.dist.shape[0]),
            "max_geom_pairs_read": _read_numeric(self.mj_model, "max_geom_pairs"),
        }

    def achieved_goal(self, obs):
        return obs[..., :2]

    def free_space(self, points, margin: float = 0.0):
        return self.layout.free_space(points, margin=margin, xp=jnp)

    def upright(self, obs):
        """The torso's z axis points up (tilted under 90 degrees). As released, an ant that
        flips over is not reset: it cannot walk, and each waypoint it chases for the rest of
        its episode times out. The quaternion (qpos 3:7, w x y z) is not unit after a reset's
        noise, so the sign of the rotated z axis' height, w^2 - x^2 - y^2 + z^2, decides."""
        w, x, y, z = (obs[..., 3 + i] for i in range(4))
        return w * w - x * x - y * y + z * z > 0

    def _obs(self, data) -> jax.Array:
        return jnp.concatenate([data.qpos[:15], data.qvel[:14]])

    def reset_with_goal(self, key, goal):
        key_q, key_v = jax.random.split(key)
        m = self.mjx_model
        qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32) + jax.random.uniform(
            key_q, (m.nq,), minval=-self.reset_noise, maxval=self.reset_noise
        )
        if self.exact_start:
            qpos = qpos.at[:2].set(jnp.asarray(self.layout.start))
        qvel = self.reset_noise * jax.random.normal(key_v, (m.nv,))
        data = self._initial_data(qpos, qvel)
        return self._new_state(data, self._obs(data), jnp.asarray(goal, jnp.float32))

    def step(self, state, action):
        data = self._advance(state.pipeline_state, jnp.clip(action, -30.0, 30.0))
        return self._finish_step(state, data, self._obs(data))


def _read_numeric(model: mujoco.MjModel, name: str) -> int | None:
    for i in range(model.nnumeric):
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i) == name:
            adr = model.numeric_adr[i]
            return int(model.numeric_data[adr])
    return None
