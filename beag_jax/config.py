"""Frozen configs and the named presets (`paper`, `released-code`), with per-env budgets.

Every field is overridable (CLI: `--agent.lr-critic 3e-4`, library: `dataclasses.replace`).
`TrainConfig.validate(env)` refuses bad values before anything is traced, naming the field and
what is allowed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from beag_jax.agent import AgentConfig
from beag_jax.buffer import BufferConfig
from beag_jax.graph import GraphConfig
from beag_jax.networks import NetworkConfig
from beag_jax.planner import PlannerConfig

EDGE_WEIGHTS = ("critic", "euclidean", "constant")
REFINE_TRIGGERS = ("path", "released")
REFINE_CHOICES = ("any", "on_path")
FAILURE_RULES = ("per_step", "per_env", "per_round", "per_tau_t")
PRESETS = ("paper", "released-code")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    env: str = "antmaze-u"
    """Registered environment name (envs.list_envs())."""
    goal_setting: str = "fixed"
    """'fixed' (paper Figure 4: the evaluation goal every episode) or 'random' (Figure 5)."""
    num_envs: int = 8
    """Parallel environments per seed; they share one graph and one replay buffer."""
    total_env_steps: int = 1_020_000
    """Env steps per seed, warm-up included (released U-maze: 1.02M)."""
    warmup_episodes: int = 200
    """Episodes of uniform random actions before learning and planning (released: 200),
    run in whole rounds of `warmup_envs` parallel episodes (rounded up)."""
    warmup_envs: int | None = None
    """Parallel envs for the warm-up episodes. They take no policy, so batching them changes
    nothing but the wall-clock; None = all at once, at least num_envs, at most 256 and at most
    what the buffer holds besides one training round, and among those the widest that divides
    warmup_episodes if one is at least half as wide."""
    episodes_per_epoch: int = 15
    """Training episodes between evaluations (released n_cycles = 15). An epoch runs whole
    rounds of num_envs parallel episodes, floor(episodes_per_epoch / num_envs) of them and at
    least one: at the default 8 envs, 8 episodes. Give a multiple of num_envs for exactly this
    many (`beag train` says when it rounds)."""
    eval_episodes: int = 10
    """Deterministic evaluation episodes per epoch, planner in the loop."""
    eval_every: int = 1
    """Evaluate after every this many epochs, and after the last one (1 = every epoch, as the
    paper's curves). On a GPU an AntMaze evaluation is about a fifth of an epoch (its 10
    episodes are as many sequential env steps as a training round); the rows of epochs without
    one carry no eval/* keys (`trainer.train`'s metrics: NaN)."""
    episode_length: int | None = None
    """T; None = the environment's own."""
    integrator: str | None = None
    """MuJoCo integrator of the Ant and Reacher models; None = the environment's own (RK4,
    as released). 'Euler' is the faster option (tests/test_envs.py: the ant's gait stays
    close to RK4's); 'implicitfast' is also allowed."""
    max_geom_pairs: int | None = None
    """Wall contacts MJX keeps per geom-type pair in the ant mazes; None = the env's own, 8.
    Fewer are faster and may drop contacts: in C MuJoCo rollouts of ants pushed into the
    walls, keeping 6 dropped none and keeping 5 dropped some (results/wall_contact_pairs); on
    an H100 at 4096 envs the walls cost 1.27x with 6 and 1.36x with 8 (docs/environments.md).
    MJX physics only."""
    physics: str = "mjx"
    """Physics backend of the MuJoCo envs: 'mjx' (any device) or 'mujoco' (C MuJoCo, the
    released simulator, through a JAX callback inside the compiled loop: on this project's
    CPU the AntMaze-U env stepped 24x faster than on MJX at 64 envs, 6,135 against 255 env
    steps/s, and a 1-seed training epoch 2x; on a GPU each env step would be a host round
    trip). point-maze-u has its own jnp physics and takes 'mjx' only."""
    physics_threads: int | None = None
    """Threads of C MuJoCo's pool under physics='mujoco'; None = every core. Give each process
    of a multi-process sweep its share, or the pools oversubscribe the machine."""
    tau_t: int = 200
    """A waypoint not reached within tau_t steps is a failure (paper: 200; released: 100)."""
    tau_n: int = 3
    """A node is cut once it failed more than tau_n times and was never reached."""
    permanent_cut: bool = False
    """False (the paper's Eq. 5: a node with n^s > 0 has a finite weight): a cut node that an
    env then reaches leaves V_u. Parallel envs make that happen: envs timing out together cut
    a node that others reach later in the round, and FindPath routes through V_u until a
    refinement lands. True (released code): it stays cut until refined."""
    failure_rule: str = "per_step"
    """How the failures of parallel envs add up in n^a (Algorithm 1); with one env every rule
    is Algorithm 1's count. 'per_step' (default): envs timing out on a node at the same step
    add 1 (one policy's one trial, as one env's timeout is); timeouts at other steps each
    count. 'per_env': every env's timeout counts (num_envs envs timing out on a node together
    add num_envs): a round's first chases start and time out together, and on AntMaze-U that
    cut the free node (4, 0) beside the start in the first epoch of three of the four seeds
    that failed; on seeds 0-4 per_step reached 0.9 on 4 against per_env's 3, and no seed of
    ten had a free node cut in the first epoch (docs/options.md). 'per_round': a round of
    num_envs parallel episodes adds, per node, the most times any one env failed it in that
    round, so tau_n spans several rounds of learning; cuts then come later, of unreachable
    nodes too (no AntMaze-U seed of five reached 0.9). 'per_tau_t': a node's failure counts
    only once tau_t steps have passed since its last counted one, the fastest one env can
    fail it, so the tau_n + 1 failures that cut a node span at least tau_n x tau_t steps of
    learning (0 of 5 AntMaze-U seeds at 0.9)."""
    reach_radius: float | None = None
    """A waypoint is reached within this distance; None = the env's delta_r (0.5 Ant)."""
    edge_weights: str = "critic"
    """'critic' (Eq. 4, the paper), 'euclidean' or 'constant' (released)."""
    constant_weight: float = 2.0
    weight_refresh_steps: int = 50
    """Edge weights are recomputed and pending refinements applied every this many steps; a
    divisor of T is used: gcd(T, this)."""
    refine_trigger: str = "path"
    """'path': refine when no path avoids V_u (the paper); 'released': the released
    expand(), which refines every failed node when no untried node borders a reached one."""
    refine_choice: str = "any"
    """Which node of V_u Algorithm 6 refines (with refine_trigger 'path'). 'any' (the paper's
    Algorithm 6): u' drawn from all of V_u, the largest interval first, then the least often
    refined, ties at random. 'on_path': the same order, with its ties broken toward the cut
    nodes of the routes that asked for the refinement (Algorithm 5's v in P with v in V_u: the
    envs' current paths that needed V_u when the chunk's refinement is applied), then at
    random. Not the default: on AntMaze-U seeds 0-4 it gave 4 of 5 at 0.9 where the draw gave
    three, but the seed that made the difference never refined (docs/options.md,
    'Which node is refined')."""
    replan_after_refinement: bool = False
    """Algorithm 5 refines and searches again within one FindPath, so no env walks a path
    through V_u on the refined graph. Here FindPath's refinement requests are served at the
    next weight refresh; True then also flags for replanning (after timeouts, at most
    max_replans_per_step a step) every env still walking a path that needed a cut node, so it
    gets a path on the refined graph within weight_refresh_steps instead of timing out on the
    cut node (up to tau_t steps). False (the behaviour of every run so far): such an env keeps
    its path. Untested on AntMaze, hence not yet the default."""
    max_replans_per_step: int = 16
    """At most this many envs of a seed get a new FindPath in one vector step (timeouts before
    envs sitting at g); every env plans at episode start. Bounds the planner's cost per step."""
    updates_per_env_step: float = 1.0
    """Gradient steps per env step (released: 1); per vector step: round(num_envs x this)."""
    batch_size: int = 1024
    graph: GraphConfig = GraphConfig()
    planner: PlannerConfig = PlannerConfig(direct_radius=4.0)
    agent: AgentConfig = AgentConfig()
    buffer: BufferConfig = BufferConfig()
    stop_on_nonfinite: bool = True
    """Stop the run (data kept) when a learner loss is NaN/inf."""

    # ---- derived sizes -------------------------------------------------------------------
    def horizon(self, env) -> int:
        return int(self.episode_length or env.max_episode_steps)

    def chunk_length(self, env) -> int:
        return math.gcd(self.horizon(env), self.weight_refresh_steps)

    @property
    def rounds_per_epoch(self) -> int:
        return max(1, self.episodes_per_epoch // self.num_envs)

    @property
    def episodes_per_epoch_run(self) -> int:
        """Training episodes an epoch really runs (see `episodes_per_epoch`)."""
        return self.rounds_per_epoch * self.num_envs

    def evaluates_after(self, epoch, last_epoch):
        """Whether epoch `epoch` (1-based; a Python int or a traced one) ends with the
        evaluation: every `eval_every` epochs and the last (`last_epoch`)."""
        return (epoch % self.eval_every == 0) | (epoch == last_epoch)

    def rounding_notes(self, env=None) -> list[str]:
        """Where whole rounds of parallel episodes change an episode count that was asked for,
        and (given the env) where whole epochs change the env steps asked for."""
        notes = []
        if self.episodes_per_epoch_run != self.episodes_per_epoch:
            notes.append(f"an epoch runs {self.episodes_per_epoch_run} training episodes "
                         f"({self.rounds_per_epoch} round(s) of num_envs={self.num_envs}), not "
                         f"episodes_per_epoch={self.episodes_per_epoch}; give a multiple of "
                         "num_envs for exactly that many")
        if self.warmup_episodes_run != self.warmup_episodes:
            notes.append(f"the warm-up runs {self.warmup_episodes_run} episodes "
                         f"({self.warmup_rounds} round(s) of {self.warmup_parallel} parallel "
                         "envs), not warmup_episodes="
                         f"{self.warmup_episodes}")
        if env is not None:
            warm, epoch, n = self.warmup_steps(env), self.steps_per_epoch(env), self.num_epochs(env)
            if warm + n * epoch != self.total_env_steps:
                notes.append(f"the run takes {warm + n * epoch:,} env steps per seed (warm-up "
                             f"{warm:,} + {n} epoch(s) of {epoch:,}), not total_env_steps="
                             f"{self.total_env_steps:,}")
        return notes

    @property
    def warmup_parallel(self) -> int:
        if self.warmup_envs is not None:
            return self.warmup_envs
        room = self.buffer.capacity_episodes - self.num_envs
        cap = min(self.warmup_episodes, 256, room)
        # The widest batch from cap down to cap / 2 that divides warmup_episodes, so that the
        # rounds hold exactly that many (released S, pi: 500 = 2 x 250; Complex: 700 = 4 x 175).
        exact = (p for p in range(cap, (cap - 1) // 2, -1) if self.warmup_episodes % p == 0)
        return max(self.num_envs, next(exact, cap))

    @property
    def warmup_rounds(self) -> int:
        return -(-self.warmup_episodes // self.warmup_parallel)

    @property
    def warmup_episodes_run(self) -> int:
        """Warm-up episodes really run (see `warmup_episodes`)."""
        return self.warmup_rounds * self.warmup_parallel

    @property
    def updates_per_vector_step(self) -> int:
        return max(0, round(self.num_envs * self.updates_per_env_step))

    def steps_per_epoch(self, env) -> int:
        return self.episodes_per_epoch_run * self.horizon(env)

    def warmup_steps(self, env) -> int:
        return self.warmup_episodes_run * self.horizon(env)

    def num_epochs(self, env) -> int:
        return max(1, -(-(self.total_env_steps - self.warmup_steps(env))
                        // self.steps_per_epoch(env)))

    def env_kwargs(self) -> dict:
        """The constructor overrides `envs.make(self.env, ...)` gets, checked first."""
        from envs.base import INTEGRATORS, check_max_geom_pairs
        from envs.physics import PHYSICS, check_physics_threads

        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator={self.integrator!r}; allowed: None (the env's own), "
                             f"{', '.join(INTEGRATORS)}")
        if self.physics not in PHYSICS:
            raise ValueError(f"physics={self.physics!r}; allowed: {', '.join(PHYSICS)}")
        check_physics_threads(self.physics, self.physics_threads)
        kw = {"goal_setting": self.goal_setting}
        if self.episode_length is not None:
            kw["max_episode_steps"] = self.episode_length
        if self.max_geom_pairs is not None:
            check_max_geom_pairs(self.max_geom_pairs, none_means="the env's own")
            if not self.env.startswith("antmaze-") or self.physics != "mjx":
                raise ValueError(
                    f"max_geom_pairs={self.max_geom_pairs!r}: only the ant mazes on MJX physics "
                    f"keep wall pairs (env={self.env!r}, physics={self.physics!r}); leave it None")
            kw["max_geom_pairs"] = self.max_geom_pairs
        if self.env == "point-maze-u":
            if self.integrator is not None or self.physics != "mjx":
                raise ValueError("integrator, physics: point-maze-u is not a MuJoCo model; "
                                 "leave them at None and 'mjx'")
            return kw
        if self.integrator is not None:
            kw["integrator"] = self.integrator
        if self.physics != "mjx":
            kw["physics"] = self.physics
        if self.physics_threads is not None:
            kw["physics_threads"] = self.physics_threads
        return kw

    def _check_env_settings(self, env) -> None:
        """The env passed must be the one `env_kwargs` builds: train and config.json would
        otherwise disagree (a resume rebuilds the env from the config)."""
        built = env.physics_settings() if hasattr(env, "physics_settings") else {}
        # physics is always the config's (env_kwargs leaves out its default, 'mjx').
        for key, wanted in {**self.env_kwargs(), "physics": self.physics}.items():
            if key in built and built[key] != wanted:
                raise ValueError(
                    f"{key}={wanted!r}, but the environment passed was built with "
                    f"{key}={built[key]!r}: build it from the config (beag_jax.run.make_env) "
                    f"or set {key} to match")

    def validate(self, env) -> None:
        import envs as envs_registry

        if self.env not in envs_registry.list_envs():
            raise ValueError(
                f"env={self.env!r}; allowed: {', '.join(envs_registry.list_envs())}"
            )
        if getattr(env, "name", self.env) != self.env:
            raise ValueError(f"env={self.env!r}, but the environment passed is {env.name!r}: "
                             "build it from the config (beag_jax.run.make_env) or name it in "
                             "the config")
        self._check_env_settings(env)
        if self.goal_setting not in ("fixed", "random"):
            raise ValueError(f"goal_setting={self.goal_setting!r}; allowed: fixed, random")
        for name in ("num_envs", "total_env_steps", "episodes_per_epoch", "eval_episodes",
                     "eval_every", "tau_t", "batch_size", "weight_refresh_steps",
                     "max_replans_per_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}; must be >= 1")
        for name in (f.name for f in dataclasses.fields(self) if f.type == "bool"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r}; must be True or False")
        if self.warmup_episodes < 1:
            raise ValueError(f"warmup_episodes={self.warmup_episodes}; must be >= 1 (the "
                             "learner samples finished episodes)")
        if self.tau_n < 0:
            raise ValueError(f"tau_n={self.tau_n}; must be >= 0")
        t = self.horizon(env)
        if self.episode_length is not None and self.episode_length < 2:
            raise ValueError(f"episode_length={self.episode_length}; must be >= 2")
        if self.tau_t >= t:
            raise ValueError(f"tau_t={self.tau_t} must be < the episode length T={t}")
        if self.edge_weights not in EDGE_WEIGHTS:
            raise ValueError(f"edge_weights={self.edge_weights!r}; "
                             f"allowed: {', '.join(EDGE_WEIGHTS)}")
        if self.refine_trigger not in REFINE_TRIGGERS:
            raise ValueError(
                f"refine_trigger={self.refine_trigger!r}; allowed: {', '.join(REFINE_TRIGGERS)}"
            )
        if self.refine_choice not in REFINE_CHOICES:
            raise ValueError(f"refine_choice={self.refine_choice!r}; "
                             f"allowed: {', '.join(REFINE_CHOICES)}")
        if self.refine_choice != "any" and self.refine_trigger != "path":
            raise ValueError(
                f"refine_choice={self.refine_choice!r} needs refine_trigger='path' (got "
                f"{self.refine_trigger!r}, whose expand() refines every failed node)"
            )
        if self.failure_rule not in FAILURE_RULES:
            raise ValueError(f"failure_rule={self.failure_rule!r}; "
                             f"allowed: {', '.join(FAILURE_RULES)}")
        if self.updates_per_env_step < 0:
            raise ValueError(f"updates_per_env_step={self.updates_per_env_step}; must be >= 0")
        if not self.constant_weight > 0:
            raise ValueError(f"constant_weight={self.constant_weight}; must be > 0")
        if self.reach_radius is not None and not self.reach_radius > 0:
            raise ValueError(f"reach_radius={self.reach_radius}; must be > 0")
        if self.graph.tolerance <= 0:
            raise ValueError(f"graph.tolerance={self.graph.tolerance}; must be > 0")
        self.graph.validate(np.asarray(env.goal_low, float), np.asarray(env.goal_high, float))
        self.planner.validate()
        self.agent.validate()
        self.buffer.validate(self.num_envs, self.horizon(env))
        if self.warmup_envs is not None and not (
                1 <= self.warmup_envs <= self.buffer.capacity_episodes - self.num_envs):
            raise ValueError(f"warmup_envs={self.warmup_envs}; must be in [1, buffer."
                             f"capacity_episodes - num_envs = "
                             f"{self.buffer.capacity_episodes - self.num_envs}]")


# Released per-env budgets (beag_official_code.md Section 6.2): warm-up episodes, epochs.
ENV_BUDGETS = {
    "antmaze-u": (200, 100),
    "antmaze-u-easy": (200, 100),
    "antmaze-u-moderate": (200, 100),
    "antmaze-bottleneck": (200, 200),
    "antmaze-s": (500, 200),
    "antmaze-pi": (500, 200),
    "antmaze-complex": (700, 100),
    "antmaze-complex-single": (700, 100),
    "reacher3d-wall": (200, 500),
    "point-maze-u": (20, 30),
}


def _budget(env_name: str, env, episodes_per_epoch: int = 15) -> dict:
    warm, epochs = ENV_BUDGETS[env_name]
    t = env.max_episode_steps
    return {"warmup_episodes": warm, "total_env_steps": (warm + epochs * episodes_per_epoch) * t}


def paper_preset(env_name: str, env) -> TrainConfig:
    """The paper: delta0 = 4 (0.4 for the 3-D reacher), tau_t = 200, tau_n = 3, critic edge
    weights (Eq. 4), 8/26-neighbour grid, infinite weight for cut nodes, refinement when a path
    needs V_u, fixed start and goal."""
    k = env.goal_size
    delta0 = 4.0 if k == 2 else 0.4
    t = env.max_episode_steps
    tau_t = min(200, t - 1) if env_name != "point-maze-u" else 30
    max_nodes = {2: 1024, 3: 2048}[k]
    if env_name == "point-maze-u":
        return _point_maze_preset(env, tau_t)
    return TrainConfig(
        env=env_name,
        tau_t=tau_t,
        graph=GraphConfig(max_nodes=max_nodes, delta0=delta0, max_degree=32 if k == 2 else 64),
        planner=PlannerConfig(direct_radius=delta0),
        agent=AgentConfig(networks=dataclasses.replace(
            AgentConfig().networks, relative_goal=not env_name.startswith("reacher"))),
        buffer=BufferConfig(
            capacity_episodes=max(2_500_000 // t, 64),
            her_max_offset=100 if env_name.startswith("reacher") else 150,
        ),
        **_budget(env_name, env),
    )


def _point_maze_preset(env, tau_t: int) -> TrainConfig:
    """The toy point maze: the paper's planner with a small, fast learner so that the README's
    CPU run finishes in minutes (2 x 64 nets, faster targets, 4 envs, batch 256)."""
    agent = AgentConfig(networks=NetworkConfig(hidden=(64, 64)), lr_actor=1e-3,
                        target_update_every=1, polyak=0.95)
    return TrainConfig(
        env="point-maze-u", num_envs=4, batch_size=256, tau_t=tau_t, warmup_episodes=8,
        episodes_per_epoch=8, total_env_steps=8 * 100 + 25 * 800,
        graph=GraphConfig(max_nodes=256, delta0=4.0), planner=PlannerConfig(direct_radius=4.0),
        agent=agent, buffer=BufferConfig(capacity_episodes=512, her_max_offset=100),
    )


def released_preset(env_name: str, env) -> TrainConfig:
    """The released scripts: Euclidean/constant weights, odd-coordinate delta0 = 2 grids with
    4-neighbour edges (800 random nodes for U), weight 1000 for removed nodes, kept removed
    until refined, tau_t = 100, radius-2 attach, expand() refinement, random training goals
    where the scripts use them."""
    base = paper_preset(env_name, env)
    k = env.goal_size
    lo = np.asarray(env.goal_low)
    if k == 3:
        graph = GraphConfig(max_nodes=2048, delta0=0.4, grid_origin=(-1.0, -1.0, -1.0),
                            connectivity="axis", max_degree=64)
        weights, radius = "constant", 2.0
        dense_slots = None
    elif env_name.startswith("antmaze-u") or env_name == "point-maze-u":
        graph = GraphConfig(max_nodes=2048, layout="random", num_random_nodes=800,
                            random_edge_radius=2.02, max_degree=64)
        weights, radius = "constant", 2.0
        # 800 nodes within radius 2.02 have 16 neighbours (median), 24 or fewer for 99%.
        dense_slots = 24
    else:
        graph = GraphConfig(max_nodes=4096, delta0=2.0, grid_origin=tuple(lo - 1.0),
                            connectivity="axis", max_degree=32)
        weights, radius = "euclidean", 2.0
        dense_slots = None
    goal_setting = "fixed" if env_name.startswith(("reacher", "antmaze-complex")) else "random"
    # The released scripts time a waypoint out after 100 steps, half the paper's 200. The toy
    # point maze is not in them: its 100-step episodes would leave no room for a timeout, so it
    # keeps that ratio to its own paper tau_t (30 -> 15) instead.
    released_tau_t = (base.tau_t // 2 if env_name == "point-maze-u"
                      else min(100, env.max_episode_steps - 1))
    return dataclasses.replace(
        base,
        goal_setting=goal_setting,
        tau_t=released_tau_t,
        edge_weights=weights,
        constant_weight=2.0,
        refine_trigger="released",
        permanent_cut=True,
        graph=graph,
        planner=PlannerConfig(attach_rule="radius", attach_radius=radius, attach_weight=1.0,
                              flat_penalty=1000.0, dense_slots=dense_slots),
    )


def get_preset(name: str, env_name: str, env) -> TrainConfig:
    if name == "paper":
        return paper_preset(env_name, env)
    if name == "released-code":
        return released_preset(env_name, env)
    raise ValueError(f"preset={name!r}; allowed: {', '.join(PRESETS)}")
