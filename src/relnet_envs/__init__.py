"""relnet_envs: the RA-VDN paper's worlds as PettingZoo environments.

Importing this package registers ``relnet/Switch-v0`` and ``relnet/ResourceGrid-v0``
in PettingZoo's registry (``pettingzoo.make("parallel", "relnet/Switch-v0")``).
"""

from relnet_envs import switch_v0
from relnet_envs.registration import register_envs

register_envs()

__all__ = ["switch_v0"]
