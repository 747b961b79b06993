"""StereoEvaluator meets the Evaluator contract on real and synthetic databases."""

from __future__ import annotations

import math
import pickle

import pytest

from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Evaluator, Measurement
from knowledge_base.space import Params
from stereo import Database, Objective
from stereo.synthetic import layered, textured_plane


@pytest.fixture(scope="module")
def synthetic() -> StereoEvaluator:
    db = Database((textured_plane(size=(140, 300)), layered(size=(140, 300))))
    return StereoEvaluator(db, Objective(time="work"))


def test_meets_the_protocol(synthetic):
    assert isinstance(synthetic, Evaluator)
    # Tiles in the order of the scenes given, then row, then column.
    assert list(synthetic.images()) == ["plane@16,0", "plane@144,0", "layered@16,0",
                                        "layered@144,0"]


def test_measurement_has_components_and_diagnostics(synthetic):
    p = synthetic.space.parse("seed5")
    m = synthetic.evaluate(p, "plane@16,0")
    assert isinstance(m, Measurement) and m.failure is None
    c = m.components
    assert set(c) >= {"density", "error", "accuracy", "time", "penalty", "q"}
    assert m.quality == pytest.approx(c["density"] * c["accuracy"] * c["penalty"])
    assert c["error"] < 0.3 and 0.05 < c["density"] < 0.5
    d = m.diagnostics
    assert d["edgels"] == d["matched"] + d["ambiguous"] + d["dissimilar"]
    assert d["edgels"] == sum(d[f"ch{k}.edgels"] for k in (1, 2, 3))
    assert "ch3.seconds" in d and "ch4.edgels" not in d
    assert m.seconds == d["work"]  # time mode "work"


def test_work_time_is_deterministic(synthetic):
    p = synthetic.space.parse("seed3")
    a = synthetic.evaluate(p, "layered@144,0")
    b = synthetic.evaluate(p, "layered@144,0")
    assert a.seconds == b.seconds and a.quality == b.quality


def test_work_time_is_charged_by_default():
    ev = StereoEvaluator(Database((textured_plane(size=(140, 300)),)))
    m = ev.evaluate(ev.space.parse("seed1"), ev.images()[0])
    assert m.seconds == m.components["time"] == m.diagnostics["work"]
    assert 0 < m.seconds < 1


def test_cpu_time_is_charged_when_asked():
    ev = StereoEvaluator(Database((textured_plane(size=(140, 300)),)), Objective(time="cpu"))
    m = ev.evaluate(ev.space.parse("seed1"), ev.images()[0])
    assert m.seconds == m.components["time"] == pytest.approx(m.diagnostics["cpu"])
    assert 0 < m.seconds < 1


def test_work_time_is_scaled_to_this_machine():
    db = Database((textured_plane(size=(140, 300)),))
    one = StereoEvaluator(db, Objective(scale=1.0))
    two = StereoEvaluator(db, Objective(scale=2.5))
    p = one.space.parse("seed3")
    a, b = one.evaluate(p, one.images()[0]), two.evaluate(p, one.images()[0])
    assert b.seconds == pytest.approx(2.5 * a.seconds) and a.diagnostics["work"] == a.seconds


def test_pickles_without_the_loaded_images():
    spec = DatabaseSpec(None, limit=2)
    ev = StereoEvaluator(spec)
    ev.images()  # opens the built-in database in this process
    blob = pickle.dumps(ev)
    assert len(blob) < 5000
    back = pickle.loads(blob)
    assert back.images() == ev.images()
    m = back.evaluate(back.space.parse("seed2"), back.images()[0])
    assert m.failure is None and m.quality > 0


def test_a_failing_matcher_is_a_failed_measurement(synthetic):
    bad = Params(((0.0, 2.0, 5.0),))  # sigma 0: the matcher refuses
    m = synthetic.evaluate(bad, "plane@16,0")
    assert m.failure and m.quality == 0.0 and not math.isnan(m.seconds)


def test_unknown_tile_is_a_usage_error(synthetic):
    with pytest.raises(UsageError, match="no tile"):
        synthetic.evaluate(synthetic.space.parse("seed1"), "nowhere@0,0")


def test_bad_database_is_a_usage_error(tmp_path):
    ev = StereoEvaluator(DatabaseSpec(str(tmp_path / "missing")))
    with pytest.raises(UsageError, match="no such folder"):
        ev.images()
