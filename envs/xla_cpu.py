"""The one XLA CPU compiler setting the MJX environments need, applied when `envs` is imported.

XLA CPU's fusion emitters (on by default in jaxlib 0.10) recompute shared subexpressions down a
kinematic chain once MJX's step is vmapped, so the cost grows about 3x per body of chain depth:
MJX `kinematics` of an 8-hinge chain under vmap(8) takes 30 ms with them and 0.27 ms without. The
10-body Reacher3D-wall arm stepped at 15.6 env steps/s at batch 1 and 9 at batch 64 on this
project's CPU; with the emitters off, 209.5 and 593.7 (`benchmarks/rows_cpu.jsonl`); the ant
(depth 4) is unchanged and compiles faster, and the learner and planner run at the same speed.

The flag is only added for jaxlib versions where it was checked to exist (an unknown flag in
XLA_FLAGS aborts the process), only if the user has not set it, and only before any backend is
initialised (XLA reads XLA_FLAGS once); otherwise a warning says what to set.
"""

from __future__ import annotations

import os
import warnings

FLAG = "--xla_cpu_use_fusion_emitters"
CHECKED_JAXLIB = ("0.10.",)


def configure() -> bool:
    """Turn the emitters off for this process if still possible; True if the flag is set."""
    import jax
    import jaxlib
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if FLAG in flags:
        return True
    if not jaxlib.__version__.startswith(CHECKED_JAXLIB):
        return False
    if xla_bridge.backends_are_initialized():
        if jax.default_backend() == "cpu":
            warnings.warn(
                f"envs was imported after JAX started its CPU backend, so {FLAG}=false could not "
                "be set: MJX arms with long joint chains (reacher3d-wall) will step up to 60x "
                f"slower under vmap. Import envs first or set XLA_FLAGS='{FLAG}=false'.",
                stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}=false".strip()
    return True
