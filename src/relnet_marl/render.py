"""An animation of one greedy episode of a trained population (``relnet eval --render``).

The episode runs through the PettingZoo env (not the batched core), so what is drawn
is exactly what a user of the env would see the first seed's policy do.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from relnet_marl.envs import make_env

if TYPE_CHECKING:
    from relnet_marl.runner import Trainer


def greedy_frames(trainer: Trainer, seed_index: int = 0) -> list[np.ndarray]:
    """RGB frames of one greedy episode of seed ``trainer.seeds[seed_index]``."""
    env = make_env(trainer.config.env, render_mode="rgb_array")
    obs, infos = env.reset()
    agents = trainer.agents
    S, A, K = len(trainer.seeds), len(agents), trainer.core.n_actions
    frames = [env.render()]
    while env.agents:
        obs_SA1O = torch.zeros(S, A, 1, trainer.core.obs_dim)
        mask_AK = np.ones((A, K), dtype=bool)
        for i, agent in enumerate(agents):
            if agent in obs:
                obs_SA1O[:, i, 0] = torch.from_numpy(np.array(obs[agent], dtype=np.float32))
                mask_AK[i] = np.asarray(infos[agent].get("action_mask", mask_AK[i]), dtype=bool)
        with torch.inference_mode():
            q_AK = trainer.learner.net(obs_SA1O)[seed_index, :, 0].numpy()
        best_A = np.where(mask_AK, q_AK, -np.inf).argmax(1)
        actions = {a: int(best_A[i]) for i, a in enumerate(agents) if a in env.agents}
        obs, _, _, _, infos = env.step(actions)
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
