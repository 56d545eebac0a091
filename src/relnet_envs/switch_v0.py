"""Switch (``relnet_envs.switch_v0``, registered as ``relnet/Switch-v0``).

The corridor world of ma-gym (``Switch2-v0`` ... ``Switch4-v3``), used by the VDN
and RA-VDN papers, reproduced step for step (tested against episodes recorded from
ma-gym itself).

World
    A 3 x 7 grid; rows 0 and 2 are walled at columns 2-4, so row 1, columns 2-4,
    is a one-cell-wide bridge between two rooms. 15 open cells.

Agents
    ``red``, ``blue``, ``green``, ``yellow`` (the first ``n_agents``, 2-4).

    ======  =======  =====
    agent   start    goal
    ======  =======  =====
    red     (0, 1)   (0, 6)
    blue    (0, 5)   (0, 0)
    green   (2, 1)   (2, 6)
    yellow  (2, 5)   (2, 0)
    ======  =======  =====

Actions
    ``Discrete(5)``: 0 DOWN, 1 LEFT, 2 UP, 3 RIGHT, 4 NOOP.

One step
    Agents resolve one after another in the order above. A live agent moves to
    its target cell if that is inside the grid, not a wall and not occupied *at
    that moment* (an agent resolved earlier has already left its old cell);
    otherwise it stays. An agent standing on its goal afterwards is finished.
    Finished agents stay on their goal, keep occupying it, and leave
    ``env.agents`` (terminated). When ``t`` reaches ``max_steps`` every remaining
    agent is truncated.

Rewards
    ``step_cost`` (-0.1) for each step of a live agent, ``goal_reward`` (+5)
    instead on the step it reaches its goal. Bounds: [-0.1, 5] per step.

Observations
    ``Box(0, 1, (d,), float32)``: ``[round(row / 2, 2), round(col / 6, 2)]`` of
    the agent's own position, then ``t / max_steps`` if ``clock``; with
    ``full_observable`` the concatenation of every agent's vector (red first), so
    d = (2 + clock) * (n_agents if full_observable else 1). ``state()`` is all
    agents' positions and the clock (``state_space``: d = 2 n_agents + 1).

Options
    ``parallel_env(n_agents=2, max_steps=50, step_cost=-0.1, goal_reward=5.0,
    full_observable=False, clock=False, render_mode=None)``. ma-gym's variants:
    v0 = defaults, v1 = ``full_observable``, v2 = ``clock``, v3 = both.
    ``max_cycles`` is accepted as PettingZoo's name for ``max_steps``.
    Render modes: ``"rgb_array"`` (goals as squares, agents as discs in their
    colours), ``"ansi"`` (text grid: ``R``/``B``/``G``/``Y`` agents, lower-case
    goals), ``"human"`` (the text grid printed).

Seeding
    The world is deterministic; ``reset(seed=...)`` is accepted and changes nothing.

Vectorised core
    ``relnet_envs.switch.SwitchCore`` steps a batch of copies with array operations
    (used by the trainer and the exact solver); tests prove it identical to this env.
"""

from relnet_envs.switch.env import SwitchEnv
from relnet_envs.wrappers import aec_constructors

parallel_env = SwitchEnv
raw_env, env = aec_constructors(SwitchEnv)

__all__ = ["env", "parallel_env", "raw_env"]
