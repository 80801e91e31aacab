"""The repository stands on its own: no references outside it or to its development history, a module map that
matches the code, and no import cycles between tshc's modules."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "tshc"
TEXT_DIRS = ("src", "tests", "docs", "benchmarks", "examples")
SUFFIXES = {".py", ".md", ".toml", ".txt", ".json", ".csv"}
#: an outside specification, a tracker number, a sibling directory of the clone
FORBIDDEN = re.compile(r"\bSPEC\s+[0-9]|SPEC\.md|\bissue\s*#?\s*[0-9]|\.\./shared|\bshared/", re.IGNORECASE)


def _texts() -> list[Path]:
    files = [ROOT / "README.md"]
    for d in TEXT_DIRS:
        files += [p for p in (ROOT / d).rglob("*") if p.suffix in SUFFIXES and p.is_file()]
    return [p for p in files if "egg-info" not in str(p) and p.name != Path(__file__).name]


def test_nothing_points_outside_the_repository() -> None:
    hits = []
    for p in _texts():
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits)


def test_reference_data_is_in_the_repository() -> None:
    for name in ("golden_results.json", "reeds_shepp_exp3_delta35.csv", "bitid_hashes.json"):
        assert (ROOT / "tests" / "data" / name).stat().st_size > 100, name
        assert name in (ROOT / "tests" / "data" / "README.md").read_text(), f"{name}: provenance missing"


def _modules() -> dict[str, Path]:
    mods = {}
    for p in sorted(SRC.rglob("*.py")):
        name = ".".join(p.relative_to(SRC.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p
    return mods


def test_module_map_matches_the_code() -> None:
    """Every module path docs/design.md names exists, and every public module appears in it."""
    design = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    named = set(re.findall(r"`(tshc/[\w/]+\.py)`", design)) | {
        f"tshc/engine/{m}" for m in re.findall(r"`engine/(\w+\.py)`", design)
    }
    missing = sorted(n for n in named if not (SRC.parent / n).is_file())
    assert not missing, f"docs/design.md names modules that do not exist: {missing}"
    unlisted = []
    for p in _modules().values():
        rel = str(p.relative_to(SRC.parent))
        if p.name in ("__init__.py", "__main__.py") or p.name.startswith("_"):
            continue
        if rel not in design and f"`{p.relative_to(SRC).as_posix()}`" not in design:
            unlisted.append(rel)
    assert not unlisted, f"modules missing from the module map in docs/design.md: {unlisted}"


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rsplit(".", 1)[0] if "." in t else ""
                if t and t not in (m, "tshc"):
                    graph[m].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_and_no_library_imports_of_experiments() -> None:
    graph = _imports(_modules())
    assert _cycles(graph) == []
    lib = [m for m in graph if not m.startswith(("tshc.experiments", "tshc.cli"))]
    bad = {m: sorted(t for t in graph[m] if t.startswith("tshc.experiments")) for m in lib}
    assert not {m: t for m, t in bad.items() if t}, bad


@pytest.mark.parametrize("name", ["LICENSE", "src/tshc/py.typed"])
def test_packaging_files(name: str) -> None:
    assert (ROOT / name).is_file()


def test_ci_runs_the_readme_commands() -> None:
    """CI calls the README's two commands: the Experiment 4 run and the test command, with the same options."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    test = re.search(r"pip install -e '\.\[test\]' && (python -m pytest[^\n`]*)", readme)
    assert test is not None, "README: no test command"
    options = test.group(1).split()[3:]
    assert any(
        line.split()[:3] == ["python", "-m", "pytest"] and line.split()[3:] == ["-q", *options]
        for line in ci.splitlines()
    ), f".ci/run does not call the README's test command with {options}"
    assert "python -m tshc reproduce exp4" in readme and "python -m tshc reproduce exp4" in ci


#: the built-in plants' names; outside ``tshc.plants`` and the experiments only a registration or an experiment's
#: choice of plant may spell one
PLANT_NAME = re.compile(r"kinematic_bicycle|cartpole|single_track")
PLANT_NAME_LINES_MAX = 5


def test_nothing_outside_the_plants_knows_a_plant_by_name() -> None:
    hits = []
    for p in sorted(SRC.rglob("*.py")):
        rel = p.relative_to(SRC)
        if rel.parts[0] in ("plants", "experiments"):
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if PLANT_NAME.search(line):
                hits.append(f"src/tshc/{rel}:{n}: {line.strip()[:100]}")
    assert len(hits) <= PLANT_NAME_LINES_MAX, f"{len(hits)} lines name a built-in plant:\n" + "\n".join(hits)


def test_no_private_names_imported_across_modules() -> None:
    """A module of tshc imports no other module's private (underscore) names: what one part offers another is public."""
    import ast

    found = []
    for path in sorted((ROOT / "src" / "tshc").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tshc"):
                found += [
                    f"{path.name}:{node.lineno} {a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert found == []
