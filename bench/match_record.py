"""What the matcher finds on a fixed set of candidates x tiles, to check that speed-ups keep it.

    python bench/match_record.py record FILE.npz [--full]
    python bench/match_record.py compare FILE.npz [--full]
    python bench/match_record.py digest tests/stereo/match_record.json

``record`` stores, per (candidate, options, tile), every channel's diagnostic
counts and the sparse disparity map; ``compare`` re-runs the same cases and
reports every difference (counts exactly, disparities bit for bit).  The
default set is small; ``--full`` adds the shared Middlebury scenes when they
exist.  ``digest`` writes the default set's counts and a SHA-1 of each
disparity map to the JSON file the fast test ``tests/stereo/test_match_record.py``
reads (it imports this file).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stereo import Database, match_pair  # noqa: E402
from stereo.parameters import SEEDS  # noqa: E402
from stereo.synthetic import layered, slanted_plane  # noqa: E402

CANDIDATES = (
    list(SEEDS.values())
    + ["0.5-1.0-2.0", "3.5-4.0-9.0/0.8-0.5-3.0", "1.2-10.0-30.0/0.3-2.0-5.0"]
)
# Matcher options beyond the defaults, each tried with seed 5.
OPTIONS = ({"vertical": 1}, {"continuity": False}, {"intensity": 0.0, "refine": 4.0})
COUNTS = ("edgels", "right_edgels", "matched", "ambiguous", "dissimilar", "resolved",
          "predicted", "pairs")
_ROOT = Path(__file__).resolve().parents[2]
# ../shared beside the repository (a worktree sits one level deeper).
SHARED = next((p / "shared" / "data" / "middlebury" for p in (_ROOT.parent, _ROOT.parent.parent)
               if (p / "shared" / "data" / "middlebury").is_dir()), _ROOT.parent / "shared")


def _channels(text: str):
    return [tuple(float(v) for v in ch.split("-")) for ch in text.split("/")]


def _views(full: bool):
    db = Database.open(None, limit=3)
    out = [db.views(t) for t in db.ids()]
    for scene in (slanted_plane(), layered()):
        sdb = Database((scene,), limit=1)
        out += [sdb.views(t) for t in sdb.ids()]
    if full and SHARED.is_dir():
        for name in ("tsukuba", "venus", "Art", "Dolls"):
            if (SHARED / name).is_dir():
                sdb = Database.open(SHARED / name, limit=3)
                out += [sdb.views(t) for t in sdb.ids()]
    return out


def cases(full: bool = False):
    """(key, channels, options, views) of every case."""
    views = _views(full)
    for v in views:
        for cand in CANDIDATES:
            yield f"{cand}|{v.tile.id}", _channels(cand), {}, v
        for i, opts in enumerate(OPTIONS):
            yield f"{SEEDS['seed5']}|opt{i}|{v.tile.id}", _channels(SEEDS["seed5"]), opts, v


def run(full: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for key, channels, opts, v in cases(full):
        r = match_pair(v.left, v.right, channels=channels, search=v.search, roi=v.tile.roi,
                       **opts)
        counts = np.array([[getattr(c, n) for n in COUNTS] for c in r.channels], np.int64)
        out[key] = (counts, r.disparity)
    return out


def compare(old: dict, new: dict) -> list[str]:
    problems = []
    for key in sorted(set(old) | set(new)):
        if key not in old or key not in new:
            problems.append(f"{key}: only in {'new' if key in new else 'old'}")
            continue
        (c0, d0), (c1, d1) = old[key], new[key]
        if c0.shape != c1.shape or (c0 != c1).any():
            problems.append(f"{key}: counts {c0.tolist()} -> {c1.tolist()}")
        same = (np.isnan(d0) & np.isnan(d1)) | (d0 == d1)
        if not same.all():
            diff = np.abs(np.nan_to_num(d0, nan=-99) - np.nan_to_num(d1, nan=-99))
            problems.append(f"{key}: {int((~same).sum())} pixels differ, max {diff.max():.3g}")
    return problems


def save(path: str, data: dict) -> None:
    flat = {}
    for i, (key, (c, d)) in enumerate(sorted(data.items())):
        flat[f"k{i}"] = np.array(key)
        flat[f"c{i}"] = c
        # Sparse: positions and values of the matched pixels.
        at = np.flatnonzero(np.isfinite(d))
        flat[f"p{i}"] = at.astype(np.int32)
        flat[f"v{i}"] = d.ravel()[at]
        flat[f"s{i}"] = np.array(d.shape)
    np.savez_compressed(path, **flat)


def load(path: str) -> dict:
    z = np.load(path)
    out = {}
    i = 0
    while f"k{i}" in z:
        d = np.full(tuple(z[f"s{i}"]), np.nan, np.float32)
        d.ravel()[z[f"p{i}"]] = z[f"v{i}"]
        out[str(z[f"k{i}"])] = (z[f"c{i}"], d)
        i += 1
    return out


def digests(data: dict) -> dict[str, dict]:
    """Counts and a SHA-1 of the matched pixels' positions and disparities, per case."""
    out = {}
    for key, (c, d) in sorted(data.items()):
        at = np.flatnonzero(np.isfinite(d)).astype(np.int64)
        h = hashlib.sha1(at.tobytes())
        h.update(np.ascontiguousarray(d.ravel()[at], np.float32).tobytes())
        out[key] = {"counts": c.tolist(), "sha1": h.hexdigest()}
    return out


if __name__ == "__main__":
    what, path = sys.argv[1], sys.argv[2]
    full = "--full" in sys.argv
    if what == "digest":
        Path(path).write_text(json.dumps(digests(run(False)), indent=0, sort_keys=True) + "\n")
        print(f"wrote {path}")
    elif what == "record":
        save(path, run(full))
        print(f"recorded {len(load(path))} cases in {path}")
    else:
        problems = compare(load(path), run(full))
        print("\n".join(problems[:40]) or "identical")
        print(f"{len(problems)} differing cases")
        sys.exit(1 if problems else 0)
