"""Rendering shows what is where: agents' discs, goals and resources, walls, battery."""

from __future__ import annotations

import numpy as np

from relnet_envs import resource_grid_v0, switch_v0
from relnet_envs.rendering import CELL_PX, COLOURS, WALL


def _centre(img: np.ndarray, cell: tuple[int, int]) -> tuple[int, ...]:
    r, c = cell
    return tuple(img[r * CELL_PX + CELL_PX // 2, c * CELL_PX + CELL_PX // 2])


def test_switch_rgb_shows_agents_walls_and_goals() -> None:
    env = switch_v0.parallel_env(n_agents=4, render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert img.shape == (3 * CELL_PX, 7 * CELL_PX, 3)
    assert img.dtype == np.uint8
    assert _centre(img, (0, 1)) == COLOURS["red"]
    assert _centre(img, (2, 5)) == COLOURS["yellow"]
    assert _centre(img, (0, 3)) == WALL
    goal = _centre(img, (0, 6))  # red's goal: a lighter red square
    assert goal != COLOURS["red"]
    assert goal[0] > goal[1]
    env.step({"red": 0, "blue": 4, "green": 4, "yellow": 4})
    assert _centre(env.render(), (1, 1)) == COLOURS["red"]


def test_ansi_grid() -> None:
    env = switch_v0.parallel_env(render_mode="ansi")
    env.reset()
    assert env.render().splitlines()[:3] == ["bR###Br", ".......", "..###.."]


def test_resource_grid_rgb_battery_and_consumed_resource() -> None:
    env = resource_grid_v0.parallel_env(
        layout=["R*.", "...", "B.*"], battery={"red": 4}, render_mode="rgb_array"
    )
    env.reset()
    before = env.render()
    env.step({"red": 3, "blue": 4})  # red consumes the resource at (0, 1) and spends battery
    after = env.render()
    assert _centre(after, (0, 1)) == COLOURS["red"]
    bar_row = CELL_PX - 5
    full = (before[bar_row, :CELL_PX] == 250).all(axis=1).sum()
    left = (after[bar_row, CELL_PX : 2 * CELL_PX] == 250).all(axis=1).sum()
    assert 0 < left < full  # the battery bar shrank from 4/4 to 3/4
    assert _centre(after, (2, 2)) != _centre(before, (2, 1))  # the unconsumed resource is drawn
    text = resource_grid_v0.parallel_env(
        layout=["R*.", "...", "B.*"], battery={"red": 4}, render_mode="ansi"
    )
    text.reset()
    assert text.render().splitlines() == ["R*.", "...", "B.*", "t=0, red battery 4/4"]
    text.step({"red": 3, "blue": 4})  # onto the resource, and on past it: drawn consumed
    text.step({"red": 3, "blue": 4})
    assert text.render().splitlines() == ["._R", "...", "B.*", "t=2, red battery 2/4"]
    vertical = resource_grid_v0.parallel_env(scenario="rc_rm", render_mode="ansi")
    vertical.reset()
    assert vertical.render().splitlines()[-1] == "t=0, red vertical only"


def test_no_render_mode_renders_nothing() -> None:
    env = switch_v0.parallel_env()
    env.reset()
    assert env.render() is None
