"""Typed configuration: one dataclass per component, defaults = the paper's settings.

``TrainConfig`` nests them; every field can be overridden from a YAML/JSON file
(nested mappings) or from ``key=value`` strings with dotted keys
(``learner.lr=5e-4``), and the resolved config is saved with each run
(``TrainConfig.to_dict``), so a run directory says exactly what produced it.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import json
import re
import textwrap
import types
import typing
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from relnet_marl.numerics import MODES


class ConfigError(ValueError):
    """A bad key or value; the message is meant for the user."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message ("" if it has none): what a one-line error
    report shows."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


BACKENDS = ("local", "ray")
"""Where worker jobs run: worker processes here, or Ray tasks (``relnet_marl.workers``)."""


@dataclass
class EnvConfig:
    name: str = "switch"
    """The env: a registered name (``switch``, ``resource_grid``, a plugin's), a PettingZoo
    id (``relnet/Switch-v0``), a module with ``parallel_env`` (``mpe2.simple_spread_v4``)
    or ``module:callable`` returning a ParallelEnv."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the env's constructor (``--env-arg KEY=VALUE``, values read as
    YAML scalars); a registered env adds its measured defaults under these (Switch:
    ``n_agents=2, full_observable=true``)."""
    max_steps: int | None = None
    """The horizon: episodes end after this many steps (the built-in worlds take it as
    their ``max_steps``); unset: the env's own ``max_cycles`` / ``max_steps``."""


@dataclass
class RewardConfig:
    aggregator: str = "relational"
    """How per-agent rewards become the reward the learner sees: ``relational`` (the
    graph's), ``sum`` (each agent's own) or ``team`` (every agent the team's sum: EPyMARL's
    common reward for independent learners)."""
    graph: str | None = None
    """Relational network: a registered name (``a`` ... ``i``) or a JSON/YAML file;
    unset means self-loops of weight 1 on the env's agents (= VDN)."""
    seed_graphs: dict[str, Any] = field(default_factory=dict)
    """Graphs of single seeds, in place of ``reward.graph`` for them: seed (as text) to a
    registered name, a JSON/YAML file or a graph itself (``{agents, edges}``);
    ``--set reward.seed_graphs.3=b`` sets one. One
    population whose members carry different weights, trained in one batched
    computation (``relnet sweep --train`` trains every point so); each seed's numbers are
    those of a run of that seed with its graph alone. The resolved config (and
    ``config.json``) holds every graph itself, so a file changed later cannot change a
    resumed run."""


@dataclass
class MixerConfig:
    name: str = "vdn"
    """Value mixer: ``vdn`` (sum), ``qmix`` (monotonic hyper-network), ``qmix_bounded``
    (QMIX with mixing weights bounded so ``dQ_tot / dQ_i < 1``; learns Switch where
    ``qmix`` deadlocks), ``none`` (independent)."""
    embed_dim: int = 32
    """QMIX: width of the mixing layer."""
    hypernet_dim: int = 64
    """QMIX: hidden width of the hyper-networks that produce the mixing weights."""


@dataclass
class NetworkConfig:
    kind: str = "mlp"
    """The agent network: ``mlp`` (the paper's) or ``gru`` (recurrent: encoder, GRU cell,
    Q head; trained on whole episodes), or a plugin's."""
    hidden: tuple[int, ...] | None = None
    """Hidden layer widths of each agent's MLP (ReLU); for ``gru``, (encoder, GRU) widths;
    unset: the network's own (``mlp`` 128, 128; ``gru`` 64, 64)."""
    shared: bool | None = None
    """One network for all agents, with a one-hot agent id appended to the observation;
    unset: per-agent networks, except for envs without a registry entry (shared there)."""


@dataclass
class ReplayConfig:
    capacity: int = 50_000
    """Transitions kept per seed (oldest overwritten)."""
    batch_size: int = 32
    """Transitions per gradient step, drawn uniformly from the seed's own memory."""


