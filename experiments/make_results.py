"""Regenerate the README's Results section from the run directories under results/.

    python experiments/make_results.py   # rewrites README.md between the markers and
                                         # benchmarks/RESULTS.md

tests/test_make_results.py checks that both are what `render()` makes of what is committed.

Each results/<name>/ is a run directory (config.json, metrics.jsonl, run_info.json, plots), as
written by `beag train` and brought back from the device tool by experiments/gpu_train.sh.
"""

from __future__ import annotations

import functools
import glob
import itertools
import json
import os
import re
import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from beag_jax import logs, plots  # noqa: E402
from beag_jax.logs import epoch_clock, evaluated, last_evaluated, read_rows  # noqa: E402
from beag_jax.plots import compare_figure, gradient_steps  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEED_FILE = "benchmarks/RESULTS.md"  # every speed table; the README keeps the targets


def first_epoch(rows, seed, thr=0.9, key="eval/success") -> int | None:
    """The first epoch where `seed` reached `thr`, or None."""
    hit = [r["epoch"] for r in rows if r["seed"] == seed and r.get(key, -1.0) >= thr]
    return min(hit) if hit else None


def steps_to(rows, seed, thr=0.9, key="eval/success"):
    e = first_epoch(rows, seed, thr, key)
    return None if e is None else next(int(r["train/env_steps"]) for r in rows
                                       if r["seed"] == seed and r["epoch"] == e)


def _graph_text(cfg: dict) -> str:
    """The node set and refinement rule, which tell the two presets apart."""
    g = cfg["graph"]
    if g.get("layout") == "random":
        nodes = f"{g['num_random_nodes']} random nodes (edges within {g['random_edge_radius']})"
    else:
        nodes = f"grid delta0 {g['delta0']} ({g.get('connectivity', 'linf')} edges)"
    return f"{nodes}, refinement {cfg.get('refine_trigger', 'path')}"


def _wall_text(info: dict, clock: dict[int, float], last_epoch: int) -> str:
    """The run's wall-clock: from the rows' clock (summed over resumed processes) when it
    reaches the last epoch, else what run_info's processes recorded, gaps named."""
    segments = info.get("segments") or [{"epochs": [0, info.get("epochs_done", last_epoch)],
                                         "wall_s": info["wall_s"]}]
    processes = f" over {len(segments)} processes" if len(segments) > 1 else ""
    if last_epoch in clock:
        return f"{clock[last_epoch]:.0f} s{processes}"
    if info.get("resumed") and "segments" not in info:
        return (f"{info['wall_s']:.0f} s in its last process, which resumed it at an epoch "
                "not recorded (earlier processes' time not recorded)")
    known = sum(seg["wall_s"] for seg in segments)
    done, gaps = 0, []
    for seg in segments:
        a, b = seg["epochs"]
        if a > done:
            gaps.append(f"{done + 1}-{a}")
        done = b
    if last_epoch > done:
        gaps.append(f"{done + 1}-{last_epoch}")
    if not gaps:
        return f"{known:.0f} s{processes}"
    return (f"{known:.0f} s in the {len(segments)} processes that recorded it (epochs "
            f"{', '.join(gaps)}: trained by processes killed before they recorded their time, "
            "not counted)")


def _at_clock(rows: list[dict], seed: int, clock: dict[int, float]) -> str:
    e = first_epoch(rows, seed)
    return f" ({clock[e]:,.0f} s)" if e in clock else ""


class Run(NamedTuple):
    """What a run directory holds, read once for its section and its overview line."""

    meta: dict
    info: dict
    rows: list[dict]
    last_epoch: int
    steps: int  # env steps per seed at the last epoch
    final: list[dict]  # the last evaluated epoch's rows, one per seed
    to09: list[int | None]  # env steps to 0.9 per seed


def read_run(run_dir: str) -> Run:
    meta = json.load(open(os.path.join(run_dir, "config.json")))
    info = json.load(open(os.path.join(run_dir, "run_info.json")))
    rows = read_rows(run_dir)
    last_epoch = max(r["epoch"] for r in rows)
    steps = int(np.mean([r["train/env_steps"] for r in rows if r["epoch"] == last_epoch]))
    return Run(meta, info, rows, last_epoch, steps,
               last_evaluated(rows),  # (the last epoch's, unless eval_every skipped it)
               [steps_to(rows, s) for s in meta["seeds"]])


def _startup_text(info: dict) -> str:
    """What the (last) process spent before training: since `startup_s`, init (or restoring
    the checkpoint) and compiling the epoch ahead of the first epoch; before it, the first
    epoch with the compile in it."""
    if "startup_s" in info:
        what = ("restoring the checkpoint" if info.get("resumed")
                else "init with its warm-up episodes")
        return (f"(start-up of the last process: {what} and compiling or loading the "
                f"programs, {info['startup_s']:.0f} s)")
    if info.get("resumed"):
        return ("(the last process's first epoch, incl. restoring the checkpoint and compiling "
                f"or loading the programs: {info['first_epoch_s_incl_compile']:.0f} s)")
    return f"(first epoch incl. compile {info['first_epoch_s_incl_compile']:.0f} s)"


def steady_epoch_seconds(rows: list[dict]) -> tuple[list[float], list[float]]:
    """Seconds each epoch took, from its rows' time/process_s, but for the first epoch of each
    process (compiling, or restoring a checkpoint): (epochs that ended with the evaluation,
    epochs that did not)."""
    seed = rows[0]["seed"]
    at = {r["epoch"]: (r.get("time/process_s"), "eval/success" in r)
          for r in rows if r["seed"] == seed}
    evaluated, plain = [], []
    for epoch, (t, did_eval) in sorted(at.items()):
        before = at.get(epoch - 1, (None, False))[0]
        if t is not None and before is not None and t > before:  # the same process
            (evaluated if did_eval else plain).append(t - before)
    return evaluated, plain


def _speed_lines(info: dict, rows: list[dict], total: int) -> list[str]:
    """Steady-state speed: epochs after each process's first, from the metrics where they
    carry time/process_s (every process's epochs), else from run_info's epoch_s (the last
    process's)."""
    evaluated, plain = steady_epoch_seconds(rows)
    if not evaluated and not plain:
        evaluated = info.get("epoch_s", [])[1:]
    if not evaluated and not plain:
        return []
    steady = float(np.median(plain or evaluated))
    line = (f"- speed after compilation: {steady:.1f} s per epoch of {total:,} env steps "
            f"summed over seeds = {total / steady:,.0f} env steps/s")
    if plain and evaluated:
        line += (f" (median of {len(plain)} epochs without the evaluation; the "
                 f"{len(evaluated)} with it took {float(np.median(evaluated)):.1f} s)")
    return [line]


def _training_end_text(last: list[dict]) -> str:
    """The last epoch's training episodes per seed: how many reached the goal, where timed-out
    chases ended and how many ants ended on their backs (metrics the trainer logs since
    857116b)."""
    last = sorted(last, key=lambda r: r["seed"])

    def per_seed(key, fmt):
        return ", ".join(format(r[key], fmt) for r in last)

    parts = [f"success {per_seed('train/success', '.2f')}",
             f"waypoint timeouts {per_seed('train/waypoint_timeouts', '.0f')}",
             f"mean distance to the waypoint at a timeout {per_seed('train/timeout_gap', '.2f')}"]
    if all("train/upside_down" in r for r in last):
        parts.append(f"share ended upside down {per_seed('train/upside_down', '.2f')}")
    return "- last epoch's training episodes (per seed): " + "; ".join(parts)


