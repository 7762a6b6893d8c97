"""`beag train | sweep | eval | plot`: a thin command line over beag_jax.run and .sweep."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import os
import signal
import sys
from typing import Annotated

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
    """Continue the run in this directory from its last checkpoint; the only flags that may go
    with it are --max-epochs, --time-budget-s and --checkpoint-every."""
    base_seed: int = 0
    """Seed i trains with key fold_in(key(base_seed), i): another base seed, other seeds."""
    max_epochs: int | None = None
    """Stop after this many epochs in this invocation (resume later)."""
    checkpoint_every: int = 5
    """Checkpoint the whole training state every this many epochs, at the last one and on
    any stop (time budget, SIGTERM, a NaN)."""
    no_checkpoints: bool = False
    """Write no checkpoints (e.g. when the replay buffer is too large to save every run)."""
    time_budget_s: float | None = None
    """Stop (checkpointed, resumable) before an epoch that would end past this many seconds."""
    distributed: bool = False
    """Join JAX's distributed runtime (one process per host; see README 'Sweeps'). Coordinator
    and ranks come from the three flags below, else JAX_COORDINATOR_ADDRESS, BEAG_NUM_PROCESSES
    and BEAG_PROCESS_ID, else JAX's cluster detection (SLURM, Open MPI)."""
    coordinator_address: str | None = None
    """HOST:PORT of process 0's coordinator (implies --distributed)."""
    num_processes: int | None = None
    """Processes in the sweep (implies --distributed)."""
    process_id: int | None = None
    """This process's rank in [0, num_processes) (implies --distributed)."""
    config: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    """Every training field (defaults come from --env and --preset)."""


@dataclasses.dataclass
class SweepArgs(TrainArgs):
    """Sweep hyperparameters x seeds, e.g. `beag sweep --grid graph.delta0=2,4,8
    --grid tau_n=1,3,5 --seeds 4 --out runs/fig8` (traced fields share one program)."""

    grid: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """FIELD=V1,V2,... (repeatable); FIELD is a TrainConfig path such as tau_n or graph.delta0."""


def _dedent_field_docstrings() -> None:
    """Help texts read as paragraphs. tyro 1.0.17 joins a field docstring's lines before it
    dedents them, and keeps a line break before every line not starting with a letter (its
    rule for lists), so each indented continuation line of a field's docstring started a new
    line in `--help`. Its docstring source is given dedented text instead; the rest of tyro's
    help handling is unchanged."""
    from tyro import _docstrings, _strings

    parse = _docstrings.parse_docstring_from_object
    if getattr(parse, "dedents", False):
        return

    @functools.lru_cache(maxsize=1024)
    def dedented(obj):
        return {name: _strings.dedent(doc) for name, doc in parse(obj).items()}

    dedented.dedents = True
    _docstrings.parse_docstring_from_object = dedented


def _distributed_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--distributed", action="store_true")
    p.add_argument("--coordinator-address", default=None)
    p.add_argument("--num-processes", type=int, default=None)
    p.add_argument("--process-id", type=int, default=None)


def _prelude(argv, cls, prog):
    """Join the distributed runtime if asked (before JAX starts), then parse `cls` with the
    preset of --env/--preset as defaults. Returns (args, None) or (None, resume_dir)."""
    import envs

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--env", default="point-maze-u")
    pre.add_argument("--preset", default="paper")
    pre.add_argument("--resume", default=None)
    _distributed_flags(pre)
    known, _ = pre.parse_known_args(argv)
    if known.distributed or any(v is not None for v in (
            known.coordinator_address, known.num_processes, known.process_id)):
        from beag_jax import distributed

        try:  # before anything else touches JAX
            distributed.initialize(known.coordinator_address, known.num_processes,
                                   known.process_id)
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
    if known.resume:
        return None, known.resume
    if known.env not in envs.list_envs():
        raise SystemExit(f"--env {known.env!r}: valid names: {', '.join(envs.list_envs())}")
    if known.preset not in PRESETS:
        raise SystemExit(f"--preset {known.preset!r}: allowed: {', '.join(PRESETS)}")
    default = cls(env=known.env, preset=known.preset,
                  config=get_preset(known.preset, known.env, envs.make(known.env)))
    _dedent_field_docstrings()
    args = tyro.cli(cls, default=default, args=argv, prog=prog)
    if args.config.env != known.env:  # the preset's per-env defaults came from --env
        raise SystemExit(f"--config.env {args.config.env!r} differs from --env {known.env!r}: "
                         "name the environment with --env alone (it picks the preset's "
                         "per-environment defaults)")
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: must be >= 1")
    if args.steps is not None:
        args = dataclasses.replace(args, config=dataclasses.replace(
            args.config, total_env_steps=args.steps))
    return args, None


