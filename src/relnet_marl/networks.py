"""Per-agent Q networks for a whole population, as one batched matmul per layer.

Every parameter carries a leading seed dimension S (each seed its own networks) and,
unless parameters are shared, an agent dimension A: a layer's weight has shape
``(S, A, in, out)`` and the layer is a single ``torch.baddbmm`` over the S*A stacks.
So the cost of a forward pass barely depends on how many seeds or agents there are,
which is what makes a population of 10 seeds nearly as cheap as one.

Networks are registered in ``NETWORKS`` (``network.kind``; plugins: entry-point group
``relnet_marl.networks``), constructor signature ``(spec: NetworkSpec) ->
PopulationNetwork``. The learner trains any of them through autograd; the MLP's
hand-written backward is its fast path (``fast_backward``), tested equal to autograd.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import torch
from torch import nn

from relnet_marl.config import NetworkConfig, with_fallbacks
from relnet_marl.registry import Registry


def stacked_uniform(
    shape: Sequence[int], bound: float, generators: Sequence[torch.Generator]
) -> torch.Tensor:
    """``U(-bound, bound)`` of ``shape`` for each seed from its own generator, stacked (S, ...)."""
    draws = [torch.rand(tuple(shape), generator=g) for g in generators]
    return (torch.stack(draws) * 2.0 - 1.0) * bound


class StackedLinear(nn.Module):
    """S x G independent linear layers, ``x_SGNI -> y_SGNO``, in one ``baddbmm``.

    Initialised like ``torch.nn.Linear`` (uniform, bound ``1 / sqrt(fan_in)``), each
    seed from its own generator, so a seed's initial weights do not depend on which
    other seeds share the population.
    """

    def __init__(
        self, groups: int, fan_in: int, fan_out: int, generators: Sequence[torch.Generator]
    ) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(fan_in)
        self.weight = nn.Parameter(stacked_uniform((groups, fan_in, fan_out), bound, generators))
        self.bias = nn.Parameter(stacked_uniform((groups, 1, fan_out), bound, generators))

    def forward(self, x_SGNI: torch.Tensor) -> torch.Tensor:
        return stacked_linear(x_SGNI, self.weight, self.bias)


def stacked_linear(
    x_SGNI: torch.Tensor, w_SGIO: torch.Tensor, b_SG1O: torch.Tensor
) -> torch.Tensor:
    """``x @ w + b`` for every (seed, group) stack: one ``baddbmm``."""
    S, G, N, n_in = x_SGNI.shape
    n_out = w_SGIO.shape[-1]
    assert w_SGIO.shape == (S, G, n_in, n_out), (tuple(w_SGIO.shape), tuple(x_SGNI.shape))
    y = torch.baddbmm(
        b_SG1O.view(S * G, 1, n_out),
        x_SGNI.reshape(S * G, N, n_in),
        w_SGIO.view(S * G, n_in, n_out),
    )
    return y.view(S, G, N, n_out)


_ALIGN = 64
"""The flat buffer is padded to a multiple of this many elements. The fused Adam step
runs SIMD over the buffer and finishes the last ``len % vector width`` elements with
scalar code that rounds differently, so without padding the last seed's final biases
depended on how many seeds share the buffer: a seed trained alone drifted (by 1e-9
after a few hundred updates, then diverged) from the same seed in a population. 64
covers vector widths up to 512 bits."""


class PopulationSpec:
    """What every component spec has: one generator per seed (``generators``)."""

    generators: Sequence[torch.Generator]

    @property
    def n_seeds(self) -> int:
        return len(self.generators)


@dataclass(frozen=True)
class NetworkSpec(PopulationSpec):
    """Everything a network constructor may need about the population and the env."""

    n_agents: int
    obs_dim: int
    n_actions: int
    config: NetworkConfig
    generators: Sequence[torch.Generator]
    """One per seed, for initialising that seed's parameters."""


NETWORKS: Registry = Registry("network", "relnet_marl.networks")


