"""The learner's update step and its options: per-seed gradient clipping at its edges,
soft target updates (``learner.target_tau``) and reward scaling
(``learner.reward_scale``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from relnet_marl import learner as learner_module
from relnet_marl.aggregators import AGGREGATORS
from relnet_marl.config import ConfigError, LearnerConfig, MixerConfig, TrainConfig
from relnet_marl.envs import GENERIC, resolve_config
from relnet_marl.graphs import PRESETS
from relnet_marl.learner import Learner, RewardScale
from relnet_marl.mixers import MIXERS, MixerSpec
from relnet_marl.networks import AgentNetworks
from relnet_marl.run.session import new_run, open_or_resume
from relnet_marl.trainer import Trainer
from tests.marl.test_schedule import _config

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


def _targets(trainer: Trainer) -> list[torch.Tensor]:
    learner = trainer.learner
    return [
        learner.target_net.flat_P.clone(),
        *(p.clone() for p in learner.target_mixer.parameters()),
    ]


def _online(trainer: Trainer) -> list[torch.Tensor]:
    learner = trainer.learner
    return [learner.net.flat_P.clone(), *(p.detach().clone() for p in learner.mixer.parameters())]


def test_soft_updates_move_the_targets_tau_of_the_way_after_every_gradient_step() -> None:
    settings = {"learner.target_tau": 0.25, "mixer.name": "qmix", "learner.grad_steps": 1}
    trainer = Trainer(_config(**settings, **{"learner.target_every": 1}))
    for _ in range(3):
        before = _targets(trainer)
        trainer.train_episode()  # one gradient step, then no hard copy despite target_every 1
        after, online = _targets(trainer), _online(trainer)
        assert len(after) > 1  # the mixer's parameters move too
        for old, new, now in zip(before, after, online, strict=True):
            torch.testing.assert_close(new, torch.lerp(old, now, 0.25), rtol=0, atol=0)
            assert not torch.equal(new, now)


@pytest.mark.parametrize("tau", ["0", "1.5", "-0.1"])
def test_a_tau_outside_zero_to_one_is_refused(tau: str) -> None:
    with pytest.raises(ConfigError, match=r"learner\.target_tau must be in"):
        Trainer(_config(**{"learner.target_tau": tau}))


def _observe_random(
    stats: RewardScale, seed: int, episodes: int, shape: tuple[int, int, int], alive: float
) -> list[list[float]]:
    """Feed ``stats`` random episodes (two seeds); each seed's rewards acted for, pooled."""
    rng = np.random.default_rng(seed)
    pooled: list[list[float]] = [[], []]
    for _ in range(episodes):
        reward_STA = torch.from_numpy(rng.normal(3.0, 2.0, shape)).float()
        alive_STA = torch.from_numpy(rng.random(shape) < alive)
        stats.observe(reward_STA, alive_STA)
        for s in range(2):
            pooled[s] += reward_STA[s][alive_STA[s]].tolist()
    return pooled


def test_the_reward_scale_is_the_root_mean_square_of_every_reward_acted_for() -> None:
    scale = RewardScale(2)
    pooled = _observe_random(scale, 0, 5, (2, 7, 3), 0.7)
    expected = [
        np.sqrt(np.mean(np.square(np.float32(values), dtype=np.float64))) for values in pooled
    ]
    np.testing.assert_allclose(scale.scale_S().numpy(), expected, rtol=1e-6)
    assert RewardScale(1).scale_S().tolist() == [1.0]  # nothing seen yet: rewards as they are


@pytest.mark.parametrize("scale", [False, True])
def test_centred_rewards_have_each_seeds_mean_subtracted_and_then_its_deviation_divided(
    scale: bool,
) -> None:
    """``reward_center``: minus the mean of every reward acted for; with ``reward_scale``
    as well, divided by their standard deviation (EPyMARL's ``standardise_rewards``)."""
    stats = RewardScale(2, scale=scale, center=True)
    pooled = _observe_random(stats, 1, 4, (2, 6, 2), 0.6)
    reward_SB = torch.tensor([[1.0, -2.0], [0.5, 4.0]])
    mean = np.array([np.mean(np.float32(v), dtype=np.float64) for v in pooled])
    std = np.array([np.std(np.float32(v), dtype=np.float64) for v in pooled])
    expected = (reward_SB.numpy() - mean[:, None]) / (std[:, None] if scale else 1.0)
    np.testing.assert_allclose(stats.divide(reward_SB).numpy(), expected, rtol=1e-5)


