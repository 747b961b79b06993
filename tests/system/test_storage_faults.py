"""Storage faults during and after a run, each through the real command line.

Every fault ends with exactly one line on standard error that says what
happened and what to do, no traceback, and a store that `teacher tune
--resume` brings to the answer of a run that was never disturbed: a full disk
(a small tmpfs where this platform lets a test mount one, else SQLite's own
page limit), a store deleted or replaced mid-run, a second writer through a
symbolic link, a killed store whose write-ahead log was deleted, and random
bytes in a finished store.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.system.support import outcome, results_count

REPO = Path(__file__).resolve().parents[2]
ARGS = ["tune", "--budget", "90", "--tiles", "3", "--time", "work", "--seed", "7",
        "--workers", "0", "--quiet"]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONWARNINGS": "ignore"}


def _cmd(*args) -> list[str]:
    return [sys.executable, "-m", "engine.cli", *args]


def _teacher(*args, env=None, check=False):
    return subprocess.run(_cmd(*args), cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**ENV, **(env or {})}, check=check)


def _one_line(res, status: int, *words: str) -> str:
    err = res.stderr.strip()
    assert res.returncode == status, (res.returncode, err)
    assert "Traceback" not in err + res.stdout
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _start(store: Path, *extra, env=None) -> subprocess.Popen:
    return subprocess.Popen(_cmd(*ARGS, "--store", str(store), *extra), cwd=REPO,
                            env={**ENV, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_results(store: Path, n: int, proc: subprocess.Popen) -> None:
    end = time.monotonic() + 120
    while results_count(store) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end
        time.sleep(0.01)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.db"
    _teacher(*ARGS, "--store", str(path), check=True)
    return outcome(path)


def _resumes_to_reference(store: Path, reference, *names: str):
    res = _teacher("tune", "--resume", "--quiet", "--store", str(store))
    assert res.returncode == 0, res.stderr
    got = outcome(store)
    assert got == reference
    assert not list(store.parent.glob("*.lock"))
    for name in names:
        assert name not in {p.name for p in store.parent.iterdir()}


def _can_mount_tmpfs() -> bool:
    if sys.platform != "linux" or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-rm", "sh", "-c",
                            "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d"],
                           capture_output=True)
    return probe.returncode == 0


FULL_DISK = r"""
set -e
mount -t tmpfs -o size=320k tmpfs "$DIR"
set +e
"$PY" -m engine.cli {args} --store "$DIR/full.db" 2> "$OUT/run.err"
echo $? > "$OUT/run.rc"
"$PY" -m engine.cli runs --json --store "$DIR/full.db" > "$OUT/runs.json" 2> "$OUT/runs.err"
echo $? > "$OUT/runs.rc"
mount -o remount,size=64m "$DIR"
"$PY" -m engine.cli tune --resume --quiet --store "$DIR/full.db" 2> "$OUT/resume.err"
echo $? > "$OUT/resume.rc"
cp "$DIR"/full.db* "$OUT/"
"""


def _full_disk_in_tmpfs(tmp_path: Path) -> Path:
    mnt, out = tmp_path / "mnt", tmp_path / "out"
    mnt.mkdir()
    out.mkdir()
    script = FULL_DISK.replace("{args}", " ".join(ARGS))
    subprocess.run(["unshare", "-rm", "sh", "-c", script], cwd=REPO, timeout=600, check=True,
                   env={**ENV, "DIR": str(mnt), "OUT": str(out), "PY": sys.executable})
    return out


def test_full_disk_stops_with_one_line_and_resumes(reference, tmp_path):
    if _can_mount_tmpfs():
        # A real full file system: a 320 kB tmpfs in a private mount namespace.
        out = _full_disk_in_tmpfs(tmp_path)
        err = (out / "run.err").read_text().strip()
        assert (out / "run.rc").read_text().strip() == "1", err
        assert "Traceback" not in err and len(err.splitlines()) == 1, err
        assert "disk is full" in err and "--resume 1" in err
        # With the disk still full, the store is intact (its latest data in the WAL).
        assert (out / "runs.rc").read_text().strip() == "0", (out / "runs.err").read_text()
        assert '"status": "running"' in (out / "runs.json").read_text()
        assert (out / "resume.rc").read_text().strip() == "0", (out / "resume.err").read_text()
        assert outcome(out / "full.db") == reference
    else:
        # No mount here: SQLite's page limit stands in for the disk.
        store = tmp_path / "full.db"
        res = _teacher(*ARGS, "--store", str(store), env={"TEACHER_STORE_MAX_PAGES": "60"})
        _one_line(res, 1, str(store), "disk is full", "committed result", "--resume 1")
        runs = _teacher("runs", "--json", "--store", str(store))
        assert runs.returncode == 0 and '"status": "running"' in runs.stdout, runs.stderr
        _resumes_to_reference(store, reference)


def test_store_deleted_mid_run_is_saved_back(reference, tmp_path):
    store = tmp_path / "gone.db"
    proc = _start(store)
    _wait_for_results(store, 10, proc)
    # `rm gone.db` leaves gone.db-wal, the old file's log, which must not be
    # replayed into the file saved back at the path.
    os.unlink(store)
    out, err = proc.communicate(timeout=300)
    res = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    _one_line(res, 1, "deleted", "saved in", str(store), "--resume 1")
    _resumes_to_reference(store, reference)


def test_store_replaced_mid_run_is_saved_beside_it(reference, tmp_path):
    store = tmp_path / "swapped.db"
    proc = _start(store)
    _wait_for_results(store, 10, proc)
    os.rename(store, tmp_path / "elsewhere.db")
    store.write_text("another file\n")
    out, err = proc.communicate(timeout=300)
    line = _one_line(subprocess.CompletedProcess(proc.args, proc.returncode, out, err), 1,
                     "replaced", "saved in")
    assert store.read_text() == "another file\n"  # the new file is left alone
    saved = Path(line.split("saved in ")[1].split(";")[0])
    assert saved.parent == tmp_path
    _resumes_to_reference(saved, reference)


def test_second_writer_through_a_symlink_is_refused(reference, tmp_path):
    store = tmp_path / "one.db"
    link = tmp_path / "link.db"
    link.symlink_to(store.name)
    proc = _start(store)
    _wait_for_results(store, 5, proc)
    # The first run is held still while the second tries, so that it cannot finish its
    # 90 tests before the second has started (a fast matcher on a quiet machine did).
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        second = _teacher(*ARGS, "--store", str(link))
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    _one_line(second, 1, "locked by a live run", f"pid {proc.pid}")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert outcome(store) == reference
    assert not list(tmp_path.glob("*.lock"))


def test_two_resumes_through_two_names_record_each_firing_once(reference, tmp_path):
    store = tmp_path / "killed.db"
    link = tmp_path / "alias.db"
    link.symlink_to(store.name)
    killed = _teacher(*ARGS, "--store", str(store), env={"TEACHER_KILL_AT_FIRING": "200"})
    assert killed.returncode == -signal.SIGKILL
    procs = [subprocess.Popen(_cmd("tune", "--resume", "--quiet", "--store", str(p)), cwd=REPO,
                              env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for p in (store, link)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 1], outs
    refused = next(err for p, (_, err) in zip(procs, outs) if p.returncode == 1)
    assert "locked by a live run" in refused and "Traceback" not in refused
    assert outcome(store) == reference
    conn = sqlite3.connect(store)
    dup = conn.execute("SELECT COUNT(*) FROM (SELECT run, fire FROM firings "
                       "GROUP BY run, fire HAVING COUNT(*) > 1)").fetchone()[0]
    conn.close()
    assert dup == 0


def test_killed_store_without_its_wal_says_so(tmp_path):
    store = tmp_path / "nowal.db"
    killed = _teacher(*ARGS, "--store", str(store), env={"TEACHER_KILL_AT_FIRING": "40"})
    assert killed.returncode == -signal.SIGKILL
    os.unlink(f"{store}-wal")
    Path(f"{store}-shm").unlink(missing_ok=True)
    for args in (["runs"], ["tune", "--resume"]):
        _one_line(_teacher(*args, "--store", str(store)), 1, str(store), "nowal.db-wal")


def test_random_bytes_in_a_finished_store_are_one_line_everywhere(reference, tmp_path):
    store = tmp_path / "bytes.db"
    _teacher(*ARGS, "--store", str(store), check=True)
    data = bytearray(store.read_bytes())
    rng = random.Random(3)
    for _ in range(300):
        data[rng.randrange(4096, len(data))] = rng.randrange(256)
    store.write_bytes(bytes(data))
    for args in (["runs"], ["show"], ["why", "C1"], ["tune", "--resume"]):
        _one_line(_teacher(*args, "--store", str(store)), 1, str(store), "damaged", "backup")
