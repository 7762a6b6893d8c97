"""Host side of a run: run directory, epoch loop with progress, metrics, graphs, checkpoints.

The host only steps through epochs: `jit(vmap(trainer.epoch))` with the state donated and,
after the epochs that evaluate, `jit(vmap(trainer.evaluate))`, then writes that epoch's rows.
Seeds are sharded over all local devices when more than one is visible (a 1-D
`jax.sharding.Mesh` over the seed axis); seed i always uses key fold_in(key(base), i), so its
result does not depend on how many seeds or devices ran beside it.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import os
import subprocess
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, SingleDeviceSharding
from jax.sharding import PartitionSpec as PS

import envs
from beag_jax import checkpoint, distributed
from beag_jax.config import TrainConfig
from beag_jax.logs import MetricsWriter, read_rows, read_run_info
from beag_jax.train import TRACED_FIELDS, TrainState, default_hparams, make_train


def make_env(cfg: TrainConfig):
    return envs.make(cfg.env, **cfg.env_kwargs())


def seed_keys(base_seed: int, seeds: list[int]) -> jax.Array:
    return jax.vmap(lambda i: jax.random.fold_in(jax.random.key(base_seed), i))(
        np.asarray(seeds, np.uint32))


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of `config_to_dict` (config.json -> TrainConfig)."""
    from beag_jax.agent import AgentConfig
    from beag_jax.buffer import BufferConfig
    from beag_jax.graph import GraphConfig
    from beag_jax.networks import NetworkConfig
    from beag_jax.planner import PlannerConfig

    d = dict(d)
    # Runs written before `warmup_envs` existed warmed up `num_envs` episodes at a time: keep
    # that, so a resumed old run counts its steps and epochs as it did.
    d.setdefault("warmup_envs", d.get("num_envs"))
    # ... and before `failure_rule` existed, every env's failure counted.
    d.setdefault("failure_rule", "per_env")
    agent = dict(d.pop("agent"))
    agent["networks"] = NetworkConfig(
        **{**agent["networks"], "hidden": tuple(agent["networks"]["hidden"])})
    graph = dict(d.pop("graph"))
    if graph.get("grid_origin") is not None:
        graph["grid_origin"] = tuple(graph["grid_origin"])
    planner = PlannerConfig(**d.pop("planner"))
    buffer = BufferConfig(**d.pop("buffer"))
    return TrainConfig(**d, agent=AgentConfig(**agent), graph=GraphConfig(**graph),
                       planner=planner, buffer=buffer)


def _seed_sharding(num_seeds: int):
    devices = jax.local_devices()
    if len(devices) <= 1 or num_seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.asarray(devices), ("seeds",)), PS("seeds"))


