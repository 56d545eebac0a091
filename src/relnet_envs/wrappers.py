"""PettingZoo's standard construction of ``env`` / ``raw_env`` from a ParallelEnv class."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import parallel_to_aec, wrappers


def aec_constructors(
    parallel_cls: Callable[..., ParallelEnv],
) -> tuple[Callable[..., AECEnv], Callable[..., AECEnv]]:
    """``(raw_env, env)``: the AEC conversion, and it with PettingZoo's usual wrappers."""

    def raw_env(**kwargs: Any) -> AECEnv:
        return parallel_to_aec(parallel_cls(**kwargs))

    def env(**kwargs: Any) -> AECEnv:
        aec = raw_env(**kwargs)
        aec = wrappers.AssertOutOfBoundsWrapper(aec)
        return wrappers.OrderEnforcingWrapper(aec)

    raw_env.__doc__ = f"{parallel_cls.__name__} converted to PettingZoo's AEC API."
    env.__doc__ = f"{parallel_cls.__name__} as an AEC env with PettingZoo's standard wrappers."
    return raw_env, env
