"""Search 5 x 5 ResourceGrid layouts whose exact optima are the paper's Table I entries.

The paper's layout figures are lost, so the four scenario presets of
``relnet_envs.resource_grid.scenarios`` were designed with this script:

1. enumerate every placement of the scenario's pieces (agents, resources) and of
   0, 1, ... walls on the 5 x 5 grid, keeping one layout per symmetry class
   (the full square group D4 for worlds without a vertical-only agent; the
   mirror group {id, left-right, up-down, 180 degrees} otherwise: a mirror
   keeps "vertical only" meaning vertical, a quarter turn does not);
2. keep those that pass cheap conditions derived from the target (breadth-first
   distances through the walls, e.g. "red is 2 steps from the resource, blue 4";
   necessary ones, plus a few design choices named in the code, such as "red's
   resource is one push away" in DRC-RM);
3. rank the survivors (fewest walls first, then a legibility / "tempting trap"
   key per scenario) and check them, in that order, with the exact solver
   ``relnet_envs.solver.solve`` against the target outcome sets; for DRC-RM also
   follow *every* optimal joint action forward (own backward induction below) to
   check that blue pushes red before it consumes its own resource (and, so that the
   cooperation is not a single obvious move: the push comes at step 2 or later,
   red still walks after it, and blue consumes later than it could on its own).

Targets checked (outcome sets exact, ties included):
- rc: (c) and VDN -> {red 9, blue -2}; (b) -> {red -4, blue 7}
- rc_rm (red vertical-only): (c) -> {red 7, blue -4}; (b) -> {red -4, blue 7}
- drc_rm (red vertical-only): (c) and VDN -> one outcome, both positive, push first
- rc_bc (battery red 10, blue 5): VDN and (b) -> {red 5, blue 8}

Every scenario has a wall-free solution, so walls are never needed (1-wall
enumeration of the four-piece worlds is millions of layouts: slow but possible).
The presets chosen (``scenarios.py``) are among the printed hits, up to mirroring.

Walls are only tried when no layout with fewer walls meets the targets (or
with ``--all-walls``). The first ``--limit`` hits per scenario are printed.

    python benchmarks/design_scenarios.py                    # all four scenarios
    python benchmarks/design_scenarios.py --scenario rc_bc --limit 3

Weights (team reward sum_j c_j r_j, order red, blue): graph (a) = VDN = (1, 1);
graph (b) "red cares about blue" = (1, 2); graph (c) "blue cares about red" = (2, 1).
"""

from __future__ import annotations

import argparse
import itertools
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from relnet_envs.resource_grid import GridConfig, ResourceGridCore
from relnet_envs.solver import solve

SIZE = 5
CELLS = [(r, c) for r in range(SIZE) for c in range(SIZE)]
VDN, GRAPH_B, GRAPH_C = (1, 1), (1, 2), (2, 1)
GAMMA = 0.99

Cell = tuple[int, int]
Layout = tuple[str, ...]

_M = SIZE - 1
MIRRORS: list[Callable[[int, int], Cell]] = [
    lambda r, c: (r, c),
    lambda r, c: (r, _M - c),
    lambda r, c: (_M - r, c),
    lambda r, c: (_M - r, _M - c),
]
D4: list[Callable[[int, int], Cell]] = [
    *MIRRORS,
    lambda r, c: (c, r),
    lambda r, c: (c, _M - r),
    lambda r, c: (_M - c, r),
    lambda r, c: (_M - c, _M - r),
]


def render(pieces: dict[Cell, str]) -> Layout:
    return tuple("".join(pieces.get((r, c), ".") for c in range(SIZE)) for r in range(SIZE))


def canonical(layout: Layout, group: list[Callable[[int, int], Cell]]) -> Layout:
    """The smallest image of ``layout`` under the symmetry group (its class representative)."""
    images = []
    for op in group:
        img = [["."] * SIZE for _ in range(SIZE)]
        for r, c in CELLS:
            tr, tc = op(r, c)
            img[tr][tc] = layout[r][c]
        images.append(tuple("".join(row) for row in img))
    return min(images)


