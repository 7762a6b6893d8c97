"""Figure-2-style pictures of BEAG's planner driven by the oracle agent (no learning).

    python experiments/oracle_figure2.py --out results/oracle

Draws the grid, cut nodes and refinements over the U-maze (delta0 = 4) and the Bottleneck
(delta0 = 8, which needs refinement to pass the 2-unit gap) at a few stages.
"""

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import jax  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from beag_jax import graph as G  # noqa: E402
from beag_jax import oracle as O  # noqa: E402
from beag_jax import planner as P  # noqa: E402
from beag_jax.plots import draw_graph  # noqa: E402
from envs.layouts import LAYOUTS  # noqa: E402


def snap_dict(gs, ep):
    g = jax.tree.map(np.asarray, gs)
    return dict(pos=g.pos, neighbors=g.neighbors, cut=g.cut, successes=g.successes,
                interval=g.interval, num_nodes=g.num_nodes, epoch=ep)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/oracle")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for name, delta0 in (("u", 4.0), ("bottleneck", 8.0)):
        layout = LAYOUTS[name]
        run = O.run_oracle(layout, (0, 0), (0, 16), G.GraphConfig(max_nodes=512, delta0=delta0),
                           P.PlannerConfig(direct_radius=delta0), clearance=0.5, episodes=60,
                           snapshot_every=1)
        snaps = run.snapshots
        pick = [snaps[i] for i in np.unique(np.linspace(0, len(snaps) - 1, 4).astype(int))]
        fig, axes = plt.subplots(1, len(pick), figsize=(3.3 * len(pick), 3.5))
        for ax, (ep, gs) in zip(np.atleast_1d(axes), pick, strict=True):
            draw_graph(ax, snap_dict(gs, ep), layout.walls_array,
                       f"{name}: episode {ep}, {int(gs.num_nodes)} nodes, "
                       f"{int(gs.num_refinements)} refinements")
        if run.final_path is not None:
            ax.plot(*run.final_path.T, "-o", color="tab:orange", ms=3, label="path to g")
        np.atleast_1d(axes)[0].legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(args.out, f"oracle_{name}.png")
        fig.savefig(path, dpi=120)
        print(path, "success episode", run.success_episode, "refinements",
              run.refinements_before_success,
              "path length", None if run.final_path is None else
              round(O.path_length(run.final_path), 2))


if __name__ == "__main__":
    main()
