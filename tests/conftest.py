"""Shared fixtures: a real SQLite store in a temporary folder, the stereo space,
the fast analytic evaluator, and the path of the shared scenes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The default clock (--time work) in nominal seconds, the same on every machine:
# no test measures this machine's calibration unless it asks to (tests/stereo/test_clock.py).
os.environ.setdefault("TEACHER_WORK_SCALE", "1")

from engine.algorithms.analytic import AnalyticEvaluator  # noqa: E402
from engine.algorithms.registry import stereo_space  # noqa: E402
from knowledge_base.store import Store

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def space():
    return stereo_space()


@pytest.fixture
def analytic(space):
    return AnalyticEvaluator(space)


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "teacher.db")
    yield s
    s.close()


def pytest_sessionstart(session):
    """Load the matcher's compiled kernels once, in the first process, before any test
    process or subprocess starts: on a fresh checkout this compiles them (numba, ~17 s of
    CPU) and caches them beside stereo/, so that the processes the tests start load them
    from the cache instead of each compiling them at the same time."""
    if not hasattr(session.config, "workerinput"):  # xdist's controller, or a plain run
        import stereo

        stereo.prepare()


# The slowest test files, slowest first (seconds a file took in a whole-suite run on
# 4a1fe61 under load 11-16: 333, 267, 164, 155, 146, 86, 55, 49).  xdist hands out
# files in collection order (`--no-loadscope-reorder` in pyproject.toml), so these
# start first and the rest fill in behind them; by xdist's own order (most tests
# first) the README file, two tests and the second-longest, started last and ran
# alone for its last two minutes.
SLOW_FIRST = (
    "tests/system/test_bad_input.py",
    "tests/system/test_readme.py",
    "tests/engine/runners/test_dask.py",
    "tests/system/test_crash_resume.py",
    "tests/system/test_storage_faults.py",
    "tests/system/test_fuzz_input.py",
    "tests/system/test_cli_evaluate.py",
    "tests/system/test_processes.py",
)


def pytest_collection_modifyitems(config, items):
    """Longest files first, then the others with the most tests first (xdist's order)."""
    per_file: dict[str, int] = {}
    for item in items:
        f = item.nodeid.split("::")[0]
        per_file[f] = per_file.get(f, 0) + 1

    def key(pair):
        k, item = pair
        f = item.nodeid.split("::")[0]
        slow = SLOW_FIRST.index(f) if f in SLOW_FIRST else len(SLOW_FIRST)
        return (slow, -per_file[f], f, k)

    items[:] = [item for _, item in sorted(enumerate(items), key=key)]
