"""Name -> constructor registries, one per strategy kind, extended by entry points.

A third-party package adds a graph, mixer, aggregator, network, exploration strategy or
env by declaring an entry point in the group of its kind (``relnet_marl.graphs``,
``relnet_marl.mixers``, ``relnet_marl.aggregators``, ``relnet_marl.networks``,
``relnet_marl.explorations``, ``relnet_marl.envs``); the object it names must have the
kind's constructor signature (see ``GRAPHS``, ``MIXERS``, ... where they are defined). A name
defined twice, built in or by a plugin, is an error: silently shadowing a strategy
would make results depend on which packages happen to be installed.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import metadata
from typing import Generic, TypeVar

T = TypeVar("T")


class RegistryError(ValueError):
    """An unknown or duplicate name; the message is meant for the user."""


class Registry(Generic[T]):
    """Constructors of one kind, by name; entry points are read on first lookup."""

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._items: dict[str, T | metadata.EntryPoint] = {}
        self._origin: dict[str, str] = {}
        self._plugins_read = False

    def register(self, name: str, item: T, origin: str = "built in") -> T:
        """Add ``item`` under ``name``; raises ``RegistryError`` if the name is taken."""
        if name in self._items:
            raise RegistryError(
                f"duplicate {self.kind} {name!r}: defined {self._origin[name]} and again {origin}"
            )
        self._items[name] = item
        self._origin[name] = origin
        return item

    def __call__(self, name: str) -> Callable[[T], T]:
        """Decorator form of ``register``."""

        def decorate(item: T) -> T:
            return self.register(name, item)

        return decorate

    def _read_plugins(self) -> None:
        if self._plugins_read:
            return
        self._plugins_read = True
        for ep in metadata.entry_points(group=self.group):
            dist = getattr(ep, "dist", None)
            where = f"by entry point {ep.value!r}" + (f" of {dist.name}" if dist else "")
            self.register(ep.name, ep, origin=where)  # type: ignore[arg-type]

    def names(self) -> list[str]:
        """All registered names, built in and from plugins, sorted."""
        self._read_plugins()
        return sorted(self._items)

    def get(self, name: str) -> T:
        """The constructor registered as ``name`` (a plugin's is imported now)."""
        self._read_plugins()
        if name not in self._items:
            known = ", ".join(sorted(self._items)) or "none"
            raise RegistryError(f"unknown {self.kind} {name!r} (known: {known})")
        item = self._items[name]
        if isinstance(item, metadata.EntryPoint):
            try:
                item = item.load()
            except Exception as exc:
                raise RegistryError(
                    f"{self.kind} {name!r}: cannot load entry point {item.value!r}: {exc}"
                ) from exc
            self._items[name] = item
        return item  # type: ignore[return-value]
