"""The population trainer end to end: determinism, equivalences, run directory, freezing."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

from relnet_marl.config import TrainConfig
from relnet_marl.run.session import load_trainer, new_run, open_or_resume
from relnet_marl.trainer import Trainer


def _config(**overrides: object) -> TrainConfig:
    config = TrainConfig()
    config.set("run.seeds", "0,1")
    config.set("run.episodes", 12)
    config.set("run.test_every", 5)
    config.set("learner.target_every", 4)
    config.set("network.hidden", "32,32")
    for key, value in overrides.items():
        config.set(key.replace("__", "."), value)
    return config


def _params(trainer: Trainer) -> list[torch.Tensor]:
    learner = trainer.learner
    return [p.detach().clone() for p in (*learner.net.parameters(), *learner.mixer.parameters())]


def _assert_identical(a: list[torch.Tensor], b: list[torch.Tensor]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("mixer", ["vdn", "qmix", "qmix_bounded", "none"])
def test_same_config_and_seeds_are_bit_identical(mixer: str) -> None:
    runs = []
    for _ in range(2):
        trainer = Trainer(_config(mixer__name=mixer, reward__graph="b"))
        summary = trainer.train()
        runs.append((_params(trainer), summary))
    _assert_identical(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    other = Trainer(_config(mixer__name=mixer, reward__graph="b", run__seeds="2,3"))
    other.train()
    assert not torch.equal(_params(other)[0], runs[0][0][0])


def test_a_seed_trains_the_same_alone_and_in_a_population() -> None:
    """Seed 2 alone and beside seeds 0 and 1: the same numbers, bit for bit (so a result
    does not depend on how many seeds were run with it)."""
    alone = Trainer(_config(run__seeds="2", reward__graph="b", run__episodes=60))
    together = Trainer(_config(run__seeds="0,1,2", reward__graph="b", run__episodes=60))
    alone_summary, together_summary = alone.train(), together.train()
    for a, t in zip(_params(alone), _params(together), strict=True):
        assert torch.equal(a[0], t[2])
    for agent, final in alone_summary["final"].items():
        assert final["per_seed"] == together_summary["final"][agent]["per_seed"][2:]


def test_seeds_out_of_order_keep_the_configs_order_each_with_its_own_numbers() -> None:
    """Seeds 11 then 2 (an env whose resets depend on the seed tells them apart): the
    trainer, the summary and every per-seed list follow the config's order, and each
    seed's numbers are those it has alone."""
    odd = {"env__name": "tests.odd_env:parallel_env", "run__episodes": 3, "network__hidden": "8"}
    both = Trainer(_config(run__seeds="11,2", **odd))
    summary = both.train()
    assert both.seeds == [11, 2]
    assert summary["seeds"] == [11, 2]
    alone = [Trainer(_config(run__seeds=s, **odd)).train() for s in ("11", "2")]
    assert alone[0]["final"] != alone[1]["final"]  # the order is visible in the numbers
    for agent, final in summary["final"].items():
        assert final["per_seed"] == [a["final"][agent]["per_seed"][0] for a in alone]
    assert summary["env_steps"] == [a["env_steps"][0] for a in alone]


@pytest.mark.parametrize("episodes", [1, 3])
def test_a_greedy_test_plays_run_test_episodes_episodes(monkeypatch, episodes: int) -> None:
    trainer = Trainer(_config(run__seeds="0", run__test_episodes=episodes, network__hidden="8"))
    played, greedy = [], trainer.collector.greedy_returns
    monkeypatch.setattr(
        trainer.collector, "greedy_returns", lambda rngs, n: played.append(n) or greedy(rngs, n)
    )
    trainer.test_episode()
    assert played == [episodes]


def test_vdn_with_relational_graph_a_is_exactly_the_plain_sum() -> None:
    relational = Trainer(_config(reward__graph="a", reward__aggregator="relational"))
    plain = Trainer(_config(reward__aggregator="sum"))
    relational.train()
    plain.train()
    _assert_identical(_params(relational), _params(plain))
    changed = Trainer(_config(reward__graph="b"))
    changed.train()
    assert not torch.equal(_params(changed)[0], _params(plain)[0])


