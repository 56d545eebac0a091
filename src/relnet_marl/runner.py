"""Training a population of seeds: batched rollouts, the schedule, and the run directory.

All seeds step through the env core together (one env copy per seed, in lock step;
copies that finish early idle until the slowest is done), act through one batched
forward pass, store into their own replay memories and update in one optimiser step.
Each seed draws its randomness (initial weights, exploration, replay batches) from its
own generators, seeded from ``(seed, purpose)``; with deterministic torch algorithms
the same config and seeds give bit-identical results on CPU.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import os
import pickle
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from relnet_marl.aggregators import AGGREGATORS
from relnet_marl.config import TrainConfig, first_difference
from relnet_marl.envs import default_episodes, make_core
from relnet_marl.graphs import RelationalGraph, resolve_graph, self_loops
from relnet_marl.learner import Learner
from relnet_marl.mixers import MIXERS, MixerSpec
from relnet_marl.networks import AgentNetworks
from relnet_marl.replay import Replay
from relnet_marl.stats import mean_ci95

_INIT, _EXPLORE = 0, 1  # purposes of the per-seed random streams
CHECKPOINT_FORMAT = 2
"""Version of ``checkpoint.pt``'s layout; a checkpoint of another version is refused."""


def seed_generators(seeds: Sequence[int], purpose: int) -> list[torch.Generator]:
    """One torch generator per seed, independent across seeds and purposes."""
    gens = []
    for seed in seeds:
        state = np.random.SeedSequence([seed, purpose]).generate_state(1, np.uint64)[0]
        gens.append(torch.Generator().manual_seed(int(state)))
    return gens


