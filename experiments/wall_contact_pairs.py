"""How many wall contacts the ant makes at once, against what MJX's `max_geom_pairs` keeps.

    python experiments/wall_contact_pairs.py --out results/wall_contact_pairs

MJX 3.17 keeps, per geom-type pair (the torso sphere against the wall boxes, the four lower-leg
capsules against them), the `max_geom_pairs` nearest candidates each substep; a contact beyond
that count is not simulated. C MuJoCo computes every pair, so counting its wall contacts per
type pair, substep by substep, over ants driven hard into the walls says how often a given
`max_geom_pairs` would drop one; ranking every admitted pair the way MJX does (centre
distance less both bounding radii, `mjx._src.collision_driver`) on C MuJoCo's states says
whether the contacts that exist are among the N that MJX would keep. Two rollouts on the
AntMaze-U model with all pairs (C MuJoCo, no culling), ants from the U-maze's start under
uniform random torques: "shot", the wall test's (tests/test_envs.py: the torso shot at 6
units/s in evenly spread directions), and "pushed", the same with a horizontal force of
`--push` on the torso in that direction all along, as an agent pressing toward a waypoint
behind a wall does, which keeps the ant against the walls. Writes
`contacts.md` (the table the README shows) and `counts.npz` (per substep).
"""

import argparse
import os
import time

import mujoco
import numpy as np

from envs.ant_maze import AntMaze

NS = (1, 2, 4, 5, 6, 8)
FRAME_SKIP = 5


def rollout(model, wall, movers, group_of, ants: int, env_steps: int, push: float):
    """C MuJoCo rollouts of `ants` ants; per substep, the wall contacts of each group (ants,
    substeps, 2) and whether MJX's top-N ranking would drop one of them (len(NS), ants,
    substeps)."""
    rng = np.random.default_rng(0)
    steps = env_steps * FRAME_SKIP
    counts = np.zeros((ants, steps, 2), np.int32)
    dropped = np.zeros((len(NS), ants, steps), bool)
    is_wall = np.zeros(model.ngeom, bool)
    is_wall[wall] = True
    rbound = model.geom_rbound
    torso = model.body("torso").id
    data = mujoco.MjData(model)
    for a, ang in enumerate(np.linspace(0, 2 * np.pi, ants, endpoint=False)):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, model.nq)
        data.qvel[:] = rng.normal(0, 0.1, model.nv)
        data.qvel[:2] = 6 * np.cos(ang), 6 * np.sin(ang)
        data.xfrc_applied[torso, :2] = push * np.cos(ang), push * np.sin(ang)
        for t in range(env_steps):
            data.ctrl[:] = rng.uniform(-30, 30, model.nu)
            for sub in range(FRAME_SKIP):
                mujoco.mj_step(model, data)
                i = t * FRAME_SKIP + sub
                hits = [(int(c.geom2), int(c.geom1)) if is_wall[c.geom1] else
                        (int(c.geom1), int(c.geom2))
                        for c in data.contact[: data.ncon] if is_wall[c.geom1] != is_wall[c.geom2]]
                hits = [(m, w) for m, w in hits if m in group_of]
                for k, gs in enumerate(movers):
                    mine = [(m, w) for m, w in hits if group_of[m] == k]
                    if not mine:
                        continue
                    # MJX's ranking (collision_driver): centre distance less both bounding radii.
                    gap = (np.linalg.norm(data.geom_xpos[gs][:, None] - data.geom_xpos[wall][None],
                                          axis=-1) - rbound[gs][:, None] - rbound[wall][None])
                    rank = np.empty(gap.size, int)
                    rank[np.argsort(gap, axis=None, kind="stable")] = np.arange(gap.size)
                    rank = rank.reshape(gap.shape)
                    worst = max(rank[np.flatnonzero(gs == m)[0], np.flatnonzero(wall == w)[0]]
                                for m, w in mine)
                    counts[a, i, k] = len(mine)
                    for j, n in enumerate(NS):
                        dropped[j, a, i] |= worst >= n
    return counts, dropped


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/wall_contact_pairs")
    ap.add_argument("--ants", type=int, default=64)
    ap.add_argument("--env-steps", type=int, default=400)
    ap.add_argument("--push", type=float, default=5.0, help="force on the torso, 'pushed'")
    args = ap.parse_args()
    if args.ants < 1 or args.env_steps < 1 or not args.push > 0:
        raise SystemExit(f"--ants={args.ants}, --env-steps={args.env_steps}, --push={args.push};"
                         " the first two must be >= 1, the push > 0")
    os.makedirs(args.out, exist_ok=True)
    t0 = time.time()
    model = mujoco.MjModel.from_xml_string(AntMaze("u").xml)
    wall = np.flatnonzero([model.geom(i).name.startswith("wall_") for i in range(model.ngeom)])
    # The geoms admitted against the walls (contype/conaffinity), grouped as MJX groups them:
    # by geom-type pair, here the torso sphere (0) and the lower-leg capsules (1).
    types = (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE)
    movers = [np.flatnonzero([(model.geom_contype[i] & model.geom_conaffinity[wall[0]]) != 0
                              and model.geom_type[i] == t for i in range(model.ngeom)])
              for t in types]
    group_of = {int(g): k for k, gs in enumerate(movers) for g in gs}
    lines = [f"{args.ants} ants x {args.env_steps} env steps per rollout "
             f"({args.ants * args.env_steps * FRAME_SKIP:,} substeps), 'pushed' with "
             f"{args.push:g} on the torso.", "",
             "| rollout | substeps with a wall contact | most torso-wall / lower-leg-wall "
             "contacts at once | max_geom_pairs | substeps where MJX's ranking drops a "
             "contact | of the substeps with a wall contact |", "|---|---|---|---|---|---|"]
    saved = {}
    for scenario, push in (("shot", 0.0), ("pushed", args.push)):
        counts, dropped = rollout(model, wall, movers, group_of, args.ants, args.env_steps, push)
        saved[f"{scenario}_counts"], saved[f"{scenario}_dropped"] = counts, dropped
        flat = counts.reshape(-1, 2)
        touching = flat.sum(1) > 0
        for j, n in enumerate(NS):
            d = dropped[j].reshape(-1)
            lines.append(
                f"| {scenario} | {touching.mean():.1%} | {flat[:, 0].max()} / {flat[:, 1].max()}"
                f" | {n} | {int(d.sum()):,} | {d[touching].mean():.2%} |")
    np.savez_compressed(os.path.join(args.out, "counts.npz"), max_geom_pairs=np.array(NS), **saved)
    lines[0] += f" {time.time() - t0:.0f} s on {os.cpu_count()} CPU cores."
    with open(os.path.join(args.out, "contacts.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
