"""The docs against the code: README.md and every docs/*.md.

Per file: (a) every relative Markdown link and image points at an existing file, and a
link's ``#anchor`` at a heading of the Markdown file it names (or of this one); (b)
every ``relnet ...`` command (in shell code blocks and inline code) names a real
subcommand and only that subcommand's options, real experiment ids (``--experiment ID``,
``relnet reproduce ID...``) and real config keys (``--set section.key=value``); (c)
every ``python path/to/script.py`` (and ``scripts/x.sh``) names an existing file, and a
script's options exist; (d) inline code that starts with a top-level directory
(``src/...``, ``results/...``) names an existing file or directory, and a pytest node id
(``tests/x.py::test_y``) an existing test. Values of ``--env-arg``, ``--graph`` and the
like are not checked; UPPERCASE words (DIR, FILE, HOST:6379, ID) and ``...`` are placeholders.
Commands run from the repository's root; links are relative to the Markdown file.
"""

from __future__ import annotations

import argparse
import ast
import functools
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import pytest

from relnet_marl.config import ConfigError, TrainConfig, config_table
from relnet_marl.experiments import EXPERIMENTS
from tests.conftest import cli_parsers

ROOT = Path(__file__).parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"", "bash", "sh", "shell", "console", "shell-session", "zsh"}
FENCE = re.compile(r"^\s*(`{3,}|~{3,})\s*([\w+-]*)")
SPAN = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", re.DOTALL)
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*[\"'])?\s*\)")
REFERENCE = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*(?:[|:.,/=-][A-Za-z0-9_]*)*(?:\.\.\.|…)?")
CHAIN = {"&&", "||", ";", "|"}


@dataclass
class Doc:
    """A Markdown file taken apart: shell commands from fenced blocks, inline code
    spans, and the prose without code (where links are looked for)."""

    path: Path
    commands: list[tuple[int, str]] = field(default_factory=list)
    spans: list[tuple[int, str]] = field(default_factory=list)
    prose: str = ""
    headings: str = ""
    """The prose with its code spans kept (a heading's anchor includes their text)."""


def parse(path: Path, text: str | None = None) -> Doc:
    doc = Doc(path)
    lines = (path.read_text() if text is None else text).splitlines()
    prose: list[str] = []
    fence, lang, pending, start = "", "", "", 0
    for number, line in enumerate(lines, 1):
        if not fence:
            match = FENCE.match(line)
            if match:
                fence, lang = match.group(1), match.group(2).lower()
                prose.append("")
            else:
                prose.append(line)
            continue
        prose.append("")
        if line.strip().startswith(fence) and not line.strip().strip(fence[0]):
            fence = ""
            continue
        if lang not in SHELL:
            continue
        if not pending:
            start = number
            if lang in ("console", "shell-session"):
                if not line.lstrip().startswith("$ "):
                    continue  # output
                line = line.lstrip()[2:]
        pending += line
        if pending.endswith("\\"):  # continued on the next line
            pending = pending[:-1] + " "
            continue
        if pending.strip():
            doc.commands.append((start, pending.strip()))
        pending = ""
    doc.headings = "\n".join(prose)
    doc.prose = _spans_out(doc, doc.headings)
    return doc


def _spans_out(doc: Doc, prose: str) -> str:
    """Record the inline code spans (paragraph by paragraph, as Markdown pairs them) and
    return the prose with them blanked out."""
    out, line = [], 1
    for paragraph in re.split(r"(\n[ \t]*\n)", prose):

        def blank(match: re.Match[str], first: int = line, paragraph: str = paragraph) -> str:
            number = first + paragraph.count("\n", 0, match.start())
            doc.spans.append((number, " ".join(match.group(2).split())))
            return re.sub(r"[^\n]", " ", match.group(0))

        out.append(SPAN.sub(blank, paragraph))
        line += paragraph.count("\n")
    return "".join(out)