def _run_kw(args) -> dict:
    return dict(base_seed=args.base_seed, max_epochs=args.max_epochs,
                checkpoint_every=args.checkpoint_every, time_budget_s=args.time_budget_s,
                save_checkpoints=not args.no_checkpoints)


RESUME_FLAGS = ("--max-epochs", "--time-budget-s", "--checkpoint-every")


def _resume_kw(argv) -> dict:
    """What may change when a run resumes: when this invocation stops and how often it
    checkpoints. Anything else is fixed by the run's config.json and refused here."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--resume")
    p.add_argument("--max-epochs", type=int, default=None)
    p.add_argument("--time-budget-s", type=float, default=None)
    p.add_argument("--checkpoint-every", type=int, default=5)
    _distributed_flags(p)  # read by _prelude
    known, rest = p.parse_known_args(argv)
    if rest:
        raise SystemExit(f"--resume: {' '.join(rest)} cannot change when a run resumes (its "
                         f"config.json fixes it); allowed with --resume: {', '.join(RESUME_FLAGS)}")
    return dict(max_epochs=known.max_epochs, time_budget_s=known.time_budget_s,
                checkpoint_every=known.checkpoint_every)


def _train(argv):
    from beag_jax.run import config_from_dict, train_run

    args, resume = _prelude(argv, TrainArgs, "beag train")
    if resume:
        meta_path = os.path.join(resume, "config.json")
        if not os.path.exists(meta_path):
            raise SystemExit(f"--resume {resume!r}: no config.json there")
        meta = json.load(open(meta_path))
        cfg = config_from_dict(meta["config"])
        _train_and_report(lambda stop: train_run(cfg, resume, meta["seeds"], meta["base_seed"],
                                                 resume=True, hparams=meta.get("hparams"),
                                                 stop_requested=stop, **_resume_kw(argv)))
    else:
        _train_and_report(lambda stop: train_run(args.config, args.out, args.seeds,
                                                 stop_requested=stop, **_run_kw(args)))


def _run_stoppable(run, before_first_epoch: str):
    """(run(stop_requested), what the signals did) under `_stop_on_signals`: a bad value exits
    with a one-line error, an interrupt that comes before train_run's epoch loop (in the
    warm-up) exits at once, saying `before_first_epoch`."""
    with _stop_on_signals() as stop:
        try:
            return run(stop.requested), stop
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        except KeyboardInterrupt:  # nothing to keep
            stop.exit_now(f"stopping: interrupted before {before_first_epoch} ended")


def _train_and_report(run):
    """Train (a bad value: a one-line error), report, and exit 130 if it was interrupted."""
    res, stop = _run_stoppable(run, "the first epoch")
    if stop.hard:
        # no report: its plots would queue jax work behind the epoch that runs on
        stop.exit_now(f"plots of what was kept: `beag plot {res.run_dir}`")
    _report(res)
    if res.interrupted:
        raise SystemExit(130)


class _Stop:
    """What `_stop_on_signals` heard. `requested()` is train_run's `stop_requested`."""

    def __init__(self):
        self.received, self.hard = [], False

    def requested(self):
        return self.received[0] if self.received else None

    def exit_now(self, message=None):
        """Exit 130 at once. After a hard stop the epoch in flight runs on (a compiled program
        cannot be cancelled) and a normal exit would wait for it, however long it takes."""
        if message:
            print(message)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)