def test_episode_buffers_mark_finished_agents_and_lengths() -> None:
    trainer = Trainer(_config())
    # Red walks its shortest path (DOWN, 5 x RIGHT, UP) and finishes at step 7; blue waits.
    path = [0, 3, 3, 3, 3, 3, 2]
    T = trainer.env.max_steps
    noise = np.zeros((2, T, 2, 6))
    for t, a in enumerate(path):
        noise[:, t, 0, 1 + a] = 1.0  # the random action of red at step t
    noise[:, :, 1, 1 + 4] = 1.0  # blue: NOOP
    returns, length = trainer.collector.rollout([0, 0], 1.0, noise)
    np.testing.assert_allclose(returns[:, 0], 4.4)
    np.testing.assert_allclose(returns[:, 1], -5.0)
    assert length.tolist() == [T, T]
    buf = trainer.collector.buffers
    assert buf.alive[:, :7, 0].all()
    assert not buf.alive[:, 7:, 0].any()
    assert buf.alive[:, :T, 1].all()
    assert buf.reward[0, 6, 0] == 5.0
    assert buf.reward[0, 7, 0] == 0.0
    # Termination ends red's value (no bootstrap from step 6); the time limit does not end
    # blue's: its last transition, cut off at step T - 1, still bootstraps.
    moves = trainer.collector.buffers.transitions()
    assert moves["next_alive"][:, :6, 0].all()
    assert not moves["next_alive"][:, 6:, 0].any()
    assert moves["next_alive"][:, :, 1].all()
    assert moves["alive"][:, T - 1, 1].all()


def test_env_steps_count_each_seeds_training_steps_and_no_test_steps(tmp_path) -> None:
    """``env_steps`` (EPyMARL's budget unit) is the sum of each seed's training episode
    lengths; greedy tests, which run every few episodes, add nothing. ResourceGrid's
    episodes end when its resources are gone, so their lengths differ across seeds and
    episodes."""
    trainer = Trainer(_config(env__name="resource_grid", run__seeds="0,1,2", run__test_every=3))
    rollout, lengths = trainer.collector.rollout, []

    def recording(reset_seeds_S, level, noise, *args, **kwargs):
        returns_SA, length_S = rollout(reset_seeds_S, level, noise, *args, **kwargs)
        if noise is not None:  # a training episode
            lengths.append(length_S.tolist())
        return returns_SA, length_S

    trainer.collector.rollout = recording
    summary = new_run(trainer, tmp_path).train()
    assert len(lengths) == 12
    assert len({tuple(row) for row in lengths}) > 1
    assert summary["env_steps"] == np.sum(lengths, axis=0).tolist()
    assert json.loads((tmp_path / "summary.json").read_text())["env_steps"] == summary["env_steps"]
    # the checkpoint carries the count, so a resumed run goes on from it
    assert load_trainer(tmp_path).env_steps_S == summary["env_steps"]
    # one written before relnet counted steps still resumes; the count is then unknown
    state = trainer.state_dict()
    del state["env_steps"]
    old = Trainer(trainer.config)
    old.load_state_dict(state)
    old.train_episode()
    assert old.env_steps_S == [None] * 3


def test_run_directory_and_eval(tmp_path) -> None:
    trainer = Trainer(_config(reward__graph="c"))
    summary = new_run(trainer, tmp_path).train()
    assert {p.name for p in tmp_path.iterdir()} >= {
        "config.json",
        "graph.json",
        "checkpoint.pt",
        "summary.json",
        "metrics_seed0.csv",
        "metrics_seed1.csv",
    }
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved == summary
    assert saved["graph"] == "c"
    assert saved["mixer"] == "vdn"
    assert saved["seeds"] == [0, 1]
    assert saved["episodes"] == 12
    assert saved["weights"] == {"red": 2.0, "blue": 1.0}
    for agent in ("red", "blue"):
        final = saved["final"][agent]
        values = final["per_seed"]
        assert final["mean"] == pytest.approx(np.mean(values))
        # two seeds: t_{0.975, 1} = 12.706
        assert final["ci95"] == pytest.approx(
            12.7062 * np.std(values, ddof=1) / np.sqrt(2), abs=1e-3
        )
    config = TrainConfig.from_dict(json.loads((tmp_path / "config.json").read_text()))
    assert dataclasses.asdict(config) == dataclasses.asdict(trainer.config)
    rows = list(csv.DictReader((tmp_path / "metrics_seed1.csv").open()))
    assert [int(r["episode"]) for r in rows] == list(range(1, 13))
    tested = [int(r["episode"]) for r in rows if r["test_red"] != ""]
    assert tested == [5, 10, 12]
    assert float(rows[-1]["test_blue"]) == saved["final"]["blue"]["per_seed"][1]
    assert float(rows[0]["epsilon"]) == 1.0
    # eval: the checkpoint's greedy policy gives the final test rewards again
    restored = load_trainer(tmp_path)
    np.testing.assert_allclose(
        restored.test_episode(),
        [[saved["final"][a]["per_seed"][s] for a in ("red", "blue")] for s in (0, 1)],
    )


