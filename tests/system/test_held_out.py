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


# ---------------------------------------------- --evaluator OTHER: your own algorithm held out

# The toy algorithm of test_algorithms, written over three other images (its optimum moved a
# little, as a held-out set's would): held-out validation of a user's algorithm.
HELD_OUT = '''
import math

name = "toy-held-out"
parameters = [
    {"name": "x", "low": 0, "high": 10, "unit": "px", "default": 5},
    {"name": "y", "low": 0, "high": 20, "integer": True, "default": 10},
]
images = ["e", "f", "g"]


def evaluate(params, image):
    shift = {"e": 0.0, "f": 0.5, "g": 1.0}[image]
    return math.exp(-((params["x"] - 3.5 - shift) ** 2 + (params["y"] - 7) ** 2 / 4) / 8)
'''


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    from tests.engine.algorithms.test_algorithms import USER_ALGORITHM

    d = tmp_path_factory.mktemp("held-out-user")
    user = d / "toy_algorithm.py"
    user.write_text(USER_ALGORITHM)
    held = d / "toy_held_out.py"
    held.write_text(HELD_OUT)
    # same names, a narrower range of x: the run's candidates with x above 2 do not fit
    narrow = d / "toy_narrow.py"
    narrow.write_text(HELD_OUT.replace('"high": 10, "unit": "px", "default": 5',
                                       '"high": 2, "unit": "px", "default": 1'))
    # a module that is no algorithm
    empty = d / "not_an_algorithm.py"
    empty.write_text("name = 'nothing'\n")
    store = str(d / "u.db")
    assert teacher(["tune", "--evaluator", f"{user}:", "--budget", "60", "--workers", "0",
                    "--quiet", "--seed", "1", "--store", store]) == 0
    with Store.open(store, create=False) as s:
        rec = s.latest_run()
        texts = {c.cid: c.text for c in s.candidates(rec.run)}
    return {"store": store, "held": str(held), "narrow": str(narrow), "empty": str(empty),
            "user": str(user), "selected": rec.selected, "texts": texts}


def test_evaluate_a_users_candidate_with_its_held_out_images(user_run, capsys):
    import importlib.util

    sel = user_run["selected"]
    capsys.readouterr()
    assert teacher(["evaluate", f"C{sel}", "--store", user_run["store"], "--evaluator",
                    user_run["held"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [t["tile"] for t in out["tiles"]] == ["e", "f", "g"]
    spec = importlib.util.spec_from_file_location("held_check", user_run["held"])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    x, y = (float(v) for v in user_run["texts"][sel].split("-"))
    want = [mod.evaluate({"x": x, "y": int(y)}, i) for i in mod.images]
    assert out["objective"] == pytest.approx(sum(want) / 3, rel=1e-9)
    # and as a table
    assert teacher(["evaluate", "selected", "--store", user_run["store"], "--evaluator",
                    user_run["held"]]) == 0
    text = capsys.readouterr().out
    assert "toy-held-out" in text and "mean quality over 3 images" in text


def test_compare_two_of_a_users_candidates_held_out(user_run, capsys):
    sel = user_run["selected"]
    other = next(c for c in user_run["texts"] if c != sel)
    capsys.readouterr()
    assert teacher(["compare", f"C{sel}", f"C{other}", "--store", user_run["store"],
                    "--evaluator", user_run["held"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pairs"] == 3 and [r["tile"] for r in out["per_tile"]] == ["e", "f", "g"]


def test_a_stereo_run_held_out_through_an_evaluator_module(run, capsys, tmp_path):
    """An --evaluator that is a full Evaluator (here the matcher on another database) scores a
    stereo run's candidates as --db OTHER does, and picture draws its tiles."""
    store, other, _, selected, _ = run
    mod = tmp_path / "stereo_held_out.py"
    mod.write_text("from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator\n"
                   "from stereo import Objective\n"
                   f"EVAL = StereoEvaluator(DatabaseSpec({other!r}), Objective(time='work'))\n")
    capsys.readouterr()
    assert teacher(["evaluate", f"C{selected}", "--store", store, "--evaluator", f"{mod}:EVAL",
                    "--json"]) == 0
    mine = json.loads(capsys.readouterr().out)
    assert teacher(["evaluate", f"C{selected}", "--store", store, "--db", other, "--json"]) == 0
    theirs = json.loads(capsys.readouterr().out)
    assert [t["tile"] for t in mine["tiles"]] == [t["tile"] for t in theirs["tiles"]]
    assert mine["objective"] == pytest.approx(theirs["objective"], rel=1e-12)
    assert teacher(["picture", f"C{selected}", "--store", store, "--evaluator", f"{mod}:EVAL",
                    "--out", str(tmp_path / "pics")]) == 0
    assert all(p.endswith(".png") for p in capsys.readouterr().out.split())


def _other_argv(command, store, spec, tmp_path, cand="C1", *, more=()):
    extra = {"compare": ["C2"]}.get(command, [])
    tail = ["--out", str(tmp_path)] if command == "picture" else []
    return [command, cand, *extra, "--store", store, "--evaluator", spec, *more, *tail]


@pytest.mark.parametrize("command", COMMANDS)
def test_held_out_evaluator_bad_inputs(user_run, run, capsys, tmp_path, command):
    store = user_run["store"]
    refused(capsys, _other_argv(command, store, "no_such_module_13:", tmp_path),
            "--evaluator 'no_such_module_13:'", "cannot import")
    refused(capsys, _other_argv(command, store, str(tmp_path / "gone.py"), tmp_path),
            "no file")
    refused(capsys, _other_argv(command, store, user_run["empty"], tmp_path),
            "no attribute 'parameters'")
    # the stereo run's candidates (sigma-low-high channels) do not fit the toy's x, y
    refused(capsys, _other_argv(command, run[0], user_run["held"], tmp_path),
            "its parameters (x, y) are not those of run", "(sigma, low, high)")
    # the right names, but the candidate's x lies outside the module's range; picture
    # refuses a user's algorithm first (it has no stereo tiles to draw)
    big = next(c for c, t in user_run["texts"].items() if float(t.split("-")[0]) > 2)
    no_tiles = ("picture draws tiles of a stereo database",) if command == "picture" else ()
    refused(capsys, _other_argv(command, store, user_run["narrow"], tmp_path, f"C{big}"),
            *(no_tiles or (f"C{big} of run", "does not fit toy-held-out", "outside 0..2")))
    refused(capsys, _other_argv(command, store, user_run["held"], tmp_path, "C999"),
            *(no_tiles or ("C999",)))
    refused(capsys, _other_argv(command, store, user_run["held"], tmp_path,
                                more=("--db", run[1])), "--db", "its own images")
