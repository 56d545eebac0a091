"""The trainer's way to the worlds: one env registry, and the vectorised interface it trains on.

``--env SPEC`` (``EnvConfig.name``) is looked up in this order:

1. a name in ``ENVS`` (built in: ``switch``, ``resource_grid``; plugins add entries
   through the entry-point group ``relnet_marl.envs``, each naming an ``EnvEntry``);
2. a PettingZoo registry id (``relnet/Switch-v0``);
3. ``module:callable`` returning a PettingZoo ``ParallelEnv``;
4. ``module:EnvId``, Gymnasium's own form, or an ``EnvId`` already registered: a
   Gymnasium multi-agent env whose spaces are ``Tuple``s over agents (EPyMARL's
   ``gymma``: ``lbforaging:Foraging-8x8-2p-2f-coop-v3``, ``rware:rware-tiny-2ag-v2``),
   through ``relnet_envs.gymma``;
5. a module with a ``parallel_env`` function, PettingZoo's ``*_vN`` convention
   (``mpe2.simple_spread_v4``, ``pettingzoo.sisl.pursuit_v6``).

The trainer steps ``n`` copies of the env in lock step through a ``VecEnv``: the
registry entry's vectorised core where it has one (the fast path), any other
ParallelEnv through ``ParallelVecEnv`` (``relnet_marl.adapter``). An entry also
carries what was measured to train there: keyword arguments, an episode budget and
config settings (``resolve_config``), so the defaults are settings that work.
"""

from __future__ import annotations

import copy
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from relnet_envs.core import VectorCore
from relnet_envs.gymma import GymmaParallelEnv, is_gymma_id
from relnet_envs.resource_grid.env import ResourceGridEnv
from relnet_envs.switch.env import SwitchEnv
from relnet_marl.adapter import ParallelVecEnv
from relnet_marl.config import UNSET_FALLBACKS, ConfigError, ResolvedConfig, first_line
from relnet_marl.graphs import resolve_graph
from relnet_marl.networks import NETWORKS
from relnet_marl.registry import Registry
from relnet_marl.vec_env import CoreVecEnv, EnvError, VecEnv

if TYPE_CHECKING:
    from pettingzoo import ParallelEnv

    from relnet_marl.config import EnvConfig, TrainConfig


@dataclass(frozen=True)
class Tuned:
    """One row of an env entry's measured settings: it applies where every keyword
    argument named in ``where`` has that value (None: not given); later rows override
    earlier ones. What was measured, and how, is in ``why``."""

    where: Mapping[str, Any] = field(default_factory=dict)
    episodes: int | None = None
    """The episode budget of a run that sets no ``run.episodes``."""
    anneal_episodes: int | None = None
    """Epsilon anneals over this many episodes (``exploration.anneal_fraction`` of the
    budget, at most all of it)."""
    anneal_at_most: int | None = None
    """Epsilon's anneal (the row's fraction of the budget) lasts at most this many
    episodes: a long budget explores at the floor after that, as one of the length the
    fraction was measured at does."""
    settings: Mapping[str, Any] = field(default_factory=dict)
    """Config keys (``section.name``) measured to work there."""
    why: str = ""

    def applies(self, kwargs: Mapping[str, Any]) -> bool:
        return all(kwargs.get(key) == value for key, value in self.where.items())


