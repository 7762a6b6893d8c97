"""MJX Reacher3D-wall: a 7-DoF PR2-like arm that must lift its fingers over a wall.

From the released `reacher3d.xml` (beag_official_code.md Section 2.4): timestep 0.01, frame skip
2, no gravity, RK4, 20 solver iterations; joint armature 0.04; the joint chain, ranges and
dampings below; only the four finger capsules collide (with the wall); 7 motors in [-20, 20];
wall box centre (0, 0.2, -0.45), half-sizes (1, 0.1, 0.55); target slides set to (0, 0.4, 0);
deterministic reset; 100-step episodes; 17-D observation qpos[:10] ++ qvel[:7] (the 3 target
coordinates included, as released); phi(s) = the point 0.16828 beyond the wrist, computed by
`achieved_goal` with the same forward kinematics MuJoCo uses (tested against `site_xpos`).

Departure: the link geoms other than the chain lengths and radii given in the reference are
simple capsules, so link masses (inertia from geometry, density 1000) are approximations.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.physics import MujocoGoalEnv

SHOULDER = (0.0, -0.188, 0.0)
UPPER_ARM, FOREARM, HAND = 0.4, 0.321, 0.16828
GOAL = (0.0, 0.4, 0.0)
WALL_CENTRE, WALL_HALF = (0.0, 0.2, -0.45), (1.0, 0.1, 0.55)

REACHER_XML = f"""<mujoco model="reacher3d_wall">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="RK4"/>
  <default>
    <joint armature="0.04" damping="1" limited="true"/>
    <geom friction=".5 .1 .1" margin="0.002" condim="1" contype="0" conaffinity="0"
          density="1000"/>
  </default>
  <worldbody>
    <geom name="wall" type="box" pos="{WALL_CENTRE[0]} {WALL_CENTRE[1]} {WALL_CENTRE[2]}"
          size="{WALL_HALF[0]} {WALL_HALF[1]} {WALL_HALF[2]}" contype="1" conaffinity="31"
          friction="2 0.1 0.002" condim="3" rgba="0.5 0.5 0.5 0.6"/>
    <body name="r_shoulder_pan_link" pos="{SHOULDER[0]} {SHOULDER[1]} {SHOULDER[2]}">
      <geom name="sp" type="capsule" fromto="0 0 -0.1 0 0 0.1" size="0.1"/>
      <joint name="r_shoulder_pan_joint" type="hinge" axis="0 0 1" range="-2.2854 1.714602"
             damping="10"/>
      <body name="r_shoulder_lift_link" pos="0.1 0 0">
        <geom name="sl" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>
        <joint name="r_shoulder_lift_joint" type="hinge" axis="0 1 0" range="-0.5236 1.3963"
               damping="10"/>
        <body name="r_upper_arm_roll_link" pos="0 0 0">
          <geom name="uar" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
          <joint name="r_upper_arm_roll_joint" type="hinge" axis="1 0 0" range="-3.9 0.8"
                 damping="0.1"/>
          <geom name="ua" type="capsule" fromto="0 0 0 {UPPER_ARM} 0 0" size="0.06"/>
          <body name="r_elbow_flex_link" pos="{UPPER_ARM} 0 0">
            <geom name="ef" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.06"/>
            <joint name="r_elbow_flex_joint" type="hinge" axis="0 1 0" range="-2.3213 0"
                   damping="1"/>
            <body name="r_forearm_roll_link" pos="0 0 0">
              <joint name="r_forearm_roll_joint" type="hinge" axis="1 0 0" limited="false"
                     damping="0.1"/>
              <geom name="fa" type="capsule" fromto="0 0 0 {FOREARM} 0 0" size="0.05"/>
              <body name="r_wrist_flex_link" pos="{FOREARM} 0 0">
                <geom name="wf" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>
                <joint name="r_wrist_flex_joint" type="hinge" axis="0 1 0" range="-2.094 0"
                       damping="0.1"/>
                <body name="r_wrist_roll_link" pos="0 0 0">
                  <joint name="r_wrist_roll_joint" type="hinge" axis="1 0 0" limited="false"
                         damping="0.1"/>
                  <geom name="palm" type="capsule" fromto="0 -0.03 0 0 0.03 0" size="0.02"/>
                  <site name="ee" pos="{HAND} 0 0" size="0.01"/>
                  <body name="l_finger" pos="0.07691 0.03 0">
                    <geom name="lf1" type="capsule" fromto="0 0 0 0.09137 0 0" size="0.01"
                          contype="1" conaffinity="8" condim="3"/>
                    <geom name="lf2" type="capsule" fromto="0.09137 0 0 0.09137 -0.02 0"
                          size="0.01" contype="1" conaffinity="8" condim="3"/>
                  </body>
                  <body name="r_finger" pos="0.07691 -0.03 0">
                    <geom name="rf1" type="capsule" fromto="0 0 0 0.09137 0 0" size="0.01"
                          contype="1" conaffinity="16" condim="3"/>
                    <geom name="rf2" type="capsule" fromto="0.09137 0 0 0.09137 0.02 0"
                          size="0.01" contype="1" conaffinity="16" condim="3"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="target" pos="0 0.25 0">
      <joint name="target_x" type="slide" axis="1 0 0" limited="false" damping="0"/>
      <joint name="target_y" type="slide" axis="0 1 0" limited="false" damping="0" ref="0.25"/>
      <joint name="target_z" type="slide" axis="0 0 1" limited="false" damping="0"/>
      <geom name="target" type="sphere" size="0.035" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="r_shoulder_pan_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_shoulder_lift_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_upper_arm_roll_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_elbow_flex_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_forearm_roll_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_wrist_flex_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
    <motor joint="r_wrist_roll_joint" ctrlrange="-20 20" ctrllimited="true" gear="1"/>
  </actuator>
