"""`beag train | eval | plot`: a thin command line over beag_jax.run (help from field docs)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import tyro

from beag_jax.config import PRESETS, TrainConfig, get_preset


@dataclasses.dataclass
class TrainArgs:
    """Train BEAG, e.g. `beag train --env antmaze-u --seeds 8 --steps 1000000 --out runs/u`."""

    env: str = "point-maze-u"
    """Environment (see envs.list_envs())."""
    preset: str = "paper"
    """'paper' (default) or 'released-code'."""
    seeds: int = 1
    """Seeds trained at once (vmapped; sharded over devices when several are visible)."""
    steps: int | None = None
    """Env steps per seed, warm-up included; None = the preset's per-env budget."""
    out: str = "runs/default"
    """Run directory (config.json, metrics, plots, checkpoints)."""
    resume: str | None = None
    """Continue the run in this directory from its last checkpoint."""
    base_seed: int = 0
    max_epochs: int | None = None
    """Stop after this many epochs in this invocation (resume later)."""
    checkpoint_every: int = 5
    no_checkpoints: bool = False
    """Write no checkpoints (e.g. when the replay buffer is too large to save every run)."""
    time_budget_s: float | None = None
    """Stop (checkpointed, resumable) after the epoch that passes this many seconds."""
    config: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    """Every training field (defaults come from --env and --preset)."""


def _train(argv):
    import envs
    from beag_jax.run import config_from_dict, train_run

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--env", default="point-maze-u")
    pre.add_argument("--preset", default="paper")
    pre.add_argument("--resume", default=None)
    known, _ = pre.parse_known_args(argv)
    if known.resume:
        meta_path = os.path.join(known.resume, "config.json")
        if not os.path.exists(meta_path):
            raise SystemExit(f"--resume {known.resume!r}: no config.json there")
        meta = json.load(open(meta_path))
        cfg = config_from_dict(meta["config"])
        res = train_run(cfg, known.resume, meta["seeds"], meta["base_seed"], resume=True)
        _report(res)
        return
    if known.env not in envs.list_envs():
        raise SystemExit(f"--env {known.env!r}: valid names: {', '.join(envs.list_envs())}")
    if known.preset not in PRESETS:
        raise SystemExit(f"--preset {known.preset!r}: allowed: {', '.join(PRESETS)}")
    env = envs.make(known.env)
    default = TrainArgs(env=known.env, preset=known.preset,
                        config=get_preset(known.preset, known.env, env))
    args = tyro.cli(TrainArgs, default=default, args=argv, prog="beag train")
    cfg = args.config
    if args.steps is not None:
        cfg = dataclasses.replace(cfg, total_env_steps=args.steps)
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: must be >= 1")
    try:
        res = train_run(cfg, args.out, args.seeds, args.base_seed, max_epochs=args.max_epochs,
                        checkpoint_every=args.checkpoint_every,
                        time_budget_s=args.time_budget_s,
                        save_checkpoints=not args.no_checkpoints)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    _report(res)


def _report(res):
    from beag_jax.plots import plot_run
    from beag_jax.run import config_from_dict, make_env

    last = [r for r in res.rows if r["epoch"] == res.epochs_done]
    succ = sum(r["eval/success"] for r in last) / max(len(last), 1)
    meta = json.load(open(os.path.join(res.run_dir, "config.json")))
    env = make_env(config_from_dict(meta["config"]))
    walls = env.layout.walls_array if hasattr(env, "layout") else None
    plots = plot_run(res.run_dir, walls)
    print(f"epochs {res.epochs_done}, env steps/seed {int(last[0]['train/env_steps'])}, "
          f"eval success {succ:.2f} (mean over {len(last)} seeds), wall {res.wall_s:.0f}s")
    print("plots:", ", ".join(plots))


def _plot(argv):
    p = argparse.ArgumentParser(prog="beag plot", description="Plot a run directory.")
    p.add_argument("run_dir")
    a = p.parse_args(argv)
    from beag_jax.plots import plot_run
    from beag_jax.run import config_from_dict, make_env

    meta = json.load(open(os.path.join(a.run_dir, "config.json")))
    env = make_env(config_from_dict(meta["config"]))
    print("\n".join(plot_run(a.run_dir, getattr(getattr(env, "layout", None), "walls_array",
                                                 None))))


def _eval(argv):
    p = argparse.ArgumentParser(prog="beag eval",
                                description="Evaluate a run's last checkpoint (10 episodes).")
    p.add_argument("run_dir")
    a = p.parse_args(argv)
    from beag_jax.evaluate import evaluate_run

    for seed, m in evaluate_run(a.run_dir).items():
        print(f"seed {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    cmds = {"train": _train, "eval": _eval, "plot": _plot}
    if not argv or argv[0] not in cmds:
        print("usage: beag {train,eval,plot} [--help]", file=sys.stderr)
        raise SystemExit(2)
    cmds[argv[0]](argv[1:])


if __name__ == "__main__":
    main()
