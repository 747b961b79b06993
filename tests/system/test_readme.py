"""Every `teacher` command the README shows runs as written, after its main job.

The commands are read from the README itself and run in scratch folders laid
out like a fresh clone with `../shared` beside it (in three lanes side by side,
each in README order, see `lanes`), so that an example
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
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
BIN = Path(sys.executable).parent
# Left out: they need a Dask scheduler on another host, or install packages.
LEFT_OUT = re.compile(r"\b(HOST|SCHEDULER)\b|pip install")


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


def _cost(cmd: str) -> int:
    """A rough cost in tests, to spread independent examples over the lanes."""
    m = re.search(r"--budget (\d+)", cmd)
    return int(m.group(1)) if m else (200 if " tune " in f" {cmd} " else 20)


# Commands that neither read nor write a store when they name none.
STORELESS = {"db", "rules"}


def _store(cmd: str) -> str | None:
    """The store a command names (``--store FILE``, or a positional ``*.db``), if any."""
    argv = shlex.split(cmd, comments=True)
    for k, arg in enumerate(argv):
        if arg == "--store" and k + 1 < len(argv):
            return argv[k + 1]
        if arg.endswith(".db"):
            return arg
    return None


def _uses_default_store(cmd: str) -> bool:
    """Whether a command reads or writes teacher.db, the store of a command that names none."""
    store = _store(cmd)
    if store is not None:
        return store == "teacher.db"
    sub = shlex.split(cmd, comments=True)[1]
    if sub in STORELESS or (sub == "simulate" and "--replay" not in cmd):
        return False
    if sub == "evaluate":  # a seed by name needs no run; a candidate id does
        return not re.match(r"seed\d", shlex.split(cmd)[2])
    return True


def lanes(cmds: list[str]) -> list[list[str]]:
    """The examples split into three lanes that can run side by side.

    Each lane runs in a folder of its own, in README order.  The examples that
    use runs.db go with the run that writes it.  Every example that uses
    teacher.db -- by name, or as the store of a command that names none (a
    `teacher tune` writes it, `teacher assess` reads its latest run) -- goes in
    the main job's lane, in README order, so that "the latest run" is the one a
    reader following the README would have.  The rest are independent and go to
    whichever lane has the least work so far.
    """
    out: list[list[str]] = [[], [], []]
    cost = [0, 0, 0]
    main, rest = cmds[0], cmds[1:]
    out[1].append(main)
    cost[1] += _cost(main)
    for cmd in rest:
        if _store(cmd) == "runs.db":
            k = 0
        elif _uses_default_store(cmd):
            k = 1
        else:
            k = min((0, 2), key=lambda i: (cost[i], i))
        out[k].append(cmd)
        cost[k] += _cost(cmd)
    return out


@pytest.fixture(scope="module")
def clones(tmp_path_factory):
    """Three folders shaped like a fresh clone: docs/ and bench/ in each, ../shared beside."""
    root = tmp_path_factory.mktemp("readme")
    shared = REPO.parent / "shared"
    if shared.exists():
        (root / "shared").symlink_to(shared)
    folders = []
    for k in range(3):
        work = root / f"clone{k}"
        work.mkdir()
        for name in ("docs", "bench"):
            (work / name).symlink_to(REPO / name)
        folders.append(work)
    return folders


def test_the_readme_has_examples_and_leaves_out_only_what_it_names():
    cmds = readme_commands(README.read_text())
    assert cmds[0].split()[:2] == [".venv/bin/teacher", "tune"], "the main job comes first"
    assert len(cmds) >= 15
    left_out = [c for c in cmds if LEFT_OUT.search(c)]
    assert len(left_out) <= 2, left_out
    spread = lanes([c for c in cmds if not LEFT_OUT.search(c)])
    assert sum(map(len, spread)) == len(cmds) - len(left_out)


def _run_lane(cmds: list[str], folder: Path, env: dict) -> list[str]:
    failures = []
    for cmd in cmds:
        res = subprocess.run(_runnable(cmd), cwd=folder, env=env, capture_output=True, text=True,
                             timeout=900, stdin=subprocess.DEVNULL)
        if res.returncode != 0 or "Traceback" in res.stderr:
            last = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
            failures.append(f"{cmd}\n    exit {res.returncode}: {last}")
    return failures


def test_every_readme_example_runs_as_written_after_the_main_job(clones):
    cmds = [c for c in readme_commands(README.read_text()) if not LEFT_OUT.search(c)]
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["COLUMNS"] = "80"
    with ThreadPoolExecutor(3) as pool:
        got = list(pool.map(lambda lane: _run_lane(*lane, env), zip(lanes(cmds), clones)))
    failures = [f for lane in got for f in lane]
    assert not failures, "README examples that do not run:\n" + "\n".join(failures)
