"""The objective, Eq 5.1-5.3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stereo import Objective, StereoInputError, accuracy, match_pair, objective, penalty, quality
from stereo.synthetic import textured_plane


@given(t0=st.floats(0, 1e3), q=st.floats(1e-3, 1e3))
def test_penalty_is_one_at_zero_time(t0, q):
    assert penalty(0.0, t0, q) == pytest.approx(1.0)


@given(t0=st.floats(0, 100), q=st.floats(1e-2, 100),
       a=st.floats(0, 1e3), b=st.floats(0, 1e3))
def test_penalty_decreases_with_time(t0, q, a, b):
    lo, hi = sorted((a, b))
    assert penalty(hi, t0, q) <= penalty(lo, t0, q) + 1e-12
    assert 0.0 <= penalty(hi, t0, q) <= 1.0


def test_penalty_matches_figure_5_2():
    # q = 0.05, t0 = 120 s: p(t0) = (1 + e^-6) / 2.
    assert penalty(120, 120, 0.05) == pytest.approx((1 + math.exp(-6)) / 2)
    assert penalty(1e6, 120, 0.05) == 0.0


def test_accuracy_clips_at_e_max():
    assert accuracy(0.0, 5.0) == 1.0
    assert accuracy(2.5, 5.0) == pytest.approx(0.5)
    assert accuracy(5.0, 5.0) == 0.0
    assert accuracy(50.0, 5.0) == 0.0
    assert accuracy(math.inf, 5.0) == 0.0


def test_quality_and_objective():
    assert quality(0.2, 0.5, 0.5) == pytest.approx(0.05)
    assert objective([0.1, 0.3]) == pytest.approx(0.2)
    assert objective([]) == 0.0


@pytest.mark.parametrize("kw", [{"e_max": 0}, {"e_max": -1}, {"t0": -1}, {"q": 0},
                                {"time": "sundial"}, {"probes": -2}])
def test_bad_objective_values_are_input_errors(kw):
    with pytest.raises(StereoInputError):
        Objective(**kw)


@pytest.fixture(scope="module")
def plane_result():
    scene = textured_plane()
    return scene, match_pair(scene.left, scene.right, channels=[(1.7, 2, 5), (1.0, 2, 5)],
                             search=scene.search)


def test_score_uses_matched_pixels_with_ground_truth(plane_result):
    scene, result = plane_result
    s = Objective(t0=0.01, q=300, e_max=2.0).score(result, scene.gt, 0.0)
    assert s.density == pytest.approx(result.density)
    assert s.scored == s.matched == result.matched_pixels
    assert s.error < 0.3
    assert s.accuracy == pytest.approx(1 - s.error / 2.0)
    assert s.quality == pytest.approx(s.density * s.accuracy)  # p(0) = 1


def test_score_clips_accuracy_when_error_exceeds_e_max(plane_result):
    scene, result = plane_result
    s = Objective(e_max=1.0).score(result, scene.gt + 3.0, 0.001)
    assert s.error > 2.5 and s.accuracy == 0.0 and s.quality == 0.0


def test_probe_points_are_fixed_per_tile(plane_result):
    scene, result = plane_result
    obj = Objective(probes=10)
    a = obj.score(result, scene.gt, 0.0, key="plane@0,0")
    b = obj.score(result, scene.gt, 0.0, key="plane@0,0")
    assert a.scored == 10 and a.error == b.error
    assert a.error < 0.5


def test_unknown_ground_truth_is_not_scored(plane_result):
    scene, result = plane_result
    gt = scene.gt.copy()
    gt[:] = np.nan
    s = Objective().score(result, gt, 0.0)
    assert s.scored == 0 and s.error == math.inf and s.quality == 0.0
