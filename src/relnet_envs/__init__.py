"""relnet_envs: the RA-VDN paper's worlds as PettingZoo environments.

Importing this package registers ``relnet/Switch-v0`` and ``relnet/ResourceGrid-v0``
in PettingZoo's registry (``pettingzoo.make("parallel", "relnet/Switch-v0")``).
``make_core`` builds the batched core of either world for trainers and the solver.
"""

from relnet_envs import resource_grid_v0, switch_v0
from relnet_envs.registration import make_core, register_envs

register_envs()

__all__ = ["make_core", "resource_grid_v0", "switch_v0"]