def summarize(run_dir: str) -> str:
    meta, info, rows, last_epoch, steps, final, to09 = read_run(run_dir)
    cfg = meta["config"]
    last = [r for r in rows if r["epoch"] == last_epoch]
    final_at = "" if final[0]["epoch"] == last_epoch else f" at epoch {final[0]['epoch']}"
    best = {s: max(r["eval/success"] for r in evaluated(rows) if r["seed"] == s)
            for s in meta["seeds"]}
    succ = np.array([r["eval/success"] for r in final])
    strict = np.array([r["eval/success_strict"] for r in final])
    name = os.path.basename(run_dir)
    rel = os.path.relpath(run_dir, ROOT)
    card = logs.card(info)
    clock = epoch_clock(rows)
    lines = [
        f"### {cfg['env']} ({name})",
        "",
        f"- card: {card}, seeds: {len(meta['seeds'])} at once, "
        f"env steps per seed: {steps:,} {_budget_text(cfg['total_env_steps'], steps)} "
        f"({last_epoch} epochs), wall-clock: {_wall_text(info, clock, last_epoch)} "
        + _startup_text(info),
        f"- settings (config.json): num_envs {cfg['num_envs']}, "
        f"updates/env step {cfg['updates_per_env_step']}, batch {cfg['batch_size']}, "
        f"tau_t {cfg['tau_t']}, {_graph_text(cfg)}, "
        f"edge weights {meta.get('make_distance_fn') or cfg['edge_weights']}, "
        f"goal setting {cfg['goal_setting']}, "
        # (runs from before failure_rule existed summed every env's failures)
        f"failures counted {_failure_rule(cfg)}, "
        f"network compute dtype "
        f"{cfg['agent']['networks'].get('compute_dtype', 'float32')}, "
        + ("" if cfg["env"] == "point-maze-u" else f"physics {cfg.get('physics', 'mjx')}, ")
        + f"replay capacity {cfg['buffer']['capacity_episodes']:,} episodes, "
        # (runs from before sample_running existed sampled finished episodes only)
        + ("finished and running episodes sampled" if cfg["buffer"].get("sample_running")
           else "finished episodes sampled"),
        f"- final evaluation success{final_at} (final distance <= env rule): "
        f"{succ.mean():.2f} +- "
        f"{succ.std():.2f}; strict (within delta_r): {strict.mean():.2f}; best per seed: "
        + ", ".join(f"{best[s]:.1f}" for s in meta["seeds"])
        + _final_dist_text(final),
        "- env steps to 0.9 success per seed: "
        + ", ".join("not reached" if t is None else f"{t:,}" + _at_clock(rows, s, clock)
                    for s, t in zip(meta["seeds"], to09, strict=True)),
        f"- graph at the end (seed mean): {np.mean([r['graph/nodes'] for r in last]):.0f} "
        f"nodes, {np.mean([r['graph/cut'] for r in last]):.0f} cut, "
        f"{np.mean([r['graph/reached_nodes'] for r in last]):.0f} reached, "
        f"{np.mean([r['graph/refinements'] for r in last]):.1f} refinements (per seed: "
        + ", ".join(f"{r['graph/refinements']:.0f}" for r in sorted(last, key=lambda r: r["seed"]))
        + ")",
    ]
    lines += _refinement_order_text(run_dir, meta["seeds"],
                                    {r["seed"]: r["graph/refinements"] for r in last})
    if all("train/timeout_gap" in r for r in last):  # (runs since 857116b)
        lines.append(_training_end_text(last))
    lines += _speed_lines(info, rows, info["steps_per_epoch_per_seed"] * len(meta["seeds"]))
    if info.get("git_sha"):
        lines.append(f"- commit: {info['git_sha']}")
    # (Runs before the fix of 2026-12-21 recorded a budget stop after their last epoch too.)
    if info.get("stopped_early_reason") and last_epoch < meta.get("num_epochs", last_epoch + 1):
        lines.append(f"- stopped early: {info['stopped_early_reason']}")
    elif last_epoch < meta.get("num_epochs", last_epoch):
        lines.append(f"- stopped after {last_epoch} of {meta['num_epochs']} epochs (a time budget "
                     "or epoch limit; this run predates run_info's reason field)")
    cov = os.path.join(run_dir, "coverage.json")
    if os.path.exists(cov):  # `beag eval --coverage` (paper Figure 6)
        c = json.load(open(cov))
        per_tile = np.mean([t["success"] for t in c["tiles"]], axis=1)
        lines.append(f"- success per tile (`beag eval --coverage`, epoch {c['epoch']}, "
                     f"{len(c['tiles'])} tiles of side {c['tile']}, {c['goals_per_tile']} "
                     f"goals each, mean of {len(c['seeds'])} seeds): mean "
                     f"{per_tile.mean():.2f}, lowest tile {per_tile.min():.2f}, "
                     f"tiles at >= 0.9: {int(np.sum(per_tile >= 0.9))}")
    lines.append("")
    for png in ("success.png", "graph.png", "graph_seeds.png", "attempts.png", "coverage.png",
                "trajectories.png"):
        if os.path.exists(os.path.join(run_dir, png)):
            lines.append(f"![{name} {png}]({rel}/{png})")
    lines.append("")
    return "\n".join(lines)


def overview_table(runs: list[str]) -> list[str]:
    """Every run in one line (its section below has the settings, curves and graph): the
    machine, seeds, env steps, final success and how many seeds reached 0.9, and when."""
    out = ["| run | env | card | seeds | env steps per seed | final success | seeds at 0.9 "
           "| env steps to 0.9 (median) | wall-clock |", "|---|---|---|---|---|---|---|---|---|"]
    for d in runs:
        meta, info, rows, last_epoch, steps, final, to09 = read_run(d)
        succ = np.array([r["eval/success"] for r in final])
        hit = [t for t in to09 if t is not None]
        wall = _wall_text(info, epoch_clock(rows), last_epoch)  # as its section says it
        out.append(f"| {os.path.basename(d)} | {meta['config']['env']} | {logs.card(info)} | "
                   f"{len(meta['seeds'])} | {steps:,} | {succ.mean():.2f} +- {succ.std():.2f} | "
                   f"{len(hit)}/{len(meta['seeds'])} | "
                   + (f"{np.median(hit):,.0f}" if hit else "-") + " | "
                   + (wall if len(wall) < 25 else "see its section") + " |")
    return out + [""]


def _runs_by_env(runs: list[str]) -> tuple[dict[str, list[str]], dict[str, set]]:
    """Run directories per env, and each env's schedules (envs per seed, updates per env
    step, batch)."""
    by_env: dict[str, list[str]] = {}
    schedules: dict[str, set] = {}
    for d in runs:
        cfg = json.load(open(os.path.join(d, "config.json")))["config"]
        by_env.setdefault(cfg["env"], []).append(d)
        schedules.setdefault(cfg["env"], set()).add(
            (cfg["num_envs"], cfg["updates_per_env_step"], cfg["batch_size"]))
    return by_env, schedules