@dataclass
class LearnerConfig:
    lr: float | None = None
    """Adam learning rate; unset: the env's measured rate (1e-3 unless its registry entry
    says otherwise: 5e-4 for Switch with 3-4 agents and for RC-BC)."""
    gamma: float | None = None
    """Discount factor of the TD target; unset: 0.99, except for envs without a registry
    entry (0.9 there: at 0.99 LBF's greedy policies learnt to stand still)."""
    grad_steps: int | None = None
    """Gradient steps after each training episode; unset: the network's own (``mlp`` 10
    batches of transitions; ``gru`` 1 batch of whole episodes)."""
    target_every: int | None = None
    """Copy the online networks into the target networks every this many episodes;
    unset: the env's measured interval (200 unless its entry says otherwise: 20 for Switch)."""
    target_tau: float | None = None
    """Soft target updates: after every gradient step the target networks move this
    fraction of the way to the online ones (Polyak averaging; ``target_every`` is then
    unused); unset: hard copies every ``target_every`` episodes."""
    grad_clip: float | None = None
    """Max per-seed gradient L2 norm (over that seed's agent and mixer parameters);
    None = no clipping."""
    reward_scale: bool | None = None
    """Divide rewards by the root mean square of every reward the seed has collected so
    far: a sparse reward worth a fraction of 1 (LBF's) then sits on the scale Adam's step
    suits. Only a scale, never a shift, so the optimal policy is unchanged (the shift is
    ``reward_center``). Unset: off, except for envs without a registry entry (on there)."""
    reward_center: bool | None = None
    """Subtract the mean of every reward the seed has collected so far; with
    ``reward_scale`` on too, divide by their standard deviation instead of the root mean
    square (together: EPyMARL's ``standardise_rewards``). A step that earns nothing then
    costs, which changes the optimal policy wherever an episode can end early (it pays to
    end it). Unset: off."""
    double_q: bool | None = None
    """Double Q-learning in the TD target: the online networks pick each agent's next
    action, the target networks evaluate it (pymarl's QMIX). Unset: off, except for envs
    without a registry entry (on there)."""
    n_step: int | None = None
    """Steps of reward in each TD target before it bootstraps: the discounted (aggregated)
    rewards of the next n steps, then the target value n steps on; a window ends early at
    the episode's end or where an agent is cut off by a time limit (it bootstraps there).
    Sparse rewards travel back n steps per update instead of one. Unset: 1 (one-step
    Q-learning, the paper's)."""
    truncation_terminal: bool | None = None
    """Treat a truncation (a time limit: the env's, or ``env.max_steps``) as the end of the
    world: the cut transition's target is its reward alone, no bootstrap. Wrong where the
    observation has no clock (the same state is then worth less near the limit, unseen),
    but it is what EPyMARL's runner does on LBF and RWARE (its Gymnasium wrapper never
    flags a time limit): on, for numbers comparable with EPyMARL's. Unset: off."""


UNSET_FALLBACKS: dict[str, Any] = {
    "network.hidden": (128, 128),
    "network.shared": False,
    "learner.gamma": 0.99,
    "learner.double_q": False,
    "learner.reward_scale": False,
    "learner.reward_center": False,
    "learner.grad_steps": 10,
    "learner.n_step": 1,
    "learner.truncation_terminal": False,
    "learner.lr": 1e-3,
    "learner.target_every": 200,
    "exploration.anneal_fraction": 0.3,
    "exploration.eps_end": 0.05,
}
"""What a measured setting left unset is where neither the env's registry entry nor the
network says otherwise (the paper's settings); ``relnet_marl.envs.resolve_config`` fills
them in."""


def with_fallbacks(config: Any, section: str, own: Mapping[str, Any] | None = None) -> Any:
    """A copy of one section's config with its unset fields at the component's ``own``
    defaults (a network's ``defaults``), else at ``UNSET_FALLBACKS``: for a component
    built on its own, outside a trainer (``relnet_marl.envs.resolve_config`` fills a whole
    config the same way, in the same order)."""
    table = {**UNSET_FALLBACKS, **(own or {})}
    filled = {
        name: table[f"{section}.{name}"]
        for name in (f.name for f in dataclasses.fields(config))
        if getattr(config, name) is None and f"{section}.{name}" in table
    }
    return dataclasses.replace(config, **filled)