@contextlib.contextmanager
def _stop_on_signals():
    """SIGTERM (a scheduler's stop, `kill`) ends training after the epoch in progress, which is
    checkpointed (beag_jax.run.train_run's `stop_requested`). A second SIGTERM, or Ctrl-C,
    stops now: the epoch in progress is lost, the rows and checkpoints written before it are
    kept, and the process exits 130 without waiting for that epoch's program to end (a normal
    exit would wait for it, and forever for an epoch that hangs). Signals are heard while an
    epoch runs and while the run's programs compile (on threads of their own, beag_jax.run's
    `Compiling`: a Ctrl-C 30 s into an AntMaze-U start-up exited at once here)."""
    stop = _Stop()

    def on_sigterm(signum, frame):
        if stop.received:
            stop.hard = True
            raise KeyboardInterrupt("second SIGTERM")
        stop.received.append("SIGTERM")  # no print here: tqdm may be mid-write on this thread

    def on_sigint(signum, frame):
        stop.hard = True
        raise KeyboardInterrupt("Ctrl-C")

    try:
        previous = {sig: signal.signal(sig, handler)
                    for sig, handler in ((signal.SIGTERM, on_sigterm),
                                         (signal.SIGINT, on_sigint))}
    except ValueError:  # not the main thread: leave signals alone
        yield stop
        return
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _sweep(argv):
    import jax

    from beag_jax.sweep import parse_grid, run_sweep

    args, resume = _prelude(argv, SweepArgs, "beag sweep")
    if resume:
        raise SystemExit("beag sweep: run the same `beag sweep` again (same grid, seeds and "
                         "--out): it resumes the run it stopped in and starts the rest")
    path, stop = _run_stoppable(
        lambda stop_requested: run_sweep(args.config, args.out, parse_grid(list(args.grid)),
                                         list(range(args.seeds)), progress=True,
                                         stop_requested=stop_requested, **_run_kw(args)),
        "the run's first epoch")
    if path is None:
        print("sweep stopped before its end; the same `beag sweep` command again resumes the "
              "stopped run, starts the rest and writes the summary")
        if stop.hard:
            stop.exit_now()
        raise SystemExit(130)
    if jax.process_index() == 0:
        print(open(path).read())
        print("summary:", path)


def _report(res):
    import jax

    from beag_jax.logs import last_evaluated
    from beag_jax.plots import plot_run
    from beag_jax.run import config_from_dict, make_env

    if jax.process_index() != 0:  # process 0 plots and reports the merged sweep
        return

    last = [r for r in res.rows if r["epoch"] == res.epochs_done]
    if not last:  # stopped before its first epoch ended
        print(f"no epoch finished; {res.run_dir} holds the config")
        return
    ev = last_evaluated(res.rows)
    if not ev:
        succ = "no evaluation yet (eval_every)"
    else:
        at = "" if ev[0]["epoch"] == res.epochs_done else f" at epoch {ev[0]['epoch']}"
        succ = (f"eval success {sum(r['eval/success'] for r in ev) / len(ev):.2f}{at} "
                + (f"(mean over {len(ev)} seeds)" if len(ev) > 1 else "(1 seed)"))
    meta = json.load(open(os.path.join(res.run_dir, "config.json")))
    env = make_env(config_from_dict(meta["config"]))
    walls = env.layout.walls_array if hasattr(env, "layout") else None
    plots = plot_run(res.run_dir, walls)
    print(f"epochs {res.epochs_done}, env steps/seed {int(last[0]['train/env_steps'])}, "
          f"{succ}, wall {res.wall_s:.0f}s")
    print("plots:", ", ".join(plots))


def _check_run_dir(p: argparse.ArgumentParser, run_dir: str) -> None:
    if not os.path.exists(os.path.join(run_dir, "config.json")):
        p.error(f"run_dir={run_dir!r}: no config.json there (not a run directory)")


