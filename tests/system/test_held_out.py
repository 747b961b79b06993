"""Held-out validation: a stored run's candidates scored on another database (--db OTHER)."""

from __future__ import annotations

import json

import pytest

from engine.cli import main as teacher
from knowledge_base.store import Store
from stereo import Database
from tests.stereo.test_database import write_scene
from tests.system.support import refused


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("held-out")
    store = str(d / "run.db")
    assert teacher(["tune", "--budget", "60", "--tiles", "3", "--time", "work", "--workers", "0",
                    "--seed", "2", "--store", store, "--quiet"]) == 0
    other = d / "other"
    write_scene(other / "plane")
    small = d / "small"
    write_scene(small / "tiny", shape=(40, 60))
    with Store.open(store, create=False) as s:
        rec = s.latest_run()
        cids = [c.cid for c in s.candidates(rec.run)]
    return store, str(other), str(small), rec.selected, cids


def test_evaluate_the_selected_candidate_on_another_database(run, capsys):
    store, other, _, selected, _ = run
    capsys.readouterr()
    assert teacher(["evaluate", f"C{selected}", "--store", store, "--db", other, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [t["tile"] for t in out["tiles"]] == Database.open(other).ids()


def test_compare_and_picture_on_another_database(run, capsys, tmp_path):
    store, other, _, selected, cids = run
    a = next(c for c in cids if c != selected)
    capsys.readouterr()
    assert teacher(["compare", f"C{selected}", f"C{a}", "--store", store, "--db", other,
                    "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"] == len(Database.open(other).ids())
    assert teacher(["picture", f"C{selected}", "--store", store, "--db", other,
                    "--out", str(tmp_path)]) == 0
    assert all(p.endswith(".png") for p in capsys.readouterr().out.split())


def test_unknown_run_and_unknown_candidate(run, capsys):
    store, other, _, _, _ = run
    refused(capsys, ["evaluate", "C1", "--store", store, "--run", "99", "--db", other], "run 99")
    refused(capsys, ["evaluate", "C999", "--store", store, "--db", other], "C999")


def test_a_database_with_no_tiles(run, capsys):
    store, _, small, selected, _ = run
    refused(capsys, ["evaluate", f"C{selected}", "--store", store, "--db", small], "no tile")


def test_a_candidate_that_does_not_fit_the_algorithm(run, capsys):
    store, other, _, _, _ = run
    # an SGBM-shaped candidate (eight numbers) for the run's edgel matcher
    refused(capsys, ["evaluate", "5-1-64-8-32-1-10-100", "--store", store, "--db", other],
           "channel 1")
