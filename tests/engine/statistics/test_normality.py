"""Normality tests of recorded populations (table 6.5)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.cli import main
from engine.statistics.normality import (
    geary,
    geary_threshold,
    kolmogorov_smirnov,
    ks_threshold,
    normality_table,
)


def _rates(draw, size: int, count: int = 1500, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    rows, _ = normality_table({i: draw(rng, size) for i in range(count)})
    ks, g = rows
    return ks.fails / ks.total, g.fails / g.total


def test_thresholds_are_the_thesis_values_for_30_points():
    assert ks_threshold(30) == pytest.approx(0.24, abs=0.005)
    assert geary_threshold(30) == pytest.approx(2.042, abs=0.001)


def test_normal_samples_are_accepted_at_the_stated_rate():
    ks, g = _rates(lambda rng, k: rng.normal(3.0, 2.0, k), 30)
    assert ks <= 0.05          # estimated parameters make KS conservative
    assert 0.02 <= g <= 0.08   # Geary: about alpha = 0.05


def test_skewed_samples_are_rejected():
    ks, g = _rates(lambda rng, k: rng.exponential(1.0, k), 100)
    assert ks >= 0.8 and g >= 0.4
    ks, g = _rates(lambda rng, k: rng.lognormal(0.0, 1.0, k), 30)
    assert ks >= 0.25 and g >= 0.35


def test_statistics_on_known_cases():
    x = np.linspace(-1, 1, 50)          # uniform: flat, Geary ratio above sqrt(2/pi)
    assert geary(x) > 2
    assert kolmogorov_smirnov(np.random.default_rng(0).normal(size=2000)) < 0.03
    assert np.isnan(geary([1.0, 1.0, 1.0]))


def test_table_skips_short_or_constant_candidates():
    rng = np.random.default_rng(1)
    rows, per = normality_table({"a": rng.normal(size=30), "b": [1.0] * 30, "c": [1.0, 2.0]})
    assert list(per) == ["a"]
    assert rows[0].total == 1 and rows[1].test == "Geary"


def test_teacher_normality_reads_a_mapping(tmp_path, capsys):
    rng = np.random.default_rng(2)
    path = tmp_path / "q.json"
    path.write_text(json.dumps({f"C{i}": list(rng.normal(size=30)) for i in range(10)}))
    assert main(["normality", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Table 6.5 counterpart" in out and "Geary" in out
    assert main(["normality", str(tmp_path / "missing.json")]) == 2


def test_teacher_normality_and_replay_read_a_store(tmp_path, capsys):
    from knowledge_base.store import Store

    rng = np.random.default_rng(3)
    path = tmp_path / "teacher.db"
    with Store.open(path) as store:
        run = store.new_run(seed=0, algorithm="test", config={})
        seq = 0
        for cid in range(1, 9):
            store.add_candidate(run, cid, f"C{cid}", 1, "seed")
            for k in range(12):
                seq += 1
                store.add_result(run, seq=seq, cid=cid, image=f"img{k}", stage=1,
                                 quality=float(rng.normal(0.02 + 0.002 * cid, 0.003)),
                                 seconds=1.0, components={}, diagnostics={}, failure=None)
        store.flush()
    assert main(["normality", str(path)]) == 0
    assert "8 candidates" in capsys.readouterr().out
    assert main(["simulate", "--replay", str(path), "--deadlines", "40", "--reps", "20"]) == 0
    assert "Table 6.4 counterpart" in capsys.readouterr().out