@dataclass
class ExplorationConfig:
    kind: str = "epsilon_greedy"
    """The behaviour policy (``relnet_marl.exploration``, or a plugin's):
    ``epsilon_greedy`` takes a random action with probability epsilon; ``boltzmann``
    samples softmax(Q / epsilon), the same annealed value read as a temperature (random
    where an agent's Q-values are nearly equal, greedy where they differ)."""
    eps_start: float = 1.0
    """Epsilon of the epsilon-greedy behaviour policy at episode 0."""
    eps_end: float | None = None
    """Epsilon after annealing (kept for the rest of training); unset: 0.05, except for
    envs without a registry entry (0.2 there: on LBF's 8x8-2p-2f-coop, after the agents
    have learnt to load one food, the second is a new problem, learnt only at this floor)."""
    anneal_fraction: float | None = None
    """Epsilon falls linearly over this fraction of the episode budget; unset: the env's
    measured schedule (0.3 unless its entry says otherwise: the first 400 episodes for
    Switch with 3-4 agents)."""
    restart_at_freeze: bool = False
    """Anneal again from ``eps_start`` after each freeze (``run.freeze``): the agents still
    learning face a new world (the frozen one no longer changes), and a fresh anneal lets
    them explore it instead of only refining what they learned beside a learning agent."""
    frozen_greedy: bool = False
    """Frozen agents act greedily: they learn nothing from exploring any more, so their
    random actions would only be noise in the world the others learn in."""


@dataclass
class RunConfig:
    episodes: int | None = None
    """Training episodes per seed; unset means the env's default budget."""
    seeds: tuple[int, ...] = (0,)
    """The population: one independent run per seed, trained together."""
    stream_seeds: dict[str, int] = field(default_factory=dict)
    """Members (seed as text) that draw another seed's random streams (initial weights,
    exploration, replay picks, env resets, tests, evaluations): each such member's
    numbers are that seed's. Lets one population hold several runs' seeds 0..9 under
    distinct member ids (``relnet reproduce`` merges experiments that differ only in
    their graph so, each member's graph in ``reward.seed_graphs``)."""
    test_every: int = 50
    """A greedy test every this many training episodes (and one at the end)."""
    test_episodes: int | None = None
    """Greedy episodes averaged per test and in the final result; unset: the env's
    entry's (1 for the deterministic built-in worlds, 10 for other envs)."""
    checkpoint_every: int = 1000
    """Write the checkpoint every this many episodes (and at the end)."""
    freeze: tuple[str, ...] = ()
    """``agent@episode`` entries: stop updating that agent's network after that episode."""
    workers: int | None = None
    """Worker processes the population is split over (``relnet train --workers N``): seeds
    are independent, so every seed's numbers are the same whatever the split. Unset: one
    per core this process may run on (its CPU affinity), at most one per seed (measured
    1.3x faster with two on 2 cores); a resumed run keeps the split it started with. How
    a run is run, not what it computes: it is not recorded in config.json (the run
    directory's layout shows the split)."""
    threads: int = 1
    """torch CPU threads. One is fastest here: the matrices are small, and more threads
    add synchronisation (measured 7x slower with two on a 2-core machine)."""
    tensorboard: bool = True
    """Also log to TensorBoard in the run directory when ``tensorboard`` is installed."""
    numerics: str = "native"
    """``portable``: MKL and ATen pinned to kernels every x86-64 CPU with AVX2 runs alike
    (``relnet_marl.numerics``), so a config gives the same bits on any such machine (the
    paper's presets and ``relnet reproduce`` use it); ``native``: the machine's own kernels,
    the same bits on this machine only, and measured 1.44-1.60x faster on the main job."""


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    mixer: MixerConfig = field(default_factory=MixerConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (tuples as lists), as saved in ``config.json``."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """The defaults, overridden by a nested mapping such as a config file's (a config
        read back is unresolved, whatever it holds: resolving it again is what fills a
        field added since it was written)."""
        config = TrainConfig()
        config.update(data)
        return config

    def update(self, data: object) -> None:
        """Override fields from a nested mapping; unknown keys are errors."""
        if not isinstance(data, dict):
            raise ConfigError("a config must be a mapping of sections")
        for section, values in data.items():
            if not isinstance(values, dict):
                raise ConfigError(f"config section {section!r} must be a mapping")
            if section == "env":
                values = _migrate_env_section(values)
            for key, value in values.items():
                self.set(f"{section}.{key}", value)

    def set(self, key: str, value: object) -> None:
        """Set the field ``section.name`` from a value or from command-line text;
        ``env.kwargs.NAME`` sets one env keyword argument (text read as a YAML scalar),
        ``reward.seed_graphs.SEED`` one seed's graph (a name, a file or a graph)."""
        if key.removeprefix("env.") in _LEGACY_ENV_KEYS:  # relnet 0.1's env.n_agents etc.
            key = f"env.kwargs.{key.removeprefix('env.')}"
        if key.startswith("env.kwargs."):
            name = key.removeprefix("env.kwargs.")
            if not name.isidentifier():
                raise ConfigError(f"{key}: {name!r} is not a keyword argument name")
            self.env.kwargs[name] = yaml_scalar(value) if isinstance(value, str) else value
            return
        if key.startswith("reward.seed_graphs."):
            seed = key.removeprefix("reward.seed_graphs.")
            if not seed.isdigit():
                raise ConfigError(f"{key}: {seed!r} is not a seed (a non-negative integer)")
            self.reward.seed_graphs[str(int(seed))] = value
            return
        section, _, name = key.partition(".")
        target = getattr(self, section, None) if section in _sections() else None
        if target is None or name not in {f.name for f in dataclasses.fields(target)}:
            raise ConfigError(f"unknown config key {key!r} (see `relnet train --help`)")
        kind = typing.get_type_hints(type(target))[name]
        setattr(target, name, _coerce(kind, value, key))


