"""BEAG with a perfect distance: the maze's true route length in place of the critic's d~.

Eq. 4 prices the grid's edges with the learned critic, so early on the planner routes by a
poor distance. This trains the same preset with `oracle.make_geodesic_distance` swapped in
(`make_train`'s `make_distance_fn`), to separate what the planner does from the critic's
errors; compare the run with the critic run of the same preset and seeds.

    python experiments/geodesic_distance.py --env point-maze-u --seeds 3 \
        --out results/point_maze_u_geodesic
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from beag_jax.config import get_preset  # noqa: E402
from beag_jax.oracle import make_geodesic_distance  # noqa: E402
from beag_jax.run import make_env, train_run  # noqa: E402


class GeodesicDistance:
    """make_distance_fn for train_run: the same geodesic table whatever the agent's state."""

    def __init__(self, layout, resolution: float):
        self.distance = make_geodesic_distance(layout, resolution)

    def __call__(self, agent_state, graph, node_obs):
        return self.distance


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="point-maze-u")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--resolution", type=float, default=1.0, help="geodesic lattice spacing")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    import envs

    cfg = get_preset(a.preset, a.env, envs.make(a.env))
    env = make_env(cfg)
    if not hasattr(env, "layout") or env.goal_size != 2:
        raise SystemExit(f"--env {a.env}: the geodesic needs a 2-D maze layout")
    res = train_run(cfg, a.out, a.seeds, make_distance_fn=GeodesicDistance(env.layout,
                                                                           a.resolution))
    last = [r for r in res.rows if r["epoch"] == res.epochs_done]
    print(f"eval success {sum(r['eval/success'] for r in last) / len(last):.2f} over "
          f"{len(last)} seeds, wall {res.wall_s:.0f} s")
    from beag_jax.plots import plot_run

    print("plots:", ", ".join(plot_run(a.out, env.layout.walls_array)))


if __name__ == "__main__":
    main()
