"""A digest of what seeded runs fire, to show a restructuring changes no behaviour.

Runs ``teacher tune`` in this process on the built-in database for a few
seeds (deterministic clock, no worker processes) and prints, per seed and
for all seeds together, a sha256 of the firing sequence read back from the
store: every firing's rule name and activating facts, in firing order, plus
every test result (candidate, image, quality).  Two commits whose digests
agree fired the same rules on the same facts and measured the same numbers.
A third hash covers what else a run writes to the store (its candidates, stages,
events, the firings' tests/cids/episode/bindings/notes, and the runs' selected
candidate): equal ``store`` hashes mean the same record of the run.

``--ignore Fact.field`` leaves a field out of the activating facts before
hashing: a restructuring that adds a field to a fact (say, the diagnostics a
Result carries) can still show that every firing and every other field agrees.
``--skip-events KIND,...`` leaves events of new kinds out of the store hash (and
the events' numbers, which new kinds shift): a commit that adds events can show
that everything else it writes is the same.

    PYTHONPATH=$PWD /work/venv/bin/python bench/firing_digest.py
    PYTHONPATH=$PWD /work/venv/bin/python bench/firing_digest.py --seeds 0,1,2 --budget 120

Every clock reading (time.perf_counter, time.process_time) is replaced by a
counter while a run goes (see _TickClock), so the digest does not depend on
the machine's load.  The work clock's scale is pinned (TEACHER_WORK_SCALE=1,
unless set), so the digest does not depend on this machine's calibration file
either: a recalibration (another machine, a changed matcher) used to change it.
It imports only ``engine.cli.main`` (the console script's entry point), so the
same file measures the code before and after files move.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import re
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("TEACHER_WORK_SCALE", "1")

from engine.cli import main as teacher  # noqa: E402


class _TickClock:
    """A clock that advances 100 us per reading: the stand-in for perf_counter/process_time.

    One domain rule picks a candidate's slowest channel by measured seconds, so on a
    loaded machine the same seed can fire differently from run to run.  With every
    clock reading replaced by this counter, a run's decisions depend only on its code.
    """

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        self.now += 1e-4
        return self.now


# Measured clocks inside diagnostics (CPU and wall seconds) differ from run to run
# even with --time work; they are masked so the digest compares decisions.
_CLOCKS = re.compile(r"('(?:cpu|wall|ch\d+\.seconds)': )[-+0-9.e]+")


def _masked(facts: str) -> str:
    return _CLOCKS.sub(r"\1~", facts)


def _without(facts: str, ignore: frozenset[tuple[str, str]]) -> str:
    """The stored facts JSON with the ``ignore``d (fact, field) pairs left out."""
    if not ignore:
        return facts
    out = []
    for f in json.loads(facts):
        out.append({k: v for k, v in f.items() if (f.get("fact"), k) not in ignore})
    return json.dumps(out)


_RECORDS = (
    "SELECT cid, text, channels, origin, parent, episode, created_seq FROM candidates "
    "ORDER BY run, cid",
    "SELECT idx, name, guidance, tests, n, started_at FROM stages ORDER BY run, idx",
    "SELECT seq, fire, tests, rule, kind, cid, stage, reason FROM events ORDER BY run, seq",
    "SELECT fire, tests, cids, episode, bindings, note FROM firings ORDER BY run, fire",
    "SELECT seq, cid, image, stage, failure FROM results ORDER BY run, seq",
    "SELECT seq, cid, image, stage, reason FROM cancelled ORDER BY run, seq",
    "SELECT status, selected FROM runs ORDER BY run",
)


def run_digest(seed: int, budget: int, extra: list[str],
               ignore: frozenset[tuple[str, str]] = frozenset(),
               skip_events: tuple[str, ...] = ()) -> tuple[str, str, int, str]:
    """(firings sha256, results sha256, number of firings, store sha256) of one seeded run."""
    with tempfile.TemporaryDirectory() as tmp:
        store = str(Path(tmp) / "digest.db")
        argv = ["tune", "--budget", str(budget), "--time", "work", "--workers", "0",
                "--seed", str(seed), "--store", store, "--quiet", *extra]
        clock = _TickClock()
        saved = time.perf_counter, time.process_time
        time.perf_counter = time.process_time = clock
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                status = teacher(argv)
        finally:
            time.perf_counter, time.process_time = saved
        if status != 0:
            raise SystemExit(f"teacher {' '.join(argv)} exited {status}")
        con = sqlite3.connect(store)
        fir = con.execute("SELECT rule, facts FROM firings ORDER BY run, fire").fetchall()
        res = con.execute("SELECT cid, image, quality FROM results ORDER BY run, seq").fetchall()
        h_store = hashlib.sha256()
        for query in _RECORDS:
            args: tuple = ()
            if skip_events and " FROM events " in query:
                query = ("SELECT fire, tests, rule, kind, cid, stage, reason FROM events WHERE "
                         f"kind NOT IN ({','.join('?' * len(skip_events))}) ORDER BY run, seq")
                args = skip_events
            for row in con.execute(query, args):
                h_store.update(_masked(repr(row)).encode() + b"\n")
            h_store.update(b"--\n")
        con.close()
    h_fire = hashlib.sha256("\n".join(f"{r}\t{_masked(_without(f, ignore))}"
                                       for r, f in fir).encode()).hexdigest()
    h_res = hashlib.sha256("\n".join(f"{c}\t{i}\t{q!r}" for c, i, q in res).encode()).hexdigest()
    return h_fire, h_res, len(fir), h_store.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--budget", type=int, default=120)
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each seed this many times and say whether the runs agree")
    ap.add_argument("--ignore", action="append", default=[], metavar="FACT.FIELD",
                    help="leave this field of the activating facts out of the firings hash")
    ap.add_argument("--skip-events", default="", metavar="KIND,...",
                    help="leave events of these kinds (and event numbers) out of the store hash")
    ap.add_argument("extra", nargs="*", help="more `teacher tune` options (after --)")
    a = ap.parse_args()
    ignore = frozenset(tuple(x.split(".", 1)) for x in a.ignore)
    total = hashlib.sha256()
    for s in (int(x) for x in a.seeds.split(",")):
        skip = tuple(k for k in a.skip_events.split(",") if k)
        runs = [run_digest(s, a.budget, a.extra, ignore, skip) for _ in range(a.repeat)]
        hf, hr, n, hs = runs[0]
        total.update(f"{hf}{hr}".encode())
        same = "" if a.repeat == 1 else ("  (repeats agree)" if len(set(runs)) == 1
                                         else f"  (UNSTABLE: {len(set(runs))} outcomes)")
        print(f"seed {s}: {n} firings  firings {hf[:16]}  results {hr[:16]}  "
              f"store {hs[:16]}{same}")
    print(f"all: {total.hexdigest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
