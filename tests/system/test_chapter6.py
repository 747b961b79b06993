"""Chapter 6 as commands on a stored run: assess (table 6.4), rescore (6.3), grid (6.2)."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator
from engine.cli import main
from engine.report import assessment
from knowledge_base.store import Store
from stereo import Objective
from tests.stereo.test_database import write_scene
from tests.system.support import refused

TUNE = ["--budget", "60", "--tiles", "4", "--time", "work", "--workers", "0", "--quiet",
        "--seed", "1"]


@pytest.fixture(scope="module")
def run_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("ch6") / "t.db"
    assert main(["tune", *TUNE, "--store", str(path)]) == 0
    return path


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_assess_evaluates_every_candidate_on_every_tile(run_store, capsys):
    out = _json(capsys, ["assess", "--store", str(run_store), "--json"])
    with Store.open(run_store, create=False) as s:
        rec = s.latest_run()
        cands = s.candidates(rec.run)
        tests = s.count_results(rec.run)
    assert out["candidates"] == len(cands) and out["tiles"] == 4
    assert out["full_tests"] == 4 * len(cands) and out["tests"] == tests
    assert out["time_gain"] == pytest.approx(1 - tests / (4 * len(cands)))
    ranks = [r["rank"] for r in out["rows"]]
    assert ranks == list(range(1, len(cands) + 1))
    truths = [r["truth"] for r in out["rows"]]
    assert truths == sorted(truths, reverse=True)
    sel = out["selected"]
    assert sel["cid"] == rec.selected
    assert out["loss"] == pytest.approx(truths[0] - sel["truth"]) and out["loss"] >= 0
    # The truth is the objective over the run's tiles, as `teacher evaluate` measures it.
    ev = StereoEvaluator(DatabaseSpec(None, limit=4), Objective(time="work"))
    p = ev.space.parse(sel["text"])
    assert sel["truth"] == pytest.approx(np.mean([ev.evaluate(p, i).quality
                                                  for i in ev.images()]), abs=1e-12)


def test_assess_is_cached_in_the_store_and_prints_table_6_4(run_store, capsys):
    assert main(["assess", "--store", str(run_store)]) == 0
    first = capsys.readouterr().out
    with sqlite3.connect(run_store) as c:
        rows = c.execute("SELECT COUNT(*) FROM assessment").fetchone()[0]
    assert main(["assess", "--store", str(run_store), "--workers", "2"]) == 0
    again = capsys.readouterr().out
    with sqlite3.connect(run_store) as c:
        assert c.execute("SELECT COUNT(*) FROM assessment").fetchone()[0] == rows
    assert first == again
    assert "Table 6.4" in first and "true rank" in first
    assert "performance loss (true best - selected)" in first and "time gain" in first
    assert max(len(line) for line in first.splitlines()) <= 80


def test_assess_on_another_database(run_store, tmp_path, capsys):
    other = write_scene(tmp_path / "other" / "plane")
    out = _json(capsys, ["assess", "--store", str(run_store), "--db", str(tmp_path / "other"),
                         "--tile", "64", "--json"])
    assert out["tiles"] >= 2 and out["database"] == str(tmp_path / "other")
    assert other.is_dir()


def test_rescore_under_another_t0_equals_re_running_those_tests(run_store):
    with Store.open(run_store, create=False) as s:
        rec = s.latest_run()
        results = s.results(rec.run)
        texts = {c.cid: c.text for c in s.candidates(rec.run)}
        out = assessment.rescore_run(s, rec.run, [(0.010, 200.0, 2.5)], use_assessment=False)
    again = StereoEvaluator(DatabaseSpec(None, limit=4),
                            Objective(t0=0.010, q=200.0, e_max=2.5, time="work"))
    values = out["cells"][0]["values"]
    k = {cid: 0 for cid in values}
    for r in results:  # in test order: each candidate's values are in that order
        rescored = values[r.cid][k[r.cid]]
        k[r.cid] += 1
        m = again.evaluate(again.space.parse(texts[r.cid]), r.image)
        assert rescored == m.quality  # exact: the same arithmetic on the same numbers
    assert any(v != r.quality for r in results for v in [values[r.cid][0]])


def test_rescore_prints_the_grid_of_table_6_3(run_store, capsys):
    assert main(["rescore", "--store", str(run_store), "--t0", "10ms,15ms",
                 "--emax", "2.5,5"]) == 0
    text = capsys.readouterr().out
    assert "Table 6.3" in text and "e_max 2.5" in text and "10ms" in text
    out = _json(capsys, ["rescore", "--store", str(run_store), "--t0", "15ms", "--emax", "5",
                         "--json"])
    cell = out["cells"][0]
    # The run's own objective: re-scoring gives back every recorded quality, and the cell's
    # answer is picked as the run picks (its last stage's pool, blocked scores, Eq 4.10):
    # the run's own answer.
    with Store.open(run_store, create=False) as s:
        rec = s.latest_run()
        results = s.results(rec.run)
        own = assessment.rescore_run(s, rec.run, [(0.015, 200.0, 5.0)], use_assessment=False)
    values = own["cells"][0]["values"]
    k = {cid: 0 for cid in values}
    for r in results:
        assert values[r.cid][k[r.cid]] == pytest.approx(r.quality, abs=1e-12)
        k[r.cid] += 1
    assert cell["selected"] == own["cells"][0]["selected"] == rec.selected
    assert "true_best" in cell  # the earlier test assessed the run
    assert "last stage" in text


def test_rescore_under_the_runs_own_objective_picks_what_the_run_picked(run_store, capsys):
    # No --t0/--emax: the run's own.  The pick is the run's (Eq 4.10 over the blocked
    # scores of the last stage's pool); the sample means of every tested candidate (the
    # old rule) pick C16 here, the run C15.
    out = _json(capsys, ["rescore", "--store", str(run_store), "--json"])
    with Store.open(run_store, create=False) as s:
        rec = s.latest_run()
        pool = assessment.last_stage_pool(s, rec.run)
        dropped = {ev.cid for ev in s.events(rec.run, "dropped")}
    assert out["selection"] == "expected" and out["run_selected"] == rec.selected
    assert out["cells"][0]["selected"] == rec.selected
    assert out["pool"] == len(pool) and dropped and not dropped & set(pool)


def test_rescore_picks_with_the_runs_own_selection_rule(tmp_path, capsys):
    store = tmp_path / "p.db"
    assert main(["tune", "--budget", "60", "--tiles", "4", "--time", "work", "--workers", "0",
                 "--quiet", "--seed", "3", "--selection", "p-best", "--store", str(store)]) == 0
    capsys.readouterr()
    out = _json(capsys, ["rescore", "--store", str(store), "--json"])
    with Store.open(store, create=False) as s:
        rec = s.latest_run()
    # seed 3: p-best picks C16, Eq 4.10 over the same pool C10
    assert out["selection"] == "p-best" and out["cells"][0]["selected"] == rec.selected


def test_select_as_the_run_discounts_the_images_and_keeps_to_the_pool():
    # C1 saw only the easy image e (raw mean 0.9), C2 and C3 both images: C2 beats C1 by
    # 0.05 on e, so on the average image C2 is best; a sample-mean rule takes C1.  C3 is
    # best of all but was cut (not in the pool).
    R = assessment._Rescored
    results = [R(1, "e", 0.90), R(2, "e", 0.95), R(2, "h", 0.15), R(3, "e", 0.99),
               R(3, "h", 0.30), R(2, "e", 0.94), R(2, "h", 0.16), R(1, "e", 0.91)]
    cid, score, _ = assessment.select_as_the_run(results, [1, 2], "mean")
    assert cid == 2 and score < 0.9
    assert assessment.select_as_the_run(results, [1, 2, 3], "mean")[0] == 3


def test_grid_runs_each_cell_once_and_prints_table_6_2(tmp_path, capsys):
    store = tmp_path / "g.db"
    head = ["grid", "--t0", "10ms,15ms", "--emax", "5", "--budget", "60", "--store", str(store)]
    rest = ["--", "--tiles", "3", "--time", "work", "--workers", "0"]
    argv = [*head, "--json", *rest]
    out = _json(capsys, argv)
    assert [(c["t0"], c["e_max"], c["budget"]) for c in out["cells"]] == [
        (0.010, 5.0, 60), (0.015, 5.0, 60)]
    with Store.open(store, create=False) as s:
        assert len(s.runs()) == 2
        assert s.run(out["cells"][0]["run"]).config["evaluator"]["t0"] == 0.010
    again = _json(capsys, argv)
    assert [c["run"] for c in again["cells"]] == [c["run"] for c in out["cells"]]
    with Store.open(store, create=False) as s:
        assert len(s.runs()) == 2  # nothing re-run
    assert main([*head, *rest]) == 0
    text = capsys.readouterr().out
    assert "Table 6.2" in text and "60 tests" in text
    # a cell planned with another noise is another run, not the stored one
    from engine.cli.assess import _same_run, _tune_parser
    from engine.cli.options import evaluator_settings
    from engine.run.tuning import DEFAULT_PLAN_NOISE, PLAN_NOISES

    cell = ["tune", "--budget", "60", "--t0", "0.01", "--emax", "5.0", *rest[1:]]
    with Store.open(store, create=False) as s:
        rec = s.run(out["cells"][0]["run"])
    other = next(p for p in PLAN_NOISES if p != DEFAULT_PLAN_NOISE)
    for extra, same in (([], True), (["--plan-noise", other], False)):
        ns = _tune_parser().parse_args([*cell, *extra])
        assert _same_run(rec, 60, evaluator_settings(ns), ns) is same


# ------------------------------------------------------------- bad inputs


def test_unknown_run(run_store, capsys):
    refused(capsys, ["assess", "99", "--store", str(run_store)], "run 99", "teacher runs")
    refused(capsys, ["rescore", "99", "--store", str(run_store)], "run 99")


def test_a_missing_store(tmp_path, capsys):
    refused(capsys, ["assess", "--store", str(tmp_path / "none.db")], "none.db")


def test_a_database_with_no_tiles(run_store, tmp_path, capsys):
    write_scene(tmp_path / "small" / "s", shape=(40, 60))
    refused(capsys, ["assess", "--store", str(run_store), "--db", str(tmp_path / "small")],
            "no tile")
    refused(capsys, ["assess", "--store", str(run_store), "--tile", "4000"], "no tile")
    refused(capsys, ["grid", "--t0", "10ms", "--emax", "5", "--budget", "60", "--store",
                    str(tmp_path / "g.db"), "--", "--db", str(tmp_path / "small"),
                    "--workers", "0"], "no tile")
    assert not (tmp_path / "g.db").exists()


def test_a_run_whose_algorithm_records_no_components(tmp_path, capsys):
    from tests.engine.algorithms.test_algorithms import USER_ALGORITHM

    user = tmp_path / "toy_algorithm.py"
    user.write_text(USER_ALGORITHM)
    store = tmp_path / "s.db"
    assert main(["tune", "--evaluator", f"{user}:", "--budget", "60", "--workers", "0",
                 "--quiet", "--store", str(store)]) == 0
    capsys.readouterr()
    refused(capsys, ["rescore", "--store", str(store), "--t0", "10ms"],
            "density/error/time", "re-scoring needs")


@pytest.mark.parametrize("argv, words", [
    (["rescore", "--t0", "10parsecs"], ["10parsecs"]),
    (["rescore", "--emax", "0"], ["must be > 0"]),
    (["rescore", "--q", "100,200"], ["--q takes one value"]),
    (["assess", "--workers", "-1"], ["--workers -1"]),
    (["assess", "--tile-seed", "2"], ["--tiles N"]),
    (["grid", "--t0", "10ms", "--emax", "5", "--budget", "0"], ["budget 0"]),
    (["grid", "--t0", "10ms", "--emax", "5", "--budget", "60", "--", "--store", "x.db"],
     ["--store is the grid's own option"]),
    (["grid", "--t0", "10ms", "--emax", "5", "--budget", "60", "--", "--colour", "red"],
     ["not valid for `teacher tune`"]),
])
def test_bad_options_are_one_line(run_store, capsys, argv, words):
    if "--store" not in argv:
        argv = [*argv[:1], "--store", str(run_store), *argv[1:]]
    refused(capsys, argv, *words)
