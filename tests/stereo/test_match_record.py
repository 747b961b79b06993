"""The matcher finds exactly what it found before its speed-ups (issue 14).

``match_record.json`` holds, for 13 candidates and option sets on 5 tiles
(built-in and synthetic), every channel's counts and a SHA-1 of the sparse
disparity map, recorded with the matcher as it was before issue 14's speed-ups.
A change that alters what the matcher finds must say so and re-record
(``python tests/stereo/match_record.py digest tests/stereo/match_record.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.stereo import match_record

RECORD = Path(__file__).with_name("match_record.json")


def test_matches_are_identical_to_the_record():
    want = json.loads(RECORD.read_text())
    got = match_record.digests(match_record.run(full=False))
    assert set(got) == set(want)
    differ = [k for k in sorted(want) if got[k] != want[k]]
    assert not differ, f"{len(differ)} of {len(want)} cases changed, e.g. {differ[:3]}"
