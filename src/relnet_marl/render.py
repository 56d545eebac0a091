"""An animation of one greedy episode of a trained population (``relnet eval --render``).

The episode runs through the PettingZoo env via the adapter (not the batched core), so
what is drawn is exactly what a user of the env would see the first seed's policy do.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from relnet_marl.adapter import ParallelVecEnv
from relnet_marl.envs import make_env
from relnet_marl.rollout import epsilon_greedy

if TYPE_CHECKING:
    from relnet_marl.runner import Trainer


def greedy_frames(trainer: Trainer, seed_index: int = 0) -> list[np.ndarray]:
    """RGB frames of one greedy episode of seed ``trainer.seeds[seed_index]``."""
    env = make_env(trainer.config.env, render_mode="rgb_array")
    one = ParallelVecEnv(lambda: env, 1, trainer.config.env.name, trainer.env.max_steps)
    step, live_1A = one.reset([0])
    frames = [env.render()]
    net = trainer.learner.net
    h_SA1H = net.initial_hidden(1) if net.recurrent else None
    for _ in range(one.max_steps):
        if not live_1A.any():
            break
        obs_SA1O = torch.from_numpy(step.obs_SAO).expand(len(trainer.seeds), -1, -1).unsqueeze(2)
        with torch.inference_mode():
            if h_SA1H is None:
                q_SA1K = net(obs_SA1O)
            else:
                q_SA1K, h_SA1H = net.step(obs_SA1O, h_SA1H)
        q_1AK = q_SA1K[seed_index : seed_index + 1, :, 0].numpy()
        step, _, terminated_1A, truncated_1A = one.step(
            epsilon_greedy(q_1AK, step.mask_SAK, None, 0.0)
        )
        live_1A &= ~terminated_1A & ~truncated_1A
        if h_SA1H is not None:  # a finished agent's memory is zeroed, as in training
            h_SA1H = h_SA1H * torch.from_numpy(live_1A)[:, :, None, None]
        frames.append(env.render())
    return frames


def render_episode(trainer: Trainer, path: Path, fps: int = 4) -> None:
    """Save seed 0's greedy episode as an animated GIF (needs ``pillow``: extra ``render``)."""
    try:
        from PIL import Image
    except ImportError:
        raise ValueError("--render needs pillow: pip install 'relnet[render]'") from None
    images = [Image.fromarray(frame) for frame in greedy_frames(trainer)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