def enumerate_layouts(
    pieces: str, n_walls: int, group: list[Callable[[int, int], Cell]]
) -> Iterator[Layout]:
    """Every layout with these pieces and ``n_walls`` walls, one per symmetry class."""
    seen: set[Layout] = set()
    for cells in itertools.permutations(CELLS, len(pieces)):
        placed = dict(zip(cells, pieces, strict=True))
        free = [cell for cell in CELLS if cell not in placed]
        for walls in itertools.combinations(free, n_walls):
            layout = render({**placed, **dict.fromkeys(walls, "#")})
            if layout in seen or canonical(layout, group) != layout:
                continue
            seen.add(layout)
            yield layout


def find(layout: Layout, ch: str) -> list[Cell]:
    return [(r, c) for r, c in CELLS if layout[r][c] == ch]


def distances(layout: Layout, start: Cell, vertical_only: bool = False) -> dict[Cell, int]:
    """Breadth-first step counts from ``start`` through everything but walls."""
    moves = [(1, 0), (-1, 0)] if vertical_only else [(1, 0), (-1, 0), (0, 1), (0, -1)]
    dist = {start: 0}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in moves:
            nr, nc = r + dr, c + dc
            inside = 0 <= nr < SIZE and 0 <= nc < SIZE
            if inside and layout[nr][nc] != "#" and (nr, nc) not in dist:
                dist[(nr, nc)] = dist[(r, c)] + 1
                queue.append((nr, nc))
    return dist


def far(dist: dict[Cell, int], cell: Cell) -> int:
    return dist.get(cell, 99)


# ---------------------------------------------------------------- exact checks
def outcome_set(core: ResourceGridCore, weights: tuple[int, int]) -> list[tuple[float, ...]]:
    return [tuple(o[a] for a in core.agents) for o in solve(core, weights, GAMMA).outcomes]


def optimal_events(
    core: ResourceGridCore, weights: tuple[int, int], gamma: float = GAMMA
) -> set[tuple]:
    """Follow every optimal joint action; per distinct path summary return
    ``(returns, first step red changed column, step each agent consumed)``.

    An independent backward induction (not ``relnet_envs.solver``): red is
    vertical-only in the scenarios this is used on, so a change of red's column
    can only be a push by blue.
    """
    n = core.n_agents
    joint = np.array(list(itertools.product(range(core.n_actions), repeat=n)))
    c_A = np.asarray(weights, dtype=float)
    start = int(core.encode(core.reset(1))[0])
    index, order, frontier = {start: 0}, [start], [start]
    succ, team, ends = [], [], []
    while frontier:
        state = core.decode(np.repeat(np.array(frontier), len(joint)))
        nxt, res = core.step(state, np.tile(joint, (len(frontier), 1)))
        nkeys = core.encode(nxt).reshape(len(frontier), -1)
        done = nxt.done_BA.all(axis=1).reshape(len(frontier), -1)
        rew = (res.reward_BA @ c_A).reshape(len(frontier), -1)
        new = []
        for s in range(len(frontier)):
            for k in nkeys[s][~done[s]]:
                k = int(k)
                if k not in index:
                    index[k] = len(order)
                    order.append(k)
                    new.append(k)
        for s in range(len(frontier)):
            succ.append([index.get(int(k), 0) for k in nkeys[s]])
            team.append(rew[s])
            ends.append(done[s])
        frontier = new
    succ_SJ, team_SJ, live_SJ = np.array(succ), np.array(team), ~np.array(ends)
    horizon = core.max_steps
    values = np.zeros((horizon + 1, len(order)))
    for t in range(horizon - 1, -1, -1):
        values[t] = (team_SJ + gamma * values[t + 1][succ_SJ] * live_SJ).max(axis=1)
    keys = np.array(order)
    red_col = lambda cells: cells[0] % SIZE  # noqa: E731
    layer = {(0, (0.0,) * n, None, (None,) * n)}
    summaries: set[tuple] = set()
    for t in range(horizon):
        nxt_layer = set()
        for s, ret, push, eat in layer:
            q = team_SJ[s] + gamma * values[t + 1][succ_SJ[s]] * live_SJ[s]
            best = np.nonzero(q >= q.max() - 1e-9 * max(1.0, abs(q.max())))[0]
            before = core.decode(np.repeat(keys[s], len(best)))
            after, res = core.step(before, joint[best])
            for b, j in enumerate(best):
                r = tuple(
                    round(x + float(y), 6) for x, y in zip(ret, res.reward_BA[b], strict=True)
                )
                p = push
                if p is None and red_col(after.cell_BA[b]) != red_col(before.cell_BA[b]):
                    p = t + 1
                e = tuple(
                    t + 1 if e_i is None and after.consumed_BA[b, i] else e_i
                    for i, e_i in enumerate(eat)
                )
                if not live_SJ[s, j] or t + 1 == horizon:
                    summaries.add((r, p, e))
                else:
                    nxt_layer.add((int(succ_SJ[s, j]), r, p, e))
        layer = nxt_layer
    return summaries