@dataclass(frozen=True)
class EnvEntry:
    """How relnet builds, and trains on, one env (a registry entry)."""

    make: Callable[..., ParallelEnv]
    """The PettingZoo ``ParallelEnv`` from keyword arguments (also used for rendering)."""
    core: Callable[..., VectorCore] | None = None
    """Its vectorised core from the same keyword arguments (the fast path, and what the
    exact solver reads); None: the trainer steps env copies through the adapter."""
    defaults: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments measured to train well there; the user's ``env.kwargs`` win."""
    tuned: tuple[Tuned, ...] = ()
    """The settings measured to train well there, as a table (they fill only what the
    user left unset); without a row naming a budget, ``GENERIC_EPISODES``."""
    test_episodes: int = 10
    """Greedy episodes averaged per test: 1 for a deterministic world."""
    horizon_kwarg: str | None = None
    """The keyword argument that sets the env's time limit, through which ``env.max_steps``
    reaches it; None: the trainer cuts episodes at ``env.max_steps`` (the adapter)."""

    def budget(self, kwargs: Mapping[str, Any]) -> int:
        """The episode budget for these (complete) keyword arguments."""
        rows = [row.episodes for row in self.tuned if row.applies(kwargs) and row.episodes]
        return rows[-1] if rows else GENERIC_EPISODES

    def settings(self, kwargs: Mapping[str, Any], episodes: int) -> dict[str, Any]:
        """The measured config settings for these keyword arguments and this budget."""
        settings: dict[str, Any] = {}
        for row in (row for row in self.tuned if row.applies(kwargs)):
            settings |= row.settings
            if row.anneal_episodes is not None:
                fraction = min(1.0, row.anneal_episodes / episodes)
                settings["exploration.anneal_fraction"] = fraction
            if row.anneal_at_most is not None:
                fraction = settings["exploration.anneal_fraction"]
                settings["exploration.anneal_fraction"] = min(
                    fraction, row.anneal_at_most / episodes
                )
        return settings


GENERIC_EPISODES = 1000
"""The budget for an env with no registry entry (override with ``--episodes``)."""

GENERIC = Tuned(
    episodes=GENERIC_EPISODES,
    settings={
        "learner.gamma": 0.9,
        "learner.double_q": True,
        "learner.reward_scale": True,
        "learner.target_every": 10,
        "learner.grad_steps": 20,
        "exploration.anneal_fraction": 0.6,
        "exploration.eps_end": 0.2,
        "network.shared": True,
    },
    anneal_at_most=2000,
    why="What an env without a registry entry (LBF, RWARE, MPE, your own) trains with,"
    " measured on LBF and MPE (docs/training.md#generic-defaults-measured): the paper's"
    " settings learnt nothing on LBF's 5x5 task in 1000 episodes (team 0.07, random play"
    " 0.47); these reach 0.83 there. Epsilon anneals over at most 2000 episodes: on LBF's"
    " 8x8-2p-2f-coop at 40,000 episodes an anneal over 60% left every seed of three on"
    " the one-food plateau, where 2000 episodes took two of three past it by 20,000.",
)


def _unregistered(make: Callable[..., ParallelEnv]) -> EnvEntry:
    """The entry of an env relnet has no registry entry for: the generic settings."""
    return EnvEntry(make=make, tuned=(GENERIC,))


ENVS: Registry[EnvEntry] = Registry("env", "relnet_marl.envs")

_CROWDED_SWITCH = Tuned(
    settings={"learner.lr": 5e-4},
    anneal_episodes=400,
    why="With 3-4 agents a random move of any agent blocks the bridge for all: epsilon"
    " reaches its floor after 400 episodes, and the rate is 5e-4 (switch3-e, native Intel"
    " kernels: optimum in 9"
    " seeds of 10, 6 with 1e-3 and a 30% anneal). Switch-3/4's budget is the paper's"
    " frozen-RA-VDN length.",
)

ENVS.register(
    "switch",
    EnvEntry(
        make=SwitchEnv,
        core=lambda **kwargs: SwitchEnv(**kwargs).core,
        # Full observability (ma-gym's v1): with own positions only, MLP agents learn nothing.
        defaults={"n_agents": 2, "full_observable": True, "clock": False},
        tuned=(
            Tuned(
                episodes=10000,
                settings={"learner.target_every": 20},
                why="Switch learns with target copies every 20 episodes (with every 200 and"
                " own-position observations, RA-VDN (b) on Switch-2 learnt nothing in 1800"
                " episodes).",
            ),
            Tuned(
                {"n_agents": 2},
                episodes=6000,
                why="Who crosses first is settled in every seed by ~2700 episodes, but the"
                " second agent's exact timing (graph c: blue 3.9, not 3.8) only by ~4000.",
            ),
            replace(_CROWDED_SWITCH, where={"n_agents": 3}),
            replace(_CROWDED_SWITCH, where={"n_agents": 4}),
        ),
        test_episodes=1,
        horizon_kwarg="max_steps",
    ),
)
ENVS.register(
    "resource_grid",
    EnvEntry(
        make=ResourceGridEnv,
        core=lambda **kwargs: ResourceGridEnv(**kwargs).core,
        defaults={"clock": False},
        tuned=(
            Tuned(episodes=10000),
            Tuned(
                {"scenario": None, "layout": None},
                episodes=1500,
                why="No scenario and no layout is RC (the world's default scenario).",
            ),
            Tuned(
                {"scenario": "rc"},
                episodes=1500,
                why="RC converges in every seed by ~800 episodes.",
            ),
            Tuned({"scenario": "rc_rm"}, episodes=25000, why="The paper's budget."),
            Tuned({"scenario": "drc_rm"}, episodes=40000, why="The paper's budget."),
            Tuned(
                {"scenario": "rc_bc"},
                episodes=10000,
                settings={"learner.lr": 5e-4},
                why="RC-BC learns at 5e-4: at 1e-3 the greedy policy kept leaving the optimum"
                " late in training (at the optimum in 512 of the last 600 greedy tests with"
                " (b); 538 at 5e-4). The budget is the paper's.",
            ),
        ),
        test_episodes=1,
        horizon_kwarg="max_steps",
    ),
)


