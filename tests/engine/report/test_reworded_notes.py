"""Notes are for people: rewording every note changes no report, live view or plot.

The same seeded run twice: once with the rule files and the host as they are,
once with every ``self.note(...)`` sentence of every rule file and the host's
"leaves the pool" sentence reworded.  The stored notes differ; the report, the
fates (who was dropped where), ``teacher why``'s test counts and fate, the live
view's tallies, stage line and selection line, and the plots' pictures must not.
"""

from __future__ import annotations

import hashlib
import io
import re
import shutil

import pytest
from rich.console import Console

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.inference import loader
from engine.inference.host import TeacherEngine
from engine.report import plots
from engine.report.live import LiveView
from engine.report.summary import fates, run_report, why_tree
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store

_NOTE_CALL = re.compile(r'(self\.note\(\s*f?)"')


def _run(tmp_path, monkeypatch, reword: bool) -> dict:
    if reword:
        rules = tmp_path / "rules"
        rules.mkdir()
        changed = 0
        for src in sorted(loader.BUILTIN_RULES.glob("*.py")):
            text, n = _NOTE_CALL.subn(r'\1"in other words, ', src.read_text(encoding="utf-8"))
            (rules / src.name).write_text(text, encoding="utf-8")
            changed += n
        assert changed >= 5  # the rewording reaches the notes
        monkeypatch.setattr(loader, "BUILTIN_RULES", rules)
        monkeypatch.setattr(TeacherEngine, "DROPPED_NOTE", "C{cid} is out ({reason})")
    store = Store.open(tmp_path / "run.db")
    view = LiveView(Console(file=io.StringIO(), force_terminal=True, width=120,
                            color_system=None), refresh_per_second=1)
    out = Tuner(TuneConfig(budget=90, seed=3), AnalyticEvaluator(stereo_space()), store,
                on_event=view).run()
    view.close()
    pictures = {}
    for name in ("progress", "budget", "distribution"):
        path = getattr(plots, f"plot_{name}")(store, out.run, tmp_path / f"{name}.png")
        pictures[name] = hashlib.sha256(path.read_bytes()).hexdigest()
    result = {
        # The measured clock (wall seconds, the engine's share of them) differs run to run.
        "report": {k: v for k, v in run_report(store, out.run).items()
                   if k not in ("wall_seconds", "evaluation_seconds", "engine_seconds",
                                "engine_share")},
        "fates": fates(store, out.run),
        "tally": {cid: (t.alive, t.n, round(t.mean, 12), t.failures)
                  for cid, t in view.tally.items()},
        "stage": dict(view.stage),
        "selected_line": [line for line in view.feed if line.startswith("selected C")],
        "why": {cid: _why_without_origin(store, out.run, cid)
                for cid in (out.selected, *sorted(fates(store, out.run))[:2])},
        "plots": pictures,
        "notes": [f.note for f in store.firings(out.run) if f.note],
        "events": {
            "chosen": len(store.events(out.run, "chosen")), "tests": out.tests,
            "proposed": sorted(e.cid for e in store.events(out.run, "proposed")),
            "generated": sorted(c.cid for c in store.candidates(out.run)
                                if not c.origin.startswith(("seed", "from:"))),
            "selected": [e.cid for e in store.events(out.run, "selected")],
            "answer": out.selected,
        },
    }
    store.close()
    if reword:
        shutil.rmtree(tmp_path / "rules")
    return result


def _why_without_origin(store, run, cid) -> list:
    """`teacher why`'s tests-per-stage lines and fate (its origin part shows notes)."""
    tree = why_tree(store, run, cid)
    tests, fate = tree.children[-2], tree.children[-1]
    return [str(tests.label), *(str(c.label) for c in tests.children), str(fate.label)]


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    try:
        plain = _run(tmp_path_factory.mktemp("plain"), mp, reword=False)
        other = _run(tmp_path_factory.mktemp("reworded"), mp, reword=True)
    finally:
        mp.undo()
    return plain, other


def test_the_notes_were_reworded(both):
    plain, other = both
    assert plain["notes"] != other["notes"]
    assert any("in other words" in n for n in other["notes"])
    assert any(" is out (" in n for n in other["notes"])


def test_report_and_fates_do_not_read_notes(both):
    plain, other = both
    assert plain["fates"] and plain["fates"] == other["fates"]
    assert plain["report"] == other["report"]


def test_live_view_does_not_read_notes(both):
    plain, other = both
    assert any(not alive for alive, *_ in plain["tally"].values())
    assert plain["tally"] == other["tally"] and plain["stage"] == other["stage"]
    assert len(plain["selected_line"]) == 1
    assert plain["selected_line"] == other["selected_line"]


def test_why_does_not_read_notes(both):
    plain, other = both
    assert len(plain["why"]) == 3 and plain["why"] == other["why"]
    assert all("chosen by" in lines[1] for lines in plain["why"].values())


def test_plots_do_not_read_notes(both):
    plain, other = both
    assert plain["plots"] == other["plots"]


def test_decisions_are_events(both):
    """One ``chosen`` event per test, one ``proposed`` per generated candidate, and one
    ``selected``: the run's answer."""
    ev = both[0]["events"]
    assert ev["chosen"] == ev["tests"] > 0
    assert ev["proposed"] == ev["generated"] and ev["generated"]
    assert ev["selected"] == [ev["answer"]]