def anchors(prose: str) -> set[str]:
    """The ``#fragment`` of every heading, as a code host makes them (GitHub's slugs:
    lower case, punctuation dropped, spaces to hyphens, repeats numbered -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for match in re.finditer(r"^\s{0,3}#{1,6}\s+(.+?)\s*#*\s*$", prose, re.MULTILINE):
        slug = re.sub(r"[^\w\- ]", "", match.group(1).lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(f"{slug}-{count}" if count else slug)
    return out


@functools.cache
def _file_anchors(path: Path) -> set[str]:
    return anchors(parse(path).headings)


def link_problems(doc: Doc) -> list[str]:
    problems = []
    own = anchors(doc.headings)
    for regex in (LINK, REFERENCE):
        for match in regex.finditer(doc.prose):
            target = match.group(1)
            if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):
                continue  # http(s)://, mailto:
            path, _, fragment = unquote(target.split("?")[0]).partition("#")
            file = (ROOT if path.startswith("/") else doc.path.parent) / path.lstrip("/")
            if path and not file.exists():
                problem = "link to a missing file"
            elif fragment and (not path or file.suffix == ".md"):
                if fragment in (_file_anchors(file) if path else own):
                    continue
                problem = "link to a missing heading"
            else:
                continue
            line = doc.prose.count("\n", 0, match.start()) + 1
            problems.append(f"{_name(doc)}:{line}: {problem}: {target}")
    return problems


def command_problems(doc: Doc) -> list[str]:
    problems = []
    found = [(n, c, True) for n, c in doc.commands] + [(n, c, False) for n, c in doc.spans]
    for number, command, fenced in found:
        first = command.split(maxsplit=1)[0] if command.split() else ""
        if not fenced and not re.fullmatch(r"relnet|python3?|cd|\S+\.sh|[A-Z_]+=\S*", first):
            continue  # inline code that is not a command
        for problem in check_command(command, strict=fenced or first in ("relnet", "python")):
            problems.append(f"{_name(doc)}:{number}: {problem}: {command}")
    return problems


TRACKED = ("src", "tests", "benchmarks", "scripts", "docs", "results", "examples", ".ci")
"""Top-level directories: inline code that starts with one of them names a file."""


def path_problems(doc: Doc) -> list[str]:
    """Inline code that names a file of the repository (``src/...``, ``results/...``)."""
    problems = []
    for number, span in doc.spans:
        span = span.strip()
        if " " in span or span.split("/")[0] not in TRACKED or PLACEHOLDER.search(span):
            continue
        file, *node = span.split("::")  # a pytest node id: file::test_name[params]
        if not (ROOT / file).exists():
            problems.append(f"{_name(doc)}:{number}: no such file or directory {file}")
        elif node and f"def {node[-1].split('[')[0]}(" not in (ROOT / file).read_text():
            problems.append(f"{_name(doc)}:{number}: {file} has no test {node[-1]}")
    return problems


def _name(doc: Doc) -> str:
    return str(doc.path.relative_to(ROOT)) if doc.path.is_relative_to(ROOT) else str(doc.path)


def _without_comment(command: str) -> str:
    """The command up to a ``#`` that starts a word outside quotes (as the shell reads it)."""
    quote, previous = "", " "
    for i, char in enumerate(command):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == "#" and previous.isspace():
            return command[:i]
        previous = char
    return command


def check_command(command: str, strict: bool = True) -> list[str]:
    """What is wrong with one shell command line (``&&`` chains and all)."""
    try:
        words = shlex.split(_without_comment(command))
    except ValueError as exc:
        return [f"cannot split the command ({exc})"] if strict else []
    parts: list[list[str]] = [[]]
    for word in words:
        if word in CHAIN:
            parts.append([])
        elif word.endswith(";") and len(word) > 1:
            parts[-1].append(word[:-1])
            parts.append([])
        else:
            parts[-1].append(word)
    problems, moved = [], False
    for part in parts:
        while part and re.match(r"[A-Za-z_][A-Za-z0-9_]*=", part[0]):
            part = part[1:]  # VAR=value command
        if not part:
            continue
        if part[0] == "cd":
            moved = True  # relative paths after this are not the root's
        elif part[0] == "relnet":
            problems += _relnet_problems(_unbracketed(part))
        elif part[:3] == ["python", "-m", "relnet_marl.cli"]:
            problems += _relnet_problems(["relnet", *_unbracketed(part[3:])])
        elif re.fullmatch(r"python(3(\.\d+)?)?", part[0]) and not moved:
            problems += _python_problems(_unbracketed(part))
        elif (
            not moved
            and (part[0].endswith(".sh") or part[0].startswith("./"))
            and not (ROOT / part[0]).exists()
        ):
            problems.append(f"no such script {part[0]}")
    return problems


def _unbracketed(words: list[str]) -> list[str]:
    """Usage-style optional brackets dropped: ``[--json]``, ``[--ma-gym-python PY]``."""
    out, depth = [], 0
    for word in words:
        if word.startswith("[") and "=" not in word and len(word) > 1:
            word, depth = word[1:], depth + 1
        if depth and word.endswith("]"):
            word, depth = word.rstrip("]"), depth - 1
        out.append(word)
    return out


def is_placeholder(word: str) -> bool:
    return word in ("...", "…") or "<" in word or bool(PLACEHOLDER.fullmatch(word))


@functools.cache
def _parsers() -> dict[str, argparse.ArgumentParser]:
    return cli_parsers()


def _subcommands(name: str) -> list[str]:
    prefix = name + " "
    return [
        n[len(prefix) :] for n in _parsers() if n.startswith(prefix) and " " not in n[len(prefix) :]
    ]


