"""The matcher finds exactly what it found before its speed-ups (issue 14).

``match_record.json`` holds, for 13 candidates and option sets on 5 tiles
(built-in and synthetic), every channel's counts and a SHA-1 of the sparse
disparity map, recorded with the matcher as it was before issue 14's speed-ups.
A change that alters what the matcher finds must say so and re-record
(``python bench/match_record.py digest tests/stereo/match_record.json``; the tool that
records and compares the full set lives in bench/, and this test uses its cases).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

RECORD = Path(__file__).with_name("match_record.json")
_TOOL = Path(__file__).resolve().parents[2] / "bench" / "match_record.py"
_spec = importlib.util.spec_from_file_location("match_record", _TOOL)
match_record = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(match_record)


@pytest.fixture(scope="module")
def found():
    return match_record.run(full=False)


def test_matches_are_identical_to_the_record(found):
    want = json.loads(RECORD.read_text())
    got = match_record.digests(found)
    assert set(got) == set(want)
    differ = [k for k in sorted(want) if got[k] != want[k]]
    assert not differ, f"{len(differ)} of {len(want)} cases changed, e.g. {differ[:3]}"


def test_a_record_reads_back_and_a_changed_map_is_reported(found, tmp_path):
    path = tmp_path / "record.npz"
    match_record.save(str(path), found)
    back = match_record.load(str(path))
    assert match_record.compare(found, back) == []
    key = sorted(found)[0]
    counts, disparity = back[key]
    moved = disparity.copy()
    moved.ravel()[np.flatnonzero(np.isfinite(moved))[0]] += 0.5
    back[key] = (counts + 1, moved)
    problems = match_record.compare(found, back)
    assert len(problems) == 2 and all(p.startswith(key) for p in problems)
