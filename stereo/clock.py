"""The default clock: the matcher's work count, in seconds of this machine.

A test's time t in Eq 5.1 is charged as ``MatchResult.work * scale``:

* ``MatchResult.work`` counts what the matcher did (pixels filtered, edgels
  found, candidate pairs compared), weighted by nominal seconds per operation
  (``stereo.matching.WORK_PER_*``).  It is a pure function of the candidate and
  the tile, so the same candidate on the same tile is always charged the same
  time, whatever else the machine is doing.
* ``scale`` turns nominal seconds into seconds of this machine.  It is measured
  once per machine by :func:`calibrate` -- the least thread CPU time of a few
  repetitions of a fixed workload (four seeds of table 6.1 on four tiles of the
  built-in motorcycle pair), divided by that workload's work count -- and kept
  in a small JSON file (:func:`clock_file`).  A run stores the scale it used,
  so resuming it, or re-running it with the same seed, charges the same times.

So a charged second means: what this matcher, on this machine, spends of one
CPU core's time on such a tile when nothing else competes for the core.  Load
from other processes does not change it.  ``TEACHER_WORK_SCALE=<number>`` pins
the scale (CI, tests, or to compare machines in one unit); ``TEACHER_CLOCK_FILE``
moves the file.  Nothing here imports the rest of TEACHER.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

# Bump when the work model (the WORK_PER_* weights or what they count) changes:
# a stored calibration of another model is measured again.
WORK_MODEL = "2"
# The matcher's code the scale was measured with: a faster (or slower) matcher
# does the same work in other seconds, so a calibration of other code is measured
# again too.  A digest of the modules a match runs, read as bytes.
_MATCHER_FILES = ("edgels.py", "matching.py", "_kernels.py")


def _matcher_digest() -> str:
    h = hashlib.sha1()
    for name in _MATCHER_FILES:
        h.update((Path(__file__).with_name(name)).read_bytes())
    return h.hexdigest()[:12]


MODEL = f"{WORK_MODEL}/{_matcher_digest()}"

# The calibration workload: seeds of table 6.1 (1 to 3 channels) on tiles of the
# built-in scene.
_CANDIDATES = ("1.3-2.0-5.0", "0.9-2.0-5.0/0.6-2.0-5.0", "2.4-2.0-5.0/1.7-2.0-5.0/1.0-2.0-5.0",
               "3.0-2.0-5.0/1.0-2.0-5.0/0.4-2.0-5.0")
_TILES = 4


@dataclass(frozen=True)
class Calibration:
    """How many seconds of this machine one nominal work second takes.

    scale     seconds of this machine per nominal second of work
    host      machine name it was measured on
    model     work model version and matcher code digest (MODEL)
    measured  when (UTC, ISO 8601)
    repeats   timed repetitions per (candidate, tile); the least one counts
    samples   (candidate, tile) pairs measured
    spread    largest |cpu / (work * scale) - 1| over the samples: how well the
              work count follows CPU time across candidates and tiles
    source    "measured", "file" or "environment"
    """

    scale: float
    host: str
    model: str
    measured: str
    repeats: int
    samples: int
    spread: float
    source: str = "measured"

    def describe(self) -> str:
        """One line: what the clock is and where its scale came from."""
        if self.source == "environment":
            where = "pinned by TEACHER_WORK_SCALE"
        else:
            where = f"calibrated on {self.host} {self.measured[:10]}"
        return (f"work count x {self.scale:.3g} s per work-second ({where}): deterministic, "
                f"least CPU time of this machine")


def clock_file() -> Path:
    """Where the machine's calibration is kept."""
    given = os.environ.get("TEACHER_CLOCK_FILE")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "teacher" / "clock.json"


def calibrate(*, repeats: int = 5, tiles: int = _TILES) -> Calibration:
    """Measure this machine's scale now (about a second on a 2-vCPU machine)."""
    import cv2

    from stereo.database import Database
    from stereo.matching import match_pair

    cv2.setNumThreads(1)
    db = Database.open(None, limit=tiles)
    cpu, work = [], []
    for tid in db.ids():
        v = db.views(tid)
        for text in _CANDIDATES:
            channels = [tuple(float(x) for x in ch.split("-")) for ch in text.split("/")]
            best = math.inf
            result = None
            for _ in range(repeats + 1):  # the first run warms caches and is not counted
                t = time.thread_time()
                result = match_pair(v.left, v.right, channels=channels, search=v.search,
                                    roi=v.tile.roi)
                best = min(best, time.thread_time() - t) if result is not None else best
            cpu.append(best)
            work.append(result.work)
    scale = sum(cpu) / sum(work)
    spread = max(abs(c / (w * scale) - 1.0) for c, w in zip(cpu, work))
    return Calibration(scale=scale, host=platform.node(), model=MODEL,
                       measured=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                       repeats=repeats, samples=len(cpu), spread=spread)


def machine_calibration(*, measure: bool = True) -> Calibration:
    """This machine's calibration: pinned by the environment, read from the file, or measured.

    A missing file, a file of another host, work model or matcher code, or one
    that cannot be read is measured again (if ``measure``) and written back.
    """
    pinned = os.environ.get("TEACHER_WORK_SCALE")
    if pinned:
        try:
            scale = float(pinned)
        except ValueError:
            scale = math.nan
        if not (math.isfinite(scale) and scale > 0):
            from stereo.errors import StereoInputError

            raise StereoInputError(f"TEACHER_WORK_SCALE={pinned!r}: give a positive number")
        return Calibration(scale=scale, host=platform.node(), model=MODEL, measured="",
                           repeats=0, samples=0, spread=math.nan, source="environment")
    path = clock_file()
    try:
        data = json.loads(path.read_text())
        cal = Calibration(**{**data, "source": "file"})
        if cal.host == platform.node() and cal.model == MODEL and cal.scale > 0:
            return cal
    except (OSError, ValueError, TypeError):
        pass
    if not measure:
        raise LookupError(f"no calibration in {path}")
    cal = calibrate()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(asdict(cal), indent=1) + "\n")
        os.replace(tmp, path)  # atomic: concurrent first runs agree on one file
        cal = Calibration(**{**json.loads(path.read_text()), "source": "file"})
    except OSError:
        pass  # a read-only home still gets a clock, measured per process
    return cal
