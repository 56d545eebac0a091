"""Registration of relnet's envs in PettingZoo's own registry (PettingZoo >= 1.27)."""

from __future__ import annotations

from typing import Any

import pettingzoo

from relnet_envs.core import VectorCore
from relnet_envs.resource_grid.env import ResourceGridEnv
from relnet_envs.switch.env import SwitchEnv

ENV_CLASSES = {"switch": SwitchEnv, "resource_grid": ResourceGridEnv}

ENVS = {
    "relnet/Switch-v0": "relnet_envs.switch_v0",
    "relnet/ResourceGrid-v0": "relnet_envs.resource_grid_v0",
}


def register_envs() -> None:
    """Register both envs (AEC and parallel); a no-op where PettingZoo has no registry."""
    register = getattr(pettingzoo, "register", None)
    if register is None:  # PettingZoo < 1.27: the modules are the way in
        return
    for env_id, module in ENVS.items():
        for env_type, attr in (("aec", "env"), ("parallel", "parallel_env")):
            registry = getattr(pettingzoo, f"{env_type}_registry", {})
            if env_id not in registry:
                register(env_type, env_id, entry_point=f"{module}:{attr}")


def make_core(env: str, **kwargs: Any) -> VectorCore:
    """The vectorised core of ``env`` (``"switch"`` or ``"resource_grid"``).

    Takes the same keyword arguments as the env's ``parallel_env`` (minus
    rendering), so a trainer rolls out exactly the world a user configured.
    """
    if env not in ENV_CLASSES:
        raise ValueError(f"unknown env {env!r}; known: {', '.join(ENV_CLASSES)}")
    return ENV_CLASSES[env](**kwargs).core
