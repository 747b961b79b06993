"""engine/inference/rete.py: experta's Rete with its fast paths fires exactly as without them."""

from __future__ import annotations

from engine.algorithms.analytic import AnalyticEvaluator
from engine.inference import rete
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store


def _firings(space, path, width: int) -> list[tuple]:
    store = Store.open(path)
    try:
        out = Tuner(TuneConfig(budget=120, seed=4, width=width), AnalyticEvaluator(space),
                    store).run()
        return [(f.fire, f.rule, f.facts, f.bindings, f.note) for f in store.firings(out.run)]
    finally:
        store.close()


def test_fast_paths_fire_as_experta_does(space, tmp_path):
    fast = {w: _firings(space, tmp_path / f"fast{w}.db", w) for w in (1, 3)}
    rete.uninstall()
    try:
        slow = {w: _firings(space, tmp_path / f"slow{w}.db", w) for w in (1, 3)}
    finally:
        rete.install()
    for w in (1, 3):
        assert len(fast[w]) > 300
        assert fast[w] == slow[w]