def test_the_summary_mean_and_ci_come_from_the_test_returns(tmp_path, monkeypatch) -> None:
    """Test returns that differ across seeds (the real ones are often equal, so 0 == 0):
    each seed's metrics hold its own, and the summary has their mean and Student-t 95%
    half-width, ``t_{0.975, 2} * sd / sqrt(3)`` with t_{0.975, 2} = 4.302653."""
    trainer = Trainer(_config(run__seeds="0,1,2", run__episodes=4, run__test_every=2))
    returns_SA = np.array([[1.5, -2.0], [4.0, 3.0], [-0.5, 3.0]])
    monkeypatch.setattr(trainer, "test_episode", lambda: returns_SA.copy())
    summary = new_run(trainer, tmp_path).train()
    red, blue = summary["final"]["red"], summary["final"]["blue"]
    assert red["per_seed"] == [1.5, 4.0, -0.5]
    assert red["mean"] == pytest.approx(5.0 / 3, abs=1e-6)
    # red: deviations -1/6, 7/3, -13/6 -> sd^2 = (1/36 + 49/9 + 169/36) / 2 = 61/12
    assert red["ci95"] == pytest.approx(4.302653 * (61 / 12) ** 0.5 / 3**0.5, abs=1e-5)
    assert blue["mean"] == pytest.approx(4.0 / 3, abs=1e-6)
    # blue: deviations -10/3, 5/3, 5/3 -> sd^2 = (100 + 25 + 25) / 9 / 2 = 25/3
    assert blue["ci95"] == pytest.approx(4.302653 * (25 / 3) ** 0.5 / 3**0.5, abs=1e-5)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    for s in range(3):
        rows = list(csv.DictReader((tmp_path / f"metrics_seed{s}.csv").open()))
        tested = [(float(r["test_red"]), float(r["test_blue"])) for r in rows if r["test_red"]]
        assert tested == [tuple(returns_SA[s])] * 2  # episodes 2 and 4


@pytest.mark.parametrize(("agent", "at"), [(1, 5), (0, 0)])
def test_freeze_schedule_stops_one_agents_updates(agent: int, at: int) -> None:
    """Frozen after episode ``at`` (0: never updated at all); the other agent learns on."""
    trainer = Trainer(_config(run__freeze=f"{('red', 'blue')[agent]}@{at}"))
    for _ in range(at):
        trainer.train_episode()
    frozen = _params(trainer)
    trainer.train()
    assert trainer.learner.frozen.agents == [agent]
    for old, new in zip(frozen, _params(trainer), strict=True):
        assert torch.equal(old[:, agent], new[:, agent])
        assert not torch.equal(old[:, 1 - agent], new[:, 1 - agent])


@pytest.mark.parametrize("restart", [False, True])
def test_exploration_restarts_at_a_freeze_only_when_asked(tmp_path, restart: bool) -> None:
    """Logged epsilons: annealed over 10 episodes, then (restart) again from the freeze."""
    trainer = Trainer(
        _config(
            run__episodes=40,
            run__freeze="blue@20",
            exploration__anneal_fraction=0.25,
            exploration__restart_at_freeze=restart,
            learner__grad_steps=0,
        )
    )
    new_run(trainer, tmp_path).train()
    rows = list(csv.DictReader((tmp_path / "metrics_seed0.csv").open()))
    eps = [float(r["epsilon"]) for r in rows]  # row i: the episode after i done
    assert eps[:10] == pytest.approx(np.linspace(1.0, 0.05, 11)[:10])
    assert eps[10:20] == [0.05] * 10
    after = eps[:20] if restart else [0.05] * 20
    assert eps[20:] == pytest.approx(after)


