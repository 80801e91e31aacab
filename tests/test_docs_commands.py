"""The command lines of README.md and docs/usage.md, checked against the command line itself.

Every fenced block's lines that start with ``tshc`` or ``python -m tshc`` (continuation lines joined, ``pip install``
and other programs skipped), and every inline code span that starts so, are one of two kinds:

- a synopsis (placeholders such as ``DIR``, ``CONFIG.toml``, ``[--seed N]``, ``a|b``): every option it names must
  be an option of that command, found by introspection of the click group; and every option of a command must
  appear in at least one of its documented lines;
- a concrete example (no placeholders): the fenced ones run, in order within their block, in a temporary
  directory that has the repository's ``examples/``, with a small budget added to commands that train (through
  the option that takes ``KEY=VALUE`` config overrides), and must exit 0 (or the code a ``# exit N`` comment
  gives). Full experiment reproductions run only in the slow set.
"""

from __future__ import annotations

import logging
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from tshc.cli import cli

REPO = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/usage.md")
#: config overrides that make any training tiny (one restart, two iterations of 8 candidates, 200 steps a task)
SMALL_BUDGET = ("tshc.n_restarts=1", "tshc.n_iter=2", "tshc.n=8", "tasks.t_max=200")
#: commands whose examples run whole experiments: the slow set only
HEAVY = ("reproduce", "bench")
PROGRAM = re.compile(r"^(?:\$ )?(tshc|python -m tshc)(?=\s|$)")


@dataclass(frozen=True)
class DocLine:
    doc: str
    line: int  # 1-based line of the document where it starts
    text: str  # the command line, from ``tshc`` on, comments removed
    block: int | None  # index of its fenced block (None: an inline code span)
    exit_code: int = 0

    @property
    def args(self) -> list[str]:
        return shlex.split(PROGRAM.sub("", self.text))

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}: {self.text}"


def _segments(text: str) -> list[str]:
    """The commands of one shell line (``a && b``), program names as written."""
    return [s.strip() for s in re.split(r"&&|;", text) if s.strip()]


def doc_lines(name: str) -> list[DocLine]:
    """Every ``tshc`` command line of document ``name``: fenced (continuation lines joined) and inline."""
    text = (REPO / name).read_text(encoding="utf-8")
    out: list[DocLine] = []
    rows = text.splitlines()
    fenced_rows: set[int] = set()
    block, i = -1, 0
    while i < len(rows):
        if not rows[i].startswith("```"):
            i += 1
            continue
        block += 1
        j = i + 1
        while j < len(rows) and not rows[j].startswith("```"):
            j += 1
        fenced_rows.update(range(i, j + 1))
        body = rows[i + 1 : j]
        k = 0
        while k < len(body):
            start = k
            line = body[k]
            while k + 1 < len(body) and body[k + 1].startswith((" ", "\t")) and body[k + 1].strip().startswith("["):
                k += 1
                line += " " + body[k].strip()
            k += 1
            code = 0
            m = re.search(r"\s#\s*(.*)$", line)
            if m:
                said = re.match(r"exit (\d+)", m.group(1))
                code = int(said.group(1)) if said else 0
                line = line[: m.start()]
            for seg in _segments(line.strip()):
                if PROGRAM.match(seg):
                    out.append(DocLine(name, i + 2 + start, PROGRAM.sub(r"\1", seg, count=1), block, code))
        i = j + 1
    prose = "\n".join("" if n in fenced_rows else row for n, row in enumerate(rows))
    for m in re.finditer(r"`([^`]+)`", prose):
        span = " ".join(m.group(1).split())
        if PROGRAM.match(span):
            out.append(DocLine(name, prose[: m.start()].count("\n") + 1, span, None))
    return out


ALL_LINES = [line for name in DOCS for line in doc_lines(name)]


def resolve(args: list[str]) -> tuple[click.Command, list[str], list[str]]:
    """The command ``args`` names (walking the group), its words and the remaining tokens."""
    cmd: click.Command = cli
    words: list[str] = []
    rest = list(args)
    while isinstance(cmd, click.Group) and rest and rest[0] in cmd.commands:
        words.append(rest[0])
        cmd = cmd.commands[rest.pop(0)]
    return cmd, words, rest


def option_names(cmd: click.Command) -> set[str]:
    names = {"--help", "-h"}
    for p in cmd.params:
        names.update(getattr(p, "opts", ()))
        names.update(getattr(p, "secondary_opts", ()))
    return names


def named_options(tokens: list[str]) -> set[str]:
    """The options a line names, inside brackets and alternatives too (``[--resume | --overwrite]``)."""
    return set(re.findall(r"(?<![\w-])(--?[A-Za-z][\w-]*)", " ".join(tokens)))


PLACEHOLDER = re.compile(r"[\[\]|]|\.\.\.|(?<![\w.-])[A-Z][A-Z0-9_]*(?![a-z])")


def is_synopsis(line: DocLine) -> bool:
    return bool(PLACEHOLDER.search(PROGRAM.sub("", line.text)))


