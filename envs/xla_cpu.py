"""The XLA CPU compiler settings the trainer needs, applied when `envs` is imported.

- `--xla_cpu_use_fusion_emitters=false`. XLA CPU's fusion emitters (on by default in jaxlib
  0.10) recompute shared subexpressions down a kinematic chain once MJX's step is vmapped, so the
  cost grows about 3x per body of chain depth: MJX `kinematics` of an 8-hinge chain under
  vmap(8) takes 30 ms with them and 0.27 ms without. The 10-body Reacher3D-wall arm stepped at
  15.6 env steps/s at batch 1 and 9 at batch 64 on this project's CPU; with the emitters off,
  209.5 and 593.7 (`benchmarks/rows_cpu.jsonl`); the ant (depth 4) is unchanged and compiles
  faster, and the learner and planner run at the same speed.
- `--xla_cpu_experimental_ynn_fusion_type=` (no YNNPACK fusions). XLA hands reductions to
  YNNPACK library calls, and MJX physics and the planner are full of reductions over axes of 2
  to 4 elements (norms, quaternion products), where the call costs more than the arithmetic.
  AntMaze-U training (1 seed x 16 envs, `benchmarks/bench_train.py`) ran at 29.8, 33.7 and 28.8
  env steps/s without them against 20.4, 21.9 and 22.0 with them, alternating runs on this
  project's CPU at aeffb99, with the epoch compiling in about 48 s instead of 30-48 s.

Each flag is only added for jaxlib versions where it was checked to exist (an unknown flag in
XLA_FLAGS aborts the process), only if the user has not set it, and only before any backend is
initialised (XLA reads XLA_FLAGS once); otherwise a warning says what to set.
`BEAG_JAX_XLA_CPU_DEFAULTS=1` keeps XLA's own defaults (nothing is added).
"""

from __future__ import annotations

import os
import warnings

FLAGS = {"--xla_cpu_use_fusion_emitters": "false", "--xla_cpu_experimental_ynn_fusion_type": ""}
CHECKED_JAXLIB = ("0.10.",)
KEEP_DEFAULTS = "BEAG_JAX_XLA_CPU_DEFAULTS"


def configure() -> bool:
    """Add the flags for this process if still possible; True if they are all set."""
    import jax
    import jaxlib
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    missing = {k: v for k, v in FLAGS.items() if k not in flags}
    if not missing:
        return True
    if os.environ.get(KEEP_DEFAULTS) == "1" or not jaxlib.__version__.startswith(CHECKED_JAXLIB):
        return False
    wanted = " ".join(f"{k}={v}" for k, v in missing.items())
    if xla_bridge.backends_are_initialized():
        if jax.default_backend() == "cpu":
            warnings.warn(
                f"envs was imported after JAX started its CPU backend, so {wanted} could not "
                "be set: MJX arms with long joint chains (reacher3d-wall) will step up to 60x "
                f"slower under vmap, AntMaze training about 1.4x. Import envs first or set "
                f"XLA_FLAGS='{wanted}'.",
                stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {wanted}".strip()
    return True
