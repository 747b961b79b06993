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
