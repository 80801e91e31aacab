"""Fuzz of the command line: generated bad arguments and corrupted input files for every subcommand.

The commands and their options are found by introspection of the click group (``tshc.cli.cli``: every command,
every sub-group's commands, each one's params with their types, choices, ranges and path kinds), so the cases
follow the options as they are. Each case runs in-process (``click.testing.CliRunner``) in a sandbox holding real
files (controller files of tests/data and partitions of them, the configs of examples/, a run directory, a
robustness spec, a route, obstacles, a user plant) and the corrupted ones the case writes (truncated, empty,
binary, another format's name, one field deleted, of the wrong type, NaN, infinite, huge or negative, unknown
keys); the sandbox is put back as it was after each case. Six cases in ten give one parameter a generated value
and every other one a fine value; the rest generate every parameter.

A case must end with exit code 0, 1 or 2 (never an exception, never a traceback in the output), leave every file
that existed before it byte-identical (sha256), and leave no new file behind when it fails. Where a command would
start work (load or compile a kernel, simulate, train, start processes, Ray or an optional heavy library), the
case stops there (:class:`WorkStarted`) and counts as accepted: bad input must be refused before that point, so a
case that carries certainly bad input (a value outside an option's range or choices, an unknown option, a missing
or unreadable file, ...) must end with exit code 2, not start work. Every case has a time limit.
"""

from __future__ import annotations

import collections
import functools
import hashlib
import importlib.machinery
import json
import logging
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
DATA = REPO / "tests" / "data"
#: the most seconds one case may take
CASE_LIMIT_S = 20.0
#: cases of the default run and of the slow run
N_DEFAULT = 560
N_SLOW = 10_000


class WorkStarted(BaseException):
    """Raised where a command starts work: the case's input was accepted."""


class CaseTimeout(BaseException):
    """A case ran past :data:`CASE_LIMIT_S`."""


# ------------------------------------------------------------------------------------------ the commands
def leaf_commands(group: click.Group, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], click.Command]]:
    """Every runnable command under ``group`` with its words, sub-groups included."""
    out = []
    for name in sorted(group.commands):
        cmd = group.commands[name]
        if isinstance(cmd, click.Group):
            out += leaf_commands(cmd, (*prefix, name))
        else:
            out.append(((*prefix, name), cmd))
    return out