@pytest.mark.parametrize("frozen_greedy", [False, True])
def test_a_frozen_agent_explores_unless_frozen_greedy(frozen_greedy: bool) -> None:
    """At epsilon 1 every agent acts at random, except (frozen_greedy) the frozen one,
    which takes its greedy action at every step; the others still explore."""
    trainer = Trainer(_config(run__freeze="blue@1", exploration__frozen_greedy=frozen_greedy))
    trainer.train_episode()
    assert trainer.learner.frozen.agents == [1]
    noise_STAK, _ = trainer._draw()
    _, length_S = trainer.collector.rollout([0], 1.0, noise_STAK, trainer._greedy_agents())
    buf = trainer.collector.buffers
    obs, mask, alive, action = (t.numpy() for t in (buf.obs, buf.mask, buf.alive, buf.action))
    with torch.no_grad():
        q_SATK = trainer.learner.net(torch.from_numpy(obs).transpose(1, 2)).numpy()
    greedy_STA = np.where(mask, q_SATK.transpose(0, 2, 1, 3), -np.inf).argmax(3)
    acted_STA = (np.arange(obs.shape[1]) < length_S.numpy()[:, None])[:, :, None] & alive
    red, blue = acted_STA[..., 0], acted_STA[..., 1]
    assert red.sum() > 10
    assert blue.sum() > 10
    blue_greedy = action[..., 1][blue] == greedy_STA[..., 1][blue]
    assert blue_greedy.all() if frozen_greedy else not blue_greedy.all()
    assert not (action[..., 0][red] == greedy_STA[..., 0][red]).all()


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("run.episodes", 0, "run.episodes must be positive"),
        ("run.freeze", "purple@3", "bad freeze"),
        ("run.freeze", "blue@99", "episode must be in"),
        ("reward.graph", "e", "env has"),
        ("mixer.name", "nope", "unknown mixer 'nope'"),
        ("reward.aggregator", "nope", "unknown aggregator"),
        ("env.name", "nope", "unknown env"),
        ("env.n_agents", 5, "n_agents"),
    ],
)
def test_bad_settings_fail_before_training(key: str, value: object, message: str) -> None:
    config = _config()
    config.set(key, value)
    with pytest.raises(ValueError, match=message):
        Trainer(config)


def test_denormal_flushing_does_not_leak_out_of_training() -> None:
    subnormal = torch.tensor(1e-40)
    Trainer(_config(run__episodes=2)).train()
    assert (subnormal * 1.0).item() != 0.0  # the process's float semantics are untouched


def test_tensorboard_scalars_match_the_metrics(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    new_run(Trainer(_config()), tmp_path).train()
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    assert {"train/red", "train/blue", "test/red", "test/blue", "train/loss"} <= set(
        events.Tags()["scalars"]
    )
    rows = [list(csv.DictReader((tmp_path / f"metrics_seed{s}.csv").open())) for s in (0, 1)]
    logged = {e.step: e.value for e in events.Scalars("test/blue")}
    assert sorted(logged) == [5, 10, 12]
    for step, value in logged.items():
        expected = np.mean([float(r[step - 1]["test_blue"]) for r in rows])
        assert value == pytest.approx(expected)
    for tag in ("train/red", "train/blue", "train/loss"):
        assert [e.step for e in events.Scalars(tag)] == list(range(1, 13))


def _scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }


@pytest.mark.parametrize(("checkpoint_every", "stop_at"), [(4, 6), (8, 3)])
def test_a_resumed_run_logs_each_episode_to_tensorboard_once(
    tmp_path, monkeypatch, checkpoint_every: int, stop_at: int
) -> None:
    """Stopped after episode 6, resumed from the checkpoint after 4: every tag holds each
    episode once, with the uninterrupted run's values (the events after the checkpoint are
    dropped, the checkpoint's own kept). Stopped after 3, before any checkpoint: the run
    starts over, its first sitting's events gone with it."""
    pytest.importorskip("tensorboard")
    config = _config(run__checkpoint_every=checkpoint_every)
    new_run(Trainer(config), tmp_path / "reference").train()
    trainer = Trainer(config)
    original = trainer.train_episode

    def stop():
        if trainer.episode == stop_at:
            raise KeyboardInterrupt
        return original()

    monkeypatch.setattr(trainer, "train_episode", stop)
    with pytest.raises(KeyboardInterrupt):
        new_run(trainer, tmp_path / "resumed").train()
    open_or_resume(config, tmp_path / "resumed").train()
    resumed, reference = _scalars(tmp_path / "resumed"), _scalars(tmp_path / "reference")
    assert resumed == reference
    assert [step for step, _ in resumed["train/red"]] == list(range(1, 13))


def test_no_tensorboard_events_when_it_is_off(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    new_run(Trainer(_config(run__episodes=2, run__tensorboard=False)), tmp_path).train()
    assert not (tmp_path / "tensorboard").exists()
