"""Environment registry: `envs.make(name, **overrides)` and `envs.list_envs()`.

| name                 | robot     | goal(s)                               | T    |
|----------------------|-----------|---------------------------------------|------|
| antmaze-u            | MJX ant   | (0, 16)                               | 600  |
| antmaze-u-easy       | MJX ant   | (16, 0): end of the first corridor    | 600  |
| antmaze-u-moderate   | MJX ant   | (16, 16): after the first turn        | 600  |
| antmaze-bottleneck   | MJX ant   | (0, 16), 2-unit gap at y = 8          | 600  |
| antmaze-s            | MJX ant   | (32, 32)                              | 1000 |
| antmaze-pi           | MJX ant   | (16, 0)                               | 1000 |
| antmaze-complex      | MJX ant   | one of 4 per episode (released)       | 2000 |
| antmaze-complex-single | MJX ant | (40, 48), the farthest of the 4       | 2000 |
| reacher3d-wall       | MJX arm   | (0, 0.4, 0)                           | 100  |
| point-maze-u         | jnp point | (0, 16)                               | 100  |

The paper names U-maze easy and moderate goals without giving them and the released code has
none: we take the corridor ends before and after the U's turn, (16, 0) and (16, 16). For Complex
the paper's "most challenging goal" is unnamed; the single-goal variant uses (40, 48), the
goal with the longest route from the start among the released four.
"""

from __future__ import annotations

import contextlib
import functools
import io
from collections.abc import Callable

from envs import xla_cpu

_WARP_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_mjx_quietly() -> None:
    """Import `mujoco.mjx` without the two lines MJX 3.17 prints on stdout when its optional
    Warp backend is not installed (`Failed to import warp: ...`): every `beag` command and
    every test worker printed them, and nothing here uses Warp. Anything else printed during
    the import still shows."""
    with contextlib.redirect_stdout(io.StringIO()) as out:
        import mujoco.mjx  # noqa: F401
    for line in out.getvalue().splitlines():
        if not line.startswith(_WARP_NOTICES):
            print(line)


xla_cpu.configure()  # before any backend exists: see envs/xla_cpu.py
_import_mjx_quietly()  # before brax (envs.base) imports it

from envs.base import GOAL_SETTINGS, GoalEnv  # noqa: E402

_REGISTRY: dict[str, Callable[..., GoalEnv]] = {}


def register_environment(name: str, factory: Callable[..., GoalEnv]) -> None:
    _REGISTRY[name] = factory


def list_envs() -> list[str]:
    return sorted(_REGISTRY)


def make(name: str, **overrides) -> GoalEnv:
    """Build a registered environment; keyword overrides go to its constructor."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; valid names: {', '.join(list_envs())}")
    factory = _REGISTRY[name]
    try:
        return factory(**overrides)
    except TypeError as e:
        raise ValueError(f"bad override for {name!r}: {e}") from None


def _ant(layout, **kw):
    from envs.ant_maze import AntMaze

    return AntMaze(layout, **kw)


def _reacher(**kw):
    from envs.reacher import Reacher3DWall

    return Reacher3DWall(**kw)


def _point(**kw):
    from envs.point_maze import PointMaze

    return PointMaze("u", **kw)


for _name, _layout, _kw in (
    ("antmaze-u", "u", {}),
    ("antmaze-u-easy", "u", {"eval_goals": ((16.0, 0.0),)}),
    ("antmaze-u-moderate", "u", {"eval_goals": ((16.0, 16.0),)}),
    ("antmaze-bottleneck", "bottleneck", {"exact_start": True}),
    ("antmaze-s", "s", {"max_episode_steps": 1000}),
    ("antmaze-pi", "pi", {"max_episode_steps": 1000}),
    ("antmaze-complex", "complex", {"max_episode_steps": 2000}),
    (
        "antmaze-complex-single",
        "complex",
        {"max_episode_steps": 2000, "eval_goals": ((40.0, 48.0),)},
    ),
):
    register_environment(
        _name, functools.partial(_ant, _layout, **{"name": _name, **_kw})
    )
register_environment("reacher3d-wall", _reacher)
register_environment("point-maze-u", _point)

__all__ = ["GOAL_SETTINGS", "GoalEnv", "list_envs", "make", "register_environment"]
