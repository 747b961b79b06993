"""The live view, the plain and JSON observers, and the run report, from a real small run."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from rich.console import Console

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.cli import main
from engine.report.live import JsonLines, LiveView, PlainLines, Quiet, observer_for
from engine.report.summary import print_report, run_report, why_tree
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store


class Recorder:
    """Passes events on to an observer and keeps them."""

    def __init__(self, inner):
        self.inner = inner
        self.events: list[tuple[str, dict]] = []

    def __call__(self, kind, data):
        self.events.append((kind, dict(data)))
        self.inner(kind, data)


def _terminal() -> Console:
    return Console(file=io.StringIO(), force_terminal=True, width=140, record=True,
                   color_system=None)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """One analytic run of 90 tests watched by a LiveView on a recorded terminal."""
    path = tmp_path_factory.mktemp("live") / "teacher.db"
    store = Store.open(path)
    console = _terminal()
    view = LiveView(console, refresh_per_second=20)
    renders = {"n": 0}
    render = view.render

    def counted():
        renders["n"] += 1
        return render()

    view.render = counted
    rec = Recorder(view)
    outcome = Tuner(TuneConfig(budget=90, seed=1), AnalyticEvaluator(stereo_space()), store,
                    on_event=rec).run()
    view.close()
    yield {"store": store, "run": outcome.run, "outcome": outcome, "console": console,
           "events": rec.events, "renders": renders["n"], "view": view}
    store.close()


def test_live_view_shows_budget_stage_pool_and_feed(live_run):
    text = live_run["console"].export_text()
    last = text[text.rfind("run 1"):]  # the last frame
    assert "90/90 tests" in last
    assert "tests/s" in last and "left" in last
    stages = [d["name"] for k, d in live_run["events"] if k == "stage"]
    assert stages and stages[-1] in last
    assert "top of the pool, by score" in last and "±95%" in last
    sel = live_run["outcome"].selected
    assert f"C{sel} " in last
    assert "what the rules did" in last and f"selected C{sel}" in last


def test_live_view_redraws_on_its_clock_not_per_result(live_run):
    results = sum(1 for k, _ in live_run["events"] if k == "result")
    assert results == 90
    wall = live_run["outcome"].wall
    # 20 refreshes a second plus the first and the closing frame, never one per result.
    assert live_run["renders"] <= 20 * wall + 5


def test_live_view_marks_retired_candidates(live_run):
    view = live_run["view"]
    alive = {t.cid for t in view.tally.values() if t.alive}
    retired = {t.cid for t in view.tally.values() if not t.alive}
    assert live_run["outcome"].selected in alive
    if any(k == "stage" and d["kept"] < d["of"] for k, d in live_run["events"]):
        assert retired


def test_live_view_tallies_match_the_store(live_run):
    store, run = live_run["store"], live_run["run"]
    for cid, qs in store.qualities(run).items():
        t = live_run["view"].tally[cid]
        assert t.n == len(qs)
        assert t.mean == pytest.approx(float(np.mean(qs)))


def test_plain_lines_print_one_line_per_event_of_interest(live_run):
    console = _terminal()
    plain = PlainLines(console)
    for kind, data in live_run["events"]:
        plain(kind, data)
    lines = console.export_text().splitlines()
    stages = [d for k, d in live_run["events"] if k == "stage"]
    generated = [d for k, d in live_run["events"]
                 if k == "candidate" and not d["origin"].startswith("seed")]
    assert lines[0].startswith("run 1: budget 90 tests")
    assert sum(line.startswith("…") for line in lines) == 90 // 25
    assert len(lines) == 1 + len(stages) + len(generated) + 90 // 25


def test_json_lines_are_one_parseable_object_per_event(live_run):
    out = io.StringIO()
    js = JsonLines(out)
    for kind, data in live_run["events"]:
        js(kind, data)
    records = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(records) == len(live_run["events"])
    start = next(r for r in records if r["event"] == "start")
    assert start["budget"] == 90 and start["unit"] == "tests"
    assert {r["event"] for r in records} >= {"start", "candidate", "stage", "result", "note"}


def test_observer_for_picks_by_flags():
    assert isinstance(observer_for(console=_terminal()), LiveView)
    assert isinstance(observer_for(plain=True, console=_terminal()), PlainLines)
    assert isinstance(observer_for(console=Console(file=io.StringIO())), PlainLines)  # no TTY
    assert isinstance(observer_for(json=True), JsonLines)
    assert isinstance(observer_for(json=True, quiet=True), Quiet)


def test_report_has_components_budget_rules_and_confidence(live_run):
    rep = run_report(live_run["store"], live_run["run"])
    console = _terminal()
    print_report(console, rep)
    text = console.export_text()
    assert f"Selected C{rep['selected_cid']}" in text
    assert "Best candidates against the best seed" in text
    for col in ("density", "error", "accuracy", "time", "vs seed"):
        assert col in text
    assert "(seed)" in text or rep["best_seed"]["cid"] == rep["selected_cid"]
    assert "Budget per candidate" in text and "presample" in text
    assert "Generated per rule:" in text
    assert f"P = {rep['selected_p_best']:.2f}" in text
    # P_i over the last stage's pool is a distribution that includes the selected one.
    assert rep["selected_cid"] in rep["final_pool"]
    assert math.fsum(rep["p_best"].values()) == pytest.approx(1.0)
    assert sum(r["tests"] for r in rep["per_candidate"]) == rep["tests"] == 90
    assert sum(s["spent"] for s in rep["stages"]) == 90


def test_show_prints_the_same_report(live_run, capsys):
    assert main(["show", str(live_run["run"]), "--store", str(live_run["store"].path)]) == 0
    out = capsys.readouterr().out
    for heading in ("Best candidates against the best seed", "Budget per candidate",
                    "Generated per rule", "confidence it is the best"):
        assert heading in out


def test_why_tree_still_traces_the_selected(live_run):
    console = _terminal()
    console.print(why_tree(live_run["store"], live_run["run"], live_run["outcome"].selected))
    text = console.export_text()
    assert f"C{live_run['outcome'].selected}" in text and "selected" in text
