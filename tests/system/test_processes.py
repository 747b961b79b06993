"""Processes end with their driver; signals end a run as interrupted, resumable.

- SIGKILL of the driver: no worker process (pool worker, forkserver, resource
  tracker) is left alive 10 s later, and a pipe reader sees its end.
- SIGTERM of `teacher tune | cat`: the run is marked interrupted with one line
  saying how to resume, the pipeline ends, and the run resumes.
- SIGHUP marks the run interrupted too.
- Ctrl-C (SIGINT to the process group, workers included) of `teacher tune | cat` with a
  process pool: one line, the run interrupted, no process left; the CLI's handler
  records SIGINT as it does SIGTERM and SIGHUP, so a swallowed KeyboardInterrupt still
  ends the run.
- Worker counts beyond what the machine can run are capped with one line.
- With workers, the summary's engine time is the driver's own, never negative.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from engine.report.summary import run_report
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import capped_workers, process_runner, worker_cap
from tests.system.support import results_count

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONWARNINGS": "ignore"}
TUNE = [sys.executable, "-m", "engine.cli", "tune", "--budget", "150", "--tiles", "3",
        "--time", "work", "--seed", "3", "--workers", "2", "--plain"]


def _status(store: Path) -> str:
    conn = sqlite3.connect(store)
    try:
        return conn.execute("SELECT status FROM runs ORDER BY run DESC").fetchone()[0]
    finally:
        conn.close()


def _alive_in_group(pgid: int) -> list[str]:
    """Processes of group ``pgid`` that are not zombies: (pid, command)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, group = fields[0], int(fields[2])
        if group == pgid and state not in ("Z", "X"):
            out.append(f"{entry} {cmd[:100]}")
    return out


def _driver_pid(shell: int) -> int:
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == shell and b"engine.cli" in cmd:
                return int(entry)
    raise AssertionError("no driver process under the shell")


def _pipeline(store: Path) -> subprocess.Popen:
    """`teacher tune ... | cat` in its own process group, started when 20 results are in."""
    cmd = " ".join(TUNE) + f" --store {store} | cat"
    proc = subprocess.Popen(["sh", "-c", cmd], cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, text=True)
    end = time.monotonic() + 120
    while results_count(store) < 20:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end
        time.sleep(0.02)
    return proc


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_sigkill_of_the_driver_leaves_no_worker_alive(tmp_path):
    store = tmp_path / "killed.db"
    proc = _pipeline(store)
    assert len(_alive_in_group(proc.pid)) >= 5  # sh, driver, cat, forkserver, workers
    os.kill(_driver_pid(proc.pid), signal.SIGKILL)
    proc.communicate(timeout=10)  # the pipe reader sees its end
    end = time.monotonic() + 10
    while _alive_in_group(proc.pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert _alive_in_group(proc.pid) == []
    assert _status(store) == "running"  # resumable


def _ends_interrupted(proc: subprocess.Popen, store: Path, signame: str) -> None:
    """The pipeline ends with one line naming ``signame`` and how to resume, no traceback,
    the run marked interrupted, and no process of its group left 10 s later."""
    _, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.splitlines() if ln.startswith("teacher:")]
    assert lines and f"interrupted by {signame}" in lines[-1] and "--resume" in lines[-1], err
    assert "Traceback" not in err
    assert _status(store) == "interrupted"
    end = time.monotonic() + 10
    while _alive_in_group(proc.pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert _alive_in_group(proc.pid) == []


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_sigterm_of_a_piped_run_marks_it_interrupted_and_ends(tmp_path):
    store = tmp_path / "term.db"
    proc = _pipeline(store)
    driver = _driver_pid(proc.pid)
    os.kill(driver, signal.SIGTERM)
    _ends_interrupted(proc, store, "SIGTERM")
    kept = results_count(store)
    res = subprocess.run([sys.executable, "-m", "engine.cli", "tune", "--resume", "--quiet",
                          "--workers", "0", "--store", str(store)], cwd=REPO, env=ENV,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert _status(store) == "finished" and results_count(store) == 150 > kept


def test_sighup_marks_the_run_interrupted(tmp_path):
    store = tmp_path / "hup.db"
    # A budget far beyond the 10 results we wait for: the signal must reach a run still
    # testing. (At 150 tests an in-process run could finish first under load, and a
    # SIGHUP after main() restored the default handler ended it with no message.)
    args = [*TUNE[:-3], "--workers", "0", "--quiet", "--store", str(store)]
    args[args.index("--budget") + 1] = "5000"
    proc = subprocess.Popen(args, cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    while results_count(store) < 10:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGHUP, err
    assert err.strip().count("\n") == 0 and "interrupted by SIGHUP" in err
    assert _status(store) == "interrupted"


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_ctrl_c_of_a_pool_run_marks_it_interrupted_and_leaves_no_process(tmp_path):
    store = tmp_path / "int.db"
    proc = _pipeline(store)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
    _ends_interrupted(proc, store, "SIGINT")


def test_the_cli_records_sigint_like_the_termination_signals():
    # Python's own SIGINT handler raises KeyboardInterrupt and records nothing, so a run
    # whose code swallowed it would go on; ours records it for the run loop to raise again
    # (engine/run/tuning.py), and a second Ctrl-C ends the process at once.
    from engine.cli import _on_signals
    from knowledge_base.errors import PENDING_SIGNALS, Terminated

    previous = _on_signals()
    try:
        assert signal.SIGINT in previous
        with pytest.raises(Terminated) as got:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs at the next bytecode; never reached
        assert got.value.signum == signal.SIGINT and PENDING_SIGNALS == [signal.SIGINT]
        assert signal.getsignal(signal.SIGINT) is signal.SIG_DFL
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        PENDING_SIGNALS.clear()


def test_a_thousand_workers_are_capped_with_one_line(capsys):
    cap, why = worker_cap()
    assert 1 <= cap <= 8 * (os.cpu_count() or 1)
    assert capped_workers(1000) == cap
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--workers 1000" in err and f"using {cap}" in err
    assert why.split()[0] in err
    assert capped_workers(1) == 1 and capsys.readouterr().err == ""


def test_engine_share_with_workers_is_the_drivers_own(analytic, store):
    runner = process_runner(analytic, 2)
    out = Tuner(TuneConfig(budget=80, seed=1), analytic, store, runner=runner).run()
    rep = run_report(store, out.run)
    s = out.summary
    assert 0 < s["engine_seconds"] <= s["wall_seconds"]
    assert 0 < rep["engine_share"] <= 1
