"""Switch: ma-gym's one-corridor world (see ``relnet_envs.switch_v0`` for the rules)."""

from relnet_envs.switch.core import SwitchConfig, SwitchCore, SwitchState
from relnet_envs.switch.env import SwitchEnv

__all__ = ["SwitchConfig", "SwitchCore", "SwitchEnv", "SwitchState"]
