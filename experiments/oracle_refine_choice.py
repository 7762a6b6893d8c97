"""Which cut node Algorithm 6 refines, and where Algorithm 4's grid starts, with the planner
alone (oracle agent, no learning).

    python experiments/oracle_refine_choice.py --out results/oracle_refine_choice
    python experiments/oracle_refine_choice.py --study grid_origin --out results/oracle_grid_origin

For every maze and fixed goal, delta0 = 4 and 8, and `--keys` refinement draws, the oracle of
`beag_jax.oracle` (a move succeeds iff its segment keeps 0.5 from every wall) runs Algorithm 1
until it reaches g. `--study refine_choice` (the default): Algorithm 6 draws u' from all of
V_u ('any', the paper) or breaks its ties toward the cut nodes of the route that asked
('on_path', `TrainConfig.refine_choice`). `--study grid_origin`: the grid starts at the goal
box's lower corner L (Algorithm 4, whose lines run along the ant mazes' wall faces) or half an
interval up, L + delta0 / 2 (`graph.grid_origin`). Writes `runs.csv` (one row per run) and
`STUDY.md` (the table the README shows: medians over the keys).
"""

import argparse
import csv
import os
import time

import jax
import numpy as np

from beag_jax import graph as G
from beag_jax import oracle as O
from beag_jax import planner as P
from envs.ant_maze import ANT_MAZES
from envs.layouts import LAYOUTS

# study -> {variant: (graph config overrides from (goal_low, delta0), run_oracle overrides)}
STUDIES = {
    "refine_choice": {"any": (lambda lo, d: {}, {}),
                      "on_path": (lambda lo, d: {}, {"refine_on_path": True})},
    "grid_origin": {"L": (lambda lo, d: {}, {}),
                    "L + delta0/2": (lambda lo, d: {"grid_origin": tuple(lo + d / 2)}, {})},
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--study", default="refine_choice", choices=sorted(STUDIES))
    ap.add_argument("--out", default=None, help="default: results/oracle_STUDY")
    ap.add_argument("--keys", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=60)
    args = ap.parse_args()
    if args.keys < 1 or args.episodes < 1:
        raise SystemExit(f"--keys={args.keys}, --episodes={args.episodes}; both must be >= 1")
    out = args.out or f"results/oracle_{args.study}"
    os.makedirs(out, exist_ok=True)
    rows = []
    t0 = time.time()
    for maze, goals in ANT_MAZES.items():
        lo = np.asarray(LAYOUTS[maze].goal_low, float)
        for goal in goals:
            for delta0 in (4.0, 8.0):
                for variant, (graph_kw, oracle_kw) in STUDIES[args.study].items():
                    for k in range(args.keys):
                        run = O.run_oracle(
                            LAYOUTS[maze], LAYOUTS[maze].start, goal,
                            G.GraphConfig(max_nodes=1024, delta0=delta0,
                                          **graph_kw(lo, delta0)),
                            P.PlannerConfig(direct_radius=delta0), clearance=0.5,
                            episodes=args.episodes, key=jax.random.key(k), **oracle_kw)
                        gs = run.graph
                        rows.append({
                            "maze": maze, "goal": f"({goal[0]:g}, {goal[1]:g})",
                            "delta0": delta0, args.study: variant, "key": k,
                            "reached": run.success_episode is not None,
                            "episodes": (run.success_episode + 1
                                         if run.success_episode is not None else ""),
                            "refinements": run.refinements_before_success,
                            "failed_tries": int(np.sum(np.asarray(gs.attempts)
                                                       - np.asarray(gs.successes))),
                            "nodes": int(gs.num_nodes)})
                    print(maze, goal, delta0, variant, f"{time.time() - t0:.0f} s", flush=True)
    with open(os.path.join(out, "runs.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    header = (f"{args.keys} keys per row, at most {args.episodes} episodes per run; "
              f"{time.time() - t0:.0f} s on {os.cpu_count()} CPU cores.")
    write_table(out, header, args.study)


def write_table(out: str, header: str, study: str = "refine_choice") -> None:
    """`STUDY.md` from `runs.csv`: per maze, goal, delta0 and variant, how many runs reached g,
    the refinements before that, and the failed tries the final graph holds (a refinement
    restarts its node's counters, so the tries of refined nodes are not in it)."""
    with open(os.path.join(out, "runs.csv")) as f:
        rows = list(csv.DictReader(f))
    lines = [header, "", f"| maze | goal | delta0 | {study} | reached g | refinements "
             "(median, max) | failed tries on the final graph (median) | nodes (median) |",
             "|---|---|---|---|---|---|---|---|"]
    groups = {}
    for r in rows:
        groups.setdefault((r["maze"], r["goal"], r["delta0"], r[study]), []).append(r)
    for (maze, goal, delta0, choice), rs in groups.items():
        ref = [int(r["refinements"]) for r in rs]
        lines.append(
            f"| {maze} | {goal} | {float(delta0):g} | {choice} | "
            f"{sum(r['reached'] == 'True' for r in rs)}/{len(rs)} | "
            f"{np.median(ref):g}, {max(ref)} | "
            f"{np.median([int(r['failed_tries']) for r in rs]):g} | "
            f"{np.median([int(r['nodes']) for r in rs]):g} |")
    with open(os.path.join(out, f"{study}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print(open(os.path.join(out, f"{study}.md")).read())


if __name__ == "__main__":
    main()
