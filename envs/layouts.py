"""Maze layouts as data: cell grids from the released code (beag_official_code.md Section 2.2).

`1` = wall cell, `0` = free, `r` = robot start. Row i, column j has its centre at
(x, y) = (j * S - x_r, i * S - y_r) with S = 8 and (x_r, y_r) the start cell, so the start is the
origin. Rows are listed in the code's order (row 0 = lowest y).
"""

from __future__ import annotations

import dataclasses

import numpy as np

CELL = 8.0

U_MAZE = [
    [1, 1, 1, 1, 1],
    [1, "r", 0, 0, 1],
    [1, 1, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
]
S_MAZE = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, "r", 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 0, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 0, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
]
PI_MAZE = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, 0, "r", 1, 0, 0, 1],
    [1, 0, 1, 1, 1, 0, 1],
    [1, 0, 0, 1, 0, 0, 1],
    [1, 1, 0, 1, 0, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
]
COMPLEX_MAZE = [
    [1, 1, 1, 1, 1, 1, 1, 1, 1],
    [1, "r", 0, 0, 1, 0, 0, 0, 1],
    [1, 1, 1, 0, 1, 0, 0, 0, 1],
    [1, 0, 0, 0, 1, 1, 0, 1, 1],
    [1, 0, 1, 1, 1, 0, 0, 1, 1],
    [1, 0, 1, 0, 1, 0, 1, 1, 1],
    [1, 0, 0, 0, 0, 0, 1, 0, 1],
    [1, 0, 1, 0, 1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1, 1],
]


@dataclasses.dataclass(frozen=True)
class Layout:
    """A maze as axis-aligned wall boxes in the goal plane."""

    name: str
    walls: tuple[tuple[float, float, float, float], ...]
    """(x_min, x_max, y_min, y_max) per wall box; the ant's torso must never enter one."""
    goal_low: tuple[float, float]
    goal_high: tuple[float, float]
    start: tuple[float, float] = (0.0, 0.0)

    @property
    def walls_array(self) -> np.ndarray:
        return np.asarray(self.walls, np.float32).reshape(-1, 4)

    def free_space(self, points, margin: float = 0.0, xp=np):
        """(..., 2) points -> (...,) bool: inside the goal box and outside every (closed) wall
        box, both grown by `margin`. `xp` = numpy or jax.numpy."""
        w = xp.asarray(self.walls_array)
        x = points[..., 0:1]
        y = points[..., 1:2]
        # Closed boxes: a point on a face shared by two wall cells is inside the wall.
        inside_wall = (
            (x >= w[:, 0] - margin) & (x <= w[:, 1] + margin)
            & (y >= w[:, 2] - margin) & (y <= w[:, 3] + margin)
        )
        lo = xp.asarray(self.goal_low)
        hi = xp.asarray(self.goal_high)
        in_box = xp.all((points >= lo + margin) & (points <= hi - margin), axis=-1)
        return in_box & ~xp.any(inside_wall, axis=-1)


def wall_cells(grid) -> list[tuple[float, float]]:
    """Centres of the wall cells that touch a free cell (8-neighbourhood). Walls fully
    surrounded by other walls can never be touched, so they are not simulated."""
    rows, cols = len(grid), len(grid[0])
    (ir, jr), = [(i, j) for i in range(rows) for j in range(cols) if grid[i][j] == "r"]
    out = []
    for i in range(rows):
        for j in range(cols):
            if grid[i][j] != 1:
                continue
            touches = any(
                0 <= i + di < rows and 0 <= j + dj < cols and grid[i + di][j + dj] != 1
                for di in (-1, 0, 1)
                for dj in (-1, 0, 1)
            )
            if touches:
                out.append(((j - jr) * CELL, (i - ir) * CELL))
    return out


def layout_from_grid(name: str, grid, extra_walls=()) -> Layout:
    cells = wall_cells(grid)
    walls = tuple((x - 4, x + 4, y - 4, y + 4) for x, y in cells) + tuple(extra_walls)
    rows, cols = len(grid), len(grid[0])
    (ir, jr), = [(i, j) for i in range(rows) for j in range(cols) if grid[i][j] == "r"]
    # The free area is the interior of the outer wall ring.
    low = (-jr * CELL + 4.0, -ir * CELL + 4.0)
    high = ((cols - 1 - jr) * CELL - 4.0, (rows - 1 - ir) * CELL - 4.0)
    return Layout(name=name, walls=walls, goal_low=low, goal_high=high)


# Bottleneck: the U-maze plus two thin blocks at y = 8 leaving a 2-unit gap x in [15, 17]
# (ant_maze_bottleneck.xml: wall19 centre (13.5, 8) half (1.5, 1); wall20 (18.5, 8) half (1.5, 1)).
BOTTLENECK_EXTRA = ((12.0, 15.0, 7.0, 9.0), (17.0, 20.0, 7.0, 9.0))

LAYOUTS = {
    "u": layout_from_grid("u", U_MAZE),
    "bottleneck": layout_from_grid("bottleneck", U_MAZE, BOTTLENECK_EXTRA),
    "s": layout_from_grid("s", S_MAZE),
    "pi": layout_from_grid("pi", PI_MAZE),
    "complex": layout_from_grid("complex", COMPLEX_MAZE),
}