class PopulationNetwork(nn.Module):
    """Base of agent networks: S seeds x A agents (or one shared network per seed).

    Subclasses build their layers from parameters whose leading dimension is S * G
    (G = A, or 1 if shared; ``StackedLinear`` and ``stacked_param`` do this), then call
    ``_flatten()``: every parameter becomes a view of one flat buffer ``flat_P``, so
    the optimiser updates the population in one fused call, and freezing or copying to
    a target network is one operation. ``params()`` gives views made now, which autograd
    tracks while ``flat_P`` requires grad (the learner's autograd path).

    Every network acts through one protocol, feed-forward or recurrent:
    ``initial_hidden(B) -> h_SABH`` (zeros; H = ``hidden_dim``, 0 for a feed-forward
    network, which has no memory), ``step(obs_SABO, h_SABH) -> (q_SABK, h_SABH)``,
    ``forget(h_SABH, live_SA)`` (a finished agent's memory zeroed), and
    ``unroll(obs_SABLO, alive_SABL) -> q_SABLK`` over whole episodes. The defaults here
    are a feed-forward network's, from ``forward(obs_SABO) -> q_SABK``.

    ``learns_from`` declares what the network learns from: single ``transitions`` or whole
    ``episodes`` (a recurrent network, which must replay the recurrence). The learner
    looks its scheme up by it (``relnet_marl.learner.SCHEMES``: the replay memory and
    the loss); nothing asks what kind a network is.
    """

    learns_from: ClassVar[str] = "transitions"
    fast_backward: ClassVar[bool] = False
    """True for a network with a hand-written ``forward_with_inputs`` / ``backward``."""
    hidden_dim = 0
    """Size of a recurrent network's per-agent hidden state (0: none)."""

    def __init__(self, spec: NetworkSpec) -> None:
        super().__init__()
        self.n_seeds, self.n_agents = spec.n_seeds, spec.n_agents
        self.obs_dim, self.n_actions = spec.obs_dim, spec.n_actions
        self.shared = bool(with_fallbacks(spec.config, "network").shared)
        self.groups = 1 if self.shared else self.n_agents
        self.in_dim = self.obs_dim + (self.n_agents if self.shared else 0)
        self.register_buffer("agent_id_AA", torch.eye(self.n_agents), persistent=False)

    def _flatten(self) -> None:
        """Move every parameter into one new flat buffer and make the parameters its views."""
        params = list(self.parameters())
        for name, p in self.named_parameters():
            assert p.shape[:2] == (self.n_seeds, self.groups), (name, tuple(p.shape))
        # Computed on as (S * G, ...) stacks: one batched matmul over seeds and agents.
        self._shapes = [(p.shape[0] * p.shape[1], *p.shape[2:]) for p in params]
        self._names = [name for name, _ in self.named_parameters()]
        used = [p.detach().reshape(-1) for p in params]
        padding = torch.zeros(self.n_params - sum(u.numel() for u in used))
        self.flat_P = torch.cat([*used, padding])
        for p, view in zip(params, self.views(self.flat_P), strict=True):
            p.data = view.view(p.shape)
            p.requires_grad_(False)
        self._wb = self.views(self.flat_P)

    def views(self, flat_P: torch.Tensor) -> list[torch.Tensor]:
        """``flat_P`` (or a gradient laid out like it) cut into the parameters, each as
        ``(S * G, ...)``, in ``self.parameters()`` order."""
        assert flat_P.shape == (self.n_params,), (tuple(flat_P.shape), self.n_params)
        out, offset = [], 0
        for shape in self._shapes:
            size = math.prod(shape)
            out.append(flat_P[offset : offset + size].view(shape))
            offset += size
        return out

    def params(self) -> list[torch.Tensor]:
        """The parameters as fresh views of ``flat_P`` (tracked by autograd when it is)."""
        return self.views(self.flat_P) if self.flat_P.requires_grad else self._wb

    def members_flat(self, flat_P: torch.Tensor, members: Sequence[int]) -> torch.Tensor:
        """``flat_P`` (or anything laid out like it: Adam's moments) cut to the seeds at
        positions ``members``, laid out as a population of just them lays it out."""
        pieces = [
            view.view(self.n_seeds, -1)[list(members)].reshape(-1) for view in self.views(flat_P)
        ]
        used = sum(p.numel() for p in pieces)
        return torch.cat([*pieces, flat_P.new_zeros(-(-used // _ALIGN) * _ALIGN - used)])

    @property
    def n_params(self) -> int:
        """The flat buffer's length: every parameter, padded to a multiple of ``_ALIGN``."""
        used = sum(math.prod(shape) for shape in self._shapes)
        return -(-used // _ALIGN) * _ALIGN

    def clone(self) -> PopulationNetwork:
        """An independent copy with its own flat buffer (a plain deepcopy would clone each
        parameter separately and lose the flat layout)."""
        other = copy.deepcopy(self)
        other._flatten()
        return other

    def _inputs(self, obs_SABO: torch.Tensor) -> torch.Tensor:
        """The first layer's input ``x_GNI`` with G = S * groups, N = (A if shared) * B."""
        S, A, B, n_obs = obs_SABO.shape
        assert (self.n_seeds, self.n_agents, self.obs_dim) == (S, A, n_obs), (
            tuple(obs_SABO.shape),
            (self.n_seeds, self.n_agents, "B", self.obs_dim),
        )
        if self.shared:
            ids_SABA = self.agent_id_AA.view(1, A, 1, A).expand(S, A, B, A)
            return torch.cat([obs_SABO, ids_SABA], dim=3).view(S, A * B, n_obs + A)
        return obs_SABO.reshape(S * A, B, n_obs)

    def initial_hidden(self, batch: int) -> torch.Tensor:
        """``h_SABH`` at the start of an episode: zeros (no memory at all if H = 0)."""
        return torch.zeros(self.n_seeds, self.n_agents, batch, self.hidden_dim)

    def step(
        self, obs_SABO: torch.Tensor, h_SABH: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step (acting): ``q_SABK`` and the next hidden state (a feed-forward
        network's is the empty one it was given)."""
        return self(obs_SABO), h_SABH

    def forget(self, h_SABH: torch.Tensor, live_SA: np.ndarray) -> torch.Tensor:
        """The hidden state with the memory of agents no longer live zeroed (acting runs
        the recurrence training's unroll runs); nothing to forget without memory."""
        return h_SABH

    def unroll(self, obs_SABLO: torch.Tensor, alive_SABL: torch.Tensor) -> torch.Tensor:
        """``q_SABLK`` over whole episodes: without memory, every step on its own."""
        S, A, B, L, n_obs = obs_SABLO.shape
        return self(obs_SABLO.reshape(S, A, B * L, n_obs)).view(S, A, B, L, self.n_actions)

    def agent_mask(self, agents: Sequence[int]) -> torch.Tensor:
        """A bool mask over ``flat_P`` selecting the given agents' parameters.

        Used to freeze agents; impossible with shared parameters, where every agent's
        behaviour lives in the same weights.
        """
        if self.shared:
            raise ValueError(
                "freezing single agents needs per-agent networks (network.shared=false)"
            )
        select_A = torch.zeros(self.n_agents, dtype=torch.bool)
        select_A[list(agents)] = True
        mask_P = torch.zeros(self.n_params, dtype=torch.bool)
        for view in self.views(mask_P):
            view.view(self.n_seeds, self.n_agents, -1).copy_(select_A.view(1, -1, 1))
        return mask_P


def stacked_param(
    groups: int, shape: Sequence[int], bound: float, generators: Sequence[torch.Generator]
) -> nn.Parameter:
    """A ``(S, groups, *shape)`` parameter, ``U(-bound, bound)`` from each seed's generator."""
    return nn.Parameter(stacked_uniform((groups, *shape), bound, generators))


class AgentNetworks(PopulationNetwork):
    """Q-value MLPs for S seeds x A agents: ``obs_SABO -> q_SABK``, with a hand-written backward.

    With ``shared=True`` all agents of a seed use one network (G = 1) and a one-hot
    agent id is appended to each observation, so the agents can still act differently.
    The parameters do not require grad: autograd's per-op bookkeeping costs more than the
    arithmetic at these sizes, so ``backward`` computes the gradient by hand (the layers
    are ``baddbmm`` + ReLU: a few ``bmm`` s) into a flat gradient laid out like ``flat_P``.
    """

    fast_backward = True

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        n_actions: int,
        hidden: Sequence[int],
        generators: Sequence[torch.Generator],
        shared: bool = False,
    ) -> None:
        config = NetworkConfig(hidden=tuple(hidden), shared=shared)
        super().__init__(NetworkSpec(n_agents, obs_dim, n_actions, config, generators))
        widths = [self.in_dim, *hidden, n_actions]
        self.widths = tuple(widths)
        self.layers = nn.ModuleList(
            StackedLinear(self.groups, i, o, generators) for i, o in itertools.pairwise(widths)
        )
        self._flatten()

    def forward(self, obs_SABO: torch.Tensor) -> torch.Tensor:
        q_SABK, _ = self.forward_with_inputs(obs_SABO)
        return q_SABK

    def forward_with_inputs(
        self, obs_SABO: torch.Tensor
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``q_SABK`` and each layer's input (what ``backward`` needs)."""
        S, A, B, _ = obs_SABO.shape
        x = self._inputs(obs_SABO)
        inputs, wb, last = [], self.params(), len(self.layers) - 1
        for i in range(len(self.layers)):
            inputs.append(x)
            x = torch.baddbmm(wb[2 * i + 1], x, wb[2 * i])
            if i < last:
                x = x.relu() if self.flat_P.requires_grad else x.relu_()
        return x.view(S, A, B, self.n_actions), inputs

    def backward(
        self, inputs: list[torch.Tensor], dq_SABK: torch.Tensor, grad_P: torch.Tensor
    ) -> None:
        """Write ``dL/dparams`` into ``grad_P`` (laid out like ``flat_P``) given ``dL/dq``.

        For ``y = x @ W + b``: ``dW = x^T dy``, ``db = sum_N dy``, ``dx = dy W^T``; a ReLU
        passes ``dx`` where its output (the next layer's input) is positive.
        """
        assert dq_SABK.shape[:2] == (self.n_seeds, self.n_agents), tuple(dq_SABK.shape)
        grads, wb = self.views(grad_P), self._wb
        dy = dq_SABK.reshape(inputs[-1].shape[0], inputs[-1].shape[1], self.n_actions)
        for i in range(len(self.layers) - 1, -1, -1):
            x = inputs[i]
            torch.bmm(x.transpose(1, 2), dy, out=grads[2 * i])
            torch.sum(dy, dim=1, keepdim=True, out=grads[2 * i + 1])
            if i > 0:
                dx = torch.bmm(dy, wb[2 * i].transpose(1, 2))
                dy = torch.ops.aten.threshold_backward(dx, x, 0.0)  # ReLU's own backward


@NETWORKS("mlp")
def mlp(spec: NetworkSpec) -> AgentNetworks:
    """ReLU MLPs of widths ``network.hidden`` (the paper's agents)."""
    c = with_fallbacks(spec.config, "network")
    return AgentNetworks(
        spec.n_agents, spec.obs_dim, spec.n_actions, c.hidden, spec.generators, c.shared
    )


@NETWORKS("gru")
class GRUAgents(PopulationNetwork):
    """Recurrent agents (EPyMARL's default): a ReLU encoder, a GRU cell, a linear Q head.

    ``network.hidden = (E, H)``: encoder width E, hidden state size H (one width: both).
    The hidden state starts at zero each episode, is carried step to step, and is zeroed
    for an agent that has finished: training's unroll runs the recurrence acting ran.
    """

    learns_from = "episodes"
    defaults: ClassVar[dict[str, object]] = {
        "network.hidden": (64, 64),
        "learner.grad_steps": 1,
    }
    """One batch of 32 whole episodes per training episode (pymarl's schedule); widths 64
    (pymarl's): 10 batches at 128 cost about 40x the MLP's update."""

    def __init__(self, spec: NetworkSpec) -> None:
        super().__init__(spec)
        widths = with_fallbacks(spec.config, "network", self.defaults).hidden
        if len(widths) not in (1, 2):
            raise ValueError(f"network.kind=gru takes hidden=(E, H) or (H,), got {widths}")
        E, H = widths[0], widths[-1]
        G, gens = self.groups, spec.generators
        self.hidden_dim = H
        self.encoder = StackedLinear(G, self.in_dim, E, gens)
        bound = 1.0 / math.sqrt(H)  # torch.nn.GRUCell's initialisation
        self.w_ih = stacked_param(G, (E, 3 * H), bound, gens)
        self.b_ih = stacked_param(G, (1, 3 * H), bound, gens)
        self.w_hh = stacked_param(G, (H, 3 * H), bound, gens)
        self.b_hh = stacked_param(G, (1, 3 * H), bound, gens)
        self.head = StackedLinear(G, H, spec.n_actions, gens)
        self._flatten()

    def step(
        self, obs_SABO: torch.Tensor, h_SABH: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step (acting): ``q_SABK`` and the next hidden state ``h_SABH``."""
        S, A, B, _ = obs_SABO.shape
        assert h_SABH.shape == (S, A, B, self.hidden_dim), tuple(h_SABH.shape)
        p = self._named(self.params())
        gates = self._input_gates(self._inputs(obs_SABO), p)
        h = self._cell(gates, h_SABH.reshape(*gates[0].shape), p)
        q = torch.baddbmm(p.head_b, h, p.head_w)
        return q.view(S, A, B, self.n_actions), h.view(S, A, B, self.hidden_dim)

    def forget(self, h_SABH: torch.Tensor, live_SA: np.ndarray) -> torch.Tensor:
        return h_SABH * torch.from_numpy(live_SA)[:, :, None, None]

    def unroll(self, obs_SABLO: torch.Tensor, alive_SABL: torch.Tensor) -> torch.Tensor:
        """``q_SABLK`` over whole episodes from a zero hidden state; after step t the state
        of an agent whose ``alive_SABL[..., t + 1]`` is false is zeroed (the learner passes
        "not terminated", so a truncated agent keeps its memory for its bootstrap). The
        input side of every step is one batched matmul; only the recurrence runs step by
        step."""
        S, A, B, L, n_obs = obs_SABLO.shape
        p = self._named(self.params())
        gates = self._input_gates(self._inputs(obs_SABLO.reshape(S, A, B * L, n_obs)), p)
        SG, NL, H = gates[0].shape
        N = NL // L
        per_step = [g.view(SG, N, L, H).unbind(2) for g in gates]  # one unbind, not L slices
        alive_GNL1 = alive_SABL.reshape(SG, N, L, 1)
        h, hs = torch.zeros(SG, N, H), []
        for t in range(L):
            h = self._cell([g[t] for g in per_step], h, p)
            hs.append(h)
            if t + 1 < L:
                h = h * alive_GNL1[:, :, t + 1]
        q = torch.baddbmm(p.head_b, torch.stack(hs, dim=2).view(SG, NL, H), p.head_w)
        return q.view(S, A, B, L, self.n_actions)

    def _input_gates(self, x_GNI: torch.Tensor, p: GRUParams) -> list[torch.Tensor]:
        """The encoder, then the GRU's input side: ``[r, z, n]`` pre-activations."""
        x = torch.baddbmm(p.encoder_b, x_GNI, p.encoder_w).relu()
        gi = torch.baddbmm(p.b_ih, x, p.w_ih)
        return list(gi.view(*gi.shape[:2], 3, self.hidden_dim).unbind(2))

    def _cell(self, gi: list[torch.Tensor], h: torch.Tensor, p: GRUParams) -> torch.Tensor:
        """``h' = (1 - z) n + z h`` (``torch.nn.GRUCell``'s equations)."""
        gh = torch.baddbmm(p.b_hh, h, p.w_hh)
        gh_r, gh_z, gh_n = gh.view(*h.shape[:2], 3, -1).unbind(2)
        r, z = torch.sigmoid(gi[0] + gh_r), torch.sigmoid(gi[1] + gh_z)
        n = torch.tanh(gi[2] + r * gh_n)
        return (1.0 - z) * n + z * h

    def _named(self, params: list[torch.Tensor]) -> GRUParams:
        """``params()`` (views in ``self.parameters()`` order) by name."""
        by_name = dict(zip(self._names, params, strict=True))
        return GRUParams(*(by_name[name] for name in _GRU_MODULE_NAMES))


class GRUParams(NamedTuple):
    """The GRU agents' parameters, each ``(S * G, ...)``: what ``_named`` hands the maths."""

    encoder_w: torch.Tensor
    encoder_b: torch.Tensor
    w_ih: torch.Tensor
    b_ih: torch.Tensor
    w_hh: torch.Tensor
    b_hh: torch.Tensor
    head_w: torch.Tensor
    head_b: torch.Tensor


_GRU_MODULE_NAMES = (
    "encoder.weight",
    "encoder.bias",
    "w_ih",
    "b_ih",
    "w_hh",
    "b_hh",
    "head.weight",
    "head.bias",
)
"""``GRUParams``' fields as ``named_parameters`` calls them, in the same order."""
