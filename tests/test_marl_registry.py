"""Registries: lookup, loud duplicates, and plugin discovery through entry points."""

from __future__ import annotations

from importlib import metadata

import pytest

from relnet_marl import registry as registry_module
from relnet_marl.registry import Registry, RegistryError


def _fake_entry_points(monkeypatch, group: str, *points: tuple[str, str]) -> None:
    eps = [metadata.EntryPoint(name=n, value=v, group=group) for n, v in points]
    monkeypatch.setattr(
        registry_module.metadata, "entry_points", lambda group: [e for e in eps if e.group == group]
    )


def test_entry_point_plugins_are_found_and_loaded_lazily(monkeypatch) -> None:
    _fake_entry_points(
        monkeypatch,
        "relnet_marl.graphs",
        ("loops", "relnet_marl.graphs:self_loops"),
        ("broken", "relnet_marl.graphs:does_not_exist"),
    )
    reg = Registry("graph", "relnet_marl.graphs")
    reg.register("a", object())
    assert reg.names() == ["a", "broken", "loops"]
    from relnet_marl.graphs import self_loops

    assert reg.get("loops") is self_loops
    with pytest.raises(RegistryError, match="cannot load entry point"):
        reg.get("broken")


def test_duplicates_are_rejected_loudly(monkeypatch) -> None:
    reg = Registry("mixer", "relnet_marl.mixers")
    reg.register("vdn", object())
    with pytest.raises(RegistryError, match="duplicate mixer 'vdn'"):
        reg.register("vdn", object())
    _fake_entry_points(monkeypatch, "relnet_marl.mixers", ("vdn", "relnet_marl.mixers:VDNMixer"))
    fresh = Registry("mixer", "relnet_marl.mixers")
    fresh.register("vdn", object())
    with pytest.raises(RegistryError, match=r"duplicate mixer 'vdn'.*entry point"):
        fresh.names()


def test_unknown_names_list_the_known_ones() -> None:
    reg = Registry("aggregator", "relnet_marl.nothing_here")
    reg.register("sum", object())
    with pytest.raises(RegistryError, match=r"unknown aggregator 'x' \(known: sum\)"):
        reg.get("x")


def test_builtin_registries() -> None:
    from relnet_marl.aggregators import AGGREGATORS
    from relnet_marl.mixers import MIXERS

    assert {"vdn", "qmix", "qmix_bounded", "none"} <= set(MIXERS.names())
    assert {"relational", "sum"} <= set(AGGREGATORS.names())
