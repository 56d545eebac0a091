"""ResourceGrid (``relnet_envs.resource_grid_v0``, registered as ``relnet/ResourceGrid-v0``).

The RA-VDN paper's resource-collection grid world: agents consume resources,
push each other, and live with battery and mobility constraints. The paper never
published it; these rules make its description exact (the paper's Table I
entries come out as the exact optima of the presets, proven in the tests).

Layout notation
    A list of equal-length strings: ``.`` floor, ``#`` wall, ``R`` ``B`` ``G``
    ``Y`` the start of the red, blue, green, yellow agent (an agent takes part
    iff its letter appears), ``*`` a shared resource (any agent may consume it),
    ``r`` ``b`` ``g`` ``y`` a resource dedicated to that agent.

Agents
    Those in the layout, always ordered red, blue, green, yellow; this order
    resolves each step.

Actions
    ``Discrete(5)``: 0 DOWN, 1 LEFT, 2 UP, 3 RIGHT, 4 NOOP. An agent with a
    ``battery`` budget may take that many non-NOOP actions per episode (a bump
    into a wall spends one too); at 0 only NOOP is allowed. A ``vertical_only``
    agent may not use LEFT or RIGHT. A disallowed action is executed as NOOP and
    spends nothing. ``infos[agent]["action_mask"]`` (int8, 5 entries) says which
    actions are allowed next.

One step
    1. Agents resolve in order. A moving agent aims at the neighbouring cell:
       off the grid or a wall, it stays; a free cell (floor or resource), it
       moves; a cell holding an agent whose effective action is NOOP, it *pushes*
       that agent one cell further (if that cell is inside, not a wall and free;
       the pusher stays either way; constrained agents can be pushed in any
       direction); a cell holding a non-idle agent, it stays.
    2. Every agent on a resource it may consume, not yet consumed, consumes it
       if it has not consumed one before this episode (one per agent): +10.
    3. Every agent that did not consume this step and does not stand on a
       resource cell (consumed or not, any colour: a safe spot) gets -1 per
       resource unconsumed at the start of the step.
    4. All resources consumed: every agent terminates. Otherwise at
       ``max_steps`` every agent is truncated. Agents stay in the game after
       consuming (they can still push and block).

Rewards
    Per step, in [-(number of resources), +10].

Observations
    The same ``Box(0, 1, (4 n + k [+ 1],), float32)`` vector for every agent:
    for each agent in order ``[row / (rows - 1), col / (cols - 1), battery left /
    budget (1 without a budget), consumed (0/1)]``, then for each resource in
    reading order whether it is gone (0/1), then ``t / max_steps`` if ``clock``.
    ``state()`` is the same vector with the clock always included.

Scenarios (5 x 5, the paper's four; ``relnet_envs.resource_grid.scenarios``)
    ``rc`` resource collection; ``rc_rm`` red restricted to vertical moves;
    ``drc_rm`` dedicated resources with red restricted; ``rc_bc`` battery
    constraints (red 10, blue 5). Each preset's description says its optimum.

Options
    ``parallel_env(scenario=None, layout=None, battery=None, vertical_only=None,
    max_steps=None, render_mode=None, clock=False)``. A scenario supplies
    defaults for layout, battery, vertical_only and max_steps; every argument
    given overrides it (``vertical_only=()`` lifts a preset's restriction).
    Without a scenario or layout: ``rc``. ``max_cycles`` is accepted as
    PettingZoo's name for ``max_steps``. Render modes: ``"rgb_array"``
    (resources as squares in their agent's colour, shared ones green, consumed
    ones faded; agents as discs with a battery bar), ``"ansi"``, ``"human"``.

Seeding
    The world is deterministic; ``reset(seed=...)`` is accepted and changes nothing.

Vectorised core
    ``relnet_envs.resource_grid.ResourceGridCore`` steps batches of worlds with
    array operations; tests prove it identical to this env.
"""

from relnet_envs.resource_grid.env import ResourceGridEnv
from relnet_envs.wrappers import aec_constructors

parallel_env = ResourceGridEnv
raw_env, env = aec_constructors(ResourceGridEnv)

__all__ = ["env", "parallel_env", "raw_env"]