</mujoco>
"""


def _rot(axis: str, q: jax.Array) -> jax.Array:
    c, s = jnp.cos(q), jnp.sin(q)
    o, z = jnp.ones_like(q), jnp.zeros_like(q)
    rows = {
        "x": [[o, z, z], [z, c, -s], [z, s, c]],
        "y": [[c, z, s], [z, o, z], [-s, z, c]],
        "z": [[c, -s, z], [s, c, z], [z, z, o]],
    }[axis]
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def end_effector(q: jax.Array) -> jax.Array:
    """Forward kinematics of the arm: (..., 7) joint angles -> (..., 3) phi(s)."""
    chain = (("z", 0.1), ("y", 0.0), ("x", UPPER_ARM), ("y", 0.0), ("x", FOREARM), ("y", 0.0),
             ("x", HAND))
    p = jnp.broadcast_to(jnp.asarray(SHOULDER, q.dtype), q.shape[:-1] + (3,))
    r = jnp.broadcast_to(jnp.eye(3, dtype=q.dtype), q.shape[:-1] + (3, 3))
    for i, (axis, length) in enumerate(chain):
        r = r @ _rot(axis, q[..., i])
        p = p + length * r[..., :, 0]
    return p


class Reacher3DWall(MujocoGoalEnv):
    goal_is_obs_prefix = False
    def __init__(self, goal_setting: str = "fixed", max_episode_steps: int = 100,
                 frame_skip: int = 2, integrator: str = "RK4", physics: str = "mjx",
                 physics_threads: int | None = None):
        self._check_goal_setting(goal_setting)
        self._check_integrator(integrator)
        if max_episode_steps < 1 or frame_skip < 1:
            raise ValueError(
                f"max_episode_steps={max_episode_steps}, frame_skip={frame_skip}; both >= 1"
            )
        self.name = "reacher3d-wall"
        self.goal_setting = goal_setting
        self.eval_goals = np.asarray([GOAL], np.float32)
        self.max_episode_steps = int(max_episode_steps)
        self.goal_size = 3
        self.goal_low = np.full(3, -1.0, np.float32)
        self.goal_high = np.full(3, 1.0, np.float32)
        self.reward_threshold = 0.25
        self.eval_success_threshold = 0.25
        self._init_physics(REACHER_XML.replace('integrator="RK4"', f'integrator="{integrator}"'),
                           frame_skip, physics, physics_threads=physics_threads)

    @property
    def observation_size(self) -> int:
        return 17

    @property
    def action_size(self) -> int:
        return 7

    @property
    def action_max(self) -> float:
        return 20.0

    def achieved_goal(self, obs):
        return end_effector(obs[..., :7])

    def free_space(self, points):
        """Outside the wall and within the arm's reach (a 0.99 ball around the shoulder lift
        joint, a conservative bound on the workspace)."""
        c = jnp.asarray(WALL_CENTRE)
        h = jnp.asarray(WALL_HALF)
        in_wall = jnp.all(jnp.abs(points - c) < h, axis=-1)
        reach = jnp.linalg.norm(points - jnp.asarray((0.1, SHOULDER[1], 0.0)), axis=-1)
        return ~in_wall & (reach <= UPPER_ARM + FOREARM + HAND)

    def reset_with_goal(self, key, goal):
        del key  # the released reset is deterministic
        m = self.mjx_model
        goal = jnp.asarray(goal, jnp.float32)
        qpos = jnp.zeros(m.nq).at[7:10].set(goal)
        data = self._initial_data(qpos, jnp.zeros(m.nv))
        return self._new_state(data, self._obs(data), goal)

    def _obs(self, data):
        return jnp.concatenate([data.qpos[:10], data.qvel[:7]])

    def step(self, state, action):
        data = self._advance(state.pipeline_state, jnp.clip(action, -20.0, 20.0))
        return self._finish_step(state, data, self._obs(data))
