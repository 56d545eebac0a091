"""The structure the docs promise (docs/architecture.md), checked on the source itself.

Every import counts, at module level or inside a function or ``TYPE_CHECKING``: a
function-level import hides a circle from Python, not from a reader.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _module_name(path: Path) -> str:
    return ".".join(path.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")


MODULES = {_module_name(p): p for p in SRC.rglob("*.py")}


def _imports(module: str) -> set[str]:
    """The project modules ``module`` imports (``from pkg import mod`` names ``pkg.mod``)."""
    path, found = MODULES[module], set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            subs = {f"{base}.{a.name}" for a in node.names}
            found |= (subs & MODULES.keys()) or {base}
    return {m for m in found if m in MODULES and m != module}


GRAPH = {m: _imports(m) for m in MODULES}


def _cycle() -> list[str] | None:
    """One import circle, or None (depth-first search for a back edge)."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for dep in sorted(GRAPH[m]):
            if state.get(dep) == 1:
                return [*stack[stack.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(GRAPH):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_graph_sees_the_imports_it_must() -> None:
    """The parser itself: known edges of every form are found."""
    assert "relnet_marl.trainer" in GRAPH["relnet_marl.run.session"]  # from a import B
    assert "relnet_marl.numerics" in GRAPH["relnet_marl.trainer"]  # from pkg import mod
    assert "relnet_marl.run.session" in GRAPH["relnet_marl"]  # a package's __init__


def test_no_import_circle() -> None:
    assert _cycle() is None, " -> ".join(_cycle() or [])


def test_the_worlds_never_import_the_trainer() -> None:
    """relnet_envs stands alone: a PettingZoo user installs the worlds, not the learner."""
    for module, deps in GRAPH.items():
        if module.startswith("relnet_envs"):
            assert not {d for d in deps if d.startswith("relnet_marl")}, module


def _strings(path: Path) -> set[str]:
    """The string constants in a module's code (docstrings, of modules, functions and
    attributes, are prose: a string standing alone as a statement)."""
    tree = ast.parse(path.read_text())
    docs = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    return {
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
    }


def test_the_run_directory_has_one_owner() -> None:
    """Only ``relnet_marl.run`` names the run directory's files."""
    files = ("summary.json", "config.json", "graph.json", "checkpoint.pt", "metrics_seed")
    assert "metrics_seed" in "".join(_strings(MODULES["relnet_marl.run.directory"]))
    for module, path in MODULES.items():
        if module.startswith("relnet_marl") and not module.startswith("relnet_marl.run"):
            named = [f for f in files for text in _strings(path) if f in text]
            assert not named, (module, named)


def test_nothing_branches_on_what_kind_a_network_is() -> None:
    """A network declares what it learns from (``learns_from``); only
    ``learner.scheme_for`` reads it, to look the scheme up, and no code anywhere compares
    a network's kind (``network.kind == "gru"``) or asks for ``recurrent``."""
    readers = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for f in ast.walk(tree):
            if isinstance(f, ast.FunctionDef) and any(
                isinstance(n, ast.Attribute) and n.attr == "learns_from" for n in ast.walk(f)
            ):
                readers.append((module, f.name))
        for node in ast.walk(tree):
            assert not (isinstance(node, ast.Attribute) and node.attr == "recurrent"), module
            if isinstance(node, ast.Compare) and isinstance(node.left, ast.Attribute):
                assert node.left.attr != "kind", (module, node.lineno)
    assert readers == [("relnet_marl.learner", "scheme_for")]


LONG_CLASSES = {"RunDir", "Trainer", "ResourceGridCore"}
"""The classes docs/architecture.md ("Size") names as over 150 lines, and why."""


def test_functions_and_classes_stay_the_size_the_docs_state() -> None:
    long = []
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                continue
            lines = node.end_lineno - node.lineno + 1
            limit = 150 if isinstance(node, ast.ClassDef) else 60
            if lines > limit and node.name not in LONG_CLASSES:
                long.append(f"{path.relative_to(SRC)}: {node.name} ({lines} lines)")
    assert not long, long
