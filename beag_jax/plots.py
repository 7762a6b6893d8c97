"""Plots of a run directory: success curves, the grid over the maze (paper Figures 2, 7),
where subgoal attempts went (Figure 1), success per region (Figure 6, `beag_jax.coverage`) and
the evaluation episodes' paths (`beag eval --trajectories`)."""

from __future__ import annotations

import glob
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import EngFormatter  # noqa: E402

from beag_jax.logs import card, epoch_clock, last_evaluated, read_rows, read_run_info  # noqa: E402

X_AXES = {"env_steps": "env steps per seed",
          "gradient_steps": "gradient steps per seed",
          "wall_s": "wall-clock s (compilation included)"}


def gradient_steps(meta: dict, env_steps):
    """Gradient steps a seed had taken at `env_steps` (warm-up included), from its
    config.json: the schedule's round(num_envs x updates_per_env_step) per vector step after
    the warm-up. Runs whose learning is bound by updates line up on this axis."""
    c = meta["config"]
    per_vector_step = max(0, round(c["num_envs"] * c["updates_per_env_step"]))
    return np.maximum(np.asarray(env_steps) - meta["warmup_steps"], 0) * per_vector_step \
        / c["num_envs"]


def success_series(run_dir: str, key: str = "eval/success",
                   x: str = "env_steps") -> tuple[np.ndarray, np.ndarray]:
    """A run's learning curve: per evaluated epoch, x (its env steps per seed, or with
    x="wall_s" the seconds since the run began, summed over resumed processes:
    `logs.epoch_clock`, or x="gradient_steps" the updates a seed had taken) and the
    (epochs, seeds) values of `key`."""
    if x not in X_AXES:
        raise ValueError(f"x={x!r}; must be one of {sorted(X_AXES)}")
    all_rows = read_rows(run_dir)
    if not all_rows:
        raise ValueError(f"no metrics in {run_dir!r} (expected metrics.jsonl)")
    rows = [r for r in all_rows if key in r]  # epochs that evaluated (TrainConfig.eval_every)
    if not rows:
        have = sorted({k for r in all_rows for k in r if "/" in k})
        raise ValueError(f"key={key!r}: not in the metrics of {run_dir!r}; they have {have}")
    epochs = sorted({r["epoch"] for r in rows})
    if x == "wall_s":
        clock = epoch_clock(all_rows, read_run_info(run_dir))
        epochs = [e for e in epochs if e in clock]
        if not epochs:
            raise ValueError(f"{run_dir!r}: its rows carry no wall-clock (a resumed run from "
                             "before time/wall_s); plot it against env steps")
        xs = np.array([clock[e] for e in epochs])
    else:
        xs = np.array([np.mean([r["train/env_steps"] for r in rows if r["epoch"] == e])
                       for e in epochs])
        if x == "gradient_steps":
            xs = gradient_steps(json.load(open(os.path.join(run_dir, "config.json"))), xs)
    return xs, np.array([[r[key] for r in rows if r["epoch"] == e] for e in epochs])


def _is_rate(key: str) -> bool:
    return "success" in key


def _curve(ax, xs, vals, label, key):
    mean, std = vals.mean(1), vals.std(1)
    (line,) = ax.plot(xs, mean, label=label)
    lo, hi = mean - std, mean + std
    if _is_rate(key):
        lo, hi = np.clip(lo, 0, 1), np.clip(hi, 0, 1)
    ax.fill_between(xs, lo, hi, alpha=0.2, color=line.get_color())
    return line


def _finish_curves(fig, ax, key, x, out, legend_below=False):
    ax.set_xlabel(X_AXES[x])
    ax.set_ylabel(key)
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 150k, not 150000
    if _is_rate(key):
        ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    if legend_below:  # long labels, one per run: under the axes, not over the curves
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=7)
    else:
        ax.legend(loc="best", fontsize=8)  # a seed stuck at 0 runs along the bottom
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


MAX_SEED_LINES = 16  # beyond this many seeds, one thin line each would hide the mean


