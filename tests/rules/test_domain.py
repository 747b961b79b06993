"""Each domain rule fires on the working memory it is written for, and not otherwise.

The real engine (every built-in rule file) is given one well-tested C_ref with
hand-made diagnostics and a generation episode at rule 4's turn; the origin of
the candidate the episode makes says which rule made it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.inference.loader import engine_class
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.facts import Episode
from knowledge_base.store import Store
from tests.rules.working_memory import bare_engine

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_RULES = REPO / "docs" / "examples" / "rules"

TWO = "2.4-2.0-5.0/1.0-2.0-5.0"


@pytest.fixture(scope="module")
def engine_cls():
    cls, _ = engine_class()
    return cls


def benign() -> dict:
    """Diagnostics of a two-channel candidate no domain rule has advice for."""
    return {
        "channels": 2.0, "pixels": 16384.0, "time": 0.004, "t0": 0.010,
        "edgels": 2500.0, "ambiguous": 250.0, "dissimilar": 500.0, "matched": 1750.0,
        "matched_pixels": 1500.0,
        "ch1.edgels": 1000.0, "ch1.ambiguous": 100.0, "ch1.dissimilar": 200.0,
        "ch1.matched": 700.0, "ch1.seconds": 0.003,
        "ch2.edgels": 1500.0, "ch2.ambiguous": 150.0, "ch2.dissimilar": 300.0,
        "ch2.matched": 1050.0, "ch2.seconds": 0.001,
    }


def episode(engine_cls, diag, *, text=TWO, space=None, known=(), well_tested=True):
    """Run one generation episode from C1 = ``text``; return the engine and the new candidate."""
    space = space or stereo_space()
    eng = bare_engine(engine_cls, space)
    ref = eng.add_candidate(space.parse(text), origin="seed")
    for k in known:
        eng.add_candidate(space.parse(k), origin="seed")
    n = 10 if well_tested else 1
    eng.change(eng.candidate(ref), n=n, mean=0.05, m2=1e-7, var=1e-8 if n > 1 else float("nan"),
               well_tested=well_tested, diagnostics=diag)
    before = {c["cid"] for c in eng.candidates()}
    eng.assert_fact(Episode(eid=1, step="widest", ref=ref))
    eng.run(500)
    new = [c for c in eng.candidates() if c["cid"] not in before]
    assert len(new) <= 1
    return eng, (new[0] if new else None)


def made_by(engine_cls, diag, **kw):
    _, c = episode(engine_cls, diag, **kw)
    return (c["origin"], c["text"]) if c else (None, None)


def test_benign_diagnostics_leave_the_episode_to_table_5_2(engine_cls):
    origin, _ = made_by(engine_cls, benign())
    assert not origin.startswith("domain_")


def test_no_advice_for_a_candidate_that_is_not_well_tested(engine_cls):
    d = benign() | {"time": 0.02}
    _, c = episode(engine_cls, d, well_tested=False)
    assert c is None or not c["origin"].startswith("domain_")


def test_drop_finest_over_limit(engine_cls):
    d = benign() | {"time": 0.012}
    assert made_by(engine_cls, d) == ("domain_drop_finest_over_limit", "2.4-2.0-5.0")


def test_one_channel_over_limit_is_blurred_not_dropped(engine_cls):
    d = benign() | {"channels": 1.0, "time": 0.012}
    origin, text = made_by(engine_cls, d, text="1.0-2.0-5.0")
    assert origin == "domain_blur_slow_channel" and text == "1.4-2.0-5.0"


def test_drop_idle_finest(engine_cls):
    d = benign() | {"ch2.matched": 100.0}
    assert made_by(engine_cls, d) == ("domain_drop_idle_finest", "2.4-2.0-5.0")


def test_blur_slow_channel(engine_cls):
    d = benign() | {"time": 0.009}
    # Channel 1 takes the most time: its sigma goes up by one scale (0.4 px).
    assert made_by(engine_cls, d) == ("domain_blur_slow_channel", "2.8-2.0-5.0/1.0-2.0-5.0")


def test_raise_busy_thresholds(engine_cls):
    d = benign() | {"ch2.edgels": 4000.0}
    assert made_by(engine_cls, d) == ("domain_raise_busy_thresholds", "2.4-2.0-5.0/1.0-3.0-7.5")


def test_coarser_channel_in_front(engine_cls):
    d = benign() | {"ch1.ambiguous": 300.0}
    assert made_by(engine_cls, d) == ("domain_coarser_channel_in_front",
                                      "3.6-2.0-5.0/2.4-2.0-5.0/1.0-2.0-5.0")


def test_no_coarser_channel_when_time_is_short(engine_cls):
    d = benign() | {"ch1.ambiguous": 300.0, "time": 0.0085}
    origin, _ = made_by(engine_cls, d)
    assert origin != "domain_coarser_channel_in_front"


def test_less_blur_for_a_dissimilar_finest_channel(engine_cls):
    d = benign() | {"ch2.dissimilar": 800.0}
    assert made_by(engine_cls, d) == ("domain_less_blur_dissimilar", "2.4-2.0-5.0/0.6-2.0-5.0")


def _fired(eng) -> set[str]:
    return {f.rule for f in eng.firings}


def test_similarity_rules_need_the_matcher_space(engine_cls):
    # Their precondition is a pattern (Shape(similarity=True)): without the thresholds
    # in the space they do not fire at all, rather than fire and do nothing.
    d = benign() | {"ambiguous": 800.0, "dissimilar": 1400.0}
    eng, c = episode(engine_cls, d)
    assert c is not None and c["origin"] not in ("domain_tighter_similarity",
                                                 "domain_looser_similarity")
    assert not _fired(eng) & {"domain_tighter_similarity", "domain_looser_similarity"}


def test_tighter_similarity(engine_cls):
    space = stereo_space(tune_matcher=True)
    d = benign() | {"ambiguous": 800.0}
    origin, text = made_by(engine_cls, d, space=space)
    assert origin == "domain_tighter_similarity"
    assert text == TWO + ":gradient=5.0,orientation=8.0"


def test_looser_similarity(engine_cls):
    space = stereo_space(tune_matcher=True)
    d = benign() | {"dissimilar": 1400.0}
    origin, text = made_by(engine_cls, d, space=space)
    assert origin == "domain_looser_similarity"
    assert text == TWO + ":gradient=7.5,orientation=12.5"


def test_explored_advice_passes_to_table_5_2_and_says_so(engine_cls):
    d = benign() | {"time": 0.012}
    eng, c = episode(engine_cls, d, known=["2.4-2.0-5.0"])
    assert c is not None and c["origin"] != "domain_drop_finest_over_limit"
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "explored already; Table 5.2 continues" in notes


def test_domain_rules_are_silent_for_another_algorithm(engine_cls):
    from engine.algorithms.sgbm import sgbm_space

    d = benign() | {"channels": 1.0, "time": 0.02, "ch1.edgels": 9000.0}
    eng, c = episode(engine_cls, d, space=sgbm_space(), text="bench")
    assert c is not None and not c["origin"].startswith("domain_")
    assert not {r for r in _fired(eng) if r.startswith("domain_")}


def test_channel_limits_are_patterns_too(engine_cls):
    # Two channels past t0 in a space whose candidates have at least two: the drop
    # rule's limit is in its pattern, so it does not fire (and then do nothing).
    import dataclasses

    space = dataclasses.replace(stereo_space(), min_channels=2)
    d = benign() | {"time": 0.012}
    eng, c = episode(engine_cls, d, space=space)
    assert not _fired(eng) & {"domain_drop_finest_over_limit", "domain_drop_idle_finest"}
    assert made_by(engine_cls, d)[0] == "domain_drop_finest_over_limit"


def test_table_5_2_alone_leaves_the_domain_rules_out():
    _, infos = engine_class((), ["domain"])
    names = {r.name for r in infos}
    assert "rule1_select_reference" in names
    assert not any(n.startswith("domain_") for n in names)


# ------------------------------------------------- a user's rule file (--rules)

def test_a_rule_file_in_a_folder_is_loaded_and_fires(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "sharp_finest.py").write_text((EXAMPLE_RULES / "sharp_finest.py").read_text())
    space = stereo_space()
    store = Store.open(tmp_path / "t.db")
    config = TuneConfig(budget=160, seed=1, rules_dirs=[str(folder)])
    tuner = Tuner(config, AnalyticEvaluator(space), store)
    assert "my_sharp_finest_channel" in {r.name for r in tuner.rules}
    outcome = tuner.run()
    made = [c for c in tuner.engine.candidates() if c["origin"] == "my_sharp_finest_channel"]
    assert made, "the user's rule never made a candidate"
    # `teacher why` reads the store's firings: the rule's note is there, on its candidate.
    firings = store.firings(outcome.run, cid=made[0]["parent"], rule_prefix="my_sharp")
    assert firings and "my rule: set" in firings[0].note
    assert store.candidate(outcome.run, made[0]["cid"]).origin == "my_sharp_finest_channel"
    store.close()


def test_teacher_rules_lists_a_rule_folder():
    out = subprocess.run([sys.executable, "-m", "engine.cli", "rules", "--rules",
                          str(EXAMPLE_RULES)], capture_output=True, text=True, check=False, cwd=REPO,
                         env={"COLUMNS": "200", "PATH": ""}, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "my_sharp_finest_channel" in out.stdout and "domain_drop_idle_finest" in out.stdout


def test_the_guide_lists_the_facts_as_the_classes_define_them():
    from engine.cli.facts_doc import block, embedded

    text = (REPO / "docs" / "rules.md").read_text()
    assert embedded(text) == block(), (
        "docs/rules.md's facts are stale: run python -m engine.cli.facts_doc --write docs/rules.md")