class ResolvedConfig(TrainConfig):
    """A ``TrainConfig`` with every setting left unset filled in, as a run trains it and
    ``config.json`` saves it. Only ``relnet_marl.envs.resolve_config`` makes one, and
    resolving one again returns a copy as it is, so a run's settings are decided once, at
    the boundary, and code that needs them decided says so by this type. It never equals
    an unresolved config, even one with the same fields (compare resolved with resolved).
    """


_LEGACY_ENV_KEYS = ("n_agents", "scenario", "full_observable", "clock")
"""``env`` fields of config files written before ``env.kwargs`` (relnet 0.1's runs)."""

_LEGACY_ACCEPTED = {
    "switch": {"n_agents", "full_observable", "clock"},
    "resource_grid": {"scenario", "clock"},
}
"""Which of them relnet 0.1's two worlds took (0.1 had no other envs)."""


def _migrate_env_section(values: dict[str, Any]) -> dict[str, Any]:
    """An old ``env`` section's world options as ``kwargs``: those its env takes, not None."""
    legacy = {k: values[k] for k in _LEGACY_ENV_KEYS if k in values}
    if not legacy:
        return values
    accepted = _LEGACY_ACCEPTED.get(str(values.get("name", EnvConfig.name)))
    kwargs = {
        k: v for k, v in legacy.items() if v is not None and (accepted is None or k in accepted)
    }
    rest = {k: v for k, v in values.items() if k not in legacy}
    return {**rest, "kwargs": {**kwargs, **rest.get("kwargs", {})}}


def yaml_scalar(text: str) -> Any:
    """Command-line text as YAML reads it: ``3`` an int, ``true`` a bool, ``[a, b]`` a list."""
    try:
        return yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        return text


def _sections() -> list[str]:
    return [f.name for f in dataclasses.fields(TrainConfig)]


