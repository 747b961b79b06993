"""Benchmark: our edgel matcher against OpenCV's StereoSGBM on the same tiles.

    nice /work/venv/bin/python bench/stereo.py [--candidate seed5] [--repeats 20]
        [--data ../shared/data/middlebury] [--scenes tsukuba venus Art]
        [--held-back Books Dolls Laundry Moebius Reindeer]

For every tile of the development scenes (the built-in motorcycle pair and the
shared tsukuba, venus and Art, on which the matcher was developed) and of the
held-back scenes of the 2005 set (never looked at while developing it), both
matchers get the same crop (the tile plus a left margin as wide as the search
range) in one process, on one thread:

* ours: ``match_pair`` with the candidate's channels (seed 5 of table 6.1);
* SGBM: block 5, numDisparities = the search range (a multiple of 16),
  P1 = 8·25, P2 = 32·25, uniqueness 10 (OpenCV's documented defaults for 1 channel).

Time: per tile the median over ``--repeats`` runs of each, as CPU time of the
one thread doing the work (``time.thread_time``, ``cv2.setNumThreads(1)``), so
that other load on the machine does not favour the matcher that makes fewer
calls; summed over the scene's tiles; the ratio is ours / SGBM.
Accuracy: bad-2 (|d - gt| > 2 px) of both on exactly the pixels our matcher
matched that have ground truth; an SGBM pixel without a disparity counts as bad
and is reported separately.  Rows: one per scene, then the development and the
held-back scenes together.  Not a test: numbers depend on the machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stereo import Database, match_pair
from stereo.parameters import SEEDS


def channels_of(text: str) -> list[tuple[float, ...]]:
    text = SEEDS.get(text, text)
    return [tuple(float(v) for v in ch.split("-")) for ch in text.split("/")]


def sgbm_for(search: int) -> cv2.StereoSGBM:
    block = 5
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=int(search), blockSize=block,
        P1=8 * block * block, P2=32 * block * block, uniquenessRatio=10,
    )


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.thread_time()
        fn()
        times.append(time.thread_time() - t)
    return statistics.median(times)


def bench_scene(db: Database, channels, repeats: int) -> dict:
    ours_t = sgbm_t = 0.0
    pixels = ours_bad = sgbm_bad = sgbm_missing = 0
    for tid in db.ids():
        v = db.views(tid)
        x0, y0, x1, y1 = v.tile.roi
        left8 = np.clip(v.left, 0, 255).astype(np.uint8)
        right8 = np.clip(v.right, 0, 255).astype(np.uint8)
        matcher = sgbm_for(v.search)

        def ours(v=v):
            return match_pair(v.left, v.right, channels=channels, search=v.search,
                              roi=v.tile.roi)

        def sgbm(left8=left8, right8=right8, matcher=matcher):
            return matcher.compute(left8, right8)

        result, raw = ours(), sgbm()
        ours_t += median_time(ours, repeats)
        sgbm_t += median_time(sgbm, repeats)
        mine = result.disparity[y0:y1, x0:x1]
        theirs = raw[y0:y1, x0:x1].astype(np.float32) / 16.0
        gt = v.gt_tile
        at = np.isfinite(mine) & np.isfinite(gt)
        valid = theirs[at] >= 0
        pixels += int(at.sum())
        ours_bad += int((np.abs(mine[at] - gt[at]) > 2).sum())
        sgbm_bad += int(((np.abs(theirs[at] - gt[at]) > 2) | ~valid).sum())
        sgbm_missing += int((~valid).sum())
    return {"tiles": len(db.ids()), "ours_s": ours_t, "sgbm_s": sgbm_t, "pixels": pixels,
                "ours_bad": ours_bad, "sgbm_bad": sgbm_bad, "sgbm_missing": sgbm_missing}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidate", default="seed5")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--data", default=str(_shared()))
    ap.add_argument("--scenes", nargs="*", default=["tsukuba", "venus", "Art"])
    ap.add_argument("--held-back", nargs="*", default=list(HELD_BACK))
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    channels = channels_of(args.candidate)
    dbs: list[tuple[str, Database, bool]] = [("motorcycle (built-in)", Database.open(None), True)]
    for name, dev in [(n, True) for n in args.scenes] + [(n, False) for n in args.held_back]:
        folder = Path(args.data) / name
        if folder.is_dir():
            dbs.append((name if dev else f"{name} (held back)", Database.open(folder), dev))
        else:
            print(f"skipping {name}: {folder} not found")
    print(f"candidate {args.candidate} = {'/'.join('-'.join(f'{v:g}' for v in c) for c in channels)}"
          f" vs StereoSGBM(block 5, P1 200, P2 800); 128x128 tiles + left margin = search range;"
          f" median of {args.repeats} repeats per tile, thread CPU time, 1 thread")
    head = (f"{'scene':<22}{'tiles':>6}{'search':>7}{'ours ms/tile':>13}{'sgbm ms/tile':>13}"
            f"{'ratio':>7}{'our px':>8}{'bad2 ours':>10}{'bad2 sgbm':>10}{'sgbm none':>10}")
    print(head)
    zero = {"tiles": 0, "ours_s": 0.0, "sgbm_s": 0.0, "pixels": 0, "ours_bad": 0,
            "sgbm_bad": 0, "sgbm_missing": 0}
    totals = {True: dict(zero), False: dict(zero)}
    for name, db, dev in dbs:
        r = bench_scene(db, channels, args.repeats)
        for k in zero:
            totals[dev][k] += r[k]
        _row(name, r, db.scenes[0].search)
    _row("development", totals[True], None)
    if totals[False]["tiles"]:
        _row("held back", totals[False], None)
    return 0


# Scenes of the 2005 set the matcher was not developed on.
HELD_BACK = ("Books", "Dolls", "Laundry", "Moebius", "Reindeer")


def _shared() -> Path:
    """../shared/data/middlebury beside the repository (a worktree sits one level deeper)."""
    for base in (ROOT.parent, ROOT.parent.parent):
        if (base / "shared" / "data" / "middlebury").is_dir():
            return base / "shared" / "data" / "middlebury"
    return ROOT.parent / "shared" / "data" / "middlebury"


def _row(name: str, r: dict, search: int | None) -> None:
    n = max(1, r["tiles"])
    px = max(1, r["pixels"])
    print(f"{name:<22.22}{r['tiles']:>6}{search if search else '':>7}"
          f"{1e3 * r['ours_s'] / n:>13.2f}{1e3 * r['sgbm_s'] / n:>13.2f}"
          f"{r['ours_s'] / max(r['sgbm_s'], 1e-12):>7.2f}{r['pixels']:>8}"
          f"{100 * r['ours_bad'] / px:>9.1f}%{100 * r['sgbm_bad'] / px:>9.1f}%"
          f"{100 * r['sgbm_missing'] / px:>9.1f}%")


if __name__ == "__main__":
    sys.exit(main())