def success_axes(xs: np.ndarray, vals: np.ndarray, key: str = "eval/success"):
    """The figure of a run's (epochs, seeds) curve: mean +- std over seeds and, for up to
    MAX_SEED_LINES seeds, each seed as a thin line (a band alone hides one seed stuck at 0
    beside four at 1)."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    n = vals.shape[1]
    line = _curve(ax, xs, vals, f"{key} (mean over {_count(n, 'seed')})", key)
    if 1 < n <= MAX_SEED_LINES:
        ax.plot(xs, vals, lw=0.7, alpha=0.45, color=line.get_color())
        ax.plot([], [], lw=0.7, alpha=0.45, color=line.get_color(), label="each seed")
    return fig, ax


def success_curve(run_dir: str, key: str = "eval/success", out: str | None = None) -> str:
    fig, ax = success_axes(*success_series(run_dir, key), key)
    return _finish_curves(fig, ax, key, "env_steps", out or os.path.join(run_dir, "success.png"))


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + "s" * (n != 1)


def run_label(run_dir: str) -> str:
    """A run's name in a comparison: its folder, env, schedule, seeds and machine."""
    meta = json.load(open(os.path.join(run_dir, "config.json")))
    c, info = meta["config"], read_run_info(run_dir)
    return (f"{os.path.basename(os.path.normpath(run_dir))}: {c['env']}, "
            f"{_count(c['num_envs'], 'env')} x {c['updates_per_env_step']:g} updates/env step, "
            f"{_count(len(meta['seeds']), 'seed')}" + (f", {card(info)}" if info else ""))


def compare_figure(run_dirs: list[str], out: str, key: str = "eval/success",
                   x: str = "env_steps") -> str:
    """Several runs' learning curves (mean +- std over seeds) on one figure, e.g. the `paper`
    and `released-code` presets or two schedules, against env steps, gradient steps or
    wall-clock (`X_AXES`)."""
    if not run_dirs:
        raise ValueError("run_dirs=[]; give at least one run directory")
    series = [(run_label(d), *success_series(d, key, x)) for d in run_dirs]  # checks first
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    for label, xs, vals in series:
        _curve(ax, xs, vals, label, key)
    return _finish_curves(fig, ax, key, x, out, legend_below=True)


def _plane(pos: np.ndarray) -> np.ndarray:
    """Goal points as drawn: a 3-D goal space (the reacher) is seen from above (x, y)."""
    return pos[:, :2]


def _label_axes(ax, k: int) -> None:
    ax.set_xlabel("x" if k == 2 else "x (3-D goals seen from above)", fontsize=8)
    ax.set_ylabel("y", fontsize=8)