# ------------------------------------------------------------------ scenarios
@dataclass(frozen=True)
class Target:
    name: str
    pieces: str
    group: list[Callable[[int, int], Cell]]
    battery: dict[str, int]
    vertical_only: tuple[str, ...]
    prefilter: Callable[[Layout], tuple | None]
    """Cheap necessary conditions; returns a ranking key (smaller is better) or None."""
    check: Callable[[ResourceGridCore], str | None]
    """Exact check; returns a report line if the layout meets every target, else None."""


def _rc_pre(layout: Layout) -> tuple | None:
    (red,), (blue,), (res,) = find(layout, "R"), find(layout, "B"), find(layout, "*")
    if far(distances(layout, red), res) != 2 or far(distances(layout, blue), res) != 4:
        return None
    return ()


def _rc_check(core: ResourceGridCore) -> str | None:
    want = {GRAPH_C: [(9.0, -2.0)], GRAPH_B: [(-4.0, 7.0)], VDN: [(9.0, -2.0)]}
    got = {w: outcome_set(core, w) for w in want}
    return f"outcomes {got}" if got == want else None


def _rc_rm_pre(layout: Layout) -> tuple | None:
    (red,), (blue,), (res,) = find(layout, "R"), find(layout, "B"), find(layout, "*")
    if res in distances(layout, red, vertical_only=True):
        return None  # the resource must be out of red's reach without a push
    if far(distances(layout, blue), res) > 4:
        return None  # blue must get there by step 4 (graph (b): blue 7)
    # prefer red standing in every shortest path of blue's (the paper: under graph (b) red
    # "deviates from the blue agent's path"), then red close to the resource's column
    walled = render({**{c: layout[c[0]][c[1]] for c in CELLS}, red: "#"})
    blocks = far(distances(walled, blue), res) > far(distances(layout, blue), res)
    return (
        not blocks,
        abs(red[1] - res[1]),
        sum(abs(a - b) for a, b in zip(red, blue, strict=True)),
    )


def _rc_rm_check(core: ResourceGridCore) -> str | None:
    want = {GRAPH_C: [(7.0, -4.0)], GRAPH_B: [(-4.0, 7.0)]}
    got = {w: outcome_set(core, w) for w in want}
    return f"outcomes {got}, VDN {outcome_set(core, VDN)}" if got == want else None


def _drc_rm_pre(layout: Layout) -> tuple | None:
    (red,), (blue,) = find(layout, "R"), find(layout, "B")
    (own_r,), (own_b,) = find(layout, "r"), find(layout, "b")
    column = distances(layout, red, vertical_only=True)
    if own_r in column or own_b in column:
        return None  # red needs a push; a `b` in red's column would be a free safe spot
    if abs(own_r[1] - red[1]) != 1:
        return None  # one push away (keeps the story simple)
    to_r = abs(own_r[0] - red[0]) + 1  # lower bounds on the steps at which each can eat
    to_b = far(distances(layout, blue), own_b)
    # Heuristic bound: if red eats first at t_r and blue at t_b, red gets 10 - 2 (t_r - 1) and
    # blue 10 - 2 t_r - (t_b - 1 - t_r) (and symmetrically), so both positive needs
    # t_r + t_b <= 8 and min(t_r, t_b) <= 5 (ignoring rests on the other's resource cell).
    if to_r + to_b > 8 or min(to_r, to_b) > 5:
        return None
    # b near blue first: then helping red first is a real sacrifice for blue (a trap for VDN)
    return (to_b, to_r)