def _relnet_problems(words: list[str]) -> list[str]:
    name, i = "relnet", 1
    while _subcommands(name) and i < len(words) and not words[i].startswith("-"):
        if is_placeholder(words[i]):
            return []  # relnet COMMAND --help
        if words[i] not in _subcommands(name):
            known = ", ".join(_subcommands(name))
            return [f"{name} has no subcommand {words[i]!r} (it has {known})"]
        name, i = f"{name} {words[i]}", i + 1
    options = _parsers()[name]._option_string_actions
    problems, positionals = [], []
    while i < len(words):
        word, i = words[i], i + 1
        if not word.startswith("-") or word == "-" or re.fullmatch(r"-[\d.]+(e-?\d+)?", word):
            positionals.append(word)
            continue
        flag, eq, value = word.partition("=")
        action = options.get(flag)
        if action is None:
            problems.append(f"{name} has no option {flag}")
            continue
        if action.nargs == 0:
            continue
        if not eq:
            if i >= len(words):
                continue  # the flag named in prose, without a value
            value, i = words[i], i + 1
        if flag == "--experiment":
            problems += _experiment_problems([value])
        elif flag == "--set":
            problems += _set_problems(value)
    if name == "relnet reproduce":
        problems += _experiment_problems(positionals)
    return problems


def _experiment_problems(ids: list[str]) -> list[str]:
    return [
        f"unknown experiment {e!r}" for e in ids if e not in EXPERIMENTS and not is_placeholder(e)
    ]


def _set_problems(item: str) -> list[str]:
    key, sep, value = item.partition("=")
    if is_placeholder(item) or is_placeholder(key):
        return []
    if not sep:
        return [f"--set {item!r} is not KEY=VALUE"]
    keys = {f"{s}.{k}" for s, values in TrainConfig().to_dict().items() for k in values}
    if key not in keys and not key.startswith("env.kwargs."):
        return [f"--set {key}: no such config key"]
    if is_placeholder(value) or key.startswith("env.kwargs."):
        return []
    try:
        TrainConfig().set(key, value)
    except ConfigError as exc:
        return [f"--set {item}: {exc}"]
    return []


def _python_problems(words: list[str]) -> list[str]:
    if len(words) < 2 or words[1].startswith("-") or is_placeholder(words[1]):
        return []  # python -m module, python -c, python alone
    script = ROOT / words[1]
    if not script.is_file():
        return [f"no such script {words[1]}"]
    flags = {w.partition("=")[0] for w in words[2:] if re.match(r"--?[A-Za-z]", w)}
    missing = flags - _script_options(script) - {"-h", "--help"}
    if missing and "argparse" in script.read_text():
        missing -= _help_options(script)  # options the source does not spell out
    return [f"{words[1]} has no option {flag}" for flag in sorted(missing)]


@functools.cache
def _script_options(script: Path) -> frozenset[str]:
    """The option strings a script's argparse calls spell out (read, not run)."""
    tree = ast.parse(script.read_text())
    return frozenset(
        node.value
        for call in ast.walk(tree)
        if isinstance(call, ast.Call)
        and isinstance(call.func, ast.Attribute)
        and call.func.attr == "add_argument"
        for node in call.args
        if isinstance(node, ast.Constant) and str(node.value).startswith("-")
    )