def _save(fig, out: str) -> str:
    """Lay out, write at 120 dpi and close a figure; returns its path."""
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _draw_walls(ax, walls: np.ndarray | None) -> None:
    for x0, x1, y0, y1 in () if walls is None else walls:
        ax.add_patch(mpatches.Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.6"))


def refined_nodes(snap: dict) -> np.ndarray:
    """(num_nodes,) bool: nodes on a finer interval than the snapshot's coarsest (Algorithm 6
    made them, or halved theirs)."""
    interval = snap["interval"][:int(snap["num_nodes"])]
    return interval < interval.max() - 1e-6


def refined_between(before: dict, after: dict) -> list[tuple[tuple[float, ...], int]]:
    """The nodes Algorithm 6 chose as u' between two snapshots of one seed's graph, as
    (position, times chosen), in slot order. Snapshots that hold `refine_count` give it
    exactly; for older ones a node of `before` whose interval shrank was chosen
    log2(old / new) times, since refinement halves only u's interval among the nodes that
    exist (new nodes chosen in the same span are missed there)."""
    n0, n1 = int(before["num_nodes"]), int(after["num_nodes"])
    if "refine_count" in before and "refine_count" in after:
        times = np.asarray(after["refine_count"][:n1], np.int64)
        times[:n0] -= np.asarray(before["refine_count"][:n0], np.int64)
    else:
        ratio = np.asarray(before["interval"][:n0]) / np.asarray(after["interval"][:n0])
        times = np.round(np.log2(np.maximum(ratio, 1.0))).astype(np.int64)
    pos = np.asarray(after["pos"][:n1])
    return [(tuple(float(x) for x in pos[i]), int(times[i])) for i in np.flatnonzero(times > 0)]


def draw_graph(ax, snap: dict, walls: np.ndarray | None, title: str = ""):
    """One graph snapshot: edges, nodes (reached / untried / cut), refined nodes larger."""
    n = int(snap["num_nodes"])
    pos, nb = _plane(snap["pos"][:n]), snap["neighbors"][:n]
    _draw_walls(ax, walls)
    segs = [(pos[i], pos[j]) for i in range(n) for j in nb[i] if 0 <= j < n and j > i]
    for a, b in segs:
        ax.plot([a[0], b[0]], [a[1], b[1]], color="0.8", lw=0.5, zorder=1)
    cut = snap["cut"][:n]
    reached = snap["successes"][:n] > 0
    size = np.where(refined_nodes(snap), 8, 16)
    ax.scatter(*pos[~cut & ~reached].T, s=size[~cut & ~reached], c="tab:blue", label="untried",
               zorder=2)
    ax.scatter(*pos[reached].T, s=size[reached], c="tab:green", label="reached", zorder=3)
    ax.scatter(*pos[cut].T, s=size[cut], c="tab:red", marker="x", label="cut (V_u)", zorder=4)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    _label_axes(ax, snap["pos"].shape[1])


def load_graph_snapshot(path: str, seed: int | None = None) -> dict:
    """One seed's graph from a graphs/epoch_EEEE.npz (`run.save_graph_snapshot`): `seed`
    (default: the file's first) picked from the seeds it holds. Files written before
    snapshots held every seed hold the run's first seed only."""
    snap = dict(np.load(path))
    if "seeds" not in snap:  # one seed, no seed axis
        if seed is not None:
            raise ValueError(f"seed={seed}: {path} holds only the run's first seed (written "
                             "before graph snapshots kept every seed)")
        return snap
    seeds = [int(s) for s in snap.pop("seeds")]
    if seed is not None and seed not in seeds:
        raise ValueError(f"seed={seed}: {path} holds seeds {seeds}")
    i = 0 if seed is None else seeds.index(seed)
    epoch = snap.pop("epoch")
    return {**{k: v[i] for k, v in snap.items()}, "epoch": epoch, "seed": seeds[i]}


def graph_files(run_dir: str) -> list[str]:
    return sorted(glob.glob(os.path.join(run_dir, "graphs", "epoch_*.npz")))


def _seed_text(snap: dict) -> str:
    return f"seed {int(snap['seed'])}, " if "seed" in snap else ""


def graph_figure(run_dir: str, walls: np.ndarray | None = None, out: str | None = None,
                 seed: int | None = None):
    """graph.png: one seed's graph (default the run's first) at up to 4 epochs."""
    files = graph_files(run_dir)
    if not files:
        return None
    pick = files if len(files) <= 4 else [files[i] for i in np.linspace(0, len(files) - 1, 4)
                                           .astype(int)]
    fig, axes = plt.subplots(1, len(pick), figsize=(3.2 * len(pick), 3.4))
    axes = np.atleast_1d(axes)
    for ax, f in zip(axes, pick, strict=True):
        snap = load_graph_snapshot(f, seed)
        draw_graph(ax, snap, walls, f"{_seed_text(snap)}epoch {int(snap['epoch'])}, "
                   f"{int(snap['env_steps'])} steps, {int(snap['num_nodes'])} nodes")
    axes[0].legend(fontsize=7, loc="upper right")
    return _save(fig, out or os.path.join(run_dir, "graph.png"))


def attempts_figure(run_dir: str, walls: np.ndarray | None = None, out: str | None = None,
                    seed: int | None = None):
    """attempts.png: where one seed's subgoal attempts went, at the last snapshot."""
    files = graph_files(run_dir)
    if not files:
        return None
    snap = load_graph_snapshot(files[-1], seed)
    n = int(snap["num_nodes"])
    fig, ax = plt.subplots(figsize=(4, 3.6))
    _draw_walls(ax, walls)
    v = snap["visits"][:n]
    sc = ax.scatter(*_plane(snap["pos"][:n]).T, c=v, s=10 + 60 * v / max(v.max(), 1),
                    cmap="viridis")
    fig.colorbar(sc, ax=ax, label="subgoal attempts")
    ax.set_aspect("equal")
    _label_axes(ax, snap["pos"].shape[1])
    ax.set_title(f"where subgoal attempts went ({_seed_text(snap)}epoch {int(snap['epoch'])})",
                 fontsize=9)
    return _save(fig, out or os.path.join(run_dir, "attempts.png"))


def coverage_figure(run_dir: str, walls: np.ndarray | None = None,
                    out: str | None = None) -> str | None:
    """Success per tile (paper Figure 6) from RUN_DIR/coverage.json (`beag eval --coverage`):
    each tile coloured by its success rate averaged over seeds, walls over them, the start
    and the evaluation goal(s) marked. None when there is no coverage.json."""
    path = os.path.join(run_dir, "coverage.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        cov = json.load(f)
    low = np.array([t["low"] for t in cov["tiles"]])
    high = np.array([t["high"] for t in cov["tiles"]])
    success = np.array([np.mean(t["success"]) for t in cov["tiles"]])
    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    cmap = plt.get_cmap("viridis")
    for lo, hi, v in zip(low, high, success, strict=True):
        ax.add_patch(mpatches.Rectangle(lo, *(hi - lo), color=cmap(float(v)), lw=0))
    _draw_walls(ax, walls)
    start, goals = cov.get("start", (0.0, 0.0)), np.asarray(cov.get("eval_goals", []))
    ax.scatter([start[0]], [start[1]], marker="o", c="w", edgecolors="k", s=40, label="start",
               zorder=3)
    if goals.size:
        ax.scatter(*goals.reshape(-1, 2).T, marker="*", c="tab:red", s=90,
                   label="evaluation goal", zorder=3)
    fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1)), ax=ax,
                 label="success rate")
    ax.set_xlim(low[:, 0].min(), high[:, 0].max())
    ax.set_ylim(low[:, 1].min(), high[:, 1].max())
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    _label_axes(ax, 2)
    steps = cov.get("env_steps_per_seed")
    ax.set_title(f"{cov['env']}: success per tile ({cov['goals_per_tile']} goals each)\n"
                 f"mean of {len(cov['seeds'])} seeds, epoch {cov['epoch']}"
                 + (f", {steps:,} env steps per seed" if steps is not None else ""), fontsize=8)
    return _save(fig, out or os.path.join(run_dir, "coverage.png"))