def _drc_rm_check(core: ResourceGridCore) -> str | None:
    layout = core.config.layout
    (blue,), (own_b,) = find(layout, "B"), find(layout, "b")
    alone = far(distances(layout, blue), own_b)  # when blue could eat its own, ignoring red
    lines = []
    for w in (GRAPH_C, VDN):
        got = outcome_set(core, w)
        if len(got) != 1 or min(got[0]) <= 0:
            return None  # one optimal outcome, both agents positive
        events = optimal_events(core, w)
        for _ret, push, (eat_red, eat_blue) in events:
            if push is None or eat_red is None or eat_blue is None or push >= eat_blue:
                return None  # every optimal path: blue pushes red before eating its own
            if push < 2 or eat_red <= push or eat_blue <= alone:
                return None  # red walks after the push, and blue gives up time for it
        lines.append(f"{w}: {got[0]} paths (returns, push step, eat steps) {sorted(events)}")
    return f"blue alone eats at step {alone}; " + "; ".join(lines)


def _rc_bc_pre(layout: Layout) -> tuple | None:
    (red,), (blue,) = find(layout, "R"), find(layout, "B")
    d_red, d_blue = distances(layout, red), distances(layout, blue)
    for near, far_res in itertools.permutations(find(layout, "*")):
        if (
            far(d_blue, near) == 2  # blue eats the near one at step 2
            and far(d_red, far_res) == 4  # red the far one at step 4
            and far(d_blue, far_res) > 5  # beyond blue's battery
            and far(d_red, near) <= 2  # the trap: red could grab the near one first
        ):
            return (far(d_red, near),)
    return None


def _rc_bc_check(core: ResourceGridCore) -> str | None:
    want = {VDN: [(5.0, 8.0)], GRAPH_B: [(5.0, 8.0)]}
    got = {w: outcome_set(core, w) for w in want}
    return f"outcomes {got}, graph (c) {outcome_set(core, GRAPH_C)}" if got == want else None


TARGETS = {
    t.name: t
    for t in [
        Target("rc", "RB*", D4, {}, (), _rc_pre, _rc_check),
        Target("rc_rm", "RB*", MIRRORS, {}, ("red",), _rc_rm_pre, _rc_rm_check),
        Target("drc_rm", "RBrb", MIRRORS, {}, ("red",), _drc_rm_pre, _drc_rm_check),
        Target("rc_bc", "RB**", D4, {"red": 10, "blue": 5}, (), _rc_bc_pre, _rc_bc_check),
    ]
}


def search(target: Target, max_walls: int, limit: int, max_steps: int, all_walls: bool) -> int:
    hits = 0
    for n_walls in range(max_walls + 1):
        t0 = time.time()
        ranked = []
        for layout in enumerate_layouts(target.pieces, n_walls, target.group):
            key = target.prefilter(layout)
            if key is not None:
                ranked.append((key, layout))
        ranked.sort()
        print(
            f"[{target.name}] {n_walls} walls: {len(ranked)} candidates after prefilter "
            f"({time.time() - t0:.1f}s)"
        )
        checked = 0
        for _key, layout in ranked:
            config = GridConfig.build(
                layout,
                battery=target.battery,
                vertical_only=target.vertical_only,
                max_steps=max_steps,
            )
            checked += 1
            if checked % 500 == 0:
                print(f"[{target.name}] ... {checked} checked ({time.time() - t0:.0f}s)")
            report = target.check(ResourceGridCore(config))
            if report is not None:
                hits += 1
                print(f"[{target.name}] HIT {hits} (checked {checked}):")
                print("    " + "\n    ".join(layout))
                print(f"    {report}")
                if hits >= limit:
                    return hits
        print(
            f"[{target.name}] {n_walls} walls: {checked} checked, {hits} hits so far "
            f"({time.time() - t0:.1f}s)"
        )
        if hits and not all_walls:
            return hits
    return hits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", nargs="*", default=list(TARGETS), choices=list(TARGETS))
    parser.add_argument("--max-walls", type=int, default=1)
    parser.add_argument("--limit", type=int, default=3, help="hits to print per scenario")
    parser.add_argument("--max-steps", type=int, default=20)
    parser.add_argument(
        "--all-walls", action="store_true", help="keep searching with more walls after a hit"
    )
    args = parser.parse_args()
    for name in args.scenario:
        search(TARGETS[name], args.max_walls, args.limit, args.max_steps, args.all_walls)


if __name__ == "__main__":
    main()
