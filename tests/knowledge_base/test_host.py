"""Rules reach the host only through knowledge_base/host.py's RuleHost: no legacy use left."""

from __future__ import annotations

import ast
from pathlib import Path

import knowledge_base.host as contract
from engine.inference.host import TeacherEngine
from knowledge_base.host import MEMBERS

RULES = Path(__file__).resolve().parents[2] / "rules"


def _used_on_self() -> dict[str, set[str]]:
    used: dict[str, set[str]] = {}
    for path in sorted(RULES.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        own = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in ("self", "engine") and node.attr not in own):
                used.setdefault(node.attr, set()).add(path.name)
            # getattr(self, "name") / getattr(engine, "name", default) reach the host too.
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("getattr", "setattr", "hasattr", "vars")
                    and node.args and isinstance(node.args[0], ast.Name)
                    and node.args[0].id in ("self", "engine")):
                name = (node.args[1].value if len(node.args) > 1
                        and isinstance(node.args[1], ast.Constant) else f"{node.func.id}(...)")
                used.setdefault(str(name), set()).add(path.name)
    return used


def test_rules_use_only_the_documented_host():
    used = _used_on_self()
    assert used  # the parse sees the rules' calls
    unknown = {k: sorted(v) for k, v in used.items() if k not in MEMBERS}
    assert not unknown, f"undocumented host members used by rules: {unknown}"
    # The host internals rules used to touch are gone for good, and so is the list.
    assert not hasattr(contract, "LEGACY") and not hasattr(contract, "LEGACY_WRITES")
    gone = {"current", "store", "run_id", "next_stage", "next_episode", "last_diagnostics",
            "__dict__", "fire_count", "firings", "services"}
    assert not gone & set(used) and not gone & MEMBERS


def test_every_documented_method_exists_on_the_host():
    methods = {n for n in MEMBERS if callable(getattr(TeacherEngine, n, None))}
    assert {"assert_fact", "retire", "note", "event", "halt"} <= methods
    missing = sorted(n for n in MEMBERS - methods
                     if n not in ("space", "rng", "images", "tests", "scores", "guidance_for",
                                  "goodness", "on_event", "tests_issued", "rule_files",
                                  "ledger", "plan_stage"))
    assert not missing


def test_rules_assign_no_host_attribute():
    written = set()
    for path in sorted(RULES.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = (node.targets if isinstance(node, ast.Assign)
                       else [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign))
                       else [])
            for t in targets:
                if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) \
                        and t.value.id == "self":
                    written.add(t.attr)
    assert not written, f"rules assign host attributes: {sorted(written)}"


def test_every_member_of_the_contract_says_what_it_does():
    import inspect

    from knowledge_base.host import RuleHost

    methods = {n: f for n, f in vars(RuleHost).items()
               if inspect.isfunction(f) and not n.startswith("_")}
    assert {"issue_test", "new_episode", "open_stage", "note_once", "mark"} <= set(methods)
    assert all((f.__doc__ or "").strip() for f in methods.values()), \
        sorted(n for n, f in methods.items() if not (f.__doc__ or "").strip())
    # Attributes carry a comment on their line in the class body.
    source = inspect.getsource(RuleHost)
    for name in RuleHost.__annotations__:
        line = next(ln for ln in source.splitlines() if ln.strip().startswith(f"{name}:"))
        assert "#" in line, f"RuleHost.{name} has no comment"