def _seed_panels(n: int, width: float = 3.6, height: float = 3.8):
    """A figure of n panels, four to a row; returns (figure, the n axes in order)."""
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    return fig, list(axes.flat[:n])


def seeds_graph_figure(run_dir: str, walls: np.ndarray | None = None, max_seeds: int = 8,
                       out: str | None = None) -> str | None:
    """graph_seeds.png: every seed's graph (the first `max_seeds`) at the last snapshot, with
    its last evaluation success and refinements, so a seed stuck behind its cut nodes shows
    beside the ones that got through. None for a one-seed run or snapshots of one seed."""
    files = graph_files(run_dir)
    if not files or "seeds" not in np.load(files[-1]).files:
        return None
    seeds = [int(s) for s in np.load(files[-1])["seeds"]][:max_seeds]
    if len(seeds) < 2:
        return None
    success = {r["seed"]: r["eval/success"] for r in last_evaluated(read_rows(run_dir))}
    fig, axes = _seed_panels(len(seeds))
    for ax, seed in zip(axes, seeds, strict=True):
        snap = load_graph_snapshot(files[-1], seed)
        n = int(snap["num_nodes"])
        refined = int(np.sum(refined_nodes(snap)))
        result = f"success {success[seed]:.1f}, " if seed in success else ""
        draw_graph(ax, snap, walls, f"seed {seed}: {result}{n} nodes, {refined} refined\n"
                   f"epoch {int(snap['epoch'])}, {int(snap['env_steps']):,} env steps")
    axes[0].legend(fontsize=7, loc="upper right")
    return _save(fig, out or os.path.join(run_dir, "graph_seeds.png"))


