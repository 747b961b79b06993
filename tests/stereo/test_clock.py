"""The default clock: a deterministic work count in seconds of this machine, calibrated once."""

from __future__ import annotations

import json
import statistics

import pytest

from engine.algorithms.stereo import StereoEvaluator
from stereo import Database, Objective
from stereo.clock import MODEL, calibrate, machine_calibration
from stereo.errors import StereoInputError


def test_default_clock_repeats_exactly_over_five_calls():
    """Issue 14's 'five evaluations agree within 2%', exactly: relative sd is 0."""
    db = Database.open(None, limit=3)
    ev = StereoEvaluator(db)  # the default objective, time = "work"
    p = ev.space.parse("seed5")
    scores = [statistics.fmean(ev.evaluate(p, t).quality for t in ev.images())
              for _ in range(5)]
    assert ev.objective.time == "work"
    assert len(set(scores)) == 1 and scores[0] > 0


def test_calibration_is_measured_once_and_kept(tmp_path, monkeypatch):
    monkeypatch.delenv("TEACHER_WORK_SCALE", raising=False)
    path = tmp_path / "clock.json"
    monkeypatch.setenv("TEACHER_CLOCK_FILE", str(path))
    first = machine_calibration()
    assert first.source == "file" and first.scale > 0 and path.exists()
    stored = json.loads(path.read_text())
    assert stored["scale"] == first.scale and stored["model"] == MODEL
    again = machine_calibration()  # read back, not measured again
    assert again.scale == first.scale and again.measured == first.measured
    # Another work model's calibration is measured again, and so is one of other
    # matcher code (same weights, a digest of other edgels.py/matching.py).
    path.write_text(json.dumps({**stored, "model": "old", "scale": 123.0}))
    assert machine_calibration().scale != 123.0
    weights = MODEL.split("/")[0]
    path.write_text(json.dumps({**stored, "model": f"{weights}/0123456789ab", "scale": 123.0}))
    assert machine_calibration().scale != 123.0


def test_calibration_follows_cpu_time_of_the_workload():
    cal = calibrate(repeats=1, tiles=1)
    assert cal.samples == 4 and cal.scale > 0
    # The nominal weights were fitted on a machine like this one: within a factor 10.
    assert 0.1 < cal.scale < 10


def test_the_environment_pins_the_scale(monkeypatch):
    monkeypatch.setenv("TEACHER_WORK_SCALE", "0.5")
    cal = machine_calibration()
    assert cal.scale == 0.5 and cal.source == "environment"
    assert "pinned" in cal.describe()
    monkeypatch.setenv("TEACHER_WORK_SCALE", "fast")
    with pytest.raises(StereoInputError, match="TEACHER_WORK_SCALE"):
        machine_calibration()


def test_objective_says_which_clock_it_is():
    assert Objective().clock().startswith("work: deterministic")
    assert "x 2.5 s" in Objective(scale=2.5).clock()
    assert Objective(time="cpu").clock().startswith("cpu")
    assert Objective(time="wall").charge(cpu=1.0, wall=2.0, work=3.0) == 2.0
    assert Objective(scale=2.0).charge(cpu=1.0, wall=2.0, work=3.0) == 6.0
    with pytest.raises(StereoInputError, match="scale"):
        Objective(scale=0.0)


def test_a_run_stores_its_scale_and_a_stored_scale_wins(tmp_path, monkeypatch):
    import argparse

    from engine.cli import main
    from engine.cli.options import objective_from_args
    from knowledge_base.store import Store

    monkeypatch.setenv("TEACHER_WORK_SCALE", "0.7")
    db = tmp_path / "runs.db"
    assert main(["tune", "--budget", "60", "--workers", "0", "--tiles", "2", "--quiet",
                 "--store", str(db)]) == 0
    store = Store.open(db)
    run = store.runs()[-1]
    assert run.config["evaluator"]["time"] == "work"
    assert run.config["evaluator"]["work_scale"] == 0.7
    for r in store.results(run.run):
        assert r.components["time"] > 0
    store.close()
    # Resuming rebuilds the objective from the run's options: the stored scale,
    # not this machine's (here: the environment's) current one.
    monkeypatch.setenv("TEACHER_WORK_SCALE", "3.0")
    ns = argparse.Namespace(**run.config["evaluator"])
    assert objective_from_args(ns).scale == 0.7
