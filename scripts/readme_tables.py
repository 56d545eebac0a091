"""Copy the tables of ``results/paper/results.md`` into README.md, between its result
markers, the table of every config key (from the config's attribute docstrings) into
docs/training.md, between its config markers, and the per-path shares of
``results/numerics/paths.md`` into docs/reproduction.md, between its paths markers, and
the trained designs of ``results/design/verified/verified.md`` into README.md, between its
designed markers.

Run after ``relnet report results/paper``, ``benchmarks/arithmetic_paths.py``,
``benchmarks/design_paper.py --verified`` or a change
to a config field; ``tests/cli/test_results.py`` and ``tests/test_docs.py`` check that
all four are current.

    python scripts/readme_tables.py
"""

from __future__ import annotations

import re
from pathlib import Path

from relnet_marl.config import config_table

ROOT = Path(__file__).resolve().parents[1]


def replace_between(path: Path, marker: str, block: str) -> None:
    """Put ``block`` between ``<!-- marker:begin -->`` and ``<!-- marker:end -->`` in ``path``."""
    text, count = re.subn(
        rf"(<!-- {marker}:begin -->\n).*?(<!-- {marker}:end -->)",
        lambda m: m.group(1) + block + "\n" + m.group(2),
        path.read_text(),
        flags=re.S,
    )
    if count != 1:
        raise SystemExit(f"{path.name} has no <!-- {marker}:begin/end --> markers")
    path.write_text(text)


def main() -> None:
    md = (ROOT / "results" / "paper" / "results.md").read_text()
    end = md.index("## Not reported") if "## Not reported" in md else len(md)
    block = md[md.index("## Table I") : end].strip().replace("## Table", "### Table")
    replace_between(ROOT / "README.md", "results", block)
    replace_between(ROOT / "docs" / "training.md", "config", config_table())
    paths = (ROOT / "results" / "numerics" / "paths.md").read_text().strip()
    replace_between(ROOT / "docs" / "reproduction.md", "paths", paths)
    designed = (ROOT / "results" / "design" / "verified" / "verified.md").read_text().strip()
    replace_between(ROOT / "README.md", "designed", designed)


if __name__ == "__main__":
    main()