@functools.cache
def _help_options(script: Path) -> frozenset[str]:
    """The options ``python SCRIPT --help`` prints."""
    result = subprocess.run(
        [sys.executable, str(script), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        check=False,
    )
    return frozenset(re.findall(r"(?<![\w-])(--?[A-Za-z][\w-]*)", result.stdout))


def _id(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _fail_on(problems: list[str], what: str) -> None:
    if problems:
        pytest.fail(f"{len(problems)} {what}:\n" + "\n".join(problems), pytrace=False)


@pytest.mark.parametrize("path", DOCS, ids=_id)
def test_links_point_at_files(path: Path) -> None:
    _fail_on(link_problems(parse(path)), "broken links")


@pytest.mark.parametrize("path", DOCS, ids=_id)
def test_commands_match_the_cli_and_scripts(path: Path) -> None:
    _fail_on(command_problems(parse(path)), "commands that do not match the CLI or scripts")


@pytest.mark.parametrize("path", DOCS, ids=_id)
def test_paths_in_inline_code_exist(path: Path) -> None:
    _fail_on(path_problems(parse(path)), "paths to missing files")


def test_the_checker_finds_what_is_wrong(tmp_path) -> None:
    """The checks themselves: each bad link and command below is reported, with its line,
    and none of the good ones."""
    (tmp_path / "here.md").write_text("# Top\n\n## The `eval` command, again\n\n## Top\n")
    text = "\n".join(
        [
            "[fine](here.md#top) ![fine](./here.md) [web](https://x.org/y) [a](#heading-here)",  # 1
            "[missing](nowhere.md) and `[not a link](in_code.md)`",  # 2
            "```bash",  # 3
            "pip install -e . && relnet train --experiment switch2-b \\",  # 4
            "    --seeds 0,5-7 --out DIR   # a comment --bogus",  # 5
            "relnet train --bogus 1 --set learner.nope=1 --set learner.lr=fast",  # 6
            "relnet reproduce rc-c ID... nope-x --backend ray --address HOST:6379",  # 7
            "relnet graphs show NAME|FILE --env SPEC && relnet grafs list",  # 8
            "python benchmarks/env_throughput.py [--json] [--ma-gym-python PY]",  # 9
            "python scripts/nope.py && python benchmarks/env_throughput.py --fast",  # 10
            "cd elsewhere && python local.py; python -m relnet_marl.cli eval --epsiodes 1",  # 11
            "```",  # 12
            "```python",  # 13
            "relnet train --not-checked-in-python-blocks",  # 14
            "```",  # 15
            "Inline: `relnet eval DIR --episodes 5` and `relnet eval DIR --epsiodes 5`, and",  # 16
            "`relnet train --experiment`, `--seeds 7,` and `relnet train --set",  # 17
            "network.kind=gru --resume`.",  # 18
            "## Heading here",  # 19
            "[ok](#heading-here) [ok](here.md#the-eval-command-again) [ok](here.md#top-1)",  # 20
            "[no](#heading-there) [no](here.md#top-2) [no](here.md#eval)",  # 21
            "`src/relnet_marl/cli.py` `results/paper` `results/ID.md` `src/nope.py`",  # 22
            "`tests/test_docs.py::test_links_point_at_files` `tests/test_docs.py::test_x`",  # 23
        ]
    )
    doc = parse(tmp_path / "doc.md", text)
    found = "\n".join(link_problems(doc) + command_problems(doc) + path_problems(doc))
    expected = [
        "doc.md:2: link to a missing file: nowhere.md",
        "doc.md:6: relnet train has no option --bogus",
        "doc.md:6: --set learner.nope: no such config key",
        "doc.md:6: --set learner.lr=fast: learner.lr: expected float",
        "doc.md:7: unknown experiment 'nope-x'",
        "doc.md:8: relnet has no subcommand 'grafs'",
        "doc.md:10: no such script scripts/nope.py",
        "doc.md:10: benchmarks/env_throughput.py has no option --fast",
        "doc.md:11: relnet eval has no option --epsiodes",
        "doc.md:16: relnet eval has no option --epsiodes",
        "doc.md:21: link to a missing heading: #heading-there",
        "doc.md:21: link to a missing heading: here.md#top-2",
        "doc.md:21: link to a missing heading: here.md#eval",
        "doc.md:22: no such file or directory src/nope.py",
        "doc.md:23: tests/test_docs.py has no test test_x",
    ]
    for problem in expected:
        assert problem in found, found
    assert len(found.splitlines()) == len(expected), found


def _between_markers(path: Path, marker: str) -> str:
    """What ``scripts/readme_tables.py`` put between ``<!-- marker:begin/end -->``."""
    text = path.read_text()
    found = re.search(rf"<!-- {marker}:begin -->\n(.*?)\n<!-- {marker}:end -->", text, re.S)
    assert found, f"{path.name} has no <!-- {marker}:begin/end --> markers"
    return found.group(1)


def test_the_config_table_is_the_configs_own() -> None:
    """docs/training.md's table of every config key is what ``config_table()`` makes
    from the dataclasses' defaults and attribute docstrings: a field added, a default
    changed or a docstring reworded without ``python scripts/readme_tables.py`` fails."""
    table = _between_markers(ROOT / "docs" / "training.md", "config")
    assert table == config_table(), "run python scripts/readme_tables.py"


def test_the_per_path_shares_are_the_measured_ones() -> None:
    """docs/reproduction.md's table of claims under other arithmetic is
    results/numerics/paths.md, which benchmarks/arithmetic_paths.py writes."""
    table = _between_markers(ROOT / "docs" / "reproduction.md", "paths")
    measured = (ROOT / "results" / "numerics" / "paths.md").read_text().strip()
    assert table == measured, "run python scripts/readme_tables.py"


def test_the_trained_designs_are_the_measured_ones() -> None:
    """README.md's table of designed graphs trained beside the paper's is
    results/design/verified/verified.md, which benchmarks/design_paper.py --verified writes."""
    table = _between_markers(ROOT / "README.md", "designed")
    measured = (ROOT / "results" / "design" / "verified" / "verified.md").read_text().strip()
    assert table == measured, "run python scripts/readme_tables.py"
