"""Every `teacher` command the README shows runs as written, after its main job.

The commands are read from the README itself, in order, and run in a scratch
folder laid out like a fresh clone with `../shared` beside it, so that an example
which names a file, a store or a candidate the main job does not make fails
here.  Lines that need things a test machine cannot have (a scheduler on
another host, a package install) are the only ones left out, and they are named.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
BIN = Path(sys.executable).parent
# Left out: they need a Dask scheduler on another host, or install packages.
LEFT_OUT = re.compile(r"\bHOST\b|pip install")


def readme_commands(text: str) -> list[str]:
    """The README's shell examples that run teacher, in reading order."""
    out: list[str] = []
    in_fence = False
    for line in text.splitlines():
        if line.strip().startswith("```"):
            in_fence = not in_fence
            continue
        if not (in_fence or line.startswith("    ")):
            continue
        for part in line.split("&&"):
            cmd = part.strip()
            if cmd.startswith(".venv/bin/teacher"):
                out.append(cmd)
    return out


def _runnable(cmd: str) -> list[str]:
    argv = shlex.split(cmd, comments=True)
    argv[0] = str(BIN / "teacher")
    return argv


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A folder shaped like a fresh clone: docs/ and bench/ in it, ../shared beside it."""
    root = tmp_path_factory.mktemp("readme")
    work = root / "teacher"
    work.mkdir()
    for name in ("docs", "bench"):
        (work / name).symlink_to(REPO / name)
    shared = REPO.parent / "shared"
    if shared.exists():
        (root / "shared").symlink_to(shared)
    return work


def test_the_readme_has_examples_and_leaves_out_only_what_it_names():
    cmds = readme_commands(README.read_text())
    assert cmds[0].split()[:2] == [".venv/bin/teacher", "tune"], "the main job comes first"
    assert len(cmds) >= 15
    left_out = [c for c in cmds if LEFT_OUT.search(c)]
    assert len(left_out) <= 2, left_out


def test_every_readme_example_runs_as_written_after_the_main_job(clone):
    cmds = [c for c in readme_commands(README.read_text()) if not LEFT_OUT.search(c)]
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["COLUMNS"] = "80"
    failures = []
    for cmd in cmds:
        res = subprocess.run(_runnable(cmd), cwd=clone, env=env, capture_output=True, text=True,
                             timeout=900, stdin=subprocess.DEVNULL)
        if res.returncode != 0 or "Traceback" in res.stderr:
            last = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
            failures.append(f"{cmd}\n    exit {res.returncode}: {last}")
    assert not failures, "README examples that do not run:\n" + "\n".join(failures)