def trajectories_figure(run_dir: str, walls: np.ndarray | None = None, max_seeds: int = 8,
                        out: str | None = None) -> str | None:
    """The evaluation episodes of RUN_DIR/trajectories.npz (`beag eval --trajectories`), one
    panel per seed (the first `max_seeds`, four to a row): that seed's graph, each episode's
    path of phi(s) (green: a success by the env's rule, red: not), the waypoints it chased,
    the goal with its success radius. None when there is no trajectories.npz."""
    path = os.path.join(run_dir, "trajectories.npz")
    if not os.path.exists(path):
        return None
    rec = dict(np.load(path))
    seeds = rec["seeds"][:max_seeds]
    fig, axes = _seed_panels(len(seeds))
    for i, (ax, seed) in enumerate(zip(axes, seeds, strict=True)):
        snap = {k[len("graph_"):]: v[i] for k, v in rec.items() if k.startswith("graph_")}
        draw_graph(ax, snap, walls)
        for e in range(rec["trajectory"].shape[2]):
            ok = bool(rec["success"][i, e])
            path_e = _plane(rec["trajectory"][i, :, e])
            ax.plot(*path_e.T, color="tab:green" if ok else "tab:red", lw=1, alpha=0.8, zorder=5)
            chased = np.unique(_plane(rec["target"][i, :, e]), axis=0)
            ax.scatter(*chased.T, s=14, facecolors="none", edgecolors="k", lw=0.6, zorder=6)
        goal = _plane(rec["goal"][i])
        ax.scatter(*goal.T, marker="*", c="gold", edgecolors="k", s=120, zorder=7)
        for g in np.unique(goal, axis=0):
            ax.add_patch(mpatches.Circle(g, float(rec["success_threshold"]), fill=False,
                                         ls="--", color="k", lw=0.7, zorder=7))
        ax.scatter(*_plane(rec["trajectory"][i, 0]).T, marker="o", c="w", edgecolors="k",
                   s=30, zorder=7)
        ax.set_title(f"seed {int(seed)}: {int(rec['success'][i].sum())} of "
                     f"{rec['success'].shape[1]} episodes succeed\nepoch {int(rec['epoch'])}, "
                     f"{int(rec['env_steps']):,} env steps", fontsize=8)
    handles = [plt.Line2D([], [], color="tab:green", label="success"),
               plt.Line2D([], [], color="tab:red", label="failure"),
               plt.Line2D([], [], ls="none", marker="o", mfc="none", mec="k", ms=4,
                          label="waypoint"),
               plt.Line2D([], [], ls="none", marker="o", mfc="w", mec="k", label="start"),
               plt.Line2D([], [], ls="none", marker="*", mfc="gold", mec="k", ms=10,
                          label="goal")]
    axes[0].legend(handles=handles, fontsize=7, loc="upper right")
    return _save(fig, out or os.path.join(run_dir, "trajectories.png"))


def plot_run(run_dir: str, walls: np.ndarray | None = None, seed: int | None = None
             ) -> list[str]:
    """A run's plots. `seed` draws that seed's graph into graph_seed<S>.png and
    attempts_seed<S>.png (graph.png and attempts.png: the run's first seed)."""
    tag = "" if seed is None else f"_seed{seed}"
    for f in graph_files(run_dir) if seed is not None else ():
        load_graph_snapshot(f, seed)  # a seed some snapshot lacks: refused before drawing
    outs = [success_curve(run_dir)]
    outs += [p for p in (graph_figure(run_dir, walls, os.path.join(run_dir, f"graph{tag}.png"),
                                      seed),
                         attempts_figure(run_dir, walls,
                                         os.path.join(run_dir, f"attempts{tag}.png"), seed),
                         seeds_graph_figure(run_dir, walls),
                         coverage_figure(run_dir, walls), trajectories_figure(run_dir, walls))
             if p]
    return outs