def schedule_table(runs: list[str]) -> list[str]:
    """One env's runs side by side by schedule (issue 5's trade-off: envs per seed x updates
    per env step x batch -> env steps and wall-clock to 0.9). The gradient steps a seed had
    taken by then are derived from the schedule: learning that is bound by updates, not by
    env steps, shows as equal gradient steps at unequal env steps. Cards differ between rows,
    so wall-clocks compare only within one card."""
    by_env, schedules = _runs_by_env(runs)
    out = []
    for env, dirs in sorted(by_env.items()):
        if len(schedules[env]) < 2:  # runs that differ in other settings only
            continue
        lines = [f"### Schedules compared: {env} (the runs above, side by side)", "",
                 "Gradient steps per seed = (env steps - warm-up) x round(envs x updates per "
                 "env step) / envs; first success = the first evaluation with success > 0. "
                 "Medians over the seeds that got there.", "",
                 "| run | card | seeds | envs per seed | updates per env step | batch | "
                 "env steps run | seeds with a success | first success: env steps (gradient steps) "
                 "| seeds reaching 0.9 | 0.9: env steps (gradient steps) | wall-clock s to 0.9 |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for d in dirs:
            meta = json.load(open(os.path.join(d, "config.json")))
            info = json.load(open(os.path.join(d, "run_info.json")))
            cfg, rows, seeds = meta["config"], read_rows(d), meta["seeds"]
            n, ratio = cfg["num_envs"], cfg["updates_per_env_step"]
            steps = {(r["seed"], r["epoch"]): int(r["train/env_steps"]) for r in rows}
            clock = epoch_clock(rows, info)

            def at(thr):
                """(seeds that got there, median env steps (gradient steps), median clock)."""
                hit = {s: e for s in seeds if (e := first_epoch(rows, s, thr)) is not None}
                if not hit:
                    return "0", "not reached", "-"
                med = float(np.median([steps[(s, e)] for s, e in hit.items()]))
                grad = float(gradient_steps(meta, med))
                walls = [clock[e] for e in hit.values() if e in clock]
                return (str(len(hit)), f"{med:,.0f} ({grad:,.0f})",
                        f"{np.median(walls):,.0f}" if walls else "-")

            got_first, first, _ = at(1e-6)
            reached, to09, wall = at(0.9)
            card = logs.card(info)
            last = max(r["epoch"] for r in rows)
            run_steps = int(np.mean([r["train/env_steps"] for r in rows if r["epoch"] == last]))
            lines.append(f"| {os.path.basename(d)} | {card} | {len(seeds)} | {n} | {ratio} | "
                         f"{cfg['batch_size']} | {run_steps:,} | {got_first}/{len(seeds)} | "
                         f"{first} | {reached}/{len(seeds)} | {to09} | {wall} |")
        out += lines + [""]
    return out


OPEN_SPACE_MARGIN = 1.0
"""A cut node this far from every wall (and the goal box's edge) is one the ant can stand on:
cutting it was the agent's failure, not the maze's."""


@functools.cache  # the per-run tables read the same seeds' snapshots more than once
def seed_snapshots(run_dir: str, seed: int, first_seed: int) -> list[dict] | None:
    """`seed`'s graph snapshots in epoch order; None where they do not hold it (written
    before snapshots kept every seed, they hold the run's `first_seed` only). Cached: the
    callers only read them."""
    snaps = []
    for path in plots.graph_files(run_dir):
        try:
            snaps.append(plots.load_graph_snapshot(path, seed))
        except ValueError:
            if seed != first_seed:
                return None
            snaps.append(plots.load_graph_snapshot(path))
    return snaps


def first_open_space_cut(run_dir: str, seed: int, first_seed: int, layout) -> int | None | str:
    """The first epoch whose graph snapshot has a cut node in open space
    (`OPEN_SPACE_MARGIN`), None if none has; "-" where the snapshots do not hold `seed`
    (`seed_snapshots`) or the env has no maze layout."""
    snaps = seed_snapshots(run_dir, seed, first_seed) if layout is not None else None
    if not snaps:
        return "-"
    for g in snaps:
        n = int(g["num_nodes"])
        cut = np.asarray(g["cut"][:n], bool)
        if np.any(cut & layout.free_space(np.asarray(g["pos"][:n]), margin=OPEN_SPACE_MARGIN)):
            return int(g["epoch"])
    return None


def refinement_order(run_dir: str, seeds: list[int]) -> dict[int, list[tuple[int, tuple, int]]]:
    """Per seed, the nodes Algorithm 6 refined, in order: (epoch of the first snapshot that
    shows it, u's position, times), from consecutive graph snapshots (`plots.refined_between`).
    Seeds the snapshots do not hold (older runs kept the first seed's graph only) are left
    out."""
    out = {}
    for seed in seeds:
        snaps = seed_snapshots(run_dir, seed, seeds[0])
        if snaps:
            out[seed] = [(int(b["epoch"]), pos, times) for a, b in itertools.pairwise(snaps)
                         for pos, times in plots.refined_between(a, b)]
    return out


def _budget_text(asked: int, steps: int) -> str:
    """How the env steps run compare with the budget asked for: the trainer runs the warm-up
    and whole epochs, at least one, so a small `--steps` is rounded up past it."""
    if 2 * asked < steps:
        return f"(asked for {asked:,}, rounded up to the warm-up and whole epochs)"
    return f"of the {asked:,} budget"


def _final_dist_text(final):
    """The last evaluation's mean final distance to the goal per seed: a seed stuck short of
    the goal (e.g. behind a wall) shows here where its success reads only 0."""
    if not all("eval/final_dist" in r for r in final):
        return ""
    return "; final distance to the goal per seed: " + ", ".join(
        f"{r['eval/final_dist']:.2f}" for r in sorted(final, key=lambda r: r["seed"]))


def _refinement_order_text(run_dir: str, seeds: list[int], counted: dict[int, float]
                           ) -> list[str]:
    """`counted`: each seed's graph/refinements at the end, which the snapshots should add up
    to (they miss refinements after the last snapshot, or, in old ones, of new nodes)."""
    order = refinement_order(run_dir, seeds)
    if not order:
        return []

    def node(pos, times):
        return "(" + ", ".join(f"{x:g}" for x in pos) + ")" + (f" x{times}" if times > 1 else "")

    def shown(s, steps):
        got = sum(t for _, _, t in steps)
        return "" if got == counted[s] else f" (the snapshots show {got} of {counted[s]:.0f})"

    refined = [f"seed {s}: " + ", ".join(f"{node(p, t)} by epoch {e}" for e, p, t in steps)
               + shown(s, steps) for s, steps in order.items() if steps]
    none = [str(s) for s, steps in order.items() if not steps and not counted[s]]
    refined += [f"seed {s}: none{shown(s, steps)}" for s, steps in order.items()
                if not steps and counted[s]]
    if none:
        refined.append(("seeds " if len(none) > 1 else "seed ") + ", ".join(none) + ": none")
    return ["- nodes refined (Algorithm 6's u', from the graph snapshots): "
            + "; ".join(refined)]


def _layout(env_name: str):
    import envs

    return getattr(envs.make(env_name), "layout", None)


def _refined_at_walls(run_dir: str, seeds: list[int], layout) -> str:
    """How many of the nodes Algorithm 6 refined (every seed the snapshots hold) lie within
    `OPEN_SPACE_MARGIN` of a wall or of the goal box's edge, as "k of n"."""
    order = refinement_order(run_dir, seeds) if layout is not None else {}
    if not order:
        return "-"
    pts = np.array([p for steps in order.values() for _, p, _ in steps]).reshape(-1, 2)
    near = ~layout.free_space(pts, margin=OPEN_SPACE_MARGIN)
    return f"{int(near.sum())} of {len(pts)}"


def refinement_table(runs: list[str], min_seeds: int = 3) -> list[str]:
    """Per env, its runs of at least `min_seeds` seeds, each run's seeds split by whether they
    refined their grid (graph/refinements in their last rows): how many reached 0.9 and their
    final success; and which seeds cut a node in open space (`first_open_space_cut`), the
    cut that makes a path need refining. Says how much of a run's success rate rides on a
    seed's coarse grid having had to be refined."""
    by_env, _ = _runs_by_env(runs)
    out = []
    for env, dirs in sorted(by_env.items()):
        lines, layout = [], None
        for d in dirs:
            r = read_run(d)
            if len(r.meta["seeds"]) < min_seeds:
                continue
            layout = layout or _layout(env)
            last = {x["seed"]: x["graph/refinements"] for x in r.rows if x["epoch"] == r.last_epoch}
            final = {x["seed"]: x["eval/success"] for x in r.final}
            cells = []
            for refined in (False, True):
                group = [(s, t) for s, t in zip(r.meta["seeds"], r.to09, strict=True)
                         if (last[s] > 0) == refined]
                if not group:
                    cells.append("0 | - | -")
                    continue
                how_many = "" if not refined else " (refinements: " + ", ".join(
                    f"{last[s]:.0f}" for s, _ in group) + ")"
                cells.append(f"{len(group)}{how_many} | {sum(t is not None for _, t in group)} | "
                             f"{np.mean([final[s] for s, _ in group]):.2f}")
            open_cuts = {s: first_open_space_cut(d, s, r.meta["seeds"][0], layout)
                         for s in r.meta["seeds"]}
            known = {s: e for s, e in open_cuts.items() if e != "-"}
            cell = ", ".join(f"seed {s} (epoch {e})" for s, e in known.items() if e is not None)
            if not known:
                cell = "-"
            elif len(known) < len(open_cuts):
                cell = (cell or "none") + " of seeds " + ", ".join(map(str, known))
            cells.append(cell or "none")
            cells.append(_refined_at_walls(d, r.meta["seeds"], layout))
            lines.append(f"| {os.path.basename(d)} | {r.steps:,} | " + " | ".join(cells) + " |")
        if lines:
            out += [f"### Refinement and success per seed: {env} (runs of {min_seeds}+ seeds)", "",
                    "Open-space cut: a cut node at least "
                    f"{OPEN_SPACE_MARGIN:g} from every wall, from the run's graph snapshots "
                    "(`-`: none kept; older runs kept only the first seed's).", "",
                    "| run | env steps per seed | seeds that made no refinement | of them at 0.9 "
                    "| their final success | seeds that refined | of them at 0.9 | their final "
                    "success | seeds that cut a node in open space (first epoch) | refined "
                    f"nodes within {OPEN_SPACE_MARGIN:g} of a wall or the box's edge (the "
                    "seeds the snapshots hold) |",
                    "|---|---|---|---|---|---|---|---|---|---|", *lines, ""]
    return out


ISSUE_BUDGET = 1_000_000  # issue 5: ">= 0.9 on at least 4 of 5 seeds within 1M env steps"
# How a run is fitted to its card, not what BEAG does: shown in columns of their own.
SCHEDULE_FIELDS = ("num_envs", "warmup_envs", "episodes_per_epoch", "updates_per_env_step",
                   "eval_every", "total_env_steps", "graph.max_nodes", "buffer.capacity_episodes",
                   "physics", "physics_threads")
# What configs written before a field existed ran with: every env's failure counted (as
# run.config_from_dict reads them) and permanent cuts (before Eq. 5's reopening, 3640955).
LEGACY_VALUES = {"failure_rule": "per_env", "permanent_cut": True}


def _failure_rule(cfg: dict) -> str:
    """`failure_rule` as run; configs written before the option summed every env's failure
    (per_env, as `run.config_from_dict` reads them)."""
    return cfg.get("failure_rule", LEGACY_VALUES["failure_rule"])


def _permanent_cut_text(cfg: dict) -> str:
    """`permanent_cut` as run; configs written before the option have permanent cuts (Eq. 5's
    reopening came with it, at 3640955)."""
    if "permanent_cut" not in cfg:
        return "yes (before the option)"
    return "yes" if cfg["permanent_cut"] else "no"


@functools.cache
def _paper_preset(env_name: str) -> dict:
    import envs
    from beag_jax.config import get_preset
    from beag_jax.run import config_to_dict

    cfg = get_preset("paper", env_name, envs.make(env_name))
    # through JSON, as config.json holds it (tuples become lists)
    return json.loads(json.dumps(config_to_dict(cfg)))


def preset_changes(cfg: dict) -> str:
    """The fields of a run's config.json that differ from today's paper preset, schedule
    fields aside, as "field value"; fields the config predates count as LEGACY_VALUES."""
    from beag_jax.sweep import ABSENT, changed_fields

    changed = changed_fields(_paper_preset(cfg["env"]), {**LEGACY_VALUES, **cfg})
    return ", ".join(f"{k} {ran}" for k, (paper, ran) in changed.items()
                     if k not in SCHEDULE_FIELDS and ABSENT not in (paper, ran)) or "none"


def headline_table(runs: list[str], env_name: str = "antmaze-u", min_seeds: int = 5) -> list[str]:
    """Issue 5's AntMaze-U target, run by run: the fixed-goal runs of at least `min_seeds`
    seeds, how many seeds reached 0.9 within ISSUE_BUDGET env steps per seed (at an
    evaluation: a run evaluating every third epoch sees fewer chances), and what each changed
    from today's paper preset."""
    lines = []
    for d in runs:
        r = read_run(d)
        cfg = r.meta["config"]
        if cfg["env"] != env_name or cfg["goal_setting"] != "fixed" \
                or len(r.meta["seeds"]) < min_seeds:
            continue
        within = [t for t in r.to09 if t is not None and t <= ISSUE_BUDGET]
        per_seed = ", ".join("-" if t is None else f"{t:,}" for t in r.to09)
        met = "yes" if len(within) >= 4 * len(r.meta["seeds"]) / 5 else "no"
        lines.append(
            f"| {os.path.basename(d)} | {logs.card(r.info)} | {len(r.meta['seeds'])} | "
            f"{r.steps:,} | {preset_changes(cfg)} | "
            f"{cfg['num_envs']} x {cfg['updates_per_env_step']} | "
            f"{cfg.get('eval_every', 1)} | {len(within)}/{len(r.meta['seeds'])} | {per_seed} | "
            f"{_wall_text(r.info, epoch_clock(r.rows), r.last_epoch)} | {met} |")
    if not lines:
        return []
    return [f"### Issue 5's target: {env_name}, fixed goal, 0.9 on 4 of 5 seeds within "
            f"{ISSUE_BUDGET:,} env steps", "",
            f"Each run of {min_seeds} or more seeds at once; \"changed\" lists what it ran "
            "differently from today's `paper` preset (besides its envs, updates and evaluation "
            "schedule). "
            "Env steps to 0.9: the first evaluation at 0.9 or more, per seed (-: none).", "",
            "| run | card | seeds | env steps per seed run | changed from the paper preset | "
            "envs per seed x updates per env step | evaluated every (epochs) | seeds at 0.9 "
            "within 1M | env steps to 0.9 per seed | wall-clock | 4 of 5 within 1M |",
            "|---|---|---|---|---|---|---|---|---|---|---|", *lines, ""]


def learned_table(runs: list[str], min_seeds: int = 3) -> list[str]:
    """Per env, its runs of at least `min_seeds` seeds with the options that change how the
    graph is cut and refined: how many seeds reached 0.9 at some evaluation, and whether each
    seed was still learning at the end, from its last epoch's training episodes (128 a seed in
    the GPU runs, with exploration noise, against 10 deterministic evaluation episodes: one
    AntMaze-U seed evaluated 0.0 at the end while its training success held 0.91)."""
    by_env, _ = _runs_by_env(runs)
    out = []
    for env, dirs in sorted(by_env.items()):
        lines = []
        for d in dirs:
            r = read_run(d)
            seeds = r.meta["seeds"]
            if len(seeds) < min_seeds:
                continue
            cfg = r.meta["config"]
            train = [x["train/success"] for x in sorted(
                (x for x in r.rows if x["epoch"] == r.last_epoch), key=lambda x: x["seed"])]
            final = np.mean([x["eval/success"] for x in r.final])
            lines.append(
                f"| {os.path.basename(d)} | {_failure_rule(cfg)} | "
                f"{cfg.get('refine_choice', 'any')} | {_permanent_cut_text(cfg)} | "
                f"{r.meta.get('base_seed', 0)} | {r.steps:,} | "
                f"{sum(t is not None for t in r.to09)}/{len(seeds)} | {final:.2f} | "
                + ", ".join(f"{t:.2f}" for t in train) + f" | {sum(t == 0 for t in train)} | "
                f"{sum(t >= 0.85 for t in train)} |")
        if lines:
            out += [f"### Which seeds learned: {env} (runs of {min_seeds}+ seeds)", "",
                    "Training success: the share of the last epoch's training episodes that "
                    "reached the goal (planner and exploration noise in the loop).", "",
                    "| run | failures counted | refine choice | cuts kept until refined | base "
                    "seed | env steps per seed | seeds at 0.9 (some evaluation) | final "
                    "evaluation success | last epoch's training success per seed | seeds with "
                    "none | seeds at 0.85 or more |",
                    "|---|---|---|---|---|---|---|---|---|---|---|", *lines, ""]
    return out


def compared_figures(runs: list[str], figure_dir: str | None = None) -> list[str]:
    """Each env's runs on one figure (`beag plot --compare`), against env steps, gradient
    steps where schedules differ, and wall-clock where every run has one; written to
    `figure_dir` (default results/compared/, where the README links them)."""
    by_env, schedules = _runs_by_env(runs)
    link_dir = os.path.join(ROOT, "results", "compared")
    out_dir = figure_dir or link_dir
    out = []
    for env, dirs in sorted(by_env.items()):
        if len(dirs) < 2:
            continue
        os.makedirs(out_dir, exist_ok=True)
        out += [f"### Runs compared: {env} (`beag plot --compare`)", ""]
        axes = ["env_steps", "gradient_steps", "wall_s"]
        if len(schedules[env]) < 2:  # one schedule: gradient steps say what env steps do
            axes.remove("gradient_steps")
        for x in axes:
            path = os.path.join(out_dir, f"{env}_{x}.png")
            try:
                compare_figure(dirs, path, x=x)
            except ValueError as err:  # a run without a clock: env steps only
                out.append(f"Against wall-clock: not drawn ({str(err).replace(ROOT + '/', '')}).")
                continue
            link = os.path.join(link_dir, os.path.basename(path))
            out.append(f"![{env} against {x}]({os.path.relpath(link, ROOT)})")
        out.append("")
    return out


TIMING = ("timing: 'calls' = the two interleaved call by call, cold caches included; "
          "'blocks' = alternating warm blocks of 20 calls, medians; dispatch: JAX's CPU "
          "dispatch mode for FindPath, 'async' (the default) or 'sync' "
          "(jax_cpu_enable_async_dispatch=False)")


def card_matmul_fraction(rows: list[dict]) -> None:
    """Adds `fraction_of_card_matmul` to every GPU learner row: its achieved rate over the best
    matmul rate any row measured on that card in that dtype. Each row's own reference is one
    timing right after it, and on a GPU one timing can come out low (session 27's H200 64-seed
    row: 122 TFLOP/s, against 269 the session before), which would put the row near "50% of the
    matmul rate". A card's peak does not drift the way the shared CPU's does, so on a GPU the
    card's best is the fairer denominator; CPU rows keep their own (`fraction_of_matmul`)."""
    best: dict[tuple, float] = {}
    learner = [r for r in rows if r["name"] == "agent_update" and r.get("matmul_tflops_f32")
               and not r["device_kind"].startswith("cpu")]
    for r in learner:
        k = (r["device_kind"], r.get("dtype", "float32"))
        best[k] = max(best.get(k, 0.0), r["matmul_tflops_f32"])
    for r in learner:
        r["fraction_of_card_matmul"] = round(
            r["achieved_tflops"] / best[(r["device_kind"], r.get("dtype", "float32"))], 3)


def benchmark_tables() -> tuple[list[str], list[str]]:
    """Benchmark rows (benchmarks/rows*.jsonl), card named per row: the targets table (for the
    README) and every table (for SPEED_FILE)."""
    rows = []
    for path in sorted(glob.glob(os.path.join(ROOT, "benchmarks", "rows*.jsonl"))):
        rows += [json.loads(line) for line in open(path) if line.strip()]
    if not rows:
        return [], []
    for r in rows:  # JAX's dispatch mode is a CPU setting
        if not r["device_kind"].startswith("cpu"):
            r["dispatch"] = "-"
    card_matmul_fraction(rows)
    out = []

    # Rows written before a column existed ran what that column's default names.
    defaults_all = {"schedule": "traced", "dtype": "float32", "kernels_per_update": "-",
                "share_eval": "-", "max_degree": 24, "dense_slots": "all",
                "shortest_path": "sweeps", "timing": "calls", "dispatch": "async",
                "xla_flags": "-", "batched_seeds": "-", "batched_per_query_ms_same_window": "-",
                "networkx_over_batched_per_query": "-",
                "physics": "mjx.step", "max_geom_pairs_read": "-", "contacts_allocated": "-"}
    targets = targets_table(rows, defaults_all)
    out += targets

    def table(title, name, keys, values, per_commit=False, missing=None):
        """One row per configuration `keys` (and commit, if `per_commit`: a before/after
        record): a re-measured one replaces its older row (the files are in time order).
        `missing`: this table's own defaults for columns its older rows lack."""
        defaults = {**defaults_all, **(missing or {})}
        latest = {}
        for r in rows:
            if r["name"] == name:
                key = tuple(str(r.get(c, defaults.get(c))) for c in keys)
                latest[(r["device_kind"], *key, r.get("git_sha") if per_commit else "")] = r
        if not latest:
            return
        cols = keys + values
        out.extend([f"{title}", "", "| card | " + " | ".join(cols) + " | commit |",
                    "|---|" + "---|" * (len(cols) + 1)])
        for r in latest.values():
            out.append(f"| {r['device_kind']} | "
                       + " | ".join(str(r.get(c, defaults.get(c, ""))) for c in cols)
                       + f" | {r.get('git_sha', '')} |")
        out.append("")

    table("Env steps/s (random actions, compile apart; max_geom_pairs_read: the wall pairs MJX "
          "keeps per geom-type pair, as MJX reads it; contacts_allocated: its contact slots):",
          "env_step",
          ["env", "integrator", "physics", "max_geom_pairs_read", "batch"],
          ["contacts_allocated", "steps_per_s", "jit_s"])
    _pair_table(out, "Walls cost (issue 2's target: at most 1.3x): env steps/s without walls "
                "over with them, at one commit on one card, each pair measured together:",
                walls_cost_pairs(rows), ["env", "integrator", "physics", "max_geom_pairs_read",
                                         "batch"],
                ("steps_per_s_walls", "steps_per_s_no_walls", "walls_cost"), inverse=True)
    _pair_table(out, "The env against C MuJoCo's `mujoco.rollout` on one thread, same model, "
                "same run (issue 2's CPU target: at least 1x):", c_rollout_pairs(rows),
                ["env", "integrator", "physics", "batch"],
                ("steps_per_s", "c_rollout_1_thread_steps_per_s", "env_over_c_rollout"))
    table("Where an MJX env step's time goes (`bench_physics_parts.py`; ms per vmapped call; "
          "share_*: each forward-pass stage timed alone, as a part of those stages' sum):",
          "physics_parts", ["env", "integrator", "batch"],
          ["env_step_ms", "substep_ms", "forward_ms", "share_smooth", "share_collision",
           "share_constraint", "share_velocity", "share_actuation+acceleration", "share_solver",
           "efc_rows"])
    table("C MuJoCo `rollout`, one thread, same model:", "env_step_c_mujoco_rollout",
          ["env", "integrator", "batch"], ["steps_per_s"])
    table("Learner update (batch 1024, 3x256 nets; matmul_tflops_f32 is the best square "
          "matmul rate, of size matmul_n, timed in the row's dtype, the rate "
          "fraction_of_matmul divides by; rows before matmul_n timed 4096^3 only, at the "
          "default precision; fraction_of_card_matmul, GPU rows only, divides by the best "
          "rate any row measured on that card in that dtype, the fraction the targets use):",
          "agent_update", ["seeds", "precision", "dtype", "schedule"],
          ["updates_per_s", "seed_updates_per_s", "kernels_per_update", "flops_per_update",
           "fraction_of_matmul", "fraction_of_card_matmul", "matmul_tflops_f32", "matmul_n"],
          missing={"matmul_n": 4096, "fraction_of_card_matmul": "-"})
    table("Released-style PyTorch update on the same CPU (timing 'blocks': the 1-seed JAX "
          "update and PyTorch in 5 alternating blocks, medians):",
          "agent_update_torch_released", ["threads"],
          ["cpu_model", "timing", "updates_per_s", "jax_updates_per_s_same_window",
           "jax_over_torch"],
          missing={"timing": "once, after the JAX rows", "cpu_model": "not recorded",
                   "jax_updates_per_s_same_window": "-"})
    table("FindPath alone (ms per batched call):", "find_path",
          ["capacity", "nodes", "seeds", "sweeps_per_check", "max_degree", "shortest_path",
           "dense_slots", "dispatch"],
          ["run_ms"])
    table("FindPath + critic-sized weight refresh + refinement (ms):",
          "find_path_with_weights_and_refine",
          ["capacity", "nodes", "seeds", "sweeps_per_check", "max_degree", "shortest_path",
           "dense_slots", "dispatch"],
          ["run_ms"])
    table("FindPath across a wall of cut nodes through one refined gap (ms; `--wall-gap`): the "
          "wide rows hold the old nodes' new edges, without them plain sweeps finish the job:",
          "find_path_wall_gap", ["capacity", "nodes", "seeds", "wide_nodes", "shortest_path",
                                 "dense_slots", "wide_rows"], ["path_len", "run_ms"])
    table("networkx shortest_path on the same graph, timed beside FindPath in the same window "
          f"(ms; {TIMING}; batched_*: FindPath as one vmapped call over batched_seeds seeds, "
          "that call's time per query):",
          "find_path_networkx",
          ["capacity", "nodes", "max_degree", "shortest_path", "dense_slots", "timing",
           "dispatch"],
          ["run_ms", "find_path_ms_same_window", "networkx_over_find_path", "batched_seeds",
           "batched_per_query_ms_same_window", "networkx_over_batched_per_query"])
    table("One released-code FindPath query (copy H, attach start and goal, networkx), timed "
          f"beside FindPath (ms; {TIMING}):", "find_path_networkx_released_query",
          ["capacity", "nodes", "max_degree", "shortest_path", "dense_slots", "timing",
           "dispatch"],
          ["run_ms", "find_path_ms_same_window", "released_query_over_find_path"])
    table(f"scipy dijkstra on the same graph, timed beside FindPath (ms; {TIMING}):",
          "find_path_scipy_dijkstra",
          ["capacity", "nodes", "max_degree", "shortest_path", "dense_slots", "timing",
           "dispatch"],
          ["run_ms", "find_path_ms_same_window", "scipy_over_find_path"])
    table("Trainer programs' trace / lower / compile seconds (`bench_compile.py`, nothing run; "
          "cache_hits: programs loaded from JAX's persistent compilation cache, 0 = a cold "
          "cache, `-` = cache off; epoch_with_eval: the epoch program held the evaluation, as "
          "before 2081389, or it is a program of its own, `eval_*`; xla_flags: XLA_FLAGS as "
          "the row ran, `--xla_gpu_autotune_level=0` = XLA's GPU autotuning off):",
          "train_compile", ["env", "seeds", "num_envs", "cache_hits", "epoch_with_eval",
                            "xla_flags"],
          ["trace_init_shapes_s", "init_lower_s", "init_compile_s", "epoch_lower_s",
           "epoch_compile_s", "epoch_stablehlo_mchars", "eval_lower_s", "eval_compile_s"],
          per_commit=True, missing={"cache_hits": "-", "epoch_with_eval": True,
                                    "eval_lower_s": "-", "eval_compile_s": "-"})
    table("Training epoch end to end (xla_flags: XLA_FLAGS as the row ran, `-` = not recorded; "
          "see envs/xla_cpu.py):", "train_epoch",
          ["env", "physics", "integrator", "seeds", "num_envs", "updates_per_env_step", "batch",
           "xla_flags"],
          ["env_steps_per_s", "jit_s", "share_learner", "share_physics", "share_eval",
           "share_planner_and_rest"], missing={"physics": "mjx", "integrator": "env default"})
    table("Start-up of a training process (`bench_startup.py`: from `train_run`'s call to its "
          "first epoch's end, less the next epoch's time; no compilation cache; every row "
          "kept, by the time it was measured, for A/B runs that alternate commits):",
          "train_startup", ["env", "seeds", "num_envs", "warmup_episodes", "resumed", "time"],
          ["to_first_epoch_end_s", "next_epoch_s", "startup_s"])
    table("Seed sweep over devices and processes (one machine; `bench_scaling.py`):",
          "sweep_scaling", ["env", "seeds", "processes", "devices_per_process"],
          ["env_steps_per_s", "startup_s", "barrier_and_merge_s", "wall_s"])
    return targets, out


def walls_cost_pairs(rows: list[dict]) -> list[tuple[dict, dict]]:
    """Issue 2's walls ratio: (maze row, the same ant without walls) pairs from rows at one
    commit (same card, integrator, physics and batch)."""
    def base(env):  # rows before the label named its maze called it "ant-no-walls"
        return "antmaze-u" if env == "ant-no-walls" else env.removesuffix("-no-walls")

    def key(r):
        return (r["device_kind"], r.get("git_sha"), base(r["env"]), r.get("integrator"),
                r.get("physics", "mjx.step"), r["batch"])

    return _same_run_pairs(
        [r for r in rows if r["name"] == "env_step"],
        is_row=lambda r: base(r["env"]) == r["env"], is_ref=lambda r: base(r["env"]) != r["env"],
        row_key=key, ref_key=key)


def c_rollout_pairs(rows: list[dict]) -> list[tuple[dict, dict]]:
    """Issue 2's CPU target: (env row, C MuJoCo `mujoco.rollout` on one core on the same model)
    pairs, both from one benchmark run (the env jitted, vmapped, on both cores)."""
    def key(r):
        return (r["device_kind"], r.get("git_sha"), r["env"], r.get("integrator"))

    return _same_run_pairs(
        [r for r in rows if r["name"] in ("env_step", "env_step_c_mujoco_rollout")],
        is_row=lambda r: r["name"] == "env_step" and r["batch"] >= 16,
        is_ref=lambda r: r["name"] == "env_step_c_mujoco_rollout",
        row_key=lambda r: (*key(r), r.get("physics"), r["batch"]), ref_key=key)


class Target(NamedTuple):
    """A speed target an issue names."""

    issue: str
    what: str
    card: str  # "cpu", "H100" (GPU rows are listed, only an H100's can meet it) or "any"
    select: Callable  # rows -> the rows (or (row, reference) pairs) it reads
    value: Callable  # one of those -> the number compared with `threshold`
    higher: bool  # whether higher is better
    threshold: float
    cols: list[str]  # the columns that say which configuration a row ran


def _keeps_wall_pairs(r: dict) -> bool:
    """Whether an env row kept the trainer's wall pairs (rows before the field ran the default)."""
    kept = r.get("max_geom_pairs_read", "-")
    return not isinstance(kept, int) or kept >= 8


def _ratio(pair, inverse=False):
    a, b = pair[0]["steps_per_s"], pair[1]["steps_per_s"]
    return b / a if inverse else a / b


TARGETS = [
    # Fewer wall pairs than the trainer's 8 drop contacts (README, "Walls' cost"): such rows
    # are in the walls table, not here.
    Target("2", "walls cost <= 1.3x the same ant without walls, batch >= 64 (CPU and GPU), "
           "with the trainer's wall pairs",
           "any", lambda rows: [p for p in walls_cost_pairs(rows) if p[0]["batch"] >= 64
                                and _keeps_wall_pairs(p[0])],
           lambda p: _ratio(p, inverse=True), False, 1.3,
           ["env", "integrator", "physics", "max_geom_pairs_read", "batch"]),
    Target("2", "CPU: AntMaze-U >= 1x C MuJoCo's `mujoco.rollout` on one core, same model",
           "cpu",
           lambda rows: [p for p in c_rollout_pairs(rows) if p[0]["env"] == "antmaze-u"],
           _ratio, True, 1.0, ["physics", "batch"]),
    Target("2", "one H100: AntMaze-U >= 1M env steps/s at 4096-16384 envs", "H100",
           lambda rows: [r for r in rows if r["name"] == "env_step" and r["env"] == "antmaze-u"
                         and 4096 <= r["batch"] <= 16384],
           lambda r: r["steps_per_s"], True, 1e6, ["integrator", "physics", "batch"]),
    Target("3", "one H100: FindPath at 1,024 nodes for 64 seeds < 1 ms", "H100",
           lambda rows: [r for r in rows if r["name"] == "find_path" and r.get("capacity") == 1024
                         and r.get("seeds") == 64],
           lambda r: r["run_ms"], False, 1.0, ["shortest_path", "sweeps_per_check", "dispatch"]),
    Target("3", "CPU: FindPath >= 10x networkx per query at 1,024 nodes", "cpu",
           lambda rows: [r for r in rows if r["name"] == "find_path_networkx"
                         and r.get("capacity") == 1024],
           lambda r: max(r.get("networkx_over_find_path") or 0,
                         r.get("networkx_over_batched_per_query") or 0),
           True, 10.0, ["shortest_path", "dispatch", "batched_seeds"]),
    Target("4", "one H100: >= 250 updates/s at 64 seeds x batch 1024", "H100",
           lambda rows: [r for r in rows if r["name"] == "agent_update" and r["seeds"] == 64],
           lambda r: r["updates_per_s"], True, 250.0, ["precision", "dtype", "schedule"]),
    Target("4", "one H100: >= 40% of the measured matmul rate, 64 seeds", "H100",
           lambda rows: [r for r in rows if r["name"] == "agent_update" and r["seeds"] == 64],
           lambda r: r.get("fraction_of_card_matmul", r["fraction_of_matmul"]), True, 0.4,
           ["precision", "dtype", "schedule"]),
    Target("5", "one H100: end to end >= 20K env steps/s summed over 8+ seeds", "H100",
           lambda rows: [r for r in rows if r["name"] == "train_epoch" and r["seeds"] >= 8
                         and r["env"].startswith("antmaze")],
           lambda r: r["env_steps_per_s"], True, 20000.0,
           ["env", "seeds", "num_envs", "integrator", "updates_per_env_step", "physics"]),
]


def targets_table(rows: list[dict], defaults: dict) -> list[str]:
    """Per target and card: the best and the worst measured row (a pair for ratios) and
    whether the best meets the target; the speed tables hold every row. A target for one
    H100 lists the GPU cards, one for the CPU the CPU. `defaults`: what a column an older row
    lacks stood for."""
    out = ["Targets at a glance: for each speed target an issue names, the best and the worst "
           "row measured on each card (every row is in `benchmarks/RESULTS.md`; a target "
           "that names an H100 is met only by an H100 row, and lists GPU rows only):", "",
           "| issue | target | card | rows | best | its configuration, commit | worst | met |",
           "|---|---|---|---|---|---|---|---|"]

    def fmt(v):
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"

    for t in TARGETS:
        by_card: dict[str, list] = {}
        for item in t.select(rows):
            r = item[0] if isinstance(item, tuple) else item
            on_cpu = r["device_kind"].startswith("cpu")
            if (t.card == "H100" and on_cpu) or (t.card == "cpu" and not on_cpu):
                continue
            by_card.setdefault(r["device_kind"], []).append((t.value(item), r))
        for card, vals in by_card.items():
            vals.sort(key=lambda vr: vr[0], reverse=t.higher)
            (best, r), (worst, _) = vals[0], vals[-1]
            met = best >= t.threshold if t.higher else best <= t.threshold
            met = met and (t.card != "H100" or "H100" in card)
            conf = ", ".join(f"{c} {r.get(c, defaults.get(c, '-'))}" for c in t.cols)
            out.append(f"| {t.issue} | {t.what} | {card} | {len(vals)} | {fmt(best)} | {conf}, "
                       f"{r.get('git_sha', '')} | {fmt(worst)} | {'yes' if met else 'no'} |")
    return out + [""]


def _same_run_pairs(rows, is_row, is_ref, row_key, ref_key) -> list[tuple[dict, dict]]:
    """(row, reference) pairs as measured together: each row's reference is the nearest
    reference row in file order whose ref_key matches (the later one on a tie), not counting
    references beyond a re-measurement of the row itself (same row_key)."""
    def nearest(i, step):
        j = i + step
        while 0 <= j < len(rows):
            if is_ref(rows[j]) and ref_key(rows[j]) == ref_key(rows[i]):
                return j
            if is_row(rows[j]) and row_key(rows[j]) == row_key(rows[i]):
                return None
            j += step
        return None

    pairs = []
    for i, r in enumerate(rows):
        if is_row(r):
            found = [j for j in (nearest(i, 1), nearest(i, -1)) if j is not None]
            if found:
                pairs.append((r, rows[min(found, key=lambda j: (abs(j - i), j < i))]))
    return pairs


def _pair_table(out: list[str], title: str, pairs: list[tuple[dict, dict]], cols: list[str],
                names: tuple[str, str, str], inverse: bool = False) -> None:
    """One line per (row, reference row) pair: the row's `cols`, both rows' steps_per_s and
    their ratio (row over reference; reference over row if `inverse`), named by `names`."""
    if not pairs:
        return
    defaults = {"physics": "mjx.step", "max_geom_pairs_read": "-"}
    heads = ["card", *cols, *names, "commit"]
    out.extend([title, "", "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)])
    for r, ref in pairs:
        a, b = r["steps_per_s"], ref["steps_per_s"]
        cells = [r["device_kind"], *(r.get(c, defaults.get(c, "")) for c in cols), a, b,
                 f"{(b / a if inverse else a / b):.2f}x", r.get("git_sha", "")]
        out.append("| " + " | ".join(str(c) for c in cells) + " |")
    out.append("")


def sweep_table(summary: str, sweep_dir: str) -> str:
    """summary.csv as a table, with the card and commit of the sweep's runs."""
    import csv

    rows = list(csv.DictReader(open(summary)))
    infos = [json.load(open(p)) for p in glob.glob(os.path.join(sweep_dir, "*", "run_info.json"))]
    cards = sorted({logs.card(i) for i in infos})
    shas = sorted({i.get("git_sha", "?") for i in infos})
    cols = list(rows[0])
    out = [f"card: {', '.join(cards)}; commit: {', '.join(shas)}.", "",
           "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(
            f"{float(r[c]):.2f}" if c.startswith(("eval_success", "wall_s", "graph_")) and r[c]
            else r[c]
            for c in cols) + " |")
    return "\n".join(out)


def render(figure_dir: str | None = None) -> tuple[str, str | None]:
    """(the README's Results section, SPEED_FILE's text or None without benchmark rows), from
    results/ and benchmarks/rows*.jsonl; the comparison figures go to `figure_dir` (default
    results/compared/)."""
    runs = sorted(d for d in glob.glob(os.path.join(ROOT, "results", "*"))
                  if os.path.exists(os.path.join(d, "run_info.json")))
    body = ["Generated by `python experiments/make_results.py` from `results/`; nothing here is "
            "typed by hand. `experiments/README.md` gives the command behind each run.", ""]
    body += headline_table(runs)
    body += (overview_table(runs) if runs else []) + [summarize(d) for d in runs] \
        or ["No runs measured yet."]
    planned = {"antmaze-u": "AntMaze-U, 5 seeds, paper preset, one GPU",
               "antmaze-bottleneck": "Bottleneck, one GPU", "reacher3d-wall": "Reacher3D-wall"}
    done = {json.load(open(os.path.join(d, "config.json")))["config"]["env"] for d in runs}
    body += schedule_table(runs)
    body += refinement_table(runs)
    body += learned_table(runs)
    body += compared_figures(runs, figure_dir)
    missing = [v for k, v in planned.items() if k not in done]
    if missing:
        body += ["Not measured yet (no result directory under results/): " + "; ".join(missing)
                 + ". `experiments/gpu_train.sh` runs them through the device tool.", ""]
    for table in sorted(glob.glob(os.path.join(ROOT, "results", "*", "tradeoff.md"))):
        d = os.path.dirname(table)
        body += [f"### Throughput trade-off ({os.path.basename(d)}, `experiments/tradeoff.py`)", "",
                 open(table).read().strip(), "",
                 f"![tradeoff]({os.path.relpath(os.path.join(d, 'tradeoff.png'), ROOT)})", ""]
    for summary in sorted(glob.glob(os.path.join(ROOT, "results", "*", "summary.csv"))):
        d = os.path.dirname(summary)
        if os.path.exists(os.path.join(d, "tradeoff.md")):
            continue  # rendered above
        body += [f"### Sweep {os.path.basename(d)} (`beag sweep`, summary.csv)", "",
                 sweep_table(summary, d), ""]
    oracle = os.path.join(ROOT, "results", "oracle")
    if os.path.isdir(oracle):
        body.append("### The planner alone (oracle agent, `experiments/oracle_figure2.py`, CPU)")
        body.append("")
        for png in sorted(glob.glob(os.path.join(oracle, "*.png"))):
            body.append(f"![{os.path.basename(png)}]({os.path.relpath(png, ROOT)})")
        body.append("")
    # Tables written whole by an experiment script: file name -> heading.
    for name, heading in (
        ("refine_choice.md", "Which cut node is refined, the planner alone (oracle agent, "
                             "`experiments/oracle_refine_choice.py`, CPU"),
        ("grid_origin.md", "Where the grid starts, the planner alone (oracle agent, "
                           "`experiments/oracle_refine_choice.py --study grid_origin`, CPU"),
        ("contacts.md", "Wall contacts against MJX's max_geom_pairs (C MuJoCo rollouts, "
                        "`experiments/wall_contact_pairs.py`, CPU"),
    ):
        for table in sorted(glob.glob(os.path.join(ROOT, "results", "*", name))):
            d = os.path.relpath(os.path.dirname(table), ROOT)
            body += [f"### {heading}; `{d}`)", "", open(table).read().strip(), ""]
    targets, speed = benchmark_tables()
    speed_text = None
    if speed:
        body += ["### Speed (from `benchmarks/rows*.jsonl`)", "", *targets,
                 "Every speed table (env steps, physics stages, learner updates, FindPath, "
                 "compile times, training epochs, sweeps), card and commit per row: "
                 f"[{SPEED_FILE}]({SPEED_FILE}).", ""]
        speed_text = "\n".join([
            "# Speed tables", "",
            "Generated by `python experiments/make_results.py` from `benchmarks/rows*.jsonl`; "
            "nothing here is typed by hand. `benchmarks/README.md` says which machine and "
            "which device-tool call produced each row file.", "", *speed]).rstrip() + "\n"
    return "\n".join(body), speed_text


RESULTS_BLOCK = re.compile(r"<!-- results:begin -->\n(.*)\n<!-- results:end -->", re.S)


def main():
    body, speed_text = render()
    if speed_text is not None:
        with open(os.path.join(ROOT, SPEED_FILE), "w") as f:
            f.write(speed_text)
    readme = os.path.join(ROOT, "README.md")
    text = open(readme).read()
    new = RESULTS_BLOCK.sub(lambda _: f"<!-- results:begin -->\n{body}\n<!-- results:end -->",
                            text)
    open(readme, "w").write(new)
    print(body)


if __name__ == "__main__":
    main()
