"""Same seed, same width, same clock: the same run, whatever the process.

Five seeded runs of `teacher tune --time work` in fresh processes, each with
its own PYTHONHASHSEED, three on two worker processes and two in-process at
width 2, must record the same tests, the same firings (rule, activating facts,
bindings, note) and select the same candidate.  The budget is small, but the
seed is one where the domain rules take part, including the one that reads
each channel's time (which channel is slowest): under --time work that time
is the channel's work, not wall seconds.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# rules/prune.py and rules/model_proposals.py left out: with their turns the channel-time
# rule below gets no turn in 80 tests on seeds 0-19 (0-6 with the model rule).
# tests/rules/test_prune.py and tests/rules/test_model_proposals.py cover those rules, and
# the analytic fresh-process test in tests/engine/run/test_tuning.py runs every built-in file.
ARGS = ["tune", "--budget", "80", "--seed", "0", "--time", "work", "--quiet",
        "--rules-off", "prune", "--rules-off", "model_proposals"]
WIDTHS = [["--workers", "2"], ["--workers", "0", "--width", "2"], ["--workers", "2"],
          ["--workers", "0", "--width", "2"], ["--workers", "2"]]


def _record(db: Path):
    conn = sqlite3.connect(db)
    try:
        results = conn.execute("SELECT seq, cid, image, quality, seconds, components, "
                               "diagnostics, failure FROM results ORDER BY seq").fetchall()
        firings = conn.execute("SELECT fire, tests, rule, cids, facts, bindings, note "
                               "FROM firings ORDER BY fire").fetchall()
        selected = conn.execute("SELECT c.text FROM runs r JOIN candidates c "
                                "ON c.run = r.run AND c.cid = r.selected").fetchall()
        return results, firings, selected
    finally:
        conn.close()


def test_five_fresh_processes_give_one_run(tmp_path):
    procs = []
    for i, width in enumerate(WIDTHS):
        db = tmp_path / f"run{i}.db"
        env = {**os.environ, "PYTHONHASHSEED": str(1 + 11 * i), "PYTHONPATH": str(REPO)}
        procs.append((db, subprocess.Popen(
            [sys.executable, "-m", "engine.cli", *ARGS, *width, "--store", str(db)],
            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    outputs = []
    for db, p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        outputs.append((out.strip(), _record(db)))
    first_out, (results, firings, selected) = outputs[0]
    assert len(results) == 80 and selected
    rules = [f[2] for f in firings if f[6]]
    # The domain rules took part, including the one that reads channel times.
    assert "domain_blur_slow_channel" in rules, sorted(set(rules))
    for out, rec in outputs[1:]:
        assert out == first_out
        assert rec[0] == results
        assert rec[2] == selected
        assert rec[1] == firings
    # Nothing a rule can read holds wall or CPU seconds under --time work.
    for r in results:
        assert '"wall"' not in r[6] and '"cpu"' not in r[6]
