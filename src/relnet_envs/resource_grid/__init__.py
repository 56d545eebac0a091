"""ResourceGrid: the paper's resource-collection world (rules: ``relnet_envs.resource_grid_v0``)."""

from relnet_envs.resource_grid.core import GridState, ResourceGridCore
from relnet_envs.resource_grid.layout import GridConfig, Resource

__all__ = ["GridConfig", "GridState", "Resource", "ResourceGridCore"]
