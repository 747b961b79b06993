"""Build the engine from rule files.

Every class with experta rules found in the built-in ``rules/`` folder and in
any folder given with ``--rules`` is composed into one engine class (rule
files are plain mixins).  The loader refuses what experta would silently
lose: two rules with one name (only one would survive), two rules with one
rank (their order would depend on hash order), and a file that does not
import (reported with its file and line).
"""

from __future__ import annotations

import importlib.util
import inspect
import os
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

from engine.inference.host import TeacherEngine
from knowledge_base.errors import UsageError
from knowledge_base.expert import Rule

BUILTIN_RULES = Path(__file__).resolve().parents[2] / "rules"


@dataclass(frozen=True)
class RuleInfo:
    name: str
    file: str
    mixin: str
    salience: int
    doc: str


# Seconds a user's rule file may take to import (in a probe process) before it is
# refused as one that never returns.
IMPORT_TIMEOUT = float(os.environ.get("TEACHER_IMPORT_TIMEOUT", "30"))
_PROBE = """
import importlib.util, sys
spec = importlib.util.spec_from_file_location("teacher_probe", sys.argv[1])
module = importlib.util.module_from_spec(spec)
try:
    spec.loader.exec_module(module)
except Exception:
    pass  # the import in the driver says what is wrong, with its line
sys.stdout.write("teacher-import-ok")
"""


def _probe_import(path: Path) -> None:
    """Import a user's rule file in a child process first: a file that ends the process
    (exit, os._exit) or never returns is refused with one line, not obeyed."""
    import subprocess

    try:
        res = subprocess.run([sys.executable, "-c", _PROBE, str(path)], capture_output=True,
                             text=True, timeout=IMPORT_TIMEOUT, cwd=os.getcwd(),
                             env={**os.environ, "PYTHONPATH": os.pathsep.join(
                                 p for p in sys.path if p)})
    except subprocess.TimeoutExpired:
        raise UsageError(f"rule file {path} did not finish importing within "
                         f"{IMPORT_TIMEOUT:g} s (a loop or a wait at import?); a rule file "
                         "should only define rules (or raise TEACHER_IMPORT_TIMEOUT)") from None
    if not res.stdout.endswith("teacher-import-ok"):
        raise UsageError(f"rule file {path} ends the process when imported (exit status "
                         f"{res.returncode}); a rule file should only define rules")


def _import_file(path: Path, index: int, *, probe: bool = False):
    if probe:
        _probe_import(path)
    name = f"teacher_rules_{index}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise UsageError(f"rule file {path} cannot be loaded; is it a .py file?")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        raise UsageError(
            f"rule file {path}, line {exc.lineno}: syntax error ({exc.msg}); fix the file"
        ) from None
    except SystemExit as exc:
        raise UsageError(f"rule file {path} calls exit({exc.code!r}) when imported; a rule "
                         "file should only define rules") from None
    except Exception as exc:  # anything the file does at import time
        line = "?"
        for frame in reversed(traceback.extract_tb(exc.__traceback__)):
            if Path(frame.filename).resolve() == path.resolve():
                line = frame.lineno
                break
        raise UsageError(
            f"rule file {path}, line {line}: {type(exc).__name__}: {exc}; fix the file"
        ) from None
    return module


def rule_files(extra_dirs=(), exclude=()) -> list[Path]:
    """The built-in rule files, then those of ``extra_dirs``; ``exclude`` names built-in
    files to leave out, by stem (``domain`` leaves rules/domain.py out)."""
    skip = {str(e).removesuffix(".py") for e in exclude}
    files = sorted(p for p in BUILTIN_RULES.glob("*.py")
                   if not p.name.startswith("_") and p.stem not in skip)
    for d in extra_dirs:
        d = Path(d)
        if d.is_file() and d.suffix == ".py":
            files.append(d)
            continue
        if not d.is_dir():
            raise UsageError(f"--rules {d}: no such folder; give a folder of rule files")
        files.extend(sorted(p for p in d.glob("*.py") if not p.name.startswith("_")))
    return files


def load_rules(extra_dirs=(), exclude=()) -> tuple[list[type], list[RuleInfo]]:
    """Import every rule file; return the mixin classes and a description of each rule."""
    mixins: list[type] = []
    infos: list[RuleInfo] = []
    names: dict[str, str] = {}
    ranks: dict[int, str] = {}
    for i, path in enumerate(rule_files(extra_dirs, exclude)):
        module = _import_file(path, i, probe=BUILTIN_RULES not in path.resolve().parents)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__:
                continue
            rules = [(k, v) for k, v in vars(cls).items() if isinstance(v, Rule)]
            if not rules:
                continue
            for attr, rule in rules:
                fn = rule._wrapped
                name = fn.__name__ if fn else attr
                where = f"{path.name}:{cls.__name__}"
                if name in names:
                    raise UsageError(
                        f"rule {name} in {where} has the name of a rule in {names[name]}; "
                        "rename one of them"
                    )
                sal = rule.salience
                if sal in ranks:
                    raise UsageError(
                        f"rule {name} in {where} has rank {sal} like rule {ranks[sal]}; "
                        "give it a distinct rank (knowledge_base/ranks.py)"
                    )
                names[name] = where
                ranks[sal] = name
                doc = inspect.getdoc(fn) or ""
                infos.append(RuleInfo(name, str(path), cls.__name__, sal, doc))
            mixins.append(cls)
    infos.sort(key=lambda r: -r.salience)
    return mixins, infos


def engine_class(extra_dirs=(), exclude=()) -> tuple[type, list[RuleInfo]]:
    mixins, infos = load_rules(extra_dirs, exclude)
    cls = type("TeacherRules", tuple(mixins) + (TeacherEngine,), {})
    return cls, infos
