"""Jobs for worker-pool tests: one that kills its own process a given number of times,
one that never ends, one that ends at once.

A module of its own, importing nothing heavy: each death costs a fresh worker, which
imports only this to run the job again.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def die_then_finish(counter: str, deaths: int) -> str:
    """Count this attempt in ``counter``; die (as a SIGKILLed worker would) until
    ``deaths`` attempts have died, then finish."""
    path = Path(counter)
    attempt = int(path.read_text()) if path.exists() else 0
    path.write_text(str(attempt + 1))
    if attempt < deaths:
        os._exit(1)
    return f"finished after {attempt} deaths"


def never_ends() -> None:
    while True:
        time.sleep(1.0)


def ends_at_once() -> str:
    return "done"
