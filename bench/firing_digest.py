"""A digest of what seeded runs fire, to show a restructuring changes no behaviour.

Runs ``teacher tune`` in this process on the built-in database for a few
seeds (deterministic clock, no worker processes) and prints, per seed and
for all seeds together, a sha256 of the firing sequence read back from the
store: every firing's rule name and activating facts, in firing order, plus
every test result (candidate, image, quality).  Two commits whose digests
agree fired the same rules on the same facts and measured the same numbers.

    PYTHONPATH=$PWD /work/venv/bin/python bench/firing_digest.py
    PYTHONPATH=$PWD /work/venv/bin/python bench/firing_digest.py --seeds 0,1,2 --budget 120

It imports only ``engine.cli.main`` (the console script's entry point), so the
same file measures the code before and after files move.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import sqlite3
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from engine.cli import main as teacher  # noqa: E402


def run_digest(seed: int, budget: int, extra: list[str]) -> tuple[str, str, int]:
    """(firings sha256, results sha256, number of firings) of one seeded run."""
    with tempfile.TemporaryDirectory() as tmp:
        store = str(Path(tmp) / "digest.db")
        argv = ["tune", "--budget", str(budget), "--time", "work", "--workers", "0",
                "--seed", str(seed), "--store", store, "--quiet", *extra]
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            status = teacher(argv)
        if status != 0:
            raise SystemExit(f"teacher {' '.join(argv)} exited {status}")
        con = sqlite3.connect(store)
        fir = con.execute("SELECT rule, facts FROM firings ORDER BY run, fire").fetchall()
        res = con.execute("SELECT cid, image, quality FROM results ORDER BY run, seq").fetchall()
        con.close()
    h_fire = hashlib.sha256("\n".join(f"{r}\t{f}" for r, f in fir).encode()).hexdigest()
    h_res = hashlib.sha256("\n".join(f"{c}\t{i}\t{q!r}" for c, i, q in res).encode()).hexdigest()
    return h_fire, h_res, len(fir)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--budget", type=int, default=120)
    ap.add_argument("extra", nargs="*", help="more `teacher tune` options (after --)")
    a = ap.parse_args()
    total = hashlib.sha256()
    for s in (int(x) for x in a.seeds.split(",")):
        hf, hr, n = run_digest(s, a.budget, a.extra)
        total.update(f"{hf}{hr}".encode())
        print(f"seed {s}: {n} firings  firings {hf[:16]}  results {hr[:16]}")
    print(f"all: {total.hexdigest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