@contextlib.contextmanager
def flushing_denormals() -> Iterator[None]:
    """Treat subnormal floats as zero while training, then restore the default (off).

    Adam's second moments of near-zero gradients sink into the subnormal range, where
    every CPU operation on them is about ten times slower: unchecked, the optimiser step
    takes most of the update time. Flushing them changes values below 1e-38 only. The
    flag is per thread and process-wide for it, so it is scoped to the trainer's own
    calls instead of being left on for whatever runs next in the process.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def parse_freeze(
    entries: Sequence[str], agents: Sequence[str], episodes: int
) -> dict[int, list[int]]:
    """``["yellow@1000"]`` -> ``{1000: [index of yellow]}`` (frozen after that episode)."""
    schedule: dict[int, list[int]] = {}
    for entry in entries:
        agent, sep, at = entry.partition("@")
        if not sep or agent not in agents or not at.isdigit():
            raise ValueError(
                f"bad freeze {entry!r}: expected AGENT@EPISODE with AGENT one of {list(agents)}"
            )
        if not 0 <= int(at) < episodes:
            raise ValueError(f"freeze {entry!r}: episode must be in [0, {episodes})")
        schedule.setdefault(int(at), []).append(agents.index(agent))
    return schedule


def validate(config: TrainConfig) -> None:
    """Reject settings that cannot make a run, with a message naming the setting."""
    run, lrn, rep, exp = config.run, config.learner, config.replay, config.exploration
    checks = [
        (
            run.episodes is None or run.episodes > 0,
            f"run.episodes must be positive, got {run.episodes}",
        ),
        (len(run.seeds) > 0, "run.seeds must name at least one seed"),
        (len(set(run.seeds)) == len(run.seeds), f"run.seeds has duplicates: {list(run.seeds)}"),
        (run.threads > 0, f"run.threads must be positive, got {run.threads}"),
        (run.test_every > 0, f"run.test_every must be positive, got {run.test_every}"),
        (
            run.checkpoint_every > 0,
            f"run.checkpoint_every must be positive, got {run.checkpoint_every}",
        ),
        (
            rep.capacity > 0 and rep.batch_size > 0,
            "replay.capacity and replay.batch_size must be positive",
        ),
        (lrn.grad_steps >= 0, f"learner.grad_steps must be >= 0, got {lrn.grad_steps}"),
        (lrn.target_every > 0, f"learner.target_every must be positive, got {lrn.target_every}"),
        (lrn.lr > 0, f"learner.lr must be positive, got {lrn.lr}"),
        (
            lrn.grad_clip is None or lrn.grad_clip > 0,
            f"learner.grad_clip must be positive or none, got {lrn.grad_clip}",
        ),
        (0.0 <= lrn.gamma <= 1.0, f"learner.gamma must be in [0, 1], got {lrn.gamma}"),
        (0.0 <= exp.eps_end <= 1.0 and 0.0 <= exp.eps_start <= 1.0, "epsilons must be in [0, 1]"),
        (0.0 < exp.anneal_fraction <= 1.0, "exploration.anneal_fraction must be in (0, 1]"),
        (all(h > 0 for h in config.network.hidden), "network.hidden widths must be positive"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)


@dataclass
class _EpisodeBuffers:
    """One episode of all seeds, preallocated: ``(S, T + 1, ...)`` (index t+1 = after step t)."""

    obs: torch.Tensor
    mask: torch.Tensor
    alive: torch.Tensor
    state: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor

    @classmethod
    def allocate(cls, S: int, T: int, A: int, n_obs: int, K: int, D: int) -> _EpisodeBuffers:
        return cls(
            obs=torch.zeros(S, T + 1, A, n_obs),
            mask=torch.zeros(S, T + 1, A, K, dtype=torch.bool),
            alive=torch.zeros(S, T + 1, A, dtype=torch.bool),
            state=torch.zeros(S, T + 1, D),
            action=torch.zeros(S, T + 1, A, dtype=torch.long),
            reward=torch.zeros(S, T + 1, A),
        )

    def numpy_views(self) -> tuple[np.ndarray, ...]:
        """The buffers as numpy arrays sharing their memory (for the rollout loop)."""
        return tuple(
            t.numpy()
            for t in (self.obs, self.mask, self.alive, self.state, self.action, self.reward)
        )

    def transitions(self) -> dict[str, torch.Tensor]:
        """Replay fields ``(S, T, ...)``; step t's transition is index t -> t + 1."""
        return {
            "obs": self.obs[:, :-1],
            "next_obs": self.obs[:, 1:],
            "next_mask": self.mask[:, 1:],
            "alive": self.alive[:, :-1],
            "next_alive": self.alive[:, 1:],
            "state": self.state[:, :-1],
            "next_state": self.state[:, 1:],
            "action": self.action[:, :-1],
            "reward": self.reward[:, :-1],
        }


def config_graph(config: TrainConfig, agents: Sequence[str] | None = None) -> RelationalGraph:
    """The relational graph a config names (a preset, a plugin or a file), over its agents;
    without a graph, self-loops only (plain VDN)."""
    agents = tuple(agents or make_core(config.env).agents)
    spec = config.reward.graph
    graph = resolve_graph(spec) if spec else self_loops(agents, "self-loops")
    return graph.for_agents(agents)


