"""Per-seed replay memory: preallocated tensors with a leading seed dimension.

Each seed has its own ring of ``capacity`` transitions (its own write position and
fill level), so seeds never see each other's experience; adding an episode for all
seeds and sampling a batch for all seeds are each a few tensor operations.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

FieldSpec = Mapping[str, tuple[tuple[int, ...], torch.dtype]]


def _allocate(n_seeds: int, capacity: int, fields: FieldSpec) -> dict[str, torch.Tensor]:
    """Zeroed ``(S, capacity, *shape)`` storage for every field."""
    if capacity < 1:
        raise ValueError(f"replay capacity must be positive, got {capacity}")
    return {
        name: torch.zeros((n_seeds, capacity, *shape), dtype=dtype)
        for name, (shape, dtype) in fields.items()
    }


class Replay:
    """Ring memories for S seeds; fields ``name -> (S, capacity, *shape)`` tensors."""

    def __init__(self, n_seeds: int, capacity: int, fields: FieldSpec) -> None:
        self.n_seeds, self.capacity = n_seeds, capacity
        self.data = _allocate(n_seeds, capacity, fields)
        self.pos_S = torch.zeros(n_seeds, dtype=torch.long)
        self.size_S = torch.zeros(n_seeds, dtype=torch.long)
        self._row_S1 = torch.arange(n_seeds).unsqueeze(1) * capacity

    def add(self, episode: Mapping[str, torch.Tensor], length_S: torch.Tensor) -> None:
        """Store each seed's first ``length_S[s]`` steps of ``episode`` fields ``(S, T, ...)``."""
        S, C = self.n_seeds, self.capacity
        T = next(iter(episode.values())).shape[1]
        assert length_S.shape == (S,), (tuple(length_S.shape), S)
        valid_ST = torch.arange(T).unsqueeze(0) < length_S.unsqueeze(1)
        slot_ST = self._row_S1 + (self.pos_S.unsqueeze(1) + torch.arange(T)) % C
        slots = slot_ST[valid_ST]
        for name, store in self.data.items():
            values = episode[name]
            assert values.shape[:2] == (S, T), (name, tuple(values.shape), (S, T))
            store.view(S * C, *store.shape[2:])[slots] = values[valid_ST]
        self.pos_S = (self.pos_S + length_S) % C
        self.size_S = torch.clamp(self.size_S + length_S, max=C)

    def sample(self, u_SN: torch.Tensor) -> dict[str, torch.Tensor]:
        """A batch ``(S, N, ...)`` per field; ``u_SN`` uniforms in [0, 1) pick the indices.
        ``u_GSN`` gives G batches at once, ``(G, S, N, ...)`` (one gather per field, not G).

        The caller supplies the randomness so that each seed's draws come from its own
        stream. Every seed must hold at least one transition.
        """
        assert bool((self.size_S > 0).all()), "sampling from an empty replay memory"
        S = self.n_seeds
        assert u_SN.shape[-2] == S, (tuple(u_SN.shape), S)
        size_S1 = self.size_S.unsqueeze(1)
        idx_SN = torch.minimum((u_SN * size_S1).long(), size_S1 - 1)
        flat = (self._row_S1 + idx_SN).reshape(-1)
        return {  # index_select: a few times faster than advanced indexing at this size
            name: torch.index_select(store.view(S * self.capacity, *store.shape[2:]), 0, flat).view(
                *u_SN.shape, *store.shape[2:]
            )
            for name, store in self.data.items()
        }

    def state_dict(self, members: Sequence[int] | None = None) -> dict[str, Any]:
        """Positions and the filled part of every ring (what a bit-identical resume needs);
        with ``members``, those seeds' rings alone."""
        rows = slice(None) if members is None else list(members)
        size_S = self.size_S[rows]
        filled = int(size_S.max())
        return {
            "pos_S": self.pos_S[rows].clone(),
            "size_S": size_S.clone(),
            "data": {name: store[rows, :filled].clone() for name, store in self.data.items()},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        data, C = state["data"], self.capacity
        if set(data) != set(self.data):
            raise ValueError(f"replay fields {sorted(data)} do not match {sorted(self.data)}")
        for name, store in self.data.items():
            filled = data[name].shape[1]
            shape = data[name].shape
            if (shape[0], *shape[2:]) != (store.shape[0], *store.shape[2:]) or filled > C:
                raise ValueError(f"replay field {name!r} has shape {tuple(data[name].shape)}")
            store.zero_()
            store[:, :filled] = data[name]
        self.pos_S = state["pos_S"].clone()
        self.size_S = state["size_S"].clone()


class EpisodeReplay:
    """Whole episodes for S seeds (recurrent agents learn from sequences): fields
    ``name -> (S, capacity, L, ...)`` and each stored episode's ``length``.

    Every seed adds one episode per call, so all rings fill alike; what a seed samples
    comes from its own uniforms, as in ``Replay``.
    """

    def __init__(self, n_seeds: int, capacity: int, fields: FieldSpec) -> None:
        self.n_seeds, self.capacity = n_seeds, capacity
        self.data = _allocate(n_seeds, capacity, fields)
        self.length_SC = torch.zeros(n_seeds, capacity, dtype=torch.long)
        self.pos, self.size = 0, 0

    def add(self, episode: Mapping[str, torch.Tensor], length_S: torch.Tensor) -> None:
        """Store every seed's episode, fields ``(S, L, ...)``, of ``length_S`` steps."""
        assert length_S.shape == (self.n_seeds,), (tuple(length_S.shape), self.n_seeds)
        for name, store in self.data.items():
            assert episode[name].shape == (self.n_seeds, *store.shape[2:]), name
            store[:, self.pos] = episode[name]
        self.length_SC[:, self.pos] = length_S
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, u_SN: torch.Tensor) -> dict[str, torch.Tensor]:
        """N episodes per seed, ``(S, N, L, ...)``, and their ``length`` ``(S, N)``
        (``u_GSN``: G batches at once, ``(G, S, N, ...)``)."""
        assert self.size > 0, "sampling from an empty replay memory"
        idx_SN = torch.clamp((u_SN * self.size).long(), max=self.size - 1)
        rows_S1 = torch.arange(self.n_seeds).unsqueeze(1)
        batch = {name: store[rows_S1, idx_SN] for name, store in self.data.items()}
        batch["length"] = self.length_SC[rows_S1, idx_SN]
        return batch

    def state_dict(self, members: Sequence[int] | None = None) -> dict[str, Any]:
        """The ring's position and size (one for every seed) and its episodes; with
        ``members``, those seeds' episodes alone."""
        rows = slice(None) if members is None else list(members)
        return {
            "pos": self.pos,
            "size": self.size,
            "length_SC": self.length_SC[rows, : self.size].clone(),
            "data": {name: store[rows, : self.size].clone() for name, store in self.data.items()},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        data = state["data"]
        if set(data) != set(self.data):
            raise ValueError(f"replay fields {sorted(data)} do not match {sorted(self.data)}")
        size = int(state["size"])
        for name, store in self.data.items():
            if data[name].shape != (store.shape[0], size, *store.shape[2:]) or size > self.capacity:
                raise ValueError(f"replay field {name!r} has shape {tuple(data[name].shape)}")
            store.zero_()
            store[:, :size] = data[name]
        self.length_SC.zero_()
        self.length_SC[:, :size] = state["length_SC"]
        self.pos, self.size = int(state["pos"]), size