def _coerce(kind: Any, value: object, key: str) -> Any:
    """``value`` (a Python value or command-line text) as an instance of ``kind``."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null", "")):
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(inner, value, key)
    if origin is tuple:
        text = isinstance(value, str)  # "" is the empty list (``--set run.freeze=`` clears it)
        items = (value.split(",") if value.strip() else []) if text else value
        if not isinstance(items, list | tuple):
            raise ConfigError(f"{key}: expected a comma-separated list, got {value!r}")
        return tuple(_coerce(args[0], v.strip() if isinstance(v, str) else v, key) for v in items)
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise ConfigError(f"{key}: expected a mapping of names to values, got {value!r}")
        return dict(value)
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "false", "0", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if kind in (int, float):
        if isinstance(value, bool) or (kind is int and isinstance(value, float)):
            raise ConfigError(f"{key}: expected {kind.__name__}, got {value!r}")
        try:
            return kind(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{key}: expected {kind.__name__}, got {value!r}") from None
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected text, got {value!r}")
        return value
    raise TypeError(f"config field type {kind!r} is not supported")  # a bug in this module


def validate(config: TrainConfig) -> None:
    """Reject settings that cannot make a run, with a message naming the setting
    (on a resolved config: ``relnet_marl.envs.resolve_config``)."""
    for ok, message in [*_run_checks(config), *_learning_checks(config)]:
        if not ok:
            raise ConfigError(message)


def _not_seeds(keys: Iterable[str], seeds: Iterable[int]) -> list[str]:
    """The keys that name no seed of ``seeds``, numbers in their order (9 before 10)."""
    stray = set(keys) - {str(s) for s in seeds}
    return sorted(stray, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))


def _run_checks(config: TrainConfig) -> list[tuple[bool, str]]:
    run, rep = config.run, config.replay
    return [
        (
            run.episodes is None or run.episodes > 0,
            f"run.episodes must be positive, got {run.episodes}",
        ),
        (len(run.seeds) > 0, "run.seeds must name at least one seed"),
        (len(set(run.seeds)) == len(run.seeds), f"run.seeds has duplicates: {list(run.seeds)}"),
        (run.threads > 0, f"run.threads must be positive, got {run.threads}"),
        (
            run.numerics in MODES,
            f"run.numerics must be one of {', '.join(MODES)}, got {run.numerics!r}",
        ),
        (run.test_every > 0, f"run.test_every must be positive, got {run.test_every}"),
        (
            run.checkpoint_every > 0,
            f"run.checkpoint_every must be positive, got {run.checkpoint_every}",
        ),
        (
            rep.capacity > 0 and rep.batch_size > 0,
            "replay.capacity and replay.batch_size must be positive",
        ),
        (
            not (stray := _not_seeds(config.reward.seed_graphs, run.seeds)),
            f"reward.seed_graphs names seeds not in run.seeds: {', '.join(stray)}",
        ),
        (
            not (lost := _not_seeds(run.stream_seeds, run.seeds)),
            f"run.stream_seeds names seeds not in run.seeds: {', '.join(lost)}",
        ),
        (
            all(type(v) is int and v >= 0 for v in run.stream_seeds.values()),
            f"run.stream_seeds: every value must be a seed (a non-negative integer), got"
            f" {run.stream_seeds}",
        ),
    ]


def _learning_checks(config: TrainConfig) -> list[tuple[bool, str]]:
    lrn, exp = config.learner, config.exploration
    return [
        (
            lrn.grad_steps is not None and lrn.grad_steps >= 0,
            f"learner.grad_steps must be >= 0, got {lrn.grad_steps}",
        ),
        (
            lrn.target_every is not None and lrn.target_every > 0,
            f"learner.target_every must be positive, got {lrn.target_every}",
        ),
        (lrn.lr is not None and lrn.lr > 0, f"learner.lr must be positive, got {lrn.lr}"),
        (
            lrn.n_step is not None and lrn.n_step >= 1,
            f"learner.n_step must be a positive integer, got {lrn.n_step}",
        ),
        (
            lrn.target_tau is None or 0.0 < lrn.target_tau <= 1.0,
            f"learner.target_tau must be in (0, 1] or none, got {lrn.target_tau}",
        ),
        (
            lrn.grad_clip is None or lrn.grad_clip > 0,
            f"learner.grad_clip must be positive or none, got {lrn.grad_clip}",
        ),
        (
            lrn.gamma is not None and 0.0 <= lrn.gamma <= 1.0,
            f"learner.gamma must be in [0, 1], got {lrn.gamma}",
        ),
        (
            exp.eps_end is not None and 0.0 <= exp.eps_end <= 1.0 and 0.0 <= exp.eps_start <= 1.0,
            "epsilons must be in [0, 1]",
        ),
        (
            exp.anneal_fraction is not None and 0.0 < exp.anneal_fraction <= 1.0,
            "exploration.anneal_fraction must be in (0, 1]",
        ),
        (
            config.run.test_episodes is None or config.run.test_episodes > 0,
            f"run.test_episodes must be positive, got {config.run.test_episodes}",
        ),
        (
            config.env.max_steps is None or config.env.max_steps > 0,
            f"env.max_steps must be positive, got {config.env.max_steps}",
        ),
        (
            config.network.hidden is not None and all(h > 0 for h in config.network.hidden),
            "network.hidden widths must be positive",
        ),
    ]


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML or JSON config file (a nested mapping of sections)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())  # YAML is a superset of JSON
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(path)!r}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(f"config file {str(path)!r} is malformed: {first}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must hold a mapping of sections")
    return data


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string right after each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in itertools.pairwise(body):
        is_doc = isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and is_doc:
            docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


_ROLE = re.compile(r":[\w.+-]+:`([^`<]*?)\s*(?:<[^`>]*>)?`")
_CODE = re.compile(r"(`+)(.+?)\1", re.DOTALL)
_STRONG = re.compile(r"\*\*(\S(?:.*?\S)?)\*\*", re.DOTALL)
_EMPHASIS = re.compile(r"(?<![\w*])\*(\S(?:[^*]*?\S)?)\*(?![\w*])")


def _role_text(match: re.Match[str]) -> str:
    target = match.group(1)
    return target[1:].rpartition(".")[2] if target.startswith("~") else target


def plain_text(doc: str) -> str:
    """Docstring text as the command line shows it: without reST/Markdown markup.

    ``:role:`x``` becomes ``x`` (``:role:`~a.b``` ``b``, ``:role:`text <target>```
    ``text``), double and single backticks are dropped around their contents, and
    ``**x**`` / ``*x*`` become ``x``; everything else is kept.
    """
    text = _ROLE.sub(_role_text, doc)
    text = _CODE.sub(r"\2", text)
    text = _STRONG.sub(r"\1", text)
    return _EMPHASIS.sub(r"\1", text)


def _documented_keys() -> Iterator[tuple[str, Any, str]]:
    """Every ``section.key`` with its default and its attribute docstring, in order."""
    default = TrainConfig()
    for section in _sections():
        sub = getattr(default, section)
        docs = field_docs(type(sub))
        for f in dataclasses.fields(sub):
            yield f"{section}.{f.name}", getattr(sub, f.name), docs.get(f.name, "")


def describe_keys(width: int = 88) -> str:
    """Every ``section.key``, its default and its docstring (as plain text, wrapped to
    ``width`` columns): the help for ``--set``."""
    lines = []
    for key, value, text in _documented_keys():
        shown = ",".join(map(str, value)) if isinstance(value, tuple) else value
        shown = "(unset)" if value is None else shown
        doc = textwrap.fill(
            plain_text(text),
            width,
            initial_indent=" " * 6,
            subsequent_indent=" " * 6,
            break_on_hyphens=False,
        )
        lines.append(f"  {key} = {shown}\n{doc}")
    return "\n".join(lines)


def config_table() -> str:
    """Every ``section.key`` as a Markdown table row (key, default, docstring): the
    table of docs/training.md, written by ``scripts/readme_tables.py``."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for key, value, text in _documented_keys():
        if value is None:
            shown = "unset"
        elif isinstance(value, tuple):
            shown = f"`{','.join(map(str, value)) or '()'}`"
        else:
            shown = f"`{json.dumps(value) if isinstance(value, bool | dict) else value}`"
        doc = re.sub(r"``(.+?)``", r"`\1`", " ".join(text.split())).replace("|", "\\|")
        rows.append(f"| `{key}` | {shown} | {doc} |")
    return "\n".join(rows)


def first_difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    """The first ``section.key`` whose value differs between two config dicts."""
    for section in sorted({*a, *b}):
        sa, sb = a.get(section, {}), b.get(section, {})
        for key in sorted({*sa, *sb}):
            if sa.get(key) != sb.get(key):
                return f"{section}.{key}: {sa.get(key)!r} vs {sb.get(key)!r}"
    return "config"