def sub_groups(group: click.Group, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = [prefix]
    for name in sorted(group.commands):
        if isinstance(group.commands[name], click.Group):
            out += sub_groups(group.commands[name], (*prefix, name))
    return out


# ------------------------------------------------------------------------------------------ documents
def _toml_key(k: str) -> str:
    k = str(k)
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    return json.dumps(str(v))


def to_toml(doc: dict, prefix: str = "") -> str:
    """A TOML text of ``doc`` (tables, arrays of tables, inline values; ``None`` values are left out)."""
    lines, tables = [], []
    for k, v in doc.items():
        if v is None:
            continue
        if isinstance(v, dict) and v and all(not isinstance(x, list) or x for x in v.values()):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v, many in tables:
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        for t in v if many else [v]:
            lines.append(f"\n[[{name}]]" if many else f"\n[{name}]")
            lines.append(to_toml(t, name))
    return "\n".join(lines) + "\n"


def node_paths(doc: Any, path: tuple = ()) -> list[tuple]:
    """The path of every node below ``doc`` (dict keys and list indices)."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*path, k))
            out += node_paths(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:6]):  # long lists (theta): their first entries stand for the rest
            out.append((*path, i))
            out += node_paths(v, (*path, i))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    for p in path[:-1]:
        doc = doc[p]
    return doc


#: values a field is replaced by: wrong types, non-finite, huge, negative, odd strings
ODD_VALUES: tuple = (
    "x",
    "",
    "nan",
    "1e999",
    "\u00e9\u4e2d\u0000",
    [],
    {},
    None,
    True,
    False,
    0,
    -1,
    1,
    1.5,
    -0.0,
    -1e308,
    1e308,
    2**64,
    -(2**63) - 1,
    math.nan,
    math.inf,
    -math.inf,
    [1, 2],
    [[0, 0], [1, 1]],
    [math.nan] * 4,
    {"a": 1},
    "a" * 3000,
)


#: the format names of tshc's files, and near misses
FORMATS = (
    "tshc-controller/1",
    "tshc-controller/2",
    "tshc-controller/3",
    "tshc-partition/1",
    "tshc-gym-controller/1",
    "tshc-train-checkpoint/1",
    "tshc-robustness/1",
    "",
)


def mutate_doc(doc: Any, rng: random.Random) -> tuple[Any, str]:
    """One random mutation of a parsed document (deep-copied): a node deleted, replaced by an odd value, scaled,
    negated, emptied or renamed, an unknown key added, or the whole document replaced; with what was done."""
    doc = json.loads(json.dumps(doc, allow_nan=True))
    paths = node_paths(doc)
    op = rng.choice(
        ("delete", "replace", "replace", "replace", "scale", "unknown", "rename", "whole", "nonfinite", "format")
    )
    if op == "format" and isinstance(doc, dict):  # another format's name: a file read as what it is not
        doc["format"] = rng.choice(FORMATS)
        return doc, f"format = {doc['format']!r}"
    if op == "whole" or not paths:
        v = rng.choice(ODD_VALUES)
        return v, f"document replaced by {v!r:.40}"
    path = rng.choice(paths)
    parent = _parent(doc, path)
    key = path[-1]
    where = ".".join(str(p) for p in path)
    if op == "delete":
        del parent[key]
        return doc, f"{where} deleted"
    if op == "scale":
        v = parent[key]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            factor = rng.choice((-1, 0, 1e300, -1e300, 1e-300, 1.5, 2**40))
            parent[key] = v * factor if isinstance(v, float) or isinstance(factor, int) else v + 0.5
            return doc, f"{where}: {v!r} -> {parent[key]!r}"
        op = "replace"
    if op == "unknown":
        target = parent if isinstance(parent, dict) else doc if isinstance(doc, dict) else None
        if target is not None:
            target[rng.choice(("bogus", "colour", "t_maxx", "kind ", ""))] = rng.choice((1, "x", [1]))
            return doc, f"unknown key added next to {where}"
        op = "replace"
    if op == "rename" and isinstance(parent, dict):
        new = str(key)[:-1] or "k"
        parent[new] = parent.pop(key)
        return doc, f"{where} renamed to {new!r}"
    if op == "nonfinite" and isinstance(doc, dict):
        doc["non_finite"] = rng.choice(
            (
                {where: "nan"},
                {"tasks[0].result.final_state[0]": "nan"},
                {"tasks[99].result.path_length": "inf"},
                {where: "zero"},
                ["nan"],
                {"a.b[x]": "nan"},
            )
        )
        return doc, f"non_finite entry for {where}"
    v = rng.choice(ODD_VALUES)
    parent[key] = v
    return doc, f"{where} = {v!r:.40}"


def text_format(text: str) -> str:
    """``json``, ``jsonl`` (JSON lines) or ``toml``: how a seed file is read."""
    try:
        json.loads(text)
        return "json"
    except ValueError:
        pass
    try:
        for row in text.splitlines():
            json.loads(row)
        return "jsonl"
    except ValueError:
        return "toml"


def truncate(text: bytes, rng: random.Random) -> bytes:
    body = text.rstrip()
    return body[: rng.randrange(0, max(1, len(body) - 1))]


def parses(data: bytes) -> bool:
    """Whether ``data`` is a JSON or a TOML document (a file that is neither is bad input for every command)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    try:
        json.loads(text)
        return True
    except ValueError:
        pass
    try:
        tomllib.loads(text)
        return True
    except tomllib.TOMLDecodeError:
        return False


# ------------------------------------------------------------------------------------------ the sandbox
ROUTE = (
    "start = { x = 0.0, y = 0.0, psi_deg = 0.0, v_kmh = 0.0 }\nparams = { wheelbase = 3.675 }\n"
    "[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 90.0\nswitch_after_s = 2.0\n\n"
    "[[setpoint]]\nx = 0.0\ny = 0.0\npsi_deg = 180.0\n"
)
OBSTACLES = [
    {"name": "car", "polygon": [[5.0, 1.0], [9.0, 1.0], [9.0, 3.0], [5.0, 3.0], [5.0, 1.0]]},
    {"parts": [[[-3.0, -3.0], [-1.0, -3.0], [-1.0, -1.0], [-3.0, -3.0]]]},
]
#: a config whose training is tiny: 5 headings (45 deg steps) of 50 steps, one iteration of 2 candidates
TINY_CONFIG = "[tasks]\nstep_deg = 45.0\nt_max = 50\n\n[tshc]\nn_restarts = 1\nn_iter = 1\nn = 2\n"


def _checkpoint(config: Path) -> str:
    """A checkpoint as ``tshc train`` writes it before its first iteration (no kernel needed)."""
    from tshc.files.config import load_config
    from tshc.search.algorithm import init
    from tshc.search.train import CHECKPOINT_FORMAT

    spec = load_config(config)
    p = spec.problem
    state = init(spec.tshc, p.n_params, p.n_tasks, spec.seed, p.network.init_mean())
    book = {"n_log": 0, "rollout_steps": 0, "wall_time_s": 0.0, "per_restart": {}, "resumes": 0}
    doc = {"format": CHECKPOINT_FORMAT, "source": str(config), "run": spec.fingerprint(), "state": state.state_dict()}
    return json.dumps({**doc, "book": book}) + "\n"


LOG_ROW = {
    "restart": 0,
    "iteration": 0,
    "sigma": 100.0,
    "n_tasks_star": 0,
    "best_path": None,
    "best_ret": -3000.0,
    "best_so_far": 0,
    "p_star": None,
    "improved_best": False,
    "wall_time_s": 0.5,
    "rollout_steps": 1000,
}


@dataclass
class Seeds:
    """The real files the cases start from: family -> [(name, bytes)]."""

    files: dict[str, list[tuple[str, bytes]]]


@functools.cache
def _partitions() -> dict[str, bytes]:
    """Partitioned controller files of two real members, dispatched by reached goal and by start pose."""
    from tshc.files.controller_file import problem_from_dict
    from tshc.search.partition import partition_doc

    a, b = (json.loads((DATA / "export_c" / f).read_text()) for f in ("exp4.json", "exp3.json"))
    problem = problem_from_dict(b)[0]
    return {
        f"partition_{rule}.json": json.dumps(partition_doc([a, b], problem, rule=rule)).encode()
        for rule in ("nearest_reached_goal", "nearest_start")
    }


@functools.cache
def _gym_controllers() -> dict[str, bytes]:
    """A gym controller file (``tshc-gym-controller/1``) of examples/mountaincar.toml's problem, zero weights (its
    episodes are simulated once here); none without gymnasium."""
    try:
        from tshc.files.config import load_config
        from tshc.gym.certificate import gym_controller_dict
    except ImportError:
        return {}
    problem = load_config(EXAMPLES / "mountaincar.toml").problem
    return {"mountaincar.json": json.dumps(gym_controller_dict(problem, [0.0] * problem.n_params)).encode()}


def build_sandbox(root: Path) -> Seeds:
    """The files every case finds (real and valid; the cases add corrupted ones)."""
    root.mkdir(parents=True, exist_ok=True)
    ctl = {p.name: p.read_bytes() for p in sorted((DATA / "export_c").glob("*.json")) if p.name != "reference.json"}
    ctl.update(_partitions())
    ctl.update(_gym_controllers())
    shutil.copy(DATA / "export_c" / "exp4.json", root / "ctl.json")
    shutil.copy(DATA / "export_c" / "cartpole.json", root / "cartpole.json")
    (root / "cfg.toml").write_text(TINY_CONFIG)
    (root / "route.toml").write_text(ROUTE)
    (root / "obstacles.json").write_text(json.dumps(OBSTACLES))
    (root / "plant.py").write_bytes((EXAMPLES / "plants" / "quadrotor2d.py").read_bytes())
    (root / "bad_plant.py").write_text("raise RuntimeError('a plant module that fails on import')\n")
    shutil.copy(EXAMPLES / "robust_bicycle.toml", root / "robust.toml")
    run = root / "run"
    run.mkdir()
    shutil.copy(DATA / "export_c" / "exp4.json", run / "controller.json")
    (run / "log.jsonl").write_text("".join(json.dumps({**LOG_ROW, "iteration": i}) + "\n" for i in range(3)))
    (run / "summary.json").write_text(json.dumps({"tasks_solved": 1, "n_tasks": 1, "complete": False}))
    checkpoint = _checkpoint(root / "cfg.toml")
    (run / "checkpoint.json").write_text(checkpoint)
    (root / "out.h").write_text("/* a header the user already has */\n")
    (root / "empty_dir").mkdir()
    (root / "notes.txt").write_text("a file the user already has\n")
    toml = {p.name: p.read_bytes() for p in sorted(EXAMPLES.glob("*.toml"))}
    return Seeds(
        {
            "controller": list(ctl.items()),
            "config": [*((n, b) for n, b in toml.items() if "robust" not in n), ("tiny.toml", TINY_CONFIG.encode())],
            "robust": [(n, b) for n, b in toml.items() if "robust" in n],
            "route": [("route.toml", ROUTE.encode())],
            "obstacles": [("obstacles.json", json.dumps(OBSTACLES).encode())],
            "checkpoint": [("checkpoint.json", checkpoint.encode())],
            "log": [("log.jsonl", (run / "log.jsonl").read_bytes())],
        }
    )


def snapshot(root: Path) -> tuple[dict[str, str], set[str]]:
    """sha256 of every file under ``root`` (relative path -> digest), and every folder."""
    files, dirs = {}, set()
    for dirpath, dirnames, names in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        dirs.update(os.path.normpath(os.path.join(rel, d)) for d in dirnames)
        for f in names:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                files[os.path.normpath(os.path.join(rel, f))] = hashlib.sha256(fh.read()).hexdigest()
    return files, dirs


class Sandbox:
    """The folder every case runs in; after a case it is put back as it was (new files and folders removed,
    changed files rewritten), so cases need no copy of it."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.seeds = build_sandbox(root)
        (root / "in").mkdir()
        self.files, self.dirs = snapshot(root)
        self.data = {rel: (root / rel).read_bytes() for rel in self.files}

    def write(self, files: dict[str, bytes]) -> None:
        for rel, data in files.items():
            p = self.root / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)

    def restore(self, files: dict[str, str], dirs: set[str]) -> None:
        try:
            for rel in sorted(set(files) - set(self.files)):
                os.unlink(self.root / rel)
            for rel in sorted(dirs - self.dirs, key=len, reverse=True):
                shutil.rmtree(self.root / rel, ignore_errors=True)
            for rel, digest in self.files.items():
                if files.get(rel) != digest:
                    self.write({rel: self.data[rel]})
        except OSError:  # a file where a folder was, or the other way round: start from a fresh sandbox
            shutil.rmtree(self.root)
            self.__init__(self.root)  # type: ignore[misc]


# ------------------------------------------------------------------------------------------ the cases
@dataclass
class Case:
    words: tuple[str, ...]
    args: list[str] = field(default_factory=list)
    files: dict[str, bytes] = field(default_factory=dict)  # written into the sandbox before the run
    outputs: list[str] = field(default_factory=list)  # paths given to output options
    bad: list[str] = field(default_factory=list)  # certainly bad input: the case must be refused (exit 2)
    notes: list[str] = field(default_factory=list)
    help: bool = False
    fault: str | None = None  # the one parameter given a fuzzed value (None: every parameter fuzzed)

    def argv(self) -> list[str]:
        return [*self.words, *self.args]

    def describe(self) -> str:
        """The command line as a shell would take it, and what each written file is."""
        line = "tshc " + " ".join(repr(a) if " " in a or not a else a for a in self.argv())
        return line + (f"  [files: {'; '.join(self.notes)}]" if self.notes else "")


#: name hints: an option whose name holds one of these words gets that family's files more often
FAMILY_HINTS = {
    "config": "config",
    "controller": "controller",
    "robust": "robust",
    "route": "route",
    "obstacle": "obstacles",
}
#: the sandbox's valid file of each family
VALID_FILE = {
    "config": "cfg.toml",
    "controller": "ctl.json",
    "robust": "robust.toml",
    "route": "route.toml",
    "obstacles": "obstacles.json",
}
LONG_NAME = "n" * 300


class Generator:
    """Seeded generator of cases for one command (its params read by introspection)."""

    def __init__(self, seeds: Seeds, rng: random.Random) -> None:
        self.seeds, self.rng = seeds, rng
        self._family_text = {fam: [b for _, b in items] for fam, items in seeds.files.items()}

    # -------------------------------------------------------------------- files
    def input_file(self, case: Case, family: str | None) -> str:
        """A path for an existing-file parameter: a generated file (valid, mutated, truncated, garbage) or a
        missing path, a folder, ..."""
        rng = self.rng
        r = rng.random()
        if r < 0.06:
            case.bad.append("missing input file")
            return rng.choice(("missing.json", "no/such/dir/file.toml", LONG_NAME + ".json"))
        if r < 0.09:
            case.bad.append("a folder given as an input file")
            return rng.choice(("empty_dir", "run", "."))
        if r < 0.16:  # one of the sandbox's own valid files
            return rng.choice(("ctl.json", "cartpole.json", "cfg.toml", "route.toml", "robust.toml", "obstacles.json"))
        fam = family if family is not None and rng.random() < 0.6 else rng.choice(list(self._family_text))
        base = rng.choice(self._family_text[fam])
        r = rng.random()
        if r < 0.08:
            data, what = b"", "empty"
        elif r < 0.14:
            data, what = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))), "binary garbage"
        elif r < 0.26:
            data, what = truncate(base, rng), "truncated"
        elif r < 0.3:
            data, what = rng.choice((b"\xef\xbb\xbf", b"\xff\xfe", b"\x00")) + base, "odd first bytes"
        elif r < 0.35:
            data, what = base, "valid"
        else:
            data, what = self.mutated(base, rng)
        name = f"in/{len(case.files)}_{fam}.{'toml' if text_format(base.decode()) == 'toml' else 'json'}"
        case.files[name] = data
        case.notes.append(f"{name} ({fam}, {what})")
        if not parses(data):
            case.bad.append(f"{name} is neither JSON nor TOML")
        return name

    def mutated(self, base: bytes, rng: random.Random) -> tuple[bytes, str]:
        text = base.decode("utf-8")
        form = text_format(text)
        if form == "jsonl":  # JSON lines: one row mutated or cut
            rows = text.splitlines()
            k = rng.randrange(len(rows))
            doc, what = mutate_doc(json.loads(rows[k]), rng)
            rows[k] = json.dumps(doc, allow_nan=True) if rng.random() < 0.8 else rows[k][: len(rows[k]) // 2]
            return ("\n".join(rows) + "\n").encode(), f"log row {k}: {what}"
        doc = json.loads(text) if form == "json" else tomllib.loads(text)
        what = []
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            doc, w = mutate_doc(doc, rng)
            what.append(w)
        if form == "json":
            return json.dumps(doc, allow_nan=True).encode(), "; ".join(what)
        if not isinstance(doc, dict):
            return _toml_value(doc).encode(), "; ".join(what)
        return to_toml(doc).encode(), "; ".join(what)

    def input_dir(self, case: Case) -> str:
        """A path for an existing-folder parameter (a run directory to read)."""
        rng = self.rng
        r = rng.random()
        if r < 0.12:
            case.bad.append("missing folder")
            return rng.choice(("missing_run", "no/such/run", LONG_NAME))
        if r < 0.2:
            case.bad.append("a file given as a folder")
            return rng.choice(("ctl.json", "notes.txt"))
        if r < 0.3:
            return rng.choice(("run", "empty_dir"))
        return self.run_folder(case)

    def run_folder(self, case: Case) -> str:
        """A run folder written for the case: each run file there, valid or corrupted, or missing."""
        rng = self.rng
        name = f"in/run{len(case.files)}"
        files = ("controller.json", "log.jsonl", "summary.json", "checkpoint.json")
        fams = {"controller.json": "controller", "log.jsonl": "log", "checkpoint.json": "checkpoint"}
        for f in files:
            if rng.random() < 0.25:
                continue
            fam = fams.get(f)
            if fam is None:
                data = json.dumps({"complete": rng.choice((True, False, None))}).encode()
            else:
                sub = Case(case.words)
                rel = self.input_file(sub, fam)
                data = sub.files.get(rel) if rel in sub.files else None
                if data is None:
                    continue
            case.files[f"{name}/{f}"] = data
        case.notes.append(f"{name} (a run folder, some files corrupted)")
        case.files.setdefault(f"{name}/.keep", b"")
        return name

    def output_path(self, case: Case, directory: bool) -> str:
        """A path for an output parameter: new, nested new, existing (a run, a file, a folder), too long."""
        rng = self.rng
        r = rng.random()
        if r < 0.3:
            p = rng.choice(("new_out", "a/b/new_out")) if directory else rng.choice(("new.h", "new_out.json"))
        elif r < 0.5:
            p = rng.choice(("run", "empty_dir", "notes.txt", "ctl.json", "out.h"))
            if directory and p in ("notes.txt", "ctl.json", "out.h"):
                case.bad.append("a file given as an output folder")
            if not directory and p in ("run", "empty_dir"):
                case.bad.append("a folder given as an output file")
        elif r < 0.62:
            p = rng.choice(("no/such/folder/out.h", "missing/x.json", "notes.txt/x.h"))
            if directory:
                p = rng.choice(("fresh/x/y", "notes.txt/sub", "fresh/" + LONG_NAME))
            if not directory or p != "fresh/x/y":
                case.bad.append("an output path in a missing folder or below a file")
        elif r < 0.7:
            p = LONG_NAME + ("" if directory else ".h")
            if not directory:
                case.bad.append("an output file name too long")
        elif r < 0.78:
            p = ""
        elif directory and r < 0.9:  # a run folder, some of its files corrupted (--resume reads them)
            p = self.run_folder(case)
        else:
            p = rng.choice(("new_out", "run")) if directory else rng.choice(("new.h", "out.h"))
        case.outputs.append(p)
        return p

    # -------------------------------------------------------------------- values
    def number_text(self, kind: type, lo: float | None, hi: float | None, case: Case, name: str) -> str:
        rng = self.rng
        r = rng.random()
        if r < 0.45:  # inside the range
            a = lo if lo is not None else 0
            b = hi if hi is not None else a + 3
            v = rng.choice((a, b, a + (b - a) / 2)) if kind is float else rng.choice((int(a), int(b), int(a) + 1))
            if hi is not None and v > hi:
                v = hi
            return str(v)
        if r < 0.65 and (lo is not None or hi is not None):  # just outside
            edge = []
            if lo is not None:
                edge.append(lo - (1 if kind is int else max(1e-9, abs(lo) * 1e-6 + 1e-9)))
            if hi is not None:
                edge.append(hi + (1 if kind is int else max(1e-9, abs(hi) * 1e-6 + 1e-9)))
            v = rng.choice(edge)
            case.bad.append(f"{name} {v} out of range")
            return str(int(v) if kind is int else v)
        junk = rng.choice(("nan", "inf", "-inf", "1e999", "abc", "", "1,2", "0x10", "1.5", "-1", "9" * 20))
        try:
            parsed = int(junk, 10) if kind is int else float(junk)
        except ValueError:
            parsed = None
        if parsed is None or not _in_range(parsed, lo, hi, kind):
            case.bad.append(f"{name} {junk!r} not a number in range")
        return junk

    def string_value(self, p: click.Parameter, case: Case) -> str:
        rng = self.rng
        metavar = str(getattr(p, "metavar", "") or "")
        default = p.default if isinstance(p.default, str) else None
        r = rng.random()
        if "=" in metavar:
            return self.override(case)
        if "," in metavar and rng.random() < 0.8:
            n = rng.choice((0, 1, 2, 3, 3, 4, 4, 5))
            vals = [rng.choice(("0", "1.5", "-2", "90", "nan", "inf", "1e999", "x", "", "1e308")) for _ in range(n)]
            return ",".join(vals)
        if "PLANT" in metavar:
            return rng.choice(
                (
                    "plant.py:PLANT",
                    "plant.py",
                    "plant.py:NOPE",
                    "bad_plant.py",
                    "missing.py:PLANT",
                    "ctl.json:PLANT",
                    "tshc_nonexistent_module:PLANT",
                    "json:PLANT",
                    ":",
                    "",
                    "notes.txt",
                )
            )
        if default is not None and r < 0.5:
            items = default.split(",")
            op = rng.randrange(5)
            if op == 0:
                items.append(rng.choice(("zzz", "", "-1", "1e9", " ")))
            elif op == 1:
                items = [rng.choice(items)[::-1]]
            elif op == 2:
                items = items[:1]
            elif op == 3:
                items = [""] * rng.randrange(3)
            else:
                items = items + items
            return ",".join(items)
        return rng.choice(
            ("", " ", ",", "x", "-1", "0", "auto", "nan", "1e999", "1,2,x", "\u00e9", "a" * 500, "--", "-", "3", "8")
        )

    def override(self, case: Case) -> str:
        """A ``KEY=VALUE`` config override: a real key with an odd value, an unknown key, or no ``=``."""
        rng = self.rng
        keys = [
            "tshc.n",
            "tshc.n_iter",
            "tshc.n_restarts",
            "tasks.t_max",
            "tasks.step_deg",
            "tasks.t_goal",
            "network.layers",
            "tshc.sigma.lo",
            "tshc.sigma.mode",
            "tolerance.distance",
            "model.params.v_max",
            "model.name",
            "run.seed",
            "vvc.kind",
            "features.scale",
            "reward",
            "tasks.kind",
            "tshc",
        ]
        seed = tomllib.loads(rng.choice(self._family_text["config"]).decode())
        keys += [".".join(map(str, p)) for p in node_paths(seed) if all(isinstance(k, str) for k in p)]
        r = rng.random()
        if r < 0.1:
            return rng.choice(("tshc.n", "=1", "", "tshc.n==2", ".=1", "tshc..n=1", "bogus.key=1", "tshc.n=[", "a=b=c"))
        value = rng.choice(
            (
                "2",
                "0",
                "-1",
                "nan",
                "inf",
                "-inf",
                "1e999",
                "1e308",
                "[5, 8, 2]",
                "[]",
                "[1,",
                '"x"',
                "x",
                "true",
                "{a = 1}",
                "99999999999999999999999",
                "0.5",
                "",
            )
        )
        return f"{rng.choice(keys)}={value}"

    def valid_value(self, p: click.Parameter, case: Case) -> str | None:
        """A value for ``p`` that is fine on its own (a real file of its family, a choice, a number in range)."""
        t = p.type
        rng = self.rng
        fam = next((f for word, f in FAMILY_HINTS.items() if word in (p.name or "")), None)
        if isinstance(t, click.Path):
            if t.exists and not t.dir_okay:
                return VALID_FILE.get(fam or "", rng.choice(list(VALID_FILE.values())))
            if t.exists:
                return "run"
            out = "new_out" if not t.file_okay else rng.choice(("new.h", "new_out.json"))
            case.outputs.append(out)
            return out
        if isinstance(t, click.Choice):
            return str(rng.choice(list(t.choices)))
        if isinstance(t, (click.IntRange, click.FloatRange)):
            lo = t.min if t.min is not None else 1
            v = lo + (1 if t.min_open else 0)
            if t.max is not None:
                v = min(v, t.max)
            return str(int(v) if isinstance(t, click.IntRange) else float(v))
        if t in (click.INT, click.FLOAT):
            return "1"
        metavar = str(getattr(p, "metavar", "") or "")
        if "=" in metavar:
            return rng.choice(("tshc.n=2", "tasks.step_deg=45", "tshc.n_iter=1"))
        if "PLANT" in metavar:
            return None
        if "," in metavar:
            return rng.choice(("0,0,90", "0,0,180", "0,0,45,0", "1,57,0.7"))
        return p.default if isinstance(p.default, str) else None

    def value(self, p: click.Parameter, case: Case) -> str | None:
        """One value for ``p`` (None: leave the parameter out); in a one-fault case, a fine value for every
        parameter but the faulty one."""
        if case.fault is not None and case.fault != p.name:
            return self.valid_value(p, case)
        t = p.type
        name = p.name or "?"
        fam = next((f for word, f in FAMILY_HINTS.items() if word in name), None)
        if isinstance(t, click.Path):
            if t.exists and not t.dir_okay:
                return self.input_file(case, fam)
            if t.exists and not t.file_okay:
                return self.input_dir(case)
            return self.output_path(case, directory=not t.file_okay)
        if isinstance(t, click.Choice):
            if self.rng.random() < 0.7:
                return str(self.rng.choice(list(t.choices)))
            junk = self.rng.choice(("", "bogus", "FLOAT64", "numba ", "0", "auto2"))
            if junk not in t.choices:
                case.bad.append(f"{name} {junk!r} not a choice")
            return junk
        if isinstance(t, (click.IntRange, click.FloatRange)):
            kind = int if isinstance(t, click.IntRange) else float
            return self.number_text(kind, t.min, t.max, case, name)
        if t is click.INT:
            return self.number_text(int, None, None, case, name)
        if t is click.FLOAT:
            return self.number_text(float, None, None, case, name)
        return self.string_value(p, case)

    def case(self, words: tuple[str, ...], cmd: click.Command) -> Case:
        """One generated case for ``cmd``: each parameter given with some probability (required ones almost
        always), then now and then an unknown option, a missing value, or ``--help``."""
        rng = self.rng
        case = Case(words)
        params = [p for p in cmd.params if not getattr(p, "hidden", False) and p.name != "help"]
        if rng.random() < 0.6 and params:  # one fault: everything else fine
            case.fault = rng.choice(params).name
        positional: list[str] = []
        for p in cmd.params:
            chance = 0.35 if case.fault is None else 1.0 if p.name == case.fault else 0.2
            drop = 0.04 if case.fault in (None, p.name) else 0.0
            if isinstance(p, click.Argument):
                if p.required or rng.random() < chance:
                    if p.required and rng.random() < drop:
                        case.bad.append(f"{p.name} left out")
                        continue
                    v = self.value(p, case)
                    if v is not None:
                        positional.append(v)
                continue
            assert isinstance(p, click.Option)
            if p.hidden or "--help" in p.opts:
                continue
            give = p.required and rng.random() >= drop or not p.required and rng.random() < chance
            if p.required and not give:
                case.bad.append(f"{p.opts[0]} left out")
                continue
            if not give:
                continue
            if p.is_flag:
                case.args.append(rng.choice([*p.opts, *p.secondary_opts]))
                continue
            for _ in range(rng.choice((1, 1, 2)) if p.multiple else 1):
                v = self.value(p, case)
                if v is not None:
                    case.args += [rng.choice(p.opts), v]
        rng.shuffle(positional)
        case.args = positional + case.args if rng.random() < 0.7 else case.args + positional
        r = rng.random() if case.fault is None else 1.0
        if r < 0.04:
            case.args.append(rng.choice(("--bogus-option", "--outt", "-z")))
            case.bad.append("unknown option")
        elif r < 0.07:
            valued = [o for p in cmd.params if isinstance(p, click.Option) and not p.is_flag for o in p.opts]
            if valued:
                case.args.append(rng.choice(valued))
                case.bad.append("an option without its value")
        elif r < 0.09:
            case.args.append("--help")
            case.help = True
        if "overrides" in {p.name for p in cmd.params} and rng.random() < 0.5:  # a tiny budget if it trains
            case.args += ["--set", "tshc.n=2", "--set", "tshc.n_iter=1", "--set", "tshc.n_restarts=1"]
        return case


def _in_range(v: float, lo: float | None, hi: float | None, kind: type) -> bool:
    if kind is float and not math.isfinite(v):
        return False
    return (lo is None or v >= lo) and (hi is None or v <= hi)


# ------------------------------------------------------------------------------------------ running
def _stop(what: str):
    def stop(*args: Any, **kwargs: Any) -> Any:
        raise WorkStarted(what)

    return stop


def _stub_module(name: str) -> types.ModuleType:
    """A module whose every attribute starts work (an optional heavy library or Ray)."""
    mod = types.ModuleType(name)
    mod.__spec__ = importlib.machinery.ModuleSpec(name, None)

    def attr(a: str) -> Any:
        if a.startswith("__"):
            raise AttributeError(a)
        raise WorkStarted(f"uses {name}.{a}")

    mod.__getattr__ = attr  # type: ignore[method-assign]
    return mod


#: heavy libraries the commands import before work (the extras' checks); stubbed when not imported yet
HEAVY = ("stable_baselines3", "torch", "cma", "control", "casadi", "ray")


@pytest.fixture(scope="session")
def seed_files() -> None:
    """The seed files that take a simulation to make, made once before any guard is in place."""
    _partitions()
    _gym_controllers()


@pytest.fixture
def guarded(monkeypatch: pytest.MonkeyPatch, seed_files: None):
    """Every place where work starts raises WorkStarted; the tshc logger, user plants and cwd restored after."""
    import concurrent.futures
    import multiprocessing
    import multiprocessing.pool

    import tshc.engine.kernel_cache
    import tshc.engine.numba_cpu
    import tshc.engine.reference
    import tshc.online.controller
    import tshc.online.route
    import tshc.plants.registry as registry

    monkeypatch.setattr(tshc.engine.kernel_cache, "kernel_module", _stop("kernel"))
    monkeypatch.setattr(tshc.engine.numba_cpu, "kernel_module", _stop("kernel"))
    monkeypatch.setattr(tshc.engine.reference, "rollout", _stop("rollout"))
    monkeypatch.setattr(tshc.online.controller.Controller, "closed_loop", _stop("closed loop"))
    monkeypatch.setattr(tshc.online.route, "run_route", _stop("route"))
    monkeypatch.setattr(concurrent.futures.ProcessPoolExecutor, "__init__", _stop("processes"))
    monkeypatch.setattr(multiprocessing.pool.Pool, "__init__", _stop("processes"))
    monkeypatch.setattr(multiprocessing.Process, "start", _stop("processes"))
    monkeypatch.setattr(subprocess, "Popen", _stop("subprocess"))
    monkeypatch.setitem(sys.modules, "tshc.engine.ray_backend", _stub_module("tshc.engine.ray_backend"))
    for name in HEAVY:
        if name not in sys.modules:
            monkeypatch.setitem(sys.modules, name, _stub_module(name))
    import tshc.engine.bench
    import tshc.experiments.exp6

    monkeypatch.setattr(tshc.engine.bench, "bench_problem", _stop("bench problem"))

    monkeypatch.setattr(tshc.experiments.exp6, "guide_paths", _stop("curriculum paths"))
    try:
        import tshc.gym.evaluator

        monkeypatch.setattr(tshc.gym.evaluator._Runner, "episode", _stop("gym episode"))
    except ImportError:  # no gymnasium: gym configs are refused before any episode
        pass
    log = logging.getLogger("tshc")
    level = log.level
    plants = dict(registry._USER_PLANTS)
    cwd = os.getcwd()
    yield
    os.chdir(cwd)
    log.setLevel(level)
    registry._USER_PLANTS.clear()
    registry._USER_PLANTS.update(plants)


@dataclass
class Outcome:
    kind: str  # "ok", "failed" (exit 1), "refused" (exit 2), "work" (accepted, work would start)
    seconds: float
    defects: list[str]
    output: str = ""


def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout(f"more than {CASE_LIMIT_S} s")


def run_case(case: Case, box: Sandbox) -> Outcome:
    """Run ``case`` in the sandbox and check it (exit code, traceback, files); the sandbox is put back after."""
    from tshc.cli import cli

    box.write(case.files)
    before, _ = snapshot(box.root)
    cwd = os.getcwd()
    os.chdir(box.root)
    defects: list[str] = []
    kind, out = "?", ""
    t0 = time.perf_counter()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_LIMIT_S)
    try:
        result = CliRunner().invoke(cli, case.argv(), catch_exceptions=True)
        signal.setitimer(signal.ITIMER_REAL, 0)
        out = result.output
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            e = result.exception
            defects.append(f"exception {type(e).__name__}: {e}"[:600])
        if "Traceback" in out:
            defects.append("a traceback in the output")
        code = result.exit_code
        if code not in (0, 1, 2):
            defects.append(f"exit code {code}")
        kind = {0: "ok", 1: "failed", 2: "refused"}.get(code, "?")
        if case.help and code not in (0, 2):
            defects.append(f"--help gave exit code {code}: {out[-300:]}")
        elif case.bad and not case.help and code != 2 and not defects:
            defects.append(f"certainly bad input ({'; '.join(case.bad)}) gave exit code {code}: {out[-300:]}")
    except WorkStarted as e:
        kind = "work"
        if case.bad and not case.help:
            defects.append(f"certainly bad input ({'; '.join(case.bad)}) was not refused before work ({e})")
    except CaseTimeout as e:
        kind = "timeout"
        defects.append(f"the case ran for {e}")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        os.chdir(cwd)
    seconds = time.perf_counter() - t0
    after, after_dirs = snapshot(box.root)
    outputs = [o for o in case.outputs if o]
    for rel, digest in before.items():
        if after.get(rel) == digest:
            continue
        produced = kind in ("ok", "work") and any(rel == o or rel.startswith(o.rstrip("/") + "/") for o in outputs)
        if not produced:
            defects.append(f"{rel} {'changed' if rel in after else 'deleted'}")
    if kind not in ("ok", "work"):
        new = sorted(set(after) - set(before))
        if new:
            defects.append(f"a failed run left new files: {new[:5]}")
    box.restore(after, after_dirs)
    return Outcome(kind, seconds, defects, out)


def generate(n: int, seed: int, seeds: Seeds) -> list[Case]:
    """``n`` cases spread evenly over every command and sub-group of the CLI (plus bare group invocations)."""
    from tshc.cli import cli

    rng = random.Random(seed)
    gen = Generator(seeds, rng)
    commands = leaf_commands(cli)
    cases = []
    for i in range(n):
        if i % 50 == 49:  # a group alone, an unknown command, --version
            words = rng.choice(sub_groups(cli))
            extra = rng.choice(([], ["no-such-command"], ["--help"], ["-x"], *([["--version"]] if not words else [])))
            c = Case(words, list(extra), help="--help" in extra or "--version" in extra)
            if extra and extra[0] in ("no-such-command", "-x"):
                c.bad.append("unknown command or option")
            cases.append(c)
            continue
        words, cmd = commands[i % len(commands)]
        cases.append(gen.case(words, cmd))
    return cases


def fuzz(n: int, seed: int, tmp: Path) -> dict:
    """Run ``n`` generated cases; the tally per command and every defect found."""
    box = Sandbox(tmp / "sandbox")
    cases = generate(n, seed, box.seeds)
    per_command: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    defects: list[str] = []
    times: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    for i, case in enumerate(cases):
        o = run_case(case, box)
        name = " ".join(case.words) or "(group)"
        per_command[name][o.kind] += 1
        times.append((o.seconds, case.describe()[:200]))
        if o.defects:
            defects.append(f"case {i}: {case.describe()}\n    " + "\n    ".join(o.defects))
    return {
        "cases": len(cases),
        "seconds": time.perf_counter() - t0,
        "per_command": {k: dict(v) for k, v in sorted(per_command.items())},
        "defects": defects,
        "slowest": sorted(times, reverse=True)[:10],
    }


def _report(res: dict) -> str:
    lines = [f"{res['cases']} cases in {res['seconds']:.1f} s; the slowest:"]
    lines += [f"  {t:.2f} s {what}" for t, what in res["slowest"]]
    for name, tally in res["per_command"].items():
        lines.append(f"  {name:20s} " + ", ".join(f"{k} {v}" for k, v in sorted(tally.items())))
    return "\n".join(lines)


def _exp4_with(path: tuple, value: Any) -> bytes:
    doc = json.loads((DATA / "export_c" / "exp4.json").read_text())
    _parent(doc, path)[path[-1]] = value
    return json.dumps(doc).encode()


def _partition_with_member(m: int, value: Any) -> bytes:
    doc = json.loads(_partitions()["partition_nearest_reached_goal.json"])
    doc["members"][m] = value
    return json.dumps(doc).encode()


def _gym_with(path: tuple, value: Any) -> bytes:
    doc = json.loads(_gym_controllers()["mountaincar.json"])
    _parent(doc, path)[path[-1]] = value
    return json.dumps(doc).encode()


def _checkpoint_without(box: Sandbox, key: str) -> bytes:
    doc = json.loads(box.seeds.files["checkpoint"][0][1])
    del doc[key]
    return json.dumps(doc).encode()


def _with_log_rows(box: Sandbox, n: int) -> bytes:
    """The sandbox's checkpoint, counting ``n`` rows of log.jsonl."""
    doc = json.loads(box.seeds.files["checkpoint"][0][1])
    doc["book"]["n_log"] = n
    return json.dumps(doc).encode()


def _needs(module: str) -> Any:
    try:
        __import__(module)
        return ()
    except ImportError:
        return pytest.mark.skip(reason=f"needs {module}")


#: inputs the fuzz found ending in a traceback, a refusal after work had started or a new file left behind:
#: (argv, files written into the sandbox, what the one-line error says); each must be refused with exit code 2
REGRESSIONS = [
    pytest.param(["reproduce", "exp4", "--out", LONG_NAME], {}, "File name too long", id="out-name-too-long"),
    pytest.param(["train", "--out", f"new/{LONG_NAME}"], {}, "is longer than 255 bytes", id="out-part-too-long"),
    pytest.param(["reproduce", "compare", "--out", "notes.txt/sub"], {}, "Not a directory", id="out-below-a-file"),
    pytest.param(["export", "ctl.json", "--out", LONG_NAME + ".h"], {}, "cannot be created", id="header-name-too-long"),
    pytest.param(
        ["reproduce", "exp6", "--out", "new_out", "--aisle", "4.0"],
        {},
        "touches tasks[20].obstacles[3] (opposite wall)",
        id="exp6-start-pose-in-the-wall",
        marks=_needs("rsplan"),
    ),
    pytest.param(
        ["reproduce", "exp6", "--out", "new_out", "--nx", "1", "--ny", "1"],
        {},
        "k: 4 must be an integer in [1, 3]",
        id="exp6-more-networks-than-poses",
        marks=_needs("rsplan"),
    ),
    pytest.param(
        ["reproduce", "exp6", "--out", "new_out", "--n", "99999999999999999999"],
        {},
        "'--n': 99999999999999999999 is not in the range 2<=x<=1000000",
        id="exp6-n-too-large",
        marks=_needs("rsplan"),
    ),
    pytest.param(
        ["reproduce", "exp6", "--out", "new_out", "--budget-s", "inf"],
        {},
        "'--budget-s': 'inf' is not a finite number",
        id="exp6-infinite-budget",
    ),
    pytest.param(
        ["reproduce", "exp6", "--out", "new_out", "--stage-s", "nan"], {}, "'nan' is not a finite", id="exp6-nan-stage"
    ),
    pytest.param(
        ["reproduce", "exp6-rl", "--out", "new_out", "--aisle", "nan"],
        {},
        "'--aisle': 'nan' is not a finite number",
        id="exp6-rl-nan-aisle",
    ),
    pytest.param(
        ["reproduce", "exp3", "--out", "new_out", "--step-deg", "nan"], {}, "'nan' is not", id="exp3-nan-step"
    ),
    pytest.param(["bench", "--tasks", "99999999999999999999"], {}, "1<=x<=10000", id="bench-tasks-too-many"),
    pytest.param(["bench", "--n", "99999999999999999999"], {}, "1<=x<=1000000", id="bench-n-too-large"),
    pytest.param(
        ["verify", "ctl.json", "--robust", "in/spec.toml", "--no-figure"],
        {"in/spec.toml": b"\x89PNG\r\n\x1a\n"},
        "'--robust'",
        id="verify-robust-spec-garbage",
    ),
    pytest.param(
        ["verify", "ctl.json", "--robust", "in/spec.toml", "--no-figure"],
        {"in/spec.toml": b"samples = 0\n"},
        "samples",
        id="verify-robust-spec-refused-before-re-simulation",
    ),
    pytest.param(
        ["verify", "ctl.json", "--report", "missing/x.json"], {}, "applies to --robust only", id="verify-report-alone"
    ),
    pytest.param(
        ["train", "in/c.toml", "--out", "new_out"], {"in/c.toml": b"\x89PNG\r\n"}, "not UTF-8", id="config-not-utf8"
    ),
    pytest.param(
        ["plot", "in/run"],
        {"in/run/controller.json": _exp4_with(("model", "plant", "states"), True)},
        "model.plant.states: True must be a list of names",
        id="controller-plant-states-not-a-list",
    ),
    pytest.param(
        ["verify", "in/c.json"],
        {"in/c.json": _exp4_with(("model", "plant", "source_sha256"), 7)},
        "model.plant.source_sha256: 7 must be a string",
        id="controller-plant-hash-not-a-string",
    ),
    pytest.param(
        ["plot", "in/run"],
        {"in/run/controller.json": _exp4_with(("features", "name"), ["goal_delta_steer"])},
        "features.name: ['goal_delta_steer'] is not one of",
        id="controller-features-name-a-list",
    ),
    pytest.param(
        ["verify", "in/c.json"],
        {"in/c.json": _exp4_with(("non_finite",), {"tasks[0].result.path_length": ["nan"]})},
        "non_finite.tasks[0].result.path_length: ['nan'] must be",
        id="controller-non-finite-entry-a-list",
    ),
    pytest.param(
        ["train", "--out", "in/run", "--resume"],
        lambda box: {"in/run/checkpoint.json": _checkpoint_without(box, "book")},
        "checkpoint.book: expected a table, got NoneType",
        id="resume-checkpoint-without-book",
    ),
    pytest.param(
        ["verify", "in/g.json", "--backend", "python"],
        lambda box: {"in/g.json": _gym_with(("action", "high", 0), None)},
        "action.high: [None] must be a list of numbers",
        id="gym-controller-action-bound-not-a-number",
        marks=_needs("gymnasium"),
    ),
    pytest.param(
        ["export", "in/p.json", "--out", "new.h"],
        {"in/p.json": _partition_with_member(1, -math.inf)},
        "members[1]: must be a JSON object, got float",
        id="partition-member-not-an-object",
    ),
    pytest.param(
        ["train", "--out", "in/run", "--resume"],
        {"in/run/checkpoint.json": b"\xac\x00\x01"},
        "is not a readable checkpoint",
        id="resume-checkpoint-not-utf8",
    ),
    pytest.param(
        ["train", "--out", "in/run", "--resume"],
        lambda box: {"in/run/checkpoint.json": _with_log_rows(box, 1), "in/run/log.jsonl": b"{not json\n"},
        "has a row that is not JSON",
        id="resume-log-row-not-json",
    ),
]


@pytest.mark.parametrize("argv,files,says", REGRESSIONS)
def test_regressions_are_refused(argv: list[str], files: Any, says: str, guarded, tmp_path: Path) -> None:
    box = Sandbox(tmp_path / "sandbox")
    case = Case((), list(argv), dict(files(box) if callable(files) else files), bad=["a regression case"])
    o = run_case(case, box)
    assert o.defects == [] and o.kind == "refused", (o.defects, o.output)
    assert says in " ".join(o.output.split()), o.output


def test_fuzz_the_command_line(guarded, tmp_path: Path) -> None:
    """560 generated cases (40 per command at least) over every command: no traceback, no changed file, bad
    input refused before work."""
    from tshc.cli import cli

    leaves = {" ".join(w) for w, _ in leaf_commands(cli)}
    res = fuzz(max(N_DEFAULT, 40 * len(leaves)), seed=0, tmp=tmp_path)
    print(_report(res))
    assert not res["defects"], "\n".join(res["defects"][:30])
    assert res["cases"] >= 500
    assert leaves <= set(res["per_command"]), leaves - set(res["per_command"])
    assert all(sum(res["per_command"][c].values()) >= 30 for c in leaves), res["per_command"]


@pytest.mark.slow
def test_fuzz_the_command_line_long(guarded, tmp_path: Path) -> None:
    """10,000 generated cases (another seed): the same checks."""
    res = fuzz(N_SLOW, seed=1, tmp=tmp_path)
    print(_report(res))
    assert not res["defects"], "\n".join(res["defects"][:30])
    assert res["cases"] >= 10_000