def leaf_commands(group: click.Group = cli, prefix: tuple[str, ...] = ()) -> list[tuple[str, click.Command]]:
    out = []
    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, click.Group):
            out += leaf_commands(cmd, (*prefix, name))
        else:
            out.append((" ".join((*prefix, name)), cmd))
    return out


def test_the_docs_have_their_command_lines() -> None:
    fenced = [line for line in ALL_LINES if line.block is not None]
    concrete = [line.text for line in fenced if not is_synopsis(line)]
    assert concrete == [
        "python -m tshc reproduce exp4 --out runs/exp4",  # README, after its pip install
        "tshc train --out runs/first",
        "tshc plot runs/first",
        "tshc verify runs/first/controller.json",
    ]
    with_synopsis = {" ".join(resolve(line.args)[1]) for line in fenced if is_synopsis(line)}
    assert with_synopsis == {"train", "plot", "verify", "export", "drive", "bench"}
    inline = {" ".join(resolve(line.args)[1]) for line in ALL_LINES if line.block is None}
    assert {name for name, _ in leaf_commands()} <= inline | with_synopsis


@pytest.mark.parametrize("line", ALL_LINES, ids=str)
def test_every_option_the_docs_name_exists(line: DocLine) -> None:
    cmd, words, rest = resolve(line.args)
    if isinstance(cmd, click.Group) and rest and not rest[0].startswith("-"):
        # ``tshc COMMAND --help``, ``tshc reproduce exp1 | exp2``: a placeholder or alternatives of subcommands
        names = [w for w in " ".join(rest).replace("|", " ").split() if not w.startswith("-")]
        assert PLACEHOLDER.fullmatch(rest[0]) or all(w in cmd.commands for w in names), f"{line}: no such command"
        rest = [w for w in rest if w.startswith("-")]
    unknown = sorted(named_options(rest) - option_names(cmd))
    assert not unknown, f"{line}: {' '.join(['tshc', *words])} has no option {unknown}"


@pytest.mark.parametrize("name,cmd", leaf_commands(), ids=[n for n, _ in leaf_commands()])
def test_every_option_is_documented(name: str, cmd: click.Command) -> None:
    """Every option of every command appears in at least one of its documented lines."""
    lines = [line for line in ALL_LINES if " ".join(resolve(line.args)[1]) == name]
    assert lines, f"tshc {name} has no command line in {', '.join(DOCS)}"
    said = set().union(*(named_options(resolve(line.args)[2]) for line in lines))
    options = {p.opts[0] for p in cmd.params if isinstance(p, click.Option) and not p.hidden}
    secondary = {p.opts[0]: p.secondary_opts for p in cmd.params if isinstance(p, click.Option)}
    missing = sorted(o for o in options if o not in said and not said & set(secondary.get(o, ())))
    assert not missing, f"tshc {name}: options in no documented line: {missing}"


def _blocks(heavy: bool) -> list[list[DocLine]]:
    """The concrete fenced examples, block by block, of heavy commands or of the others."""
    blocks: dict[tuple[str, int], list[DocLine]] = {}
    for line in ALL_LINES:
        if line.block is not None and not is_synopsis(line):
            blocks.setdefault((line.doc, line.block), []).append(line)
    out = []
    for lines in blocks.values():
        is_heavy = any(resolve(x.args)[1][:1] and resolve(x.args)[1][0] in HEAVY for x in lines)
        if is_heavy == heavy:
            out.append(lines)
    return out


def with_budget(args: list[str]) -> list[str]:
    """``args`` with :data:`SMALL_BUDGET` through the command's ``KEY=VALUE`` option, if it has one."""
    cmd = resolve(args)[0]
    for p in cmd.params:
        if isinstance(p, click.Option) and "=" in str(p.metavar or "") and p.multiple:
            return [*args, *(x for kv in SMALL_BUDGET for x in (p.opts[0], kv))]
    return args


def run_block(lines: list[DocLine], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, budget: bool) -> None:
    """Run a block's lines in order in ``tmp_path`` (with the repository's examples/ in it)."""
    (tmp_path / "examples").symlink_to(REPO / "examples")
    monkeypatch.chdir(tmp_path)
    log = logging.getLogger("tshc")
    level = log.level
    try:
        for line in lines:
            args = with_budget(line.args) if budget else line.args
            r = CliRunner().invoke(cli, args)
            assert r.exit_code == line.exit_code, f"{line} (run as tshc {' '.join(args)}): {r.output[-2000:]}"
    finally:
        log.setLevel(level)


@pytest.mark.parametrize("lines", _blocks(heavy=False), ids=lambda b: f"{b[0].doc}:{b[0].line}")
def test_the_examples_run(lines: list[DocLine], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run_block(lines, tmp_path, monkeypatch, budget=True)


@pytest.mark.slow
@pytest.mark.parametrize("lines", _blocks(heavy=True), ids=lambda b: f"{b[0].doc}:{b[0].line}")
def test_the_experiment_examples_run(lines: list[DocLine], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run_block(lines, tmp_path, monkeypatch, budget=False)
