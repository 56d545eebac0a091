"""The learner's update step: per-seed gradient clipping at its edges."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from relnet_marl import learner as learner_module
from relnet_marl.aggregators import AGGREGATORS
from relnet_marl.config import LearnerConfig, MixerConfig
from relnet_marl.graphs import PRESETS
from relnet_marl.learner import Learner
from relnet_marl.mixers import MIXERS, MixerSpec
from relnet_marl.networks import AgentNetworks

S, B, A, OBS, K, D = 2, 4, 2, 3, 5, 4


def _learner(mixer: nn.Module | None = None, **config: object) -> Learner:
    gens = [torch.Generator().manual_seed(50 + s) for s in range(S)]
    net = AgentNetworks(A, OBS, K, (8,), gens)
    if mixer is None:
        mixer = MIXERS.get("vdn")(MixerSpec(A, D, MixerConfig(name="vdn"), gens))
    return Learner(net, mixer, AGGREGATORS.get("sum")(PRESETS["a"]), LearnerConfig(**config))


def _batch(reward: torch.Tensor) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(9)
    return {
        "obs": torch.rand(S, B, A, OBS, generator=g),
        "next_obs": torch.rand(S, B, A, OBS, generator=g),
        "action": torch.randint(0, K, (S, B, A), generator=g),
        "reward": reward,
        "alive": torch.ones(S, B, A, dtype=torch.bool),
        "next_alive": torch.ones(S, B, A, dtype=torch.bool),
        "next_mask": torch.ones(S, B, A, K, dtype=torch.bool),
        "state": torch.rand(S, B, D, generator=g),
        "next_state": torch.rand(S, B, D, generator=g),
    }


def test_clipping_leaves_a_gradient_far_below_the_bound_alone() -> None:
    """Zero networks and a TD error of 2^-30: the gradient's norm (~1e-9) is below the
    clipping epsilon itself. Scaling by ``max_norm / (norm + eps)``, capped at 1, leaves it
    exactly as it is, so the clipped and unclipped steps agree bit for bit."""
    steps = []
    for clip in (1.0, None):
        learner = _learner(grad_clip=clip)
        with torch.no_grad():
            learner.net.flat_P.zero_()
            learner.target_net.flat_P.zero_()
        reward = torch.zeros(S, B, A)
        reward[..., 0] = 2.0**-30
        learner.update(_batch(reward))
        steps.append(learner.net.flat_P.clone())
    assert steps[0].abs().max() > 0  # the step did move the networks
    assert torch.equal(steps[0], steps[1])


class _SeedlessMixer(nn.Module):
    """A (broken) plugin mixer whose parameter has no leading seed dimension."""

    def __init__(self) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(1))  # one for all seeds

    def forward(self, q_SBA, alive_SBA, state_SBD):
        return self.scale * torch.where(alive_SBA, q_SBA, 0.0).sum(-1, keepdim=True)

    def reduce(self, reward_SBA, alive_SBA):
        return reward_SBA.sum(-1, keepdim=True), alive_SBA.any(-1, keepdim=True)


def test_clipping_needs_mixer_parameters_per_seed() -> None:
    learner = _learner(_SeedlessMixer(), grad_clip=1.0)
    with pytest.raises(
        AssertionError, match=r"^\('mixer parameters need a leading seed dim', \(1,\)\)$"
    ):
        learner.update(_batch(torch.ones(S, B, A)))


@pytest.mark.parametrize("lr", [0.25, 1e-3])
def test_the_configured_learning_rate_sizes_the_first_step(lr: float) -> None:
    """Adam's first step is ``lr * g / (|g| + eps)``: about ``lr`` for every parameter with
    a gradient well above eps (no other learning rate may slip in)."""
    learner = _learner(lr=lr)
    before = learner.net.flat_P.clone()
    learner.update(_batch(torch.ones(S, B, A)))
    step = (learner.net.flat_P - before).abs()
    grad = learner.net.flat_P.grad.abs()
    torch.testing.assert_close(step[grad > 1e-4].max(), torch.tensor(lr), rtol=1e-3, atol=0)


@pytest.mark.parametrize("mixer", ["vdn", "qmix"])
def test_the_direct_adam_step_is_torchs_step_bit_for_bit(mixer: str, monkeypatch) -> None:
    """``fused_adam_step`` skips ``Optimizer.step``'s bookkeeping: twenty updates (with
    a mixer's parameters, and a learning rate changed on the way, as a resume could) must
    leave every parameter and Adam moment exactly where ``optimizer.step()`` leaves them."""
    runs = []
    for direct in (True, False):
        gens = [torch.Generator().manual_seed(70 + s) for s in range(S)]
        learner = _learner(MIXERS.get(mixer)(MixerSpec(A, D, MixerConfig(name=mixer), gens)))
        if not direct:
            monkeypatch.setattr(learner_module, "fused_adam_step", lambda opt: opt.step())
        g = torch.Generator().manual_seed(3)
        for step in range(20):
            if step == 10:
                learner.optimizer.param_groups[0]["lr"] = 3e-3
            learner.update(_batch(torch.randn(S, B, A, generator=g)))
        state = learner.optimizer.state_dict()["state"]
        runs.append([learner.net.flat_P, *learner.mixer_params, *state.values()])
    direct, ordinary = runs
    assert len(direct) == len(ordinary)
    for a, b in zip(direct, ordinary, strict=True):
        if isinstance(a, dict):
            assert all(torch.equal(a[k], b[k]) for k in a), sorted(a)
        else:
            assert torch.equal(a, b)
    assert not torch.equal(direct[0], _learner().net.flat_P)  # it did train
