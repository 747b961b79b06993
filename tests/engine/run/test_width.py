"""The report says when the decision width is a sizeable share of a stage's tests."""

from __future__ import annotations

from engine.report.summary import run_report, width_note
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import InlineRunner


def test_a_width_near_a_stages_tests_is_reported_and_a_narrow_one_is_not(analytic, store):
    notes = {}
    for width in (1, 40):
        out = Tuner(TuneConfig(budget=100, seed=1, width=width), analytic, store,
                    runner=InlineRunner(analytic)).run()
        notes[width] = run_report(store, out.run)["width_note"]
    assert notes[1] is None
    assert notes[40].startswith("Width 40: ") and "--width" in notes[40]


def test_round_robin_stages_and_wide_stages_need_no_note():
    stages = [{"name": "presample", "guidance": "round-robin", "spent": 28},
              {"name": "stage 1", "guidance": "minimum-risk", "spent": 100}]
    assert width_note({"width": 32}, stages) is None
    assert "stage 1 (100 tests)" in width_note({"width": 64}, stages)
