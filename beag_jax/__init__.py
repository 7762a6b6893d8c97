"""beag-jax: BEAG (Breadth-First Exploration on Adaptive Grid, ICML 2024) in JAX/MJX."""

from beag_jax import graph, planner
from beag_jax.agent import AgentConfig, AgentState, make_agent
from beag_jax.buffer import BufferConfig, BufferState
from beag_jax.config import PRESETS, TrainConfig, get_preset, paper_preset, released_preset
from beag_jax.evaluate import SavedRun, load_run
from beag_jax.graph import GraphConfig, GraphState, shortest_paths
from beag_jax.planner import PlannerConfig
from beag_jax.train import TRACED_FIELDS, HParams, Trainer, TrainState, default_hparams, make_train
from envs import xla_cpu as _xla_cpu  # noqa: F401  (XLA CPU setting for MJX, before any backend)

__all__ = [
    "TRACED_FIELDS", "HParams", "default_hparams",
    "PRESETS", "AgentConfig", "AgentState", "BufferConfig", "BufferState", "GraphConfig",
    "GraphState", "PlannerConfig", "SavedRun", "TrainConfig", "TrainState", "Trainer", "get_preset",
    "graph", "load_run", "make_agent", "make_train", "paper_preset", "planner", "released_preset",
    "shortest_paths",
]
