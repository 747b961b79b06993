"""Reports and the live view fit the width they are printed at, never cutting a
number or a parameter string (engine/report/layout.py, engine/report/summary.py, engine/report/live.py)."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.report.layout import Col, candidate_table, wrap_params
from engine.report.live import LiveView, PlainLines
from engine.report.summary import print_report, run_report, why_tree
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store


def _console(width: int) -> Console:
    return Console(file=io.StringIO(), width=width, force_terminal=True, color_system=None,
                   record=True)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    store = Store.open(tmp_path_factory.mktemp("layout") / "teacher.db")
    view = LiveView(_console(80), refresh_per_second=50)
    outcome = Tuner(TuneConfig(budget=90, seed=1), AnalyticEvaluator(stereo_space()), store,
                    on_event=view).run()
    view.close()
    yield {"store": store, "run": outcome.run, "view": view, "selected": outcome.selected}
    store.close()


def _rows(rep):
    return rep["top"] + rep["versus_seed"] + rep["per_candidate"][:15]


@pytest.mark.parametrize("width", [80, 160])
def test_report_fits_the_width_and_shows_every_parameter_string(run, width):
    rep = run_report(run["store"], run["run"])
    console = _console(width)
    print_report(console, rep)
    text = console.export_text()
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= width
    for r in _rows(rep):
        assert r["text"] in text, f"C{r['cid']} {r['text']} cut at width {width}"
    # Every number of the top table is on its candidate's line, whole.
    for r in rep["top"]:
        # (a table row: the id starts it; the headline's "Best seed C4 ..." is not one)
        rows = [x for x in lines if x.strip(" │┃").startswith(f"C{r['cid']} ")
                and format(r["score"], ".4g") in x]
        assert any(format(r["mean"], ".4g") in x for x in rows), (r["cid"], rows)


def test_report_by_name_shows_every_value(run):
    rep = run_report(run["store"], run["run"])
    console = _console(80)
    print_report(console, rep, names=True)
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80
    flat = " ".join(text.split())
    for r in rep["top"]:
        for channel in r["named"].split(" / "):
            assert channel in flat
    assert rep["params"] and "channels" in rep["params"]


def test_headline_and_table_print_the_same_score(run):
    rep = run_report(run["store"], run["run"])
    console = _console(80)
    print_report(console, rep)
    text = console.export_text()
    shown = format(rep["estimate"], ".4g")
    head = next(line for line in text.splitlines() if line.lstrip().startswith("score "))
    assert f"score {shown} " in head
    row = next(line for line in text.splitlines() if line.lstrip().startswith(
        f"C{rep['selected_cid']} ") and shown in line)
    assert row


def test_why_fate_is_one_line(run):
    store, r = run["store"], run["run"]
    rep = run_report(store, r)
    for cid in (run["selected"], *[c["cid"] for c in rep["per_candidate"]][-3:]):
        console = _console(80)
        console.print(why_tree(store, r, cid))
        text = console.export_text()
        fate = text[text.index("fate:"):]
        assert "leaves the pool" not in text.split("fate:")[1]
        assert ("kept" in fate or "selected" in fate or "dropped at the end of" in fate
                or "never tested" in fate)
        assert len(fate.strip().splitlines()) <= 3  # one sentence, wrapped at 80


@pytest.mark.parametrize("width", [80, 160])
def test_live_view_fits_and_ranks_by_score(run, width):
    view = run["view"]
    console = _console(width)
    view.console = console
    console.print(view.render())
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= width
    assert "top of the pool, by score" in text
    tested = [t for t in view.tally.values() if t.n > 0]
    ranked = sorted(tested, key=lambda t: (-view._scores[t.cid], t.cid))[:8]
    for t in ranked:
        assert t.text in text
    order = [line.split()[0] for line in text.splitlines() if line.strip().startswith("C")
             and line.split()[0][1:].isdigit()]
    assert order[: len(ranked)] == [f"C{t.cid}" for t in ranked]
    if any(not t.alive for t in ranked):
        assert "dropped" in text


def test_live_view_presample_line_counts_its_planned_tests():
    view = LiveView(_console(80))
    view("start", {"run": 1, "budget": 100, "unit": "tests", "seeds": 7, "presample_tests": 28})
    try:
        console = _console(80)
        console.print(view.render())
        text = console.export_text()
        assert "0/28 tests of this stage" in text and "/0 tests" not in text
        assert "– left" in text  # no estimate before results arrive
    finally:
        view.close()


def test_plain_lines_never_wrap_an_event():
    console = _console(30)
    plain = PlainLines(console)
    text = "2.4-2.0-5.0/1.7-2.0-5.0/1.0-2.0-5.0/0.6-2.0-5.0"
    plain("candidate", {"cid": 12, "text": text, "origin": "rule7_random_transform",
                        "parent": 3})
    lines = console.export_text().splitlines()
    assert len(lines) == 1 and text in lines[0]


def test_stacked_layout_keeps_numbers_and_parameters_whole():
    cols = [Col("cid"), Col("tests"), Col("score"), Col("origin", right=False, drop=1)]
    rows = [["C1", "15", "0.0123456"], ["C22", "3", "-1234.5"]]
    rows = [r + ["rule7_random_transform"] for r in rows]
    params = ["9.9-9.9-9.9/" * 6 + "1.0-2.0-3.0", "0.1-0.2-0.3"]
    console = _console(40)
    console.print(candidate_table("t", cols, rows, params, width=40))
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 40
    assert "0.0123456" in text and "-1234.5" in text
    joined = "".join(line.strip() for line in text.splitlines())
    assert params[0] in joined and params[1] in text
    assert "left out at this width: origin" in " ".join(text.split())


def test_wrap_params_breaks_at_channels():
    text = "/".join(["2.4-2.0-5.0"] * 5)
    pieces = wrap_params(text, 30)
    assert all(len(p) <= 30 for p in pieces) and "".join(pieces) == text
    assert all(p.endswith("/") for p in pieces[:-1])


def test_live_view_by_name_and_its_selection_line(run):
    store, r = run["store"], run["run"]
    space = stereo_space()
    view = LiveView(_console(80), space=space, names=True)
    try:
        view("start", {"run": r, "budget": 90, "unit": "tests", "seeds": 7,
                       "presample_tests": 28})
        for c in store.candidates(r):
            view("candidate", {"cid": c.cid, "text": c.text, "origin": c.origin,
                               "parent": c.parent})
        for res in store.results(r):
            view("result", {"cid": res.cid, "image": res.image, "quality": res.quality,
                            "failure": res.failure, "issued": res.seq})
        # The selection as the host tells it: the structured event, and the note for
        # people, marked as telling that event (the view reads the event's fields).
        view("event", {"kind": "selected", "cid": run["selected"], "stage": 1,
                       "reason": "highest", "rule": "carry_out_terminate"})
        view("note", {"rule": "carry_out_terminate", "event": "selected",
                      "text": f"selected C{run['selected']} (x): score 0.123456 on the average"})
        console = _console(80)
        console.print(view.render())
        text = " ".join(console.export_text().split())
    finally:
        view.close()
    assert "sigma=" in text and "low=" in text and "high=" in text
    assert f"selected C{run['selected']} (" in text
    assert "its score is in the report below" in text
    assert "0.123456" not in text


def test_sgbm_parameters_by_name():
    from engine.algorithms.sgbm import SGBM_SEEDS, sgbm_space

    space = sgbm_space()
    named = space.by_name(space.parse(SGBM_SEEDS["bench"]))
    assert named == {"block": 2, "p1": 200, "p2": 800, "uniqueness": 10, "speckle_window": 0,
                     "speckle_range": 0, "disp12": 0, "prefilter": 63}
    assert all(isinstance(v, int) for v in named.values())
