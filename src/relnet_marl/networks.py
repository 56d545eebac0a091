"""Per-agent Q networks for a whole population, as one batched matmul per layer.

Every parameter carries a leading seed dimension S (each seed its own networks) and,
unless parameters are shared, an agent dimension A: a layer's weight has shape
``(S, A, in, out)`` and the layer is a single ``torch.baddbmm`` over the S*A stacks.
So the cost of a forward pass barely depends on how many seeds or agents there are,
which is what makes a population of 10 seeds nearly as cheap as one.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn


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


class AgentNetworks(nn.Module):
    """Q-value MLPs for S seeds x A agents: ``obs_SABO -> q_SABK``, with a hand-written backward.

    With ``shared=True`` all agents of a seed use one network (G = 1) and a one-hot
    agent id is appended to each observation, so the agents can still act differently.

    All parameters are views of one flat buffer ``flat_P`` (P parameters, padded),
    so that the optimiser updates the whole population in one fused call over a single
    tensor, and freezing or copying to a target network is one operation. The
    parameters do not require grad: autograd's per-op bookkeeping costs more than the
    arithmetic at these sizes, so ``backward`` computes the gradient by hand (the layers
    are ``baddbmm`` + ReLU: a few ``bmm`` s) into a flat gradient laid out like ``flat_P``.
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        n_actions: int,
        hidden: Sequence[int],
        generators: Sequence[torch.Generator],
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_seeds, self.n_agents, self.obs_dim = len(generators), n_agents, obs_dim
        self.n_actions, self.shared = n_actions, shared
        self.groups = 1 if shared else n_agents
        widths = [obs_dim + (n_agents if shared else 0), *hidden, n_actions]
        self.widths = tuple(widths)
        self.layers = nn.ModuleList(
            StackedLinear(self.groups, i, o, generators) for i, o in itertools.pairwise(widths)
        )
        self.register_buffer("agent_id_AA", torch.eye(n_agents), persistent=False)
        self._flatten()

    def _flatten(self) -> None:
        """Move every parameter into one new flat buffer and make the parameters its views."""
        params = list(self.parameters())
        used = [p.detach().reshape(-1) for p in params]
        padding = torch.zeros(self.n_params - sum(u.numel() for u in used))
        self.flat_P = torch.cat([*used, padding])
        for p, view in zip(params, self.views(self.flat_P), strict=True):
            p.data = view.view(p.shape)
            p.requires_grad_(False)
        self._wb = self.views(self.flat_P)

    def views(self, flat_P: torch.Tensor) -> list[torch.Tensor]:
        """``flat_P`` (or a gradient laid out like it) cut into per-layer tensors:
        weight ``(S*G, in, out)``, bias ``(S*G, 1, out)``, alternating, in layer order."""
        assert flat_P.shape == (self.n_params,), (tuple(flat_P.shape), self.n_params)
        SG, out, offset = self.n_seeds * self.groups, [], 0
        for n_in, n_out in itertools.pairwise(self.widths):
            for shape in ((SG, n_in, n_out), (SG, 1, n_out)):
                size = math.prod(shape)
                out.append(flat_P[offset : offset + size].view(shape))
                offset += size
        return out

    @property
    def n_params(self) -> int:
        """The flat buffer's length: every parameter, padded to a multiple of ``_ALIGN``."""
        SG = self.n_seeds * self.groups
        used = sum(SG * (i + 1) * o for i, o in itertools.pairwise(self.widths))
        return -(-used // _ALIGN) * _ALIGN

    def clone(self) -> AgentNetworks:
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

    def forward(self, obs_SABO: torch.Tensor) -> torch.Tensor:
        q_SABK, _ = self.forward_with_inputs(obs_SABO)
        return q_SABK

    def forward_with_inputs(
        self, obs_SABO: torch.Tensor
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``q_SABK`` and each layer's input (what ``backward`` needs)."""
        S, A, B, _ = obs_SABO.shape
        x = self._inputs(obs_SABO)
        inputs, wb, last = [], self._wb, len(self.layers) - 1
        for i in range(len(self.layers)):
            inputs.append(x)
            x = torch.baddbmm(wb[2 * i + 1], x, wb[2 * i])
            if i < last:
                x = x.relu_()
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

    def agent_mask(self, agents: Sequence[int]) -> torch.Tensor:
        """A bool mask over ``flat_P`` selecting the given agents' parameters.

        Used to freeze agents; impossible with shared parameters, where every agent's
        behaviour lives in the same weights.
        """
        if self.shared:
            raise ValueError("freezing single agents needs per-agent networks (network.shared)")
        select_A = torch.zeros(self.n_agents, dtype=torch.bool)
        select_A[list(agents)] = True
        mask_P = torch.zeros(self.n_params, dtype=torch.bool)
        for view in self.views(mask_P):
            view.view(self.n_seeds, self.n_agents, -1).copy_(select_A.view(1, -1, 1))
        return mask_P
