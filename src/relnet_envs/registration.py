"""Registration of relnet's envs in PettingZoo's own registry (PettingZoo >= 1.27)."""

from __future__ import annotations

import pettingzoo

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
