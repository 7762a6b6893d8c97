"""Envs per seed x updates per env step x batch size -> env steps and wall-clock to 0.9 success.

The released schedule (one env, one update per env step) cannot be parallelised within a seed;
more envs per seed with fewer, larger updates can. Each combination ENVS:UPDATES:BATCH is one
run directory OUT/<combination>/ (seed i has the same key in every combination; a finished
one is kept, not retrained). Written into OUT: summary.csv (`beag sweep`'s columns,
`beag_jax.sweep.summarise_run`), tradeoff.md (the table the README shows) and
tradeoff.png (mean success against env steps and against wall-clock, one line each).

    python experiments/tradeoff.py --env point-maze-u --out results/tradeoff_point_maze_u
    # on a GPU (experiments/gpu_train.sh style), AntMaze-U:
    python experiments/tradeoff.py --env antmaze-u --seeds 3 \
        --combos 32:1:1024 128:0.5:1024 128:0.125:4096 --out $OUT/tradeoff_antmaze_u
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from beag_jax import logs  # noqa: E402
from beag_jax.logs import epoch_clock, read_rows  # noqa: E402
from beag_jax.sweep import SUCCESS_THRESHOLD  # noqa: E402

COLS = ("num_envs", "updates_per_env_step", "batch_size")
# The released schedule's neighbours on the toy maze: more envs, and fewer updates with the same
# (updates x batch) samples per env step.
DEFAULT_COMBOS = [(1, 1.0, 256), (4, 1.0, 256), (16, 1.0, 256), (4, 0.25, 256),
                  (16, 0.25, 256), (4, 0.25, 1024), (16, 0.25, 1024)]


def _combo(text: str) -> tuple[int, float, int]:
    try:
        envs_, upd, batch = text.split(":")
        return int(envs_), float(upd), int(batch)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--combos {text!r}; expected ENVS:UPDATES_PER_ENV_STEP:BATCH, e.g. 4:0.25:1024"
        ) from None


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="point-maze-u")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--combos", nargs="+", type=_combo, default=DEFAULT_COMBOS,
                    help="ENVS:UPDATES_PER_ENV_STEP:BATCH, e.g. 4:0.25:1024")
    ap.add_argument("--steps", type=int, default=None, help="env steps per seed (preset's)")
    ap.add_argument("--time-budget-s", type=float, default=None, help="per combination")
    ap.add_argument("--out", required=True)
    ap.add_argument("--report-only", action="store_true", help="re-read OUT, train nothing")
    return ap.parse_args(argv)


def run(a) -> None:
    import dataclasses

    import envs
    from beag_jax.config import get_preset
    from beag_jax.run import make_env, train_run
    from beag_jax.sweep import summarise_run

    cfg = get_preset(a.preset, a.env, envs.make(a.env))
    if a.steps is not None:
        cfg = dataclasses.replace(cfg, total_env_steps=a.steps)
    runs = []
    for num_envs, upd, batch in a.combos:  # refuse any bad combination before training any
        fixed = {"num_envs": num_envs, "updates_per_env_step": upd, "batch_size": batch}
        combo = dataclasses.replace(cfg, **fixed)
        combo.validate(make_env(combo))
        runs.append((fixed, combo, os.path.join(a.out, ",".join(f"{k}={v}"
                                                                for k, v in fixed.items()))))
    summary = []
    for fixed, combo, run_dir in runs:
        if not os.path.exists(os.path.join(run_dir, "run_info.json")):  # else: finished, kept
            shutil.rmtree(run_dir, ignore_errors=True)  # a killed run's part (no checkpoints)
            train_run(combo, run_dir, list(range(a.seeds)), time_budget_s=a.time_budget_s,
                      save_checkpoints=False, progress=False)
        summary += summarise_run(run_dir, fixed)
    with open(os.path.join(a.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)


def curves(run_dir: str):
    rows = read_rows(run_dir)
    info = json.load(open(os.path.join(run_dir, "run_info.json")))
    epochs = sorted({r["epoch"] for r in rows})
    steps = [np.mean([r["train/env_steps"] for r in rows if r["epoch"] == e]) for e in epochs]
    succ = [np.mean([r["eval/success"] for r in rows if r["epoch"] == e]) for e in epochs]
    clock = epoch_clock(rows, info)
    return np.array(steps), np.array(succ), np.array([clock[e] for e in epochs]), info


def report(out: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(os.path.join(out, "summary.csv")) as f:
        summary = list(csv.DictReader(f))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    card, meta = None, ""
    for s in summary:
        name = ",".join(f"{k}={s[k]}" for k in COLS)
        steps, succ, wall, info = curves(os.path.join(out, name))
        with open(os.path.join(out, name, "config.json")) as f:
            cfg = json.load(f)
        meta = (f"env {cfg['config']['env']}, {len(cfg['seeds'])} seeds per combination, "
                f"commit {info.get('git_sha', 'not recorded')};")
        card = logs.card(info)
        label = f"envs {s['num_envs']}, upd/step {s['updates_per_env_step']}, B {s['batch_size']}"
        ax1.plot(steps, succ, label=label)
        ax2.plot(wall, succ, label=label)
    ax1.set_xlabel("env steps per seed")
    ax2.set_xlabel(f"wall-clock s ({card}, compile included)")
    ax1.set_ylabel(f"eval success (mean of {summary[0]['seeds']} seeds)")
    for ax in (ax1, ax2):
        ax.axhline(SUCCESS_THRESHOLD, color="k", lw=0.6, ls=":")
        ax.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "tradeoff.png"), dpi=110)
    plt.close(fig)

    thr = SUCCESS_THRESHOLD
    head = (f"| envs per seed | updates per env step | batch | seeds reaching {thr} | "
            f"env steps to {thr} (median of those) | wall-clock s to {thr} (median of those) | "
            "final success | env steps run |")
    lines = [head, "|---|---|---|---|---|---|---|---|"]

    def num(text, fmt):
        return format(float(text), fmt) if text else "-"

    for s in summary:
        lines.append(
            f"| {s['num_envs']} | {s['updates_per_env_step']} | {s['batch_size']} | "
            f"{s['seeds_reaching']}/{s['seeds']} | "
            f"{num(s['env_steps_to_threshold_median'], ',.0f')} | "
            f"{num(s['wall_s_to_threshold_median'], '.0f')} | "
            f"{float(s['eval_success_mean']):.2f} ± {float(s['eval_success_std']):.2f} | "
            f"{int(float(s['env_steps']))} |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "tradeoff.md"), "w") as f:
        f.write(f"{meta} card: {card}.\n\n" + text)
    return text


def main(argv=None):
    a = parse_args(argv)
    if not a.report_only:
        run(a)
    print(report(a.out))


if __name__ == "__main__":
    main()
