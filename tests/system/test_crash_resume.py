"""Kill a seeded run with SIGKILL at several points, resume it, get the same run.

The resumed run must end with the same selected candidate and the same
recorded results (candidate, image, quality, test number) as a run that was
never interrupted, with no result lost or recorded twice.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.support import outcome

REPO = Path(__file__).resolve().parents[2]
ARGS = ["tune", "--budget", "90", "--tiles", "3", "--time", "work", "--seed", "7",
        "--workers", "0", "--quiet"]


def _teacher(store: Path, *extra, env=None, check=True):
    return subprocess.run([sys.executable, "-m", "engine.cli", *ARGS, "--store", str(store),
                           *extra], cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})}, check=check)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.db"
    _teacher(path)
    return outcome(path)


def _points(firings):
    rules = dict(firings)
    by_rule = {}
    for fire, rule in firings:
        by_rule.setdefault(rule, []).append(fire)
    tests = by_rule["decide_test"]
    return {
        "early": 6,
        "mid-stage": tests[len(tests) // 2],
        "during-generation": (by_rule.get("rule7_random_transform")
                              or by_rule.get("rule1_select_reference"))[0],
        "stage-boundary": by_rule["carry_out_advance"][0],
        "last-test": tests[-1],
    }, rules


@pytest.mark.parametrize("point", ["early", "mid-stage", "during-generation",
                                   "stage-boundary", "last-test"])
def test_killed_run_resumes_to_the_same_answer(reference, tmp_path, point):
    status, selected, results, firings = reference
    assert status == "finished"
    points, _ = _points(firings)
    store = tmp_path / "crash.db"
    killed = _teacher(store, env={"TEACHER_KILL_AT_FIRING": str(points[point])}, check=False)
    assert killed.returncode == -signal.SIGKILL
    st, _, partial, _ = outcome(store)
    assert st == "running" and len(partial) < len(results)
    resumed = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--resume",
                              "--store", str(store), "--quiet"], cwd=REPO, capture_output=True,
                             text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    st2, selected2, results2, firings2 = outcome(store)
    assert st2 == "finished"
    assert selected2 == selected
    assert results2 == results
    assert len({r[0] for r in results2}) == len(results2)
    assert firings2 == firings


def test_resume_of_a_finished_run_is_refused(tmp_path):
    store = tmp_path / "done.db"
    _teacher(store)
    res = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--resume", "1",
                          "--store", str(store)], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 2 and "finished" in res.stderr and "Traceback" not in res.stderr


def test_resume_says_what_it_replays_and_nothing_left_is_not_an_error(tmp_path):
    store = tmp_path / "crash.db"
    killed = _teacher(store, env={"TEACHER_KILL_AT_FIRING": "60"}, check=False)
    assert killed.returncode == -signal.SIGKILL
    _, _, partial, _ = outcome(store)
    resumed = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--resume", "--plain",
                              "--store", str(store)], cwd=REPO, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming run 1 of {store} (running): replaying its {len(partial)} recorded" \
        in " ".join(resumed.stderr.split())
    again = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--resume",
                            "--store", str(store)], cwd=REPO, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0 and "nothing to resume" in again.stderr