def code_version() -> str:
    """The commit this package runs from (BEAG_GIT_SHA wins: a copy without .git sets it)."""
    sha = os.environ.get("BEAG_GIT_SHA")
    if sha:
        return sha
    try:
        return subprocess.check_output(
            ["git", "rev-parse", "--short", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
            stderr=subprocess.DEVNULL, timeout=10).decode().strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def graph_snapshots(state: TrainState) -> dict[str, np.ndarray]:
    """Every seed's grid graph as numpy arrays with a leading seed axis, in one transfer
    (what `plots.draw_graph` draws, a seed at a time)."""
    g, visits, epoch, env_steps = jax.device_get(
        (state.graph, state.visits, state.epoch, state.env_steps))
    return dict(pos=g.pos, neighbors=g.neighbors, cut=g.cut, successes=g.successes,
                attempts=g.attempts, interval=g.interval, refine_count=g.refine_count,
                num_nodes=g.num_nodes, visits=visits, epoch=epoch, env_steps=env_steps)


def save_graph_snapshot(run_dir: str, state: TrainState, epoch: int, seeds: list[int]):
    """graphs/epoch_EEEE.npz: every seed's graph (`graph_snapshots`) and `seeds`, the seed of
    each row; `plots.load_graph_snapshot` reads one seed back."""
    os.makedirs(os.path.join(run_dir, "graphs"), exist_ok=True)
    np.savez_compressed(os.path.join(run_dir, "graphs", f"epoch_{epoch:04d}.npz"),
                        **{**graph_snapshots(state), "seeds": np.asarray(seeds),
                           "epoch": epoch})


@dataclasses.dataclass
class RunResult:
    run_dir: str
    rows: list
    epochs_done: int
    stopped_on_nonfinite: bool
    wall_s: float
    startup_s: float  # init (or restore) and compiling, before the first epoch ran
    interrupted: bool = False


def _clock_at(rows: list[dict], run_dir: str, epoch: int) -> float | None:
    """Seconds of wall-clock the run had spent when `epoch` ended: its row's time/wall_s, or
    for a run from before that field, the finished process's run_info if it ended there.
    None when unknown (then resumed rows carry time/process_s only)."""
    at = [r["time/wall_s"] for r in rows if r["epoch"] == epoch and "time/wall_s" in r]
    if at:
        return float(at[0])
    if epoch == 0:
        return 0.0
    info = read_run_info(run_dir)
    if not info.get("resumed") and info.get("epochs_done") == epoch:
        return float(info["wall_s"])
    return None


def _previous_segments(run_dir: str) -> list[dict]:
    info = read_run_info(run_dir)
    if not info:
        return []
    if "segments" in info:
        return list(info["segments"])
    if info.get("resumed") or "epochs_done" not in info:
        return []  # an older resumed process: where it started is not recorded
    return [{"git_sha": info.get("git_sha"), "device": info.get("device"),
             "epochs": [0, info["epochs_done"]], "wall_s": info.get("wall_s")}]


def train_run(
    cfg: TrainConfig,
    run_dir: str,
    seeds: int | list[int] = 1,
    base_seed: int = 0,
    resume: bool = False,
    max_epochs: int | None = None,
    checkpoint_every: int = 5,
    graph_every: int = 1,
    progress: bool = True,
    on_epoch=None,
    time_budget_s: float | None = None,
    save_checkpoints: bool = True,
    hparams: dict[str, list] | None = None,
    make_distance_fn=None,
    stop_requested=None,
) -> RunResult:
    """Train `seeds` seeds of `cfg` into `run_dir` (created); `resume` continues from its last
    checkpoint. `max_epochs` stops early (the config's epoch count stays the target), and so
    does `time_budget_s` (wall-clock seconds from the start: no epoch is begun that the last
    epoch's duration says would end past it; the last epoch is checkpointed, so `--resume`
    continues it).

    In a multi-process run (`jax.distributed.initialize` called, see beag_jax.distributed)
    each process trains its block of the seeds into RUN_DIR/process_PPP and process 0 writes
    the merged view into RUN_DIR; the returned rows are then the merged ones.

    `hparams` gives per-row values of traced fields (beag_jax.train.TRACED_FIELDS), one list
    entry per entry of `seeds` (which may then repeat a seed): one program trains every row.

    `make_distance_fn` swaps Eq. 4's distance (see `make_train`). config.json records its
    name, not the function: pass the same one again to resume such a run.

    `stop_requested`, a callable polled after each epoch, ends the run early when it returns a
    reason (a string): that epoch is checkpointed, so `--resume` loses nothing. `beag train`
    passes one that SIGTERM sets. Polling, rather than raising from the signal handler, is what
    makes the stop certain: an exception raised at an arbitrary bytecode can be swallowed (a
    finalizer, a library's callback) and the run then goes on to its end. It is also polled
    while an epoch runs (see `wait_for`), to say that the stop was heard.

    A KeyboardInterrupt (Ctrl-C; `beag train` raises one on a second SIGTERM) is heard while
    an epoch runs too: the rows and checkpoints written so far are kept and the result says
    `interrupted`. The epoch's compiled program cannot be cancelled: it runs on, and the
    interpreter's exit waits for it (a process stopped in an epoch that never ended never
    exited, as measured here), which is why `beag train` then ends with os._exit.

    Each metrics row also carries the host's clock, which is not a training metric (a resumed
    run matches an uninterrupted one in every other key): `time/process_s`, seconds since this
    process started (init and compilation included) when the epoch ended, and `time/wall_s`,
    the same summed over every process that trained the run, so that wall-clock to a success
    level stays honest across `--resume`. Time a killed process spent after its last
    checkpoint is not counted; `time/wall_s` is left out of resumed rows when an older process
    did not record its time. run_info.json's `segments` lists the processes."""
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if resume:
        check_distance_fn(run_dir, make_distance_fn, "resume")
    else:
        check_run_dir(run_dir)
    if not seed_list:
        raise ValueError(f"seeds={seeds}; must be >= 1")
    hparams = _check_hparams(cfg, hparams or {}, len(seed_list))
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every={checkpoint_every}; must be >= 1")
    if max_epochs is not None and max_epochs < 1:
        raise ValueError(f"max_epochs={max_epochs}; must be >= 1 (or None: the config's epochs)")
    if time_budget_s is not None and not time_budget_s > 0:
        raise ValueError(f"time_budget_s={time_budget_s}; must be > 0 (or None: no budget)")
    kw = dict(base_seed=base_seed, resume=resume, max_epochs=max_epochs,
              checkpoint_every=checkpoint_every, graph_every=graph_every, progress=progress,
              on_epoch=on_epoch, time_budget_s=time_budget_s, save_checkpoints=save_checkpoints,
              make_distance_fn=make_distance_fn, stop_requested=stop_requested)
    nproc = jax.process_count()
    if nproc == 1:
        return _train_seeds(cfg, run_dir, seed_list, hparams, **kw)
    if len(seed_list) < nproc:
        raise ValueError(f"seeds={len(seed_list)} for {nproc} processes; need at least one "
                         "seed per process")
    pid = jax.process_index()
    blocks = [distributed.process_seeds(list(range(len(seed_list))), p, nproc)
              for p in range(nproc)]  # row indices
    sweep_path = os.path.join(run_dir, "sweep.json")
    if resume:
        with open(sweep_path) as f:
            sweep = json.load(f)
        if sweep["blocks"] != blocks:
            raise ValueError(f"--resume {run_dir!r}: it ran with {sweep['num_processes']} "
                             f"processes; relaunch it with that many (got {nproc})")
    # refuse a bad config in every process first
    trainer = make_train(cfg, make_env(cfg), make_distance_fn)
    # every process has looked at run_dir (check_run_dir) before process 0 writes there
    distributed.barrier("run dir checked")
    if pid == 0 and not resume:
        os.makedirs(run_dir, exist_ok=True)
        _write_meta(run_dir, cfg, seed_list, base_seed, trainer, hparams, make_distance_fn)
        with open(sweep_path, "w") as f:
            json.dump({"num_processes": nproc, "seeds": seed_list, "blocks": blocks}, f)
    mine = blocks[pid]
    local = _train_seeds(cfg, distributed.process_dir(run_dir, pid),
                         [seed_list[i] for i in mine],
                         {f: [v[i] for i in mine] for f, v in hparams.items()},
                         **{**kw, "progress": progress and pid == 0})
    t_merge = time.time()
    distributed.barrier("trained")
    if pid == 0:
        distributed.merge(run_dir, nproc)
    distributed.barrier("merged")
    if pid == 0:  # the sweep's overhead: waiting for the slowest process, then merging
        info_path = os.path.join(run_dir, "run_info.json")
        with open(info_path) as f:
            info = json.load(f)
        info["barrier_and_merge_s"] = round(time.time() - t_merge, 3)
        with open(info_path, "w") as f:
            json.dump(info, f, indent=2)
    rows = read_rows(run_dir)
    return dataclasses.replace(local, run_dir=run_dir, rows=rows)


_CACHE_EVENTS = {"/jax/compilation_cache/cache_hits": "hits",
                 "/jax/compilation_cache/cache_misses": "misses"}
_cache_events = collections.Counter()


def _count_cache_event(event: str, *args, **kwargs) -> None:
    if event in _CACHE_EVENTS:
        _cache_events[_CACHE_EVENTS[event]] += 1


@functools.cache
def _listen_to_cache_events() -> None:
    jax.monitoring.register_event_listener(_count_cache_event)


def compilation_cache_counter():
    """() -> {'dir', 'hits', 'misses'} of JAX's persistent compilation cache since this call:
    run_info records it, since a program loaded from the cache makes the first epoch's
    "incl. compile" time mostly tracing (beag_jax.cli.use_compilation_cache)."""
    _listen_to_cache_events()
    start = {k: _cache_events[k] for k in _CACHE_EVENTS.values()}
    return lambda: {"dir": jax.config.jax_compilation_cache_dir,
                    **{k: _cache_events[k] - start[k] for k in start}}


COMPILE_ORDER_VAR = "BEAG_COMPILE_ORDER"
COMPILE_ORDERS = ("side_by_side", "chained")


def compile_order() -> str:
    """How `train_run` compiles its programs, from $BEAG_COMPILE_ORDER: 'side_by_side' (the
    default) starts every compile at once; 'chained' starts each once the one before is done
    (init, then the epoch, then the evaluation, which then compiles while the first epochs
    run). Side by side is what the start-up rows of this project's CPU were measured with
    (docs/planner_and_loop.md, "Start-up"); on one H100 (session 32) the epoch took 59.9 s
    to compile beside the others against 28.8 s alone, so there the epoch may be ready
    sooner chained (benchmarks/device/README.md, "Next calls, in order")."""
    order = os.environ.get(COMPILE_ORDER_VAR, "side_by_side")
    if order not in COMPILE_ORDERS:
        raise ValueError(f"{COMPILE_ORDER_VAR}={order!r}; allowed: {', '.join(COMPILE_ORDERS)}")
    return order


class Compiling:
    """`lowered.compile()` on a thread of its own: XLA compiles without holding the GIL, so
    several programs compile side by side while the host goes on (a fresh run dispatches its
    warm-up as soon as init is compiled). `after` (another Compiling, or None): start only
    once that one is done. `result()` waits for the program (raising what compiling raised);
    `seconds` is how long compiling took (None until done). A daemon thread, not a
    ThreadPoolExecutor, whose workers the interpreter's exit would wait for: Ctrl-C during
    start-up ends the process without waiting for the compiles."""

    def __init__(self, lowered, after: Compiling | None = None):
        self.seconds = None
        self._done = threading.Event()
        self._out = self._error = None
        threading.Thread(target=self._compile, args=(lowered, after), daemon=True,
                         name="beag-compile").start()

    def _compile(self, lowered, after):
        if after is not None:
            after._done.wait()
        t = time.perf_counter()
        try:
            self._out = lowered.compile()
        except BaseException as e:  # handed to result()'s caller
            self._error = e
        self.seconds = time.perf_counter() - t
        self._done.set()

    def result(self):
        self._done.wait()
        if self._error is not None:
            raise self._error
        return self._out


def wait_for(tree, while_waiting=None, max_sleep_s: float = 0.05):
    """Block until every array in `tree` is computed, in short sleeps, calling
    `while_waiting()` between them: train_run says there that a stop was heard while an epoch,
    which can take minutes, runs on to its checkpoint. (jaxlib's own blocking wait runs signal
    handlers too, as measured with jax 0.10.2, so a handler that raises gets through either
    way.) The sleep grows from 1 ms to `max_sleep_s`: a short epoch waits at most about as long
    again as it ran."""
    # (typed PRNG keys have no is_ready: the arrays computed beside them say it for them)
    leaves = [x for x in jax.tree.leaves(tree) if hasattr(x, "is_ready")]
    sleep_s = 1e-3
    while not all(x.is_ready() for x in leaves):
        if while_waiting is not None:
            while_waiting()
        time.sleep(sleep_s)
        sleep_s = min(2 * sleep_s, max_sleep_s)
    return tree


def _interrupted(reason: str, epochs_done: int, last_checkpoint: int | None,
                 run_dir: str) -> str:
    """run_info's stopped_early_reason for a stop from outside; says where --resume starts."""
    kept = "none" if last_checkpoint is None else f"epoch {last_checkpoint}"
    early = f"interrupted ({reason}) after epoch {epochs_done}; checkpoint: {kept}"
    print(f"stopping: {early}; data kept in {run_dir}")
    return early


def check_distance_fn(run_dir: str, make_distance_fn, what: str) -> None:
    """Refuse to resume or evaluate a run without the swapped distance it was trained with:
    its edge weights and plans would silently come from `cfg.edge_weights` instead."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        return
    with open(path) as f:
        recorded = json.load(f).get("make_distance_fn")
    if recorded is not None and make_distance_fn is None:
        raise ValueError(f"{run_dir!r} was trained with make_distance_fn={recorded}; {what} it "
                         "from Python with that function (make_distance_fn=... of train_run, "
                         "load_run, evaluate_run, coverage_run or trajectories_run): the "
                         "command line cannot rebuild it")


def _check_hparams(cfg: TrainConfig, hparams: dict[str, list], rows: int) -> dict[str, list]:
    """Per-row traced values: known fields, one value per row, each row a valid config."""
    if not hparams:
        return {}
    for f, v in hparams.items():
        if f not in TRACED_FIELDS:
            raise ValueError(f"hparams field {f!r} cannot vary inside one program; traced "
                             f"fields: {', '.join(TRACED_FIELDS)} (sweep the others as runs)")
        if len(v) != rows:
            raise ValueError(f"hparams[{f!r}] has {len(v)} values for {rows} seeds")
    env = make_env(cfg)
    for combo in {tuple((f, v[i]) for f, v in hparams.items()) for i in range(rows)}:
        dataclasses.replace(cfg, **dict(combo)).validate(env)
    return {f: list(v) for f, v in hparams.items()}


RUN_FILES = ("config.json", "metrics.jsonl", "checkpoints")


def run_files_in(run_dir: str) -> list[str]:
    """Which of a run's files (`RUN_FILES`) `run_dir` holds: none unless it holds a run."""
    return [f for f in RUN_FILES if os.path.exists(os.path.join(run_dir, f))]


def refuse_existing_run(run_dir: str) -> None:
    """ValueError if `run_dir` holds a run: a fresh run there would overwrite its config and
    metrics but keep its checkpoints, newer than the new run's (orbax skips saving an older
    step), so a later --resume would restore the old run."""
    found = run_files_in(run_dir)
    if found:
        raise ValueError(
            f"out={run_dir!r} already holds a run ({', '.join(found)}): continue it with "
            f"`beag train --resume {run_dir}`, or pick another --out, or remove it first"
        )


def check_run_dir(run_dir: str) -> None:
    """ValueError, before anything is written or traced, if `run_dir` holds a run
    (`refuse_existing_run`) or could not be made a writable directory."""
    refuse_existing_run(run_dir)
    there = os.path.abspath(run_dir)
    while not os.path.exists(there):  # the part of the path that exists decides
        there = os.path.dirname(there)
    if not os.path.isdir(there):
        raise ValueError(f"out={run_dir!r}: cannot be a directory ({there!r} is a file)")
    if not os.access(there, os.W_OK | os.X_OK):
        raise ValueError(f"out={run_dir!r}: cannot be written ({there!r} is not writable)")


def _write_meta(run_dir, cfg, seed_list, base_seed, trainer, hparams,
                make_distance_fn=None) -> None:
    meta = {"config": config_to_dict(cfg), "seeds": seed_list, "base_seed": base_seed,
            "hparams": hparams, "num_epochs": trainer.num_epochs,
            "steps_per_epoch": trainer.steps_per_epoch, "warmup_steps": trainer.warmup_steps,
            "episodes_per_epoch_run": cfg.episodes_per_epoch_run}
    if make_distance_fn is not None:  # cfg.edge_weights is not what priced the edges
        fn = make_distance_fn if hasattr(make_distance_fn, "__qualname__") else \
            type(make_distance_fn)  # a callable object: name its class
        meta["make_distance_fn"] = f"{fn.__module__}.{fn.__qualname__}"
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(meta, f, indent=2)


def backend_notes(cfg: TrainConfig, env, backend: str) -> list[str]:
    """What a run on `backend` ('cpu', 'gpu', ...) could do faster, said once at its start:
    on a CPU, C MuJoCo steps the MuJoCo envs inside the same compiled loop about twice as fast
    end to end as MJX (README, "Command line")."""
    from envs.physics import MujocoGoalEnv

    if backend == "cpu" and cfg.physics == "mjx" and isinstance(env, MujocoGoalEnv):
        return [f"{cfg.env} steps on MJX; on a CPU, --config.physics mujoco (C MuJoCo) trains "
                "it about 2x faster (README, Command line)"]
    return []


def _train_seeds(cfg: TrainConfig, run_dir: str, seed_list: list[int],
                 hparams: dict[str, list], base_seed: int,
                 resume: bool, max_epochs: int | None, checkpoint_every: int, graph_every: int,
                 progress: bool, on_epoch, time_budget_s: float | None,
                 save_checkpoints: bool, make_distance_fn=None,
                 stop_requested=None) -> RunResult:
    # The commit that runs is the one checked out now: a run can outlast several commits.
    sha = code_version()
    order = compile_order()  # a bad $BEAG_COMPILE_ORDER is refused before anything is traced
    env = make_env(cfg)
    # validates the config before anything is traced
    trainer = make_train(cfg, env, make_distance_fn)
    os.makedirs(run_dir, exist_ok=True)
    if not resume:
        _write_meta(run_dir, cfg, seed_list, base_seed, trainer, hparams, make_distance_fn)
        for note in cfg.rounding_notes(env) + backend_notes(cfg, env, jax.default_backend()):
            print("note:", note)
    keys = seed_keys(base_seed, seed_list)
    hp = jax.vmap(lambda i: default_hparams(cfg, env, **{f: jnp.asarray(v)[i]
                                                         for f, v in hparams.items()}))(
        jnp.arange(len(seed_list)))
    sharding = _seed_sharding(len(seed_list))
    # Committed to their device(s) as restored checkpoints are, so that a resumed run lowers the
    # very programs a fresh one did and loads them from the compilation cache.
    keys, hp = jax.device_put((keys, hp), jax.local_devices()[0] if sharding is None else sharding)
    cache_use = compilation_cache_counter()
    init_fn = jax.jit(jax.vmap(trainer.init))
    # The epoch program trains only; the evaluation is its own program, run by the host after
    # the epochs that evaluate (never changing the state), so the epoch program is smaller and
    # the host decides after an epoch whether it is the last the time budget allows.
    epoch_jit = jax.jit(jax.vmap(functools.partial(trainer.epoch, evaluate_now=False)),
                        donate_argnums=0)
    eval_jit = jax.jit(jax.vmap(trainer.evaluate))

    # Every epoch takes the state on `placement`, fresh or restored, so that a resumed run
    # lowers the very program a fresh one did and loads it from the compilation cache.
    placement = SingleDeviceSharding(jax.local_devices()[0]) if sharding is None else sharding
    t0 = time.time()
    # (no checkpoints folder at all for a run that keeps none)
    mgr = (checkpoint.manager(os.path.join(run_dir, "checkpoints"))
           if save_checkpoints or resume else None)
    start_epoch = 0

    def on_placement(spec):
        return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=placement),
                            spec)
    # Programs are lowered here and compiled on threads (XLA compiles without the GIL), side by
    # side: a fresh run's warm-up is dispatched as soon as init is compiled and runs while the
    # epoch and the evaluation still compile; the first evaluation waits for its program.
    if resume:
        if mgr.latest_step() is None:  # said before anything is compiled
            raise ValueError(f"--resume {run_dir!r}: no checkpoint found in {run_dir}/checkpoints")
        # A resumed run needs init's shapes, not its warm-up: the checkpoint holds the state.
        state_spec = on_placement(jax.eval_shape(init_fn, keys, hp))
    else:
        init_lowered = init_fn.lower(keys, hp)
        init_compiled = Compiling(init_lowered)
        state_spec = on_placement(init_lowered.out_info)
    chained = order == "chained"
    epoch_compiled = Compiling(epoch_jit.lower(state_spec),
                               after=init_compiled if chained and not resume else None)
    eval_compiled = Compiling(eval_jit.lower(state_spec),
                              after=epoch_compiled if chained else None)
    if resume:
        blank = checkpoint.blank_target(state_spec, placement)
        restored, step = checkpoint.restore(mgr, blank)
        del blank
        state, start_epoch = jax.device_put(restored, placement), int(step)
    else:  # dispatched and not waited for
        state = jax.device_put(init_compiled.result()(keys, hp), placement)
    epoch_fn = epoch_compiled.result()
    state = wait_for(state)
    init_s = time.time() - t0
    writer = MetricsWriter(run_dir, keep_through_epoch=start_epoch if resume else None)
    clock_offset = _clock_at(writer.rows, run_dir, start_epoch) if resume else 0.0
    segments = _previous_segments(run_dir) if resume else []
    last = trainer.num_epochs if max_epochs is None else min(trainer.num_epochs,
                                                             start_epoch + max_epochs)
    if not resume:
        save_graph_snapshot(run_dir, state, 0, seed_list)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=trainer.num_epochs, initial=start_epoch, unit="epoch",
                   desc=f"{cfg.env} x{len(seed_list)} seeds")
    stopped, epoch_s, eval_s, early, interrupted = False, [], [], None, False
    epochs_done = start_epoch
    last_checkpoint = start_epoch if resume else None
    announced, last_success = [], "-"

    def would_overrun(more_s: float) -> bool:
        return time_budget_s is not None and time.time() - t0 + more_s > time_budget_s

    def announce_stop():
        # said while the epoch runs, which can be minutes: the stop is heard, and how to hasten it
        if stop_requested is None or announced or not stop_requested():
            return
        announced.append(True)
        msg = (f"{stop_requested()}: stopping after epoch {epochs_done + 1}, which is running "
               "and will be checkpointed; send it again to stop now, without that epoch")
        (bar.write if bar is not None else print)(msg)
    try:
        for ep in range(start_epoch, last):
            t_ep = time.time()
            state, metrics = epoch_fn(state)
            # (the epoch program never evaluates: NaN there)
            metrics = {k: v for k, v in jax.device_get(wait_for(metrics, announce_stop)).items()
                       if not k.startswith("eval/")}
            train_s = time.time() - t_ep
            # Stop when going on, this epoch's evaluation if due and another epoch like this one
            # evaluated, would overrun the budget (the programs were compiled before, so an
            # epoch's time predicts the next); that last epoch is then evaluated. After the
            # last epoch there is no other to stop before. An evaluation not yet timed is
            # guessed at one round's time (its episodes are a round's sequential steps).
            due = cfg.evaluates_after(ep + 1, last)
            eval_guess = eval_s[-1] if eval_s else train_s / cfg.rounds_per_epoch
            out_of_time = ep + 1 < last and would_overrun(train_s + (1 + due) * eval_guess)
            evaluate_now = due or out_of_time
            if evaluate_now:
                evaluate = eval_compiled.result()
                t_eval = time.time()
                metrics.update(jax.device_get(wait_for(evaluate(state), announce_stop)))
                eval_s.append(round(time.time() - t_eval, 3))
            dt = time.time() - t_ep
            epoch_s.append(round(dt, 3))
            process_s = time.time() - t0
            metrics["time/process_s"] = np.full(len(seed_list), round(process_s, 3))
            if clock_offset is not None:
                metrics["time/wall_s"] = np.full(len(seed_list),
                                                 round(clock_offset + process_s, 3))
            rows = writer.write_epoch(ep + 1, metrics, seed_list)
            epochs_done = ep + 1
            if graph_every and (epochs_done % graph_every == 0 or epochs_done == last):
                save_graph_snapshot(run_dir, state, epochs_done, seed_list)
            nonfinite = float(np.max(metrics.get("train/nonfinite", np.zeros(1)))) > 0
            stop_reason = stop_requested() if stop_requested is not None else None
            if save_checkpoints and (epochs_done % checkpoint_every == 0 or epochs_done == last
                                     or nonfinite or out_of_time or stop_reason):
                checkpoint.save(mgr, epochs_done, state)
                last_checkpoint = epochs_done
            if evaluate_now:
                last_success = f"{np.mean(metrics['eval/success']):.2f}"
            if bar is not None:
                sps = trainer.steps_per_epoch * len(seed_list) / max(dt, 1e-9)
                # Strings, since tqdm shortens numbers (20000 -> "2e+4").
                bar.set_postfix({"env_steps": f"{int(np.mean(metrics['train/env_steps'])):,}",
                                 "steps/s": f"{sps:.0f}",
                                 "success": last_success})
                bar.update(1)
            if on_epoch is not None:
                on_epoch(epochs_done, rows)
            if nonfinite and cfg.stop_on_nonfinite:
                print(f"stopping: non-finite learner loss at epoch {epochs_done}; data and "
                      f"checkpoint kept in {run_dir}")
                stopped, early = True, "non-finite learner loss"
                break
            if out_of_time:
                early = f"time budget of {time_budget_s:.0f} s (time_budget_s)"
                print(f"stopping: time budget of {time_budget_s:.0f}s used after epoch "
                      f"{epochs_done}")
                break
            if stop_reason:
                early = _interrupted(stop_reason, epochs_done, last_checkpoint, run_dir)
                interrupted = True
                break
    except KeyboardInterrupt as e:  # Ctrl-C (or a second SIGTERM): keep what is written
        early = _interrupted(str(e) or "KeyboardInterrupt", epochs_done, last_checkpoint,
                             run_dir)
        interrupted = True
    if bar is not None:
        bar.close()
    writer.close()
    if mgr is not None:
        mgr.close()
    result = RunResult(run_dir, writer.rows, epochs_done, stopped, time.time() - t0, init_s,
                       interrupted)
    info = {"device": jax.devices()[0].device_kind, "platform": jax.devices()[0].platform,
            "num_devices": jax.local_device_count(), "jax": jax.__version__,
            "git_sha": sha,
            "cpu_count": os.cpu_count(),
            "wall_s": round(result.wall_s, 1), "startup_s": round(init_s, 1),
            "compile_order": order,
            "epoch_compile_s": round(epoch_compiled.seconds, 1),
            "eval_compile_s": (round(eval_compiled.seconds, 1)
                               if eval_compiled.seconds is not None else None),
            # (= startup_s, the name runs before startup_s read it by)
            "init_s_incl_compile_and_warmup": round(init_s, 1), "epoch_s": epoch_s,
            "eval_s": eval_s,
            "steps_per_epoch_per_seed": trainer.steps_per_epoch,
            "epochs_done": epochs_done, "seeds": seed_list, "resumed": resume,
            "stopped_on_nonfinite": stopped, "stopped_early_reason": early,
            "compilation_cache": cache_use()}
    # Every process that trained this run directory, oldest first (a killed one is missing:
    # it wrote no run_info, but its checkpointed epochs' rows carry time/process_s).
    info["segments"] = segments + [{
        "git_sha": sha, "device": info["device"], "epochs": [start_epoch, epochs_done],
        "wall_s": info["wall_s"]}]
    with open(os.path.join(run_dir, "run_info.json"), "w") as f:
        json.dump(info, f, indent=2)
    return result
