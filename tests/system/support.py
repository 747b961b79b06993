"""What several system tests need: a run's outcome, its result count, a one-line refusal."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from engine.cli import main
from knowledge_base.store import Store


def outcome(path: Path):
    """(status, selected candidate, results, firings) of the store's latest run."""
    with Store.open(path, create=False) as store:
        run = store.latest_run()
        results = [(r.seq, r.cid, r.image, round(r.quality, 12), r.failure)
                   for r in store.results(run.run)]
        selected = store.candidate(run.run, run.selected).text if run.selected else None
        firings = [(f.fire, f.rule) for f in store.firings(run.run)]
        return run.status, selected, results, firings


def results_count(path: Path) -> int:
    """How many results the store holds, read-only and never blocking (0 if unreadable)."""
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1)
        try:
            return conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def refused(capsys, argv, *words) -> str:
    """Run ``teacher argv`` in this process; it must exit 2 with one line naming ``words``."""
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse refuses before the command runs
        status = exc.code
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert err and "\n" not in err and "Traceback" not in err
    for w in words:
        assert w in err, err
    return err
