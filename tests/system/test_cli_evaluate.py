"""`teacher evaluate`, `teacher db` and the shared options, through the real command line."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine.cli.options import (
    add_database_arguments,
    add_objective_arguments,
    evaluator_from_args,
    objective_from_args,
    parse_duration,
    parse_rate,
)
from knowledge_base.errors import UsageError

ROOT = Path(__file__).resolve().parents[2]
VENUS = ROOT.parent / "shared" / "data" / "middlebury" / "venus"


def teacher(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "engine.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)


def test_evaluate_prints_a_table_per_tile_and_the_objective():
    out = teacher("evaluate", "seed5", "--tiles", "3")
    assert out.returncode == 0, out.stderr
    assert "motorcycle@64,0" in out.stdout
    for column in ("edgels", "matches", "density", "error", "accuracy", "time", "q"):
        assert column in out.stdout
    assert "objective O(P) =" in out.stdout


def test_evaluate_json_has_the_objective_and_every_tile():
    out = teacher("evaluate", "2.4-2.0-5.0/1.0-2.0-5.0", "--tiles", "2", "--json",
                  "--time", "work", "--t0", "30ms", "--q", "0.2/ms", "--emax", "3")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["candidate"] == "2.4-2.0-5.0/1.0-2.0-5.0"
    assert doc["objective_params"] == {"t0": 0.03, "q": 200.0, "e_max": 3.0, "time": "work",
                                       "work_scale": 1.0, "probes": 0}
    assert doc["clock"].startswith("work: deterministic")
    assert len(doc["tiles"]) == 2
    tile = doc["tiles"][0]
    assert {"tile", "edgels", "matched", "density", "error", "accuracy", "time", "q"} <= set(tile)
    assert doc["objective"] == pytest.approx(sum(t["q"] for t in doc["tiles"]) / 2)
    assert len(tile["channels"]) == 2


@pytest.mark.skipif(not VENUS.is_dir(), reason="shared Middlebury data absent")
def test_evaluate_on_a_shared_scene():
    out = teacher("evaluate", "seed5", "--db", str(VENUS), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert [t["tile"] for t in doc["tiles"]][:2] == ["venus@32,0", "venus@160,0"]
    assert 0 < doc["objective"] < 0.3


def test_db_summarises_a_database():
    out = teacher("db", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["tiles"] == 15 and doc["scenes"][0]["scene"] == "motorcycle"
    assert doc["scenes"][0]["search"] == 64
    table = teacher("db")
    assert "motorcycle" in table.stdout and "741x500" in table.stdout


@pytest.mark.parametrize("args, says", [
    (("evaluate", "seed9"), "seed9"),
    (("evaluate", "2.4-6.0-5.0"), "low"),
    (("evaluate", "seed1", "--db", "/nonexistent/scenes"), "no such folder"),
    (("evaluate", "seed1", "--emax=0"), "e_max"),
    (("evaluate", "seed1", "--t0=-5ms"), ">= 0"),
    (("evaluate", "seed1", "--q=0"), "q"),
    (("evaluate", "seed1", "--t0=soon"), "duration"),
    (("db", "/nonexistent/scenes"), "no such folder"),
])
def test_usage_errors_are_one_line_with_status_2(args, says):
    out = teacher(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0]


@pytest.mark.parametrize("text, seconds", [
    ("30ms", 0.03), ("2s", 2.0), ("1.5min", 90.0), ("500us", 5e-4), ("0.25", 0.25), ("1h", 3600),
])
def test_parse_duration(text, seconds):
    assert parse_duration(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", ["", "fast", "-1s", "3 parsecs", "1e999s"])
def test_parse_duration_rejects(text):
    with pytest.raises(UsageError):
        parse_duration(text)


def test_parse_rate():
    assert parse_rate("300") == 300.0
    assert parse_rate("0.3/ms") == pytest.approx(300.0)
    with pytest.raises(UsageError):
        parse_rate("0")


def test_options_build_the_evaluator_a_tuner_would_use():
    parser = argparse.ArgumentParser()
    add_database_arguments(parser)
    add_objective_arguments(parser)
    args = parser.parse_args(["--tiles", "2", "--t0", "2s", "--q", "3", "--emax", "2.5",
                              "--time", "wall", "--probes", "10"])
    obj = objective_from_args(args)
    assert (obj.t0, obj.q, obj.e_max, obj.time, obj.probes) == (2.0, 3.0, 2.5, "wall", 10)
    ev = evaluator_from_args(args)
    assert len(ev.images()) == 2
    m = ev.evaluate(ev.space.parse("seed1"), ev.images()[0])
    assert m.failure is None and m.diagnostics["scored"] == 10
