"""Matching synthetic scenes with exact ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from stereo import StereoInputError, match_pair
from stereo.synthetic import layered, slanted_plane, textured_plane

SEED5 = [(2.4, 2.0, 5.0), (1.7, 2.0, 5.0), (1.0, 2.0, 5.0)]


def errors(scene, result):
    m = np.isfinite(result.disparity)
    return np.abs(result.disparity[m] - scene.gt[m])


def test_fronto_parallel_plane_is_matched_with_sub_pixel_error():
    scene = textured_plane(7.25)
    result = match_pair(scene.left, scene.right, channels=SEED5, search=scene.search)
    err = errors(scene, result)
    assert result.density > 0.1
    assert np.median(err) < 0.15
    assert np.mean(err < 0.5) > 0.9


def test_slanted_plane_recovers_its_disparities():
    scene = slanted_plane(6.0, 0.04)
    result = match_pair(scene.left, scene.right, channels=SEED5, search=scene.search)
    err = errors(scene, result)
    assert result.density > 0.1
    assert np.median(err) < 0.3
    assert np.mean(err > 2) < 0.03
    # The recovered disparity grows with x as the plane does.
    m = result.matches
    slope = np.polyfit(m.x, m.disparity, 1)[0]
    assert slope == pytest.approx(0.04, abs=0.01)


def test_two_layers_recover_both_disparities():
    scene = layered(4.0, 12.0)
    result = match_pair(scene.left, scene.right, channels=SEED5, search=scene.search)
    d, gt = result.disparity, scene.gt
    front = np.isfinite(d) & (gt == 12.0)
    back = np.isfinite(d) & (gt == 4.0)
    assert front.sum() > 300 and back.sum() > 300
    assert np.median(d[front]) == pytest.approx(12.0, abs=0.3)
    assert np.median(d[back]) == pytest.approx(4.0, abs=0.3)
    assert np.mean(np.abs(d[front | back] - gt[front | back]) > 2) < 0.05


def test_diagnostics_account_for_every_edgel():
    scene = textured_plane()
    result = match_pair(scene.left, scene.right, channels=SEED5, search=scene.search)
    assert len(result.channels) == 3
    for ch in result.channels:
        assert ch.edgels == ch.matched + ch.ambiguous + ch.dissimilar
        assert ch.pairs > 0 and ch.seconds > 0
    assert result.channels[0].predicted == 0
    assert result.channels[1].predicted > 0  # the coarse channel narrowed the finer one
    assert len(result.matches) == sum(ch.matched for ch in result.channels)


def test_coarse_to_fine_compares_fewer_pairs_than_full_windows():
    scene = textured_plane()
    ch = [(1.0, 2.0, 5.0)]
    alone = match_pair(scene.left, scene.right, channels=ch, search=64)
    guided = match_pair(scene.left, scene.right, channels=[(2.4, 2.0, 5.0)] + ch, search=64)
    assert guided.channels[1].pairs < alone.channels[0].pairs / 2
    assert guided.channels[1].edgels == alone.channels[0].edgels


def test_roi_limits_the_matched_edgels_and_the_density():
    scene = textured_plane()
    full = match_pair(scene.left, scene.right, channels=SEED5[:1], search=scene.search)
    roi = (96, 0, 224, 128)
    part = match_pair(scene.left, scene.right, channels=SEED5[:1], search=scene.search, roi=roi)
    assert np.all(part.matches.col >= 96)
    assert not np.isfinite(part.disparity[:, :96]).any()
    assert part.channels[0].edgels < full.channels[0].edgels


def test_dense_map_fills_every_pixel_from_the_matches():
    scene = textured_plane()
    result = match_pair(scene.left, scene.right, channels=SEED5, search=scene.search)
    dense = result.dense
    assert np.isfinite(dense).all()
    known = np.isfinite(result.disparity)
    np.testing.assert_array_equal(dense[known], result.disparity[known])
    assert np.median(np.abs(dense - scene.gt)) < 0.3


def test_nothing_to_match_gives_an_empty_result():
    flat = np.full((64, 96), 100.0, dtype=np.float32)
    result = match_pair(flat, flat, channels=SEED5, search=16)
    assert len(result.matches) == 0 and result.density == 0.0
    assert np.isnan(result.dense).all()


def test_mismatched_views_are_input_errors():
    scene = textured_plane()
    with pytest.raises(StereoInputError, match="sizes differ"):
        match_pair(scene.left, scene.right[:, :-1], channels=SEED5, search=16)
    with pytest.raises(StereoInputError):
        match_pair(scene.left, scene.right, channels=[], search=16)
