"""relnet_marl: a CTDE value-factorisation trainer (VDN, QMIX, RA-VDN) for relnet's worlds.

``Trainer(TrainConfig()).train()`` trains a population of seeds as one batched
computation; strategies (graphs, mixers, aggregators) are chosen by name from
registries that third-party packages extend through entry points.
"""

from relnet_marl.config import TrainConfig
from relnet_marl.graphs import RelationalGraph, resolve_graph
from relnet_marl.runner import Trainer

__all__ = ["RelationalGraph", "TrainConfig", "Trainer", "resolve_graph"]