def _plot(argv):
    p = argparse.ArgumentParser(
        prog="beag plot", description="Plot run directories: each one's own plots, or with "
        "--compare one figure of all their learning curves.")
    p.add_argument("run_dirs", nargs="+", metavar="run_dir")
    p.add_argument("--compare", metavar="OUT.png", help="write one figure of every run's "
                   "learning curve (mean +- std over seeds) to OUT.png instead")
    p.add_argument("--x", choices=("env_steps", "gradient_steps", "wall_s"),
                   default="env_steps", help="--compare's x axis: env steps or gradient steps "
                   "per seed, or wall-clock seconds")
    p.add_argument("--key", default="eval/success",
                   help="--compare's metric (default eval/success; e.g. eval/success_strict)")
    p.add_argument("--seed", type=int, default=None,
                   help="also draw this seed's graph and subgoal attempts, into "
                   "graph_seed<S>.png and attempts_seed<S>.png (graph.png and attempts.png "
                   "draw the run's first seed)")
    a = p.parse_intermixed_args(argv)  # run dirs may come after --compare OUT.png
    for d in a.run_dirs:
        _check_run_dir(p, d)
    if a.compare is not None:  # said before any run is read, not after the drawing
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
        ext = os.path.splitext(a.compare)[1].lstrip(".").lower()
        if ext not in formats:
            p.error(f"--compare {a.compare!r}: name an image file, one of "
                    f"{', '.join('.' + f for f in sorted(formats))}")
    if a.compare is None and (a.x != "env_steps" or a.key != "eval/success"):
        p.error("--x and --key go with --compare")
    if a.seed is not None:
        if a.compare is not None:
            p.error("--seed draws one run's graphs; it does not go with --compare")
        for d in a.run_dirs:
            seeds = json.load(open(os.path.join(d, "config.json"))).get("seeds", [])
            if a.seed not in seeds:
                p.error(f"--seed {a.seed}: {d} trained seeds {seeds}")
    from beag_jax import plots
    from beag_jax.run import config_from_dict, make_env

    if a.compare is not None:
        try:
            print(plots.compare_figure(a.run_dirs, a.compare, a.key, a.x))
        except ValueError as err:
            p.error(str(err))
        return
    for d in a.run_dirs:
        meta = json.load(open(os.path.join(d, "config.json")))
        env = make_env(config_from_dict(meta["config"]))
        walls = getattr(getattr(env, "layout", None), "walls_array", None)
        try:
            print("\n".join(plots.plot_run(d, walls, a.seed)))
        except ValueError as err:  # graph snapshots that hold the first seed only
            p.error(str(err))