def test_statistics_of_a_checkpoint_from_before_centring_load_as_never_centred() -> None:
    old = torch.tensor([[4.0, 2.0], [36.0, 8.0]], dtype=torch.float64)  # count, sum of squares
    stats = RewardScale(2)
    stats.load(old)
    assert stats.scale_S().tolist() == [3.0, 2.0]
    assert stats.mean_S().tolist() == [0.0, 0.0]


def test_scaled_rewards_are_the_td_targets_rewards_divided_by_the_scale() -> None:
    trainer = Trainer(_config(**{"learner.reward_scale": True, "learner.gamma": 0.0}))
    for _ in range(8):
        trainer.train_episode()
    learner = trainer.learner
    scale_S = learner.reward_scale.scale_S()
    assert (scale_S != 1.0).all()
    assert not torch.equal(scale_S[0], scale_S[1])
    S, B, A = len(trainer.seeds), 4, len(trainer.agents)
    batch = {
        "reward": torch.randn(S, B, A),
        "next_alive": torch.ones(S, B, A, dtype=torch.bool),
        "next_obs": torch.zeros(S, B, A, trainer.env.obs_dim),
        "next_mask": torch.ones(S, B, A, trainer.env.n_actions, dtype=torch.bool),
        "next_state": torch.zeros(S, B, trainer.env.state_dim),
    }
    scaled = learner.td_target(batch)  # gamma 0: the target is the (aggregated) reward
    expected = batch["reward"].sum(2, keepdim=True) / scale_S.view(S, 1, 1)
    torch.testing.assert_close(scaled, expected)


def test_a_resumed_run_keeps_its_reward_statistics(tmp_path) -> None:
    settings = {"learner.reward_scale": True, "run.checkpoint_every": 4, "run.episodes": 8}
    settings |= {"exploration.eps_start": 0.3, "exploration.eps_end": 0.3}  # cut at 4 alike
    config = _config(**settings)
    full = Trainer(config)
    new_run(full, tmp_path / "full").train()
    cut = Trainer(config)
    cut.episodes = 4
    new_run(cut, tmp_path / "cut").train()
    run = open_or_resume(config, tmp_path / "cut")
    run.train()
    resumed = run.trainer
    torch.testing.assert_close(
        resumed.learner.reward_scale.stats_3S, full.learner.reward_scale.stats_3S, rtol=0, atol=0
    )
    assert torch.equal(resumed.learner.net.flat_P, full.learner.net.flat_P)


def test_rware_ids_get_the_papers_budget_with_the_generic_settings() -> None:
    """RWARE's robots learn nothing in the generic 1000 episodes: its ids default to 8000
    (the paper's 4M steps), epsilon still annealed over the generic cap of 2000; LBF's
    keep the generic budget."""
    pytest.importorskip("rware")
    pytest.importorskip("lbforaging")
    rware = TrainConfig()
    rware.set("env.name", "rware:rware-tiny-2ag-v2")
    resolved = resolve_config(rware)
    assert resolved.run.episodes == 8000
    assert resolved.exploration.anneal_fraction == 2000 / 8000
    assert resolved.learner.gamma == GENERIC.settings["learner.gamma"]
    rware.set("run.episodes", 300)  # what the user sets wins
    assert resolve_config(rware).run.episodes == 300
    lbf = TrainConfig()
    lbf.set("env.name", "lbforaging:Foraging-5x5-2p-1f-v3")
    assert resolve_config(lbf).run.episodes == 1000


def test_envs_without_an_entry_get_the_generic_settings_and_the_paper_worlds_do_not() -> None:
    odd = TrainConfig()
    odd.set("env.name", "tests.odd_env:OddEnv")
    odd.set("learner.grad_steps", 3)  # what the user sets wins
    resolved = resolve_config(odd)
    for key, value in GENERIC.settings.items():
        expected = 3 if key == "learner.grad_steps" else value
        section, _, name = key.partition(".")
        assert getattr(getattr(resolved, section), name) == expected, key
    for env in ("switch", "resource_grid"):
        paper = TrainConfig()
        paper.set("env.name", env)
        learner = resolve_config(paper).learner
        assert (learner.gamma, learner.double_q, learner.reward_scale) == (0.99, False, False)
        assert resolve_config(paper).network.shared is False
