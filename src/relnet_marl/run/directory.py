"""``RunDir``: a run directory's layout, its reads and atomic writes, and its refusals."""

from __future__ import annotations

import io
import json
import os
import pickle
import shutil
from pathlib import Path
from typing import Any

import torch

from relnet_marl.config import ConfigError, ResolvedConfig, TrainConfig, first_difference
from relnet_marl.envs import resolve_config
from relnet_marl.graphs import RelationalGraph, graph_for


def write_atomic(path: Path, data: bytes) -> None:
    """Write via a temporary file and ``os.replace``: readers never see a partial file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # on disk before it replaces the previous version
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # e.g. disk full: drop the partial copy, keep the old file
        raise


def json_bytes(data: Any) -> bytes:
    """What the run directory's JSON files hold: indented, with a final newline."""
    return (json.dumps(data, indent=2) + "\n").encode()


def _seed_of(path: Path) -> int | None:
    """The seed a metrics file belongs to (None: not a metrics file's name)."""
    text = path.name.removeprefix("metrics_seed").removesuffix(".csv")
    return int(text) if text.isdigit() else None


class RunDir:
    """One run directory (see ``relnet_marl.run``): where each file is, how it is read
    and written, and whether it holds a given run."""

    CONFIG, GRAPH, SUMMARY, CHECKPOINT, TENSORBOARD = (
        "config.json",
        "graph.json",
        "summary.json",
        "checkpoint.pt",
        "tensorboard",
    )

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def __str__(self) -> str:
        return str(self.path)

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    # -- layout ------------------------------------------------------------------------

    def metrics_path(self, seed: int) -> Path:
        return self.path / f"metrics_seed{seed}.csv"

    def metrics_by_seed(self) -> dict[int, Path]:
        """The metrics files there by seed, in seed order (by number: 10 after 9)."""
        found = {_seed_of(p): p for p in self.path.glob("metrics_seed*.csv")}
        return {seed: found[seed] for seed in sorted(s for s in found if s is not None)}

    def metrics_paths(self) -> list[Path]:
        """The metrics files there, in seed order."""
        return list(self.metrics_by_seed().values())

    def part(self, k: int) -> RunDir:
        """Group ``k``'s run directory of a split run."""
        return RunDir(self.path / "workers" / str(k))

    def parts(self) -> list[RunDir]:
        """The groups' run directories of a split run, in seed order (none: not split)."""
        parts = self.path / "workers"
        if not parts.is_dir():
            return []
        numbered = [p for p in parts.iterdir() if p.name.isdigit()]
        return [RunDir(p) for p in sorted(numbered, key=lambda p: int(p.name))]

    def trained_dirs(self) -> list[RunDir]:
        """Where the trainers' checkpoints are: the groups of a split run, else this one."""
        return self.parts() or [self]

    # -- state -------------------------------------------------------------------------

    def holds_run(self) -> bool:
        return (self.path / self.CONFIG).exists()

    def is_finished(self) -> bool:
        return (self.path / self.SUMMARY).is_file()

    def has_checkpoint(self) -> bool:
        return (self.path / self.CHECKPOINT).is_file()

    def is_current(self, config: TrainConfig) -> bool:
        """The directory was made with exactly this config and graph. A preset changed
        since (a setting, the budget, the seeds, or graph weights under the same name)
        makes it stale: neither kept nor resumed, but trained again. A config field added
        since the run is read at its default, which by convention is the behaviour from
        before the field existed, so a new option does not invalidate finished runs."""
        try:
            saved = self.read_config()
            graph = json.loads((self.path / self.GRAPH).read_text())
        except (OSError, json.JSONDecodeError, ConfigError):
            return False
        agents = graph.get("agents") if isinstance(graph, dict) else None
        if resolve_config(saved) != resolve_config(config) or not isinstance(agents, list):
            return False
        return graph == graph_for(config.reward.graph, agents).to_dict()

    def is_finished_run_of(self, config: TrainConfig) -> bool:
        """A complete run (it has a summary) of exactly this config and graph."""
        return self.is_finished() and self.is_current(config)

    # -- refusals ----------------------------------------------------------------------

    def refuse_if_taken(self) -> None:
        """A new run never overwrites another."""
        if self.holds_run():
            raise ConfigError(
                f"{str(self.path)!r} already holds a run: resume it (relnet train --resume)"
                " or choose another directory"
            )

    def check_same_run(self, config: TrainConfig) -> None:
        """Refuse to continue the run here with another config (both sides resolved, so
        a caller cannot compare an unresolved config by mistake)."""
        theirs = resolve_config(self.read_config()).to_dict()
        wanted = resolve_config(config).to_dict()
        if theirs != wanted:
            key = first_difference(theirs, wanted)
            raise ConfigError(f"{str(self.path)!r} holds another run: its config differs in {key}")

    # -- reads -------------------------------------------------------------------------

    def read_config(self) -> TrainConfig:
        return TrainConfig.from_dict(json.loads((self.path / self.CONFIG).read_text()))

    def read_summary(self) -> dict[str, Any]:
        return json.loads((self.path / self.SUMMARY).read_text())

    def read(self) -> tuple[TrainConfig, RelationalGraph, dict[str, Any]]:
        """The config, graph and last checkpoint; ``ValueError`` naming what is missing
        or unreadable."""
        try:
            config = self.read_config()
            graph = RelationalGraph.from_dict(json.loads((self.path / self.GRAPH).read_text()))
            state = torch.load(self.path / self.CHECKPOINT, weights_only=True)
        except OSError as exc:
            raise ValueError(
                f"{str(self.path)!r} is not a complete run directory: {exc.strerror}"
            ) from None
        except (json.JSONDecodeError, pickle.UnpicklingError, RuntimeError, EOFError) as exc:
            raise ValueError(f"{str(self.path)!r}: unreadable run files ({exc})") from None
        return config, graph, state

    def files(self) -> dict[str, bytes]:
        """The top-level files (what a Ray task sends back; no subdirectories)."""
        if not self.path.is_dir():
            return {}
        return {p.name: p.read_bytes() for p in sorted(self.path.iterdir()) if p.is_file()}

    # -- writes ------------------------------------------------------------------------

    def start(self, config: ResolvedConfig, graph: RelationalGraph | None = None) -> None:
        """Create the directory with its config (and graph): the run's first files."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path / self.CONFIG, json_bytes(config.to_dict()))
        if graph is not None:
            self.write_graph(graph)

    def write_graph(self, graph: RelationalGraph) -> None:
        write_atomic(self.path / self.GRAPH, json_bytes(graph.to_dict()))

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_atomic(self.path / self.SUMMARY, json_bytes(summary))

    def write_checkpoint(self, state: dict[str, Any]) -> None:
        buffer = io.BytesIO()
        torch.save(state, buffer)
        write_atomic(self.path / self.CHECKPOINT, buffer.getvalue())

    def write_files(self, files: dict[str, bytes]) -> None:
        """Write ``files()``' result here, the summary last: a directory with a summary is
        a complete one, even if this is interrupted."""
        self.path.mkdir(parents=True, exist_ok=True)
        for name in sorted(files, key=lambda n: n == self.SUMMARY):
            write_atomic(self.path / name, files[name])

    def clear(self) -> None:
        """Remove a run that never reached its first checkpoint (nothing to resume from)."""
        for path in self.path.glob("metrics_seed*.csv"):
            path.unlink()
        for name in (self.CONFIG, self.GRAPH, self.SUMMARY):
            (self.path / name).unlink(missing_ok=True)
        # its events too: a writer starting over appends to them (no checkpoint to purge to)
        shutil.rmtree(self.path / self.TENSORBOARD, ignore_errors=True)

    def gather_parts(self) -> list[RunDir]:
        """A split run's top level from its groups (their metrics and the graph); the
        groups, in seed order."""
        parts = self.parts()
        for part in parts:
            for metrics in part.metrics_paths():
                write_atomic(self.path / metrics.name, metrics.read_bytes())
        write_atomic(self.path / self.GRAPH, (parts[0] / self.GRAPH).read_bytes())
        return parts
