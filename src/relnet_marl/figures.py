"""Figures: matplotlib loaded only when a figure is drawn, and written whole.

Shared by the report, the sweep and the benchmarks, so every figure is drawn headless
(the Agg backend: no display on a cluster node) and no reader ever sees half a PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported here: only figures need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path, dpi: float | None = None) -> None:
    """Write the figure as ``path`` whole (via a temporary file), and close it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    pyplot().close(fig)
    tmp.replace(path)
