"""Everything the matcher returns is bit for bit what it returned before the compiled kernels.

``outputs_record.json`` was written by this file (``python tests/stereo/test_outputs_record.py``)
with the whole-array numpy matcher as it was before issue 14's compiled kernels (main at
9db2af2).  Per case it holds a SHA-1 of every array of every channel's edgels in both views
(``detect_channels``, right chains labelled too), of every array of ``MatchResult.matches``
and of the sparse disparity map, and the diagnostic counts and work count exactly.
``tests/stereo/test_match_record.py`` checks the maps and counts of an older, wider record;
this one adds the edgels, the matches and the work (what the work clock charges).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from stereo import Database, match_pair
from stereo.edgels import detect_channels, detect_edgels
from stereo.parameters import SEEDS
from stereo.synthetic import layered, slanted_plane

RECORD = Path(__file__).with_name("outputs_record.json")
CANDIDATES = list(SEEDS.values()) + ["0.5-0.0-2.0", "3.5-4.0-9.0/0.8-0.5-3.0/0.3-2.0-5.0"]
OPTIONS = ({}, {"vertical": 1}, {"vertical": 2, "continuity": False},
           {"intensity": 0.0, "refine": 4.0, "min_disparity": 3.0, "gradient": 3.3,
            "orientation": 7.7, "reach": 5.0})
EDGEL_FIELDS = ("x", "y", "col", "y_sub", "gx", "gy", "magnitude", "orientation", "chain",
                "side_left", "side_right", "sides")


def _channels(text):
    return [tuple(float(v) for v in ch.split("-")) for ch in text.split("/")]


def _views():
    db = Database.open(None, limit=4)
    out = [db.views(t) for t in db.ids()]
    for scene in (slanted_plane(), layered()):
        sdb = Database((scene,), limit=1)
        out += [sdb.views(t) for t in sdb.ids()]
    return out


def _hash(arrays) -> str:
    h = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def outputs() -> dict[str, object]:
    out: dict[str, object] = {}
    for v in _views():
        for cand in CANDIDATES:
            channels = _channels(cand)
            views = detect_channels(v.left, v.right, channels, roi=v.tile.roi, right_chains=True)
            out[f"edgels|{cand}|{v.tile.id}"] = [
                _hash(getattr(e, f) for f in EDGEL_FIELDS) for pair in views for e in pair]
            for i, opts in enumerate(OPTIONS if cand == SEEDS["seed5"] else OPTIONS[:1]):
                r = match_pair(v.left, v.right, channels=channels, search=v.search,
                               roi=v.tile.roi, **opts)
                m = r.matches
                out[f"match|{cand}|opt{i}|{v.tile.id}"] = {
                    "arrays": _hash([m.x, m.y, m.col, m.disparity, m.channel, r.disparity]),
                    "counts": [[c.edgels, c.right_edgels, c.matched, c.ambiguous, c.dissimilar,
                                c.resolved, c.predicted, c.pairs] for c in r.channels],
                    "work": [repr(c.work) for c in r.channels] + [repr(r.work)],
                }
        # One channel alone, whole image and a box.
        for roi in (None, (40, 3, 101, 77)):
            e = detect_edgels(v.left, sigma=1.1, low=1.5, high=4.5, roi=roi)
            out[f"detect|{roi}|{v.tile.id}"] = _hash(getattr(e, f) for f in EDGEL_FIELDS)
    return out


@pytest.fixture(scope="module")
def got():
    return outputs()


def test_every_output_is_identical_to_the_record(got):
    want = json.loads(RECORD.read_text())
    assert set(got) == set(want)
    differ = [k for k in sorted(want) if got[k] != want[k]]
    assert not differ, f"{len(differ)} of {len(want)} cases changed, e.g. {differ[:3]}"


def test_the_record_covers_matches_of_every_kind(got):
    # A record of empty results would pass whatever the matcher did.
    want = json.loads(RECORD.read_text())
    counts = np.array([c for k, v in want.items() if k.startswith("match|") for c in v["counts"]])
    assert len(want) > 60
    assert (counts[:, 2] > 0).mean() > 0.9  # matched
    assert counts[:, 3].sum() > 0 and counts[:, 4].sum() > 0 and counts[:, 5].sum() > 0
    assert counts[:, 6].sum() > 0  # predicted windows


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    RECORD.write_text(json.dumps(outputs(), indent=0, sort_keys=True) + "\n")
    print(f"wrote {RECORD}")
