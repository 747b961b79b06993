"""The one experta import: compatibility alias, logging repair, single place."""

from __future__ import annotations

import collections
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_experta_imports_with_the_mapping_alias():
    from knowledge_base import expert

    assert collections.Mapping is collections.abc.Mapping
    assert expert.VERSION.startswith("1.9")
    assert issubclass(expert.KnowledgeEngine, object)


def test_import_leaves_root_logging_alone():
    code = ("import logging; before = list(logging.getLogger().handlers); "
            "import knowledge_base.expert; "
            "assert logging.getLogger().handlers == before, logging.getLogger().handlers")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_only_one_module_imports_experta():
    pattern = re.compile(r"^\s*(import experta\b|from experta\b)", re.M)
    offenders = []
    for pkg in ("engine", "rules", "knowledge_base", "stereo"):
        for path in (REPO / pkg).rglob("*.py"):
            if pattern.search(path.read_text()):
                offenders.append(path.relative_to(REPO).as_posix())
    assert offenders == ["knowledge_base/expert.py"], offenders
