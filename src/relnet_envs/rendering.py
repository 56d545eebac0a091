"""One renderer for both worlds: a ``Scene`` in, an RGB array or a text grid out.

Drawing is plain numpy (no pygame, no fonts), so rendering works on headless
machines and in CI. Each env describes what is where; this module decides how it
looks, so the two worlds share one visual language: walls dark, floor light,
goals and resources as squares in their agent's colour, agents as discs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (214, 39, 40),
    "blue": (31, 119, 180),
    "green": (44, 160, 44),
    "yellow": (230, 190, 0),
    "shared": (60, 170, 80),
}
FLOOR = (245, 245, 240)
WALL = (60, 60, 70)
GRID_LINE = (200, 200, 195)
CELL_PX = 48


@dataclass
class Marker:
    """A square on a cell: a goal or a resource, in ``colour``; ``faded`` when consumed."""

    cell: tuple[int, int]
    colour: str
    symbol: str
    faded: bool = False


@dataclass
class AgentMark:
    """An agent's disc; ``battery`` in [0, 1] draws a charge bar under it."""

    cell: tuple[int, int]
    colour: str
    symbol: str
    battery: float | None = None
    finished: bool = False


@dataclass
class Scene:
    rows: int
    cols: int
    walls: set[tuple[int, int]]
    markers: list[Marker] = field(default_factory=list)
    agents: list[AgentMark] = field(default_factory=list)
    caption: str = ""


def _blend(colour: tuple[int, int, int], weight: float) -> np.ndarray:
    """``colour`` mixed with the floor colour; ``weight`` 1 is the pure colour."""
    return (weight * np.array(colour) + (1 - weight) * np.array(FLOOR)).astype(np.uint8)


def render_rgb(scene: Scene) -> np.ndarray:
    """The scene as an ``(rows * 48, cols * 48, 3)`` uint8 image."""
    px = CELL_PX
    img = np.empty((scene.rows * px, scene.cols * px, 3), dtype=np.uint8)
    img[:] = FLOOR
    img[::px, :] = GRID_LINE
    img[:, ::px] = GRID_LINE
    for r, c in scene.walls:
        img[r * px : (r + 1) * px, c * px : (c + 1) * px] = WALL
    inset = px // 8
    for m in scene.markers:
        r, c = m.cell
        colour = _blend(COLOURS[m.colour], 0.25 if m.faded else 0.6)
        img[r * px + inset : (r + 1) * px - inset, c * px + inset : (c + 1) * px - inset] = colour
    yy, xx = np.mgrid[0:px, 0:px]
    centre = (px - 1) / 2
    disc = (yy - centre) ** 2 + (xx - centre) ** 2 <= (px * 0.33) ** 2
    ring = (yy - centre) ** 2 + (xx - centre) ** 2 <= (px * 0.38) ** 2
    for a in scene.agents:
        r, c = a.cell
        tile = img[r * px : (r + 1) * px, c * px : (c + 1) * px]
        tile[ring & ~disc] = (255, 255, 255) if a.finished else (30, 30, 30)
        tile[disc] = COLOURS[a.colour]
        if a.battery is not None:
            y0, x0, width = px - 6, px // 6, px - 2 * (px // 6)
            tile[y0 : y0 + 4, x0 : x0 + width] = (30, 30, 30)
            filled = round(width * min(max(a.battery, 0.0), 1.0))
            tile[y0 + 1 : y0 + 3, x0 + 1 : x0 + max(filled - 1, 1)] = (250, 250, 250)
    return img


def render_ansi(scene: Scene) -> str:
    """The scene as text: ``#`` wall, ``.`` floor, markers lower-case, agents upper-case."""
    grid = [["." for _ in range(scene.cols)] for _ in range(scene.rows)]
    for r, c in scene.walls:
        grid[r][c] = "#"
    for m in scene.markers:
        grid[m.cell[0]][m.cell[1]] = "_" if m.faded else m.symbol
    for a in scene.agents:
        grid[a.cell[0]][a.cell[1]] = a.symbol
    text = "\n".join("".join(row) for row in grid)
    return f"{text}\n{scene.caption}\n" if scene.caption else text + "\n"
