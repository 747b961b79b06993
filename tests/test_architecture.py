"""The import arrows of docs/architecture.md hold: parsed from the source with ast.

Every import counts, at module level or inside a function: a function-level
import is still an arrow.  Checked: the rooms inside ``engine/`` import only
the rooms below them, the top-level packages only what they may, no module
imports itself through a cycle, and argparse lives only in ``engine/cli/``.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("engine", "rules", "knowledge_base", "stereo")

# Inside engine/: what each room may import besides itself (docs/architecture.md).
# "face" is engine/__init__.py and engine/api.py, the Python face.
ENGINE_ARROWS = {
    "cli": {"face", "inference", "run", "runners", "algorithms", "statistics", "report"},
    "face": {"inference", "run", "runners", "algorithms", "statistics", "report"},
    "run": {"inference", "runners", "statistics"},
    "report": {"statistics", "algorithms"},
    "inference": set(),
    "runners": set(),
    "algorithms": set(),
    "statistics": set(),
}
# What each top-level package may import of ours besides itself.
TOP_ARROWS = {
    "engine": {"rules", "knowledge_base", "stereo"},
    "rules": {"knowledge_base"},
    "knowledge_base": set(),
    "stereo": set(),
}
# Besides the engine's rooms: statistics is pure numbers; runners and inference
# reach only the protocols and facts of knowledge_base; algorithms also stereo.
ROOM_OUTSIDE = {
    "statistics": {"knowledge_base"},
    "runners": {"knowledge_base"},
    "inference": {"knowledge_base"},
    "algorithms": {"knowledge_base", "stereo"},
}


def _module(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            out[_module(path)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module of ours ``name`` imports (``from a import b`` counts a.b if it is one)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                root = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(root + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    ours = set()
    for mod in found:
        while mod and mod not in MODULES:
            mod = mod.rpartition(".")[0]
        if mod and mod != name:
            ours.add(mod)
    return ours


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _room(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] != "engine":
        return None
    if len(parts) == 1 or parts[1] == "api":
        return "face"
    return parts[1] if parts[1] in ENGINE_ARROWS else "face"


def test_top_level_packages_import_only_downwards():
    bad = []
    for name, deps in GRAPH.items():
        top = name.split(".")[0]
        for dep in deps:
            other = dep.split(".")[0]
            if other != top and other not in TOP_ARROWS[top]:
                bad.append(f"{name} -> {dep}")
    assert not bad, "imports against the arrows:\n" + "\n".join(sorted(bad))


def test_engine_rooms_import_only_the_rooms_below():
    bad = []
    for name, deps in GRAPH.items():
        room = _room(name)
        if room is None:
            continue
        for dep in deps:
            other = _room(dep)
            if other is None:
                if room in ROOM_OUTSIDE and dep.split(".")[0] not in ROOM_OUTSIDE[room]:
                    bad.append(f"{name} -> {dep}")
            elif other != room and other not in ENGINE_ARROWS[room]:
                bad.append(f"{name} -> {dep}")
    assert not bad, "imports against docs/architecture.md's arrows:\n" + "\n".join(sorted(bad))


def test_nothing_imports_the_cli():
    users = sorted(f"{n} -> {d}" for n, deps in GRAPH.items() for d in deps
                   if _room(d) == "cli" and _room(n) != "cli")
    assert not users


def test_no_import_cycle():
    # Tarjan's strongly connected components over modules (package __init__ included).
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH[v]):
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
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_argparse_only_in_the_cli():
    users = []
    for name, path in MODULES.items():
        if _room(name) == "cli":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == "argparse" or n.startswith("argparse.") for n in names):
                users.append(name)
    assert not users, f"argparse below engine/cli: {sorted(set(users))}"


def test_the_checker_sees_arrows():
    # The checks above would pass on an empty graph; make sure the parse finds imports.
    assert "engine.run.tuning" in GRAPH["engine.cli.tune"]
    assert "knowledge_base.facts" in GRAPH["engine.run.tuning"]
    assert "engine.statistics.planning" in GRAPH["engine.run.planner"]
    assert "engine.run.journal" in GRAPH["engine.run.tuning"]


# The Store's methods that write a run's record (knowledge_base/store.py).
RUN_WRITES = {"new_run", "reopen_run", "finish_run", "add_candidate", "add_result",
              "add_results", "add_cancelled", "add_firing", "add_event", "add_stage"}


def test_the_journal_is_the_only_writer_of_a_run():
    """engine/run/journal.py alone calls the Store's run-writing methods (the host's
    ``add_candidate`` act is the engine's own, called on ``self``/``eng``)."""
    writers = set()
    for name, path in MODULES.items():
        if name in ("engine.run.journal", "knowledge_base.store"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in RUN_WRITES):
                owner = node.func.value
                if isinstance(owner, ast.Name) and owner.id in ("self", "eng", "engine",
                                                               "Journal"):
                    continue  # the host's acts (add_candidate) and the journal's own
                writers.add(f"{name}: {ast.unparse(node.func)}")
    assert not writers, f"writes to the store outside the journal: {sorted(writers)}"
    assert "add_firing" in (REPO / "engine" / "run" / "journal.py").read_text()


def test_readme_layout_names_every_room_and_only_rooms_that_exist():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    block = text[text.index("## Layout"):].split("\n## ", 1)[0]
    listed = {line.split()[0].rstrip("/") for line in block.splitlines()
              if line.startswith("      ") and line.split() and line.split()[0].endswith("/")}
    rooms = {p.name for p in (REPO / "engine").iterdir()
             if p.is_dir() and (p / "__init__.py").exists()}
    assert listed == rooms
    assert set(ENGINE_ARROWS) - {"face"} == rooms


def test_a_command_that_computes_no_statistics_does_not_import_scipy():
    """scipy.special alone is ~0.3 s of CPU at start-up (knowledge_base/lazy.py): `teacher
    rules`, a bad option or a missing store must answer without paying it."""
    code = ("import runpy, sys\n"
            "sys.argv = ['teacher', 'tune', '--budget', 'x']\n"
            "try:\n    runpy.run_module('engine.cli', run_name='__main__')\n"
            "except SystemExit:\n    pass\n"
            "import engine.run.tuning, engine.inference.loader, engine.cli.tune\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert res.stdout.strip().splitlines()[-1] == "[]", res.stdout + res.stderr
