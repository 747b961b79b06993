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


# The three commands that score stored candidates on another database, with what each
# needs besides the candidate (compare takes two, picture writes files).
COMMANDS = ["evaluate", "compare", "picture"]


def _argv(command, cand, store, db, tmp_path, *, selected):
    extra = {"compare": [f"C{selected}"], "picture": []}.get(command, [])
    tail = ["--out", str(tmp_path)] if command == "picture" else []
    return [command, cand, *extra, "--store", store, "--db", db, *tail]


@pytest.mark.parametrize("command", COMMANDS)
def test_unknown_run_and_unknown_candidate(run, capsys, tmp_path, command):
    store, other, _, selected, _ = run
    refused(capsys, [*_argv(command, "C1", store, other, tmp_path, selected=selected),
                    "--run", "99"], "run 99")
    refused(capsys, _argv(command, "C999", store, other, tmp_path, selected=selected), "C999")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_database_with_no_tiles(run, capsys, tmp_path, command):
    store, _, small, selected, _ = run
    refused(capsys, _argv(command, f"C{selected}", store, small, tmp_path, selected=selected),
            "no tile")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_candidate_that_does_not_fit_the_algorithm(run, capsys, tmp_path, command):
    store, other, _, selected, _ = run
    # an SGBM-shaped candidate (eight numbers) for the run's edgel matcher
    refused(capsys, _argv(command, "5-1-64-8-32-1-10-100", store, other, tmp_path,
                         selected=selected), "channel 1")


def test_a_database_for_an_algorithm_that_reads_none(tmp_path, capsys):
    """A user's algorithm tests its own images: --db is refused, not silently ignored."""
    from tests.engine.algorithms.test_algorithms import USER_ALGORITHM

    user = tmp_path / "toy_algorithm.py"
    user.write_text(USER_ALGORITHM)
    other = tmp_path / "other"
    write_scene(other / "plane")
    store = str(tmp_path / "u.db")
    refused(capsys, ["tune", "--evaluator", f"{user}:", "--db", str(other), "--budget", "60",
                    "--workers", "0", "--quiet", "--store", store], "--db", "its own images")
    assert teacher(["tune", "--evaluator", f"{user}:", "--budget", "60", "--workers", "0",
                    "--quiet", "--store", store]) == 0
    for argv in (["evaluate", "C1"], ["compare", "C1", "C2"], ["assess"]):
        refused(capsys, [*argv, "--store", store, "--db", str(other)], "its own images")
    refused(capsys, ["tune", "--algorithm", "sleep:1ms", "--db", str(other), "--budget", "60",
                    "--store", store], "sleep:1ms", "its own images")