def _import(module: str, spec: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise EnvError(f"env {spec!r}: cannot import {module!r}: {exc}") from None


RWARE_BUDGET = Tuned(
    episodes=8000,
    why="RWARE's greedy robots deliver nothing in 1000 episodes (tiny-2ag, VDN and QMIX, 3"
    " seeds each, 0.00 against random play's 0.05); at 8000 episodes (the EPyMARL paper's 4M"
    " steps, 500 a episode) VDN's deliver 0.85, 0.20 and 0.05 an episode, above the paper's"
    " 0.12 at best (2026-12-24, docs/training.md#the-fields-standard-benchmarks; larger"
    " warehouses are harder, so this is their least budget too). About 47 minutes for 3"
    " seeds on 2 cores through relnet's lean RWARE.",
)
"""The budget of every ``rware-*`` id, in place of the generic one (the generic settings stay)."""


def _gymma_entry(env_id: str) -> EnvEntry:
    """A Gymnasium multi-agent id (``Tuple`` spaces over agents) through ``GymmaParallelEnv``."""
    entry = _unregistered(lambda **kwargs: GymmaParallelEnv(env_id, **kwargs))
    if env_id.startswith("rware-"):
        return replace(entry, tuned=(*entry.tuned, RWARE_BUDGET))
    return entry


def lookup(spec: str) -> EnvEntry:
    """The registry entry ``spec`` names, or an adapter-only entry for any other env spec."""
    if spec in ENVS.names():
        return ENVS.get(spec)
    import pettingzoo

    registry = getattr(pettingzoo, "parallel_registry", {})
    if spec in registry:
        return _unregistered(lambda **kwargs: pettingzoo.make("parallel", spec, **kwargs))
    if ":" in spec:
        module, _, attr = spec.partition(":")
        make = getattr(_import(module, spec), attr, None)
        if callable(make):
            return _unregistered(make)
        if is_gymma_id(attr):
            return _gymma_entry(attr)
        raise EnvError(
            f"env {spec!r}: {module!r} has no callable {attr!r} and registers no Gymnasium id"
            f" {attr!r}"
        )
    if is_gymma_id(spec):
        return _gymma_entry(spec)
    unknown = EnvError(
        f"unknown env {spec!r}: not a registered name ({', '.join(ENVS.names())}), a PettingZoo"
        " id, a Gymnasium id, a module with parallel_env, module:callable or module:EnvId"
    )
    if not all(part.isidentifier() for part in spec.split(".")):
        raise unknown
    try:
        module = importlib.import_module(spec)
    except ModuleNotFoundError as exc:
        if exc.name is not None and spec.startswith(exc.name) and "." not in spec:
            raise unknown from None
        raise EnvError(f"env {spec!r}: cannot import {spec!r}: {exc}") from None
    except ImportError as exc:
        raise EnvError(f"env {spec!r}: cannot import {spec!r}: {exc}") from None
    make = getattr(module, "parallel_env", None)
    if not callable(make):
        raise EnvError(f"env {spec!r}: the module has no parallel_env function")
    return _unregistered(make)


def env_kwargs(config: EnvConfig) -> dict[str, Any]:
    """The env's keyword arguments: the entry's measured defaults under the user's."""
    return {**lookup(config.name).defaults, **config.kwargs}


def budget(config: EnvConfig) -> int:
    """The episode budget the env's entry measured for the configured keyword arguments."""
    return lookup(config.name).budget(env_kwargs(config))


def _built_with(config: EnvConfig, entry: EnvEntry) -> dict[str, Any]:
    """The keyword arguments the env (``entry``, the configured one) is built with:
    ``env_kwargs``, and ``env.max_steps`` where the env takes its time limit as one of them."""
    kwargs = env_kwargs(config)
    name = entry.horizon_kwarg
    if config.max_steps is None or name is None:
        return kwargs
    if kwargs.get(name, config.max_steps) != config.max_steps:
        raise EnvError(
            f"env.max_steps={config.max_steps} and env.kwargs.{name}={kwargs[name]}"
            " disagree; give only one"
        )
    return {**kwargs, name: config.max_steps}


def make_env(config: EnvConfig, render_mode: str | None = None) -> ParallelEnv:
    """The configured env as a PettingZoo ParallelEnv."""
    entry = lookup(config.name)
    kwargs = _built_with(config, entry)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        return entry.make(**kwargs)
    except EnvError:
        raise
    except Exception as exc:
        first = first_line(exc) or type(exc).__name__
        raise EnvError(f"env {config.name!r} with {kwargs}: {first}") from None


def make_core(config: EnvConfig) -> VectorCore:
    """The configured env's vectorised core (what the exact solver reads)."""
    entry = lookup(config.name)
    if entry.core is None:
        raise EnvError(f"env {config.name!r} has no vectorised core (no exact solver for it)")
    kwargs = _built_with(config, entry)
    try:
        return entry.core(**kwargs)
    except (TypeError, ValueError) as exc:
        raise EnvError(f"env {config.name!r}: {exc}") from None


def make_vec_env(config: EnvConfig, n_copies: int) -> VecEnv:
    """``n_copies`` of the configured env behind the trainer's ``VecEnv`` interface."""
    if lookup(config.name).core is not None:
        return CoreVecEnv(make_core(config), n_copies)
    return ParallelVecEnv(
        lambda: make_env(config), n_copies, name=config.name, max_steps=config.max_steps
    )


def _graph_data(seed: str, spec: object) -> Mapping[str, Any]:
    """A ``reward.seed_graphs`` entry as the graph itself (a name or a file read now)."""
    if isinstance(spec, Mapping):
        return spec
    if not isinstance(spec, str):
        raise ConfigError(
            f"reward.seed_graphs.{seed}: expected a graph name, a file or a graph, got {spec!r}"
        )
    return resolve_graph(spec).to_dict()


def resolve_config(config: TrainConfig) -> ResolvedConfig:
    """A copy with every setting left unset filled in: from the env's registry entry (its
    keyword arguments, budget, measured settings), the network's defaults, then the
    trainer's fallbacks. ``run.workers`` is cleared instead: how many processes train a run
    does not change what it computes (``relnet_marl.workers.planned_workers`` decides it).
    ``Trainer`` trains (and ``config.json`` saves) the resolved config; a config resolved
    already is copied as it is."""
    if isinstance(config, ResolvedConfig):
        return copy.deepcopy(config)
    resolved = ResolvedConfig(**copy.deepcopy(vars(config)))
    resolved.run.workers = None
    entry = lookup(config.env.name)
    resolved.env.kwargs = env_kwargs(config.env)
    if resolved.run.episodes is None:
        resolved.run.episodes = entry.budget(resolved.env.kwargs)
    if resolved.run.test_episodes is None:
        resolved.run.test_episodes = entry.test_episodes
    resolved.reward.seed_graphs = {
        seed: _graph_data(seed, spec) for seed, spec in resolved.reward.seed_graphs.items()
    }
    measured = entry.settings(resolved.env.kwargs, resolved.run.episodes)
    network = getattr(NETWORKS.get(resolved.network.kind), "defaults", {})
    for key, value in {**UNSET_FALLBACKS, **network, **measured}.items():
        section, _, name = key.partition(".")
        if getattr(getattr(resolved, section), name) is None:
            resolved.set(key, value)
    return resolved