class Trainer:
    """A population of independent runs (one per seed) of a CTDE value-factorisation learner."""

    def __init__(self, config: TrainConfig, graph: RelationalGraph | None = None) -> None:
        validate(config)
        torch.use_deterministic_algorithms(True)
        torch.set_num_threads(config.run.threads)
        self.config = config
        self.core = make_core(config.env)
        self.agents: tuple[str, ...] = tuple(self.core.agents)
        self.graph = (
            config_graph(config, self.agents) if graph is None else graph.for_agents(self.agents)
        )
        self.seeds = list(config.run.seeds)
        self.episodes = config.run.episodes or default_episodes(config.env)
        self.freeze_at = parse_freeze(config.run.freeze, self.agents, self.episodes)

        core, S, A = self.core, len(self.seeds), len(self.agents)
        n_obs, K, D, T = core.obs_dim, core.n_actions, core.state_dim, core.max_steps
        init = seed_generators(self.seeds, _INIT)
        net = AgentNetworks(A, n_obs, K, config.network.hidden, init, config.network.shared)
        mixer = MIXERS.get(config.mixer.name)(MixerSpec(A, D, config.mixer, init))
        aggregator = AGGREGATORS.get(config.reward.aggregator)(self.graph)
        self.learner = Learner(net, mixer, aggregator, config.learner)
        self._buf = _EpisodeBuffers.allocate(S, T, A, n_obs, K, D)
        fields = {k: (tuple(v.shape[2:]), v.dtype) for k, v in self._buf.transitions().items()}
        self.replay = Replay(S, config.replay.capacity, fields)
        self._explore_rngs = [np.random.default_rng([seed, _EXPLORE]) for seed in self.seeds]
        self.episode = 0
        self._apply_freezes()  # ``agent@0``: never trained (a fixed initial policy)
        self.failed: dict[int, str] = {}
        """Seeds whose loss became NaN or infinite, with why; the others go on."""
        self.metrics_bytes: list[int] | None = None
        """Length of each seed's metrics file at the checkpoint this trainer resumed from."""

    def epsilon(self, episode: int) -> float:
        """The linear schedule: ``eps_start`` to ``eps_end`` over the annealing episodes
        (counted from the last freeze with ``exploration.restart_at_freeze``)."""
        cfg = self.config.exploration
        span = max(1.0, cfg.anneal_fraction * self.episodes)
        if cfg.restart_at_freeze:
            episode -= max((at for at in self.freeze_at if at <= episode), default=0)
        return cfg.eps_start + (cfg.eps_end - cfg.eps_start) * min(1.0, episode / span)

    def _draw(self) -> tuple[np.ndarray, torch.Tensor]:
        """This episode's uniforms for every seed, from each seed's own stream:
        exploration ``(S, T, A, K + 1)`` and replay picks ``(G, S, N)``."""
        S, A, K, T = len(self.seeds), len(self.agents), self.core.n_actions, self.core.max_steps
        G, N = self.config.learner.grad_steps, self.config.replay.batch_size
        n_explore = T * A * (K + 1)
        u = np.stack([rng.random(n_explore + G * N) for rng in self._explore_rngs])
        picks_GSN = torch.from_numpy(u[:, n_explore:]).view(S, G, N).transpose(0, 1)
        return u[:, :n_explore].reshape(S, T, A, K + 1), picks_GSN

    def rollout(
        self, epsilon: float, noise_STAK: np.ndarray | None
    ) -> tuple[np.ndarray, torch.Tensor]:
        """One episode of every seed into the episode buffers.

        Returns per-agent undiscounted returns ``(S, A)`` and each seed's number of
        steps taken before all its agents finished or time ran out, ``length_S``.
        ``noise_STAK`` None means greedy actions (a test episode). The hot loop works
        on numpy views of the preallocated buffers: no tensors are created per step
        except the network's activations.
        """
        core, buf, net = self.core, self._buf, self.learner.net
        obs, mask, alive, gstate, action, reward = buf.numpy_views()
        S, A = len(self.seeds), len(self.agents)
        state = core.reset(S)
        alive_SA = np.ones((S, A), dtype=bool)
        returns_SA = np.zeros((S, A))
        greedy_agents = self.learner.frozen_agents if self.config.exploration.frozen_greedy else []
        t = 0
        with torch.inference_mode():
            while True:
                obs[:, t] = core.observe(state)
                mask[:, t] = core.action_mask(state)
                alive[:, t] = alive_SA
                gstate[:, t] = core.global_state(state)
                if t == core.max_steps or not alive_SA.any():
                    break
                q_SAK = net(buf.obs[:, t].unsqueeze(2))[:, :, 0].numpy()
                action_SA = np.where(mask[:, t], q_SAK, -np.inf).argmax(2)
                if noise_STAK is not None:
                    u_SAK = noise_STAK[:, t]
                    random_SA = np.where(mask[:, t], u_SAK[..., 1:], -1.0).argmax(2)
                    explore_SA = u_SAK[..., 0] < epsilon
                    if greedy_agents:
                        explore_SA[:, greedy_agents] = False
                    action_SA = np.where(explore_SA, random_SA, action_SA)
                action[:, t] = action_SA
                state, result = core.step(state, action_SA)
                reward[:, t] = result.reward_BA
                returns_SA += result.reward_BA
                alive_SA = alive_SA & ~result.terminated_BA
                t += 1
        length_S = torch.from_numpy(alive[:, :t].any(axis=2).sum(axis=1))
        return returns_SA, length_S

    def test_episode(self) -> np.ndarray:
        """Greedy returns ``(S, A)`` of every seed's current policy."""
        with flushing_denormals():
            returns_SA, _ = self.rollout(0.0, None)
        return returns_SA

    def train_episode(self) -> tuple[np.ndarray, float, np.ndarray]:
        """One training episode plus its gradient steps, for every seed.

        Returns the training returns ``(S, A)``, the epsilon used and the mean loss ``(S,)``.
        """
        eps = self.epsilon(self.episode)
        noise_STAK, picks_GSN = self._draw()
        loss_S = torch.zeros(len(self.seeds))
        with flushing_denormals():
            returns_SA, length_S = self.rollout(eps, noise_STAK)
            self.replay.add(self._buf.transitions(), length_S)
            for u_SN in picks_GSN:
                loss_S += self.learner.update(self.replay.sample(u_SN))
        self._check_finite(loss_S)
        self.episode += 1
        if self.episode % self.config.learner.target_every == 0:
            self.learner.sync_target()
        self._apply_freezes()
        return returns_SA, eps, (loss_S / max(1, len(picks_GSN))).numpy()

    def _apply_freezes(self) -> None:
        """Freeze the agents scheduled at the current episode count (after that many)."""
        if self.episode in self.freeze_at:
            self.learner.freeze(self.freeze_at[self.episode])

    def _check_finite(self, loss_S: torch.Tensor) -> None:
        """Mark seeds whose loss is no longer finite as failed (once, with a message).

        A failed seed's slice of the batched computation keeps running -- seeds share
        no parameters, optimiser moments or data, so its NaNs cannot reach the others
        -- but its results are left out of the summary, which names it.
        """
        for s in torch.nonzero(~torch.isfinite(loss_S)).flatten().tolist():
            seed = self.seeds[s]
            if seed not in self.failed:
                self.failed[seed] = f"non-finite loss at episode {self.episode + 1}"
                print(
                    f"relnet: seed {seed} failed: non-finite loss at episode {self.episode + 1};"
                    " its training stops, the other seeds go on",
                    file=sys.stderr,
                )

    def train(
        self, out_dir: str | Path | None = None, progress: bool = False, resume: bool = False
    ) -> dict[str, Any]:
        """Train for the episode budget; write the run directory if ``out_dir``; the summary.

        ``resume`` continues the run in ``out_dir`` (this trainer must come from
        ``Trainer.resume``): its metrics are cut back to the checkpoint and appended to.
        Without it, a directory that already holds a run is refused, never overwritten.
        """
        writer = RunWriter(Path(out_dir), self, resume) if out_dir is not None else None
        run = self.config.run
        bar = tqdm(total=self.episodes - self.episode, disable=not progress, unit="ep")
        while self.episode < self.episodes:
            train_SA, eps, loss_S = self.train_episode()
            last = self.episode == self.episodes
            test_SA = None
            if self.episode % run.test_every == 0 or last:
                test_SA = self.test_episode()
                means = zip(self.agents, test_SA.mean(0), strict=True)
                bar.set_postfix_str("test " + " ".join(f"{a}={v:.2f}" for a, v in means))
            bar.update(1)
            if writer is not None:
                writer.log(self.episode, train_SA, test_SA, eps, loss_S)
                if self.episode % run.checkpoint_every == 0 or last:
                    writer.checkpoint()
        bar.close()
        # The policy is greedy and the world deterministic: this repeats the last test.
        summary = self.summary(self.test_episode())
        if writer is not None:
            writer.finish(summary)
        return summary

    def summary(self, test_SA: np.ndarray) -> dict[str, Any]:
        """``summary.json``'s content from the final greedy test returns ``(S, A)``."""
        final = {}
        ok_S = [seed not in self.failed for seed in self.seeds]
        for i, agent in enumerate(self.agents):
            values = zip(test_SA[:, i], ok_S, strict=True)
            per_seed = [round(float(v), 6) if ok else None for v, ok in values]
            kept = [v for v in per_seed if v is not None]
            mean, half = (round(v, 6) for v in mean_ci95(kept)) if kept else (None, None)
            final[agent] = {"mean": mean, "ci95": half, "per_seed": per_seed}
        env = self.config.env
        return {
            "env": env.name,
            "n_agents": len(self.agents),
            "scenario": env.scenario,
            "graph": self.graph.name,
            "weights": dict(zip(self.agents, self.graph.weights().tolist(), strict=True)),
            "mixer": self.config.mixer.name,
            "aggregator": self.config.reward.aggregator,
            "seeds": self.seeds,
            "episodes": self.episode,
            "final": final,
            "failed": {str(seed): why for seed, why in sorted(self.failed.items())},
        }

    def checkpoint_state(self) -> dict[str, Any]:
        """Everything that decides what happens next: networks, optimiser, replay memory,
        every seed's exploration stream, the episode counter (hence epsilon) and failures."""
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "episode": self.episode,
            "seeds": self.seeds,
            "failed": {str(k): v for k, v in self.failed.items()},
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "explore_rngs": [rng.bit_generator.state for rng in self._explore_rngs],
        }

    def load_checkpoint_state(self, state: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore ``checkpoint_state()``; a checkpoint of another format or run is refused."""
        fmt = state.get("format") if isinstance(state, dict) else None
        if fmt != CHECKPOINT_FORMAT:
            raise ValueError(
                f"{source}: checkpoint format {fmt!r}, this relnet reads format {CHECKPOINT_FORMAT}"
            )
        if state["config"] != self.config.to_dict():
            key = first_difference(state["config"], self.config.to_dict())
            raise ValueError(f"{source}: the checkpoint belongs to another run ({key} differs)")
        try:
            self.learner.load_state_dict(state["learner"])
            self.replay.load_state_dict(state["replay"])
        except (RuntimeError, KeyError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"{source}: checkpoint does not fit this run: {first}") from None
        for rng, rng_state in zip(self._explore_rngs, state["explore_rngs"], strict=True):
            rng.bit_generator.state = rng_state
        self.episode = int(state["episode"])
        self.failed = {int(k): v for k, v in state["failed"].items()}
        self.metrics_bytes = state.get("metrics_bytes")

    @classmethod
    def resume(cls, run_dir: str | Path) -> Trainer:
        """The trainer of a run directory exactly as at its last checkpoint."""
        run_dir = Path(run_dir)
        try:
            config = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
            graph = RelationalGraph.from_dict(json.loads((run_dir / "graph.json").read_text()))
            state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
        except OSError as exc:
            raise ValueError(
                f"{str(run_dir)!r} is not a complete run directory: {exc.strerror}"
            ) from None
        except (json.JSONDecodeError, pickle.UnpicklingError, RuntimeError, EOFError) as exc:
            raise ValueError(f"{str(run_dir)!r}: unreadable run files ({exc})") from None
        trainer = cls(config, graph=graph)
        trainer.load_checkpoint_state(state, source=str(run_dir / "checkpoint.pt"))
        return trainer

    from_run = resume  # ``relnet eval`` reads the same state


def write_atomic(path: Path, data: bytes) -> None:
    """Write via a temporary file and ``os.replace``: readers never see a partial file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # on disk before it replaces the previous version
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # e.g. disk full: drop the partial copy, keep the old file
        raise


class RunWriter:
    """The run directory: config, graph, per-seed metrics CSVs, checkpoint, summary."""

    def __init__(self, out_dir: Path, trainer: Trainer, resume: bool = False) -> None:
        self.dir, self.trainer = out_dir, trainer
        metrics = [out_dir / f"metrics_seed{s}.csv" for s in trainer.seeds]
        if resume:
            if trainer.metrics_bytes is None:
                raise ValueError(f"{str(out_dir)!r}: resuming needs a trainer from its checkpoint")
            # Rows logged after the checkpoint are replayed by the resumed run: cut them.
            self._files = []
            for path, size in zip(metrics, trainer.metrics_bytes, strict=True):
                f = open(path, "r+", newline="")  # noqa: SIM115 -- closed in finish()
                f.truncate(size)
                f.seek(size)
                self._files.append(f)
        else:
            if (out_dir / "config.json").exists():
                raise ValueError(
                    f"{str(out_dir)!r} already holds a run: resume it (relnet train --resume)"
                    " or choose another directory"
                )
            out_dir.mkdir(parents=True, exist_ok=True)
            write_atomic(out_dir / "config.json", _json(trainer.config.to_dict()))
            write_atomic(out_dir / "graph.json", _json(trainer.graph.to_dict()))
            self._files = [open(p, "w", newline="") for p in metrics]  # noqa: SIM115 -- closed in finish()
        self._csv = [csv.writer(f) for f in self._files]
        if not resume:
            agents = trainer.agents
            header = ["episode", *(f"train_{a}" for a in agents), *(f"test_{a}" for a in agents)]
            for w in self._csv:
                w.writerow([*header, "epsilon", "loss"])
        self._tb = None
        if trainer.config.run.tensorboard and importlib.util.find_spec("tensorboard") is not None:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: a resumed run drops the events logged after its checkpoint.
            self._tb = SummaryWriter(
                str(out_dir / "tensorboard"), purge_step=trainer.episode if resume else None
            )

    def log(
        self,
        episode: int,
        train_SA: np.ndarray,
        test_SA: np.ndarray | None,
        eps: float,
        loss_S: np.ndarray,
    ) -> None:
        """One metrics row per seed (test columns empty between test episodes)."""
        blank = [""] * train_SA.shape[1]
        for s, w in enumerate(self._csv):
            test = blank if test_SA is None else [f"{v:.6g}" for v in test_SA[s]]
            w.writerow(
                [
                    episode,
                    *(f"{v:.6g}" for v in train_SA[s]),
                    *test,
                    f"{eps:.6g}",
                    f"{loss_S[s]:.6g}",
                ]
            )
        if self._tb is not None:
            for i, agent in enumerate(self.trainer.agents):
                self._tb.add_scalar(f"train/{agent}", float(train_SA[:, i].mean()), episode)
                if test_SA is not None:
                    self._tb.add_scalar(f"test/{agent}", float(test_SA[:, i].mean()), episode)
            self._tb.add_scalar("train/loss", float(loss_S.mean()), episode)

    def checkpoint(self) -> None:
        """Save the training state atomically (``checkpoint.pt``), with the metrics' length.

        The metrics are flushed to disk first, so the checkpoint never points past
        what the files hold; a crash loses at most the episodes since this call.
        """
        for f in self._files:
            f.flush()
            os.fsync(f.fileno())
        state = self.trainer.checkpoint_state()
        state["metrics_bytes"] = [f.tell() for f in self._files]
        buffer = io.BytesIO()
        torch.save(state, buffer)
        write_atomic(self.dir / "checkpoint.pt", buffer.getvalue())

    def finish(self, summary: dict[str, Any]) -> None:
        for f in self._files:
            f.close()
        if self._tb is not None:
            self._tb.close()
        write_atomic(self.dir / "summary.json", _json(summary))


def _json(data: Any) -> bytes:
    return (json.dumps(data, indent=2) + "\n").encode()