def _parse_point(p: argparse.ArgumentParser, text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        p.error(f"--goal {text!r}: give the goal's coordinates separated by commas, e.g. 16,0")


def _eval(argv):
    p = argparse.ArgumentParser(
        prog="beag eval",
        description="Evaluate a run's last checkpoint: the in-loop evaluation again "
                    "(eval_episodes toward the fixed goal); with --coverage success per "
                    "tile of the maze (paper Figure 6) into RUN_DIR/coverage.{json,png}; with "
                    "--trajectories those evaluation episodes' paths into "
                    "RUN_DIR/trajectories.{npz,png}.")
    p.add_argument("run_dir")
    p.add_argument("--coverage", action="store_true",
                   help="map success over the maze: goals sampled in every tile of the free "
                        "goal space, one episode each from the start (2-D goal spaces)")
    p.add_argument("--trajectories", action="store_true",
                   help="record the evaluation episodes: phi(s) every step and the waypoints "
                        "chased, drawn over each seed's graph")
    p.add_argument("--goal", action="append", default=None, metavar="X,Y",
                   help="evaluate toward this goal instead of the fixed one (eval_episodes "
                        "episodes; repeatable), alone or with --trajectories")
    p.add_argument("--tile", type=float, default=None,
                   help="tile side for --coverage (default: the grid's delta0)")
    p.add_argument("--goals-per-tile", type=int, default=None,
                   help="goals per tile for --coverage (default 10, as in the paper)")
    a = p.parse_args(argv)
    if not a.coverage and (a.tile is not None or a.goals_per_tile is not None):
        p.error("--tile and --goals-per-tile go with --coverage")
    if a.coverage and a.goal:
        p.error("--goal goes with a plain eval or --trajectories (--coverage samples its own)")
    goals = None if a.goal is None else [_parse_point(p, g) for g in a.goal]
    _check_run_dir(p, a.run_dir)
    from beag_jax.evaluate import coverage_run, evaluate_run, trajectories_run

    try:
        if a.coverage or a.trajectories:
            if a.coverage:
                per_tile = 10 if a.goals_per_tile is None else a.goals_per_tile
                print("\n".join(coverage_run(a.run_dir, a.tile, per_tile)))
            if a.trajectories:
                print("\n".join(trajectories_run(a.run_dir, goals=goals)))
            return
        results = evaluate_run(a.run_dir, goals=goals)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    for seed, m in results.items():  # a line per seed, and per goal with --goal
        groups: dict[str, list[str]] = {}
        for k, v in m.items():
            group, name = k.split("/", 1)
            groups.setdefault(group, []).append(f"{name} {v:.3f}")
        for group, parts in groups.items():
            where = "" if group == "eval" else f", {group}"
            print(f"seed {seed}{where}: " + ", ".join(parts))


COMPILATION_CACHE_MAX_BYTES = 4 << 30


def use_compilation_cache() -> str | None:
    """XLA's persistent compilation cache for every `beag` command, so that a rerun or a
    `--resume` of the same program loads it instead of compiling it again (point-maze-u, 2
    seeds, this project's CPU: 46 s -> 16 s for a 2-epoch run, the same metrics). Where: JAX's
    own JAX_COMPILATION_CACHE_DIR if set, else BEAG_COMPILATION_CACHE (`none` turns it off),
    else ~/.cache/beag_jax/xla. Returns the directory, or None when off. Called before
    anything compiles.

    Our own directory is kept under 4 GiB, the least recently used entries evicted. JAX's is
    left to JAX's own settings (JAX_COMPILATION_CACHE_MAX_SIZE): other JAX programs may share
    it, and a JAX program without a size cap writes entries without the access-time file that
    eviction reads, after which JAX before jax-ml/jax#39883 (0.10.2 among them) fails every
    write of a capped process (reads go on), so a capped `beag` would silently stop caching."""
    import jax

    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    where = os.environ.get("BEAG_COMPILATION_CACHE", os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "beag_jax", "xla"))
    if where.lower() == "none":
        return None
    jax.config.update("jax_compilation_cache_dir", where)
    try:  # eviction (and the lock that makes concurrent processes safe) needs filelock
        import filelock  # noqa: F401
    except ImportError:  # an install without our dependencies (e.g. --no-deps): unbounded
        return where
    _adopt_orphaned_entries(where)
    jax.config.update("jax_compilation_cache_max_size", COMPILATION_CACHE_MAX_BYTES)
    return where


def _adopt_orphaned_entries(where: str) -> None:
    """Give every cache entry without its access-time file one of time 0 (the least recently
    used), as jax-ml/jax#39883 reads a missing one: such an orphan (written before the cap was
    on, or by a process killed between the two files) would otherwise fail every write."""
    if not os.path.isdir(where):
        return
    for name in os.listdir(where):
        if name.endswith("-cache"):
            atime = os.path.join(where, name[: -len("-cache")] + "-atime")
            if not os.path.exists(atime):
                try:
                    with open(atime, "xb") as f:  # "x": a concurrent writer's stays
                        f.write((0).to_bytes(8, "little"))
                except OSError:
                    pass


COMMANDS = {
    "train": (_train, "train BEAG, seeds vmapped, into a run directory (--resume continues one)"),
    "sweep": (_sweep, "a grid of config values x seeds, one run directory each, a summary.csv"),
    "eval": (_eval, "evaluate a run's last checkpoint (--coverage: success per tile, "
                    "--trajectories: the episodes)"),
    "plot": (_plot, "redraw a run's plots, or --compare several runs' learning curves"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"usage: beag {{{','.join(COMMANDS)}}} [--help]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines + ["", "`beag COMMAND --help` lists a command's options."])


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(_usage())
        return
    if not argv or argv[0] not in COMMANDS:
        said = f"unknown command {argv[0]!r}; allowed: {', '.join(COMMANDS)}" if argv else \
            "no command given"
        print(f"beag: {said}\n\n{_usage()}", file=sys.stderr)
        raise SystemExit(2)
    if argv[0] != "plot":
        use_compilation_cache()
    COMMANDS[argv[0]][0](argv[1:])


if __name__ == "__main__":
    main()
