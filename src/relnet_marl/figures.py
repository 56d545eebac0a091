"""Figures: matplotlib loaded only when a figure is drawn, and written whole.

Shared by the report, the sweep and the benchmarks, so every figure is drawn headless
(the Agg backend: no display on a cluster node) and no reader ever sees half a PNG.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from relnet_marl.run.directory import write_atomic


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported here: only figures need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path, dpi: float | None = None) -> None:
    """Write the figure as a PNG at ``path`` whole (as every file relnet writes: via a
    temporary file, fsync'd, renamed), and close it."""
    png = io.BytesIO()
    fig.savefig(png, dpi=dpi, format="png")
    pyplot().close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, png.getvalue())
