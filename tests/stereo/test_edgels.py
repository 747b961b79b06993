"""Edgel extraction: counts respond to blur and thresholds; positions are sub-pixel."""

from __future__ import annotations

import numpy as np
import pytest

from stereo import StereoInputError, detect_edgels
from stereo.synthetic import textured_plane


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return textured_plane().left


def test_more_blur_gives_fewer_edgels(image):
    counts = [len(detect_edgels(image, sigma=s, low=2.0, high=5.0)) for s in (0.6, 1.2, 2.4, 4.0)]
    assert counts == sorted(counts, reverse=True)
    assert counts[0] > counts[-1] * 1.5


def test_higher_thresholds_give_fewer_edgels(image):
    counts = [len(detect_edgels(image, sigma=1.0, low=lo, high=hi))
              for lo, hi in ((1, 3), (2, 5), (5, 10), (10, 20), (20, 40))]
    assert counts == sorted(counts, reverse=True)
    assert counts[-1] < counts[0]


def test_low_threshold_grows_chains_from_the_same_seeds(image):
    strict = detect_edgels(image, sigma=1.0, low=8.0, high=8.0)
    loose = detect_edgels(image, sigma=1.0, low=2.0, high=8.0)
    assert len(loose) > len(strict)


def test_vertical_step_is_found_at_its_sub_pixel_position():
    # A ramp-blurred step centred at x = 20.3: edgels must sit there, not at 20 or 21.
    xs = np.arange(48, dtype=np.float32)
    row = 50 + 120 / (1 + np.exp(-(xs - 20.3) / 0.8))
    img = np.tile(row, (32, 1))
    e = detect_edgels(img, sigma=1.0, low=2.0, high=5.0)
    assert len(e) > 20
    assert np.all(np.abs(e.x - 20.3) < 0.1)
    assert np.all(e.gx > 0) and np.all(np.abs(e.orientation) < 1)
    assert np.unique(e.chain).size == 1  # one straight contour, one chain
    np.testing.assert_allclose(e.magnitude, np.hypot(e.gx, e.gy), rtol=1e-5)


def test_gradient_is_in_intensity_per_pixel():
    ramp = np.tile(np.arange(64, dtype=np.float32) * 3.0, (32, 1))  # slope 3 intensity/px
    ramp[:, 32:] = ramp[:, 31:32]  # stop the ramp: an edge at its end
    e = detect_edgels(ramp, sigma=0.5, low=0.5, high=1.0)
    assert len(e) > 0
    assert np.max(e.magnitude) == pytest.approx(3.0, rel=0.05)


def test_bad_options_are_input_errors(image):
    with pytest.raises(StereoInputError):
        detect_edgels(image, sigma=1.0, low=6.0, high=5.0)
    with pytest.raises(StereoInputError):
        detect_edgels(image, sigma=0.0, low=1.0, high=5.0)


def test_one_pass_over_all_channels_finds_what_each_channel_finds_alone():
    from stereo.edgels import detect_channels

    scene = textured_plane()
    channels = [(2.4, 2.0, 5.0), (1.7, 3.0, 6.0), (1.0, 2.0, 5.0)]
    roi = (20, 4, 180, 120)
    together = detect_channels(scene.left, scene.right, channels, roi=roi, right_chains=True)
    assert len(together) == len(channels)
    # by default the right view's contours are not labelled (the matcher never reads them)
    plain = detect_channels(scene.left, scene.right, channels, roi=roi)
    for (lp, rp), (lt, rt) in zip(plain, together):
        assert (rp.chain == -1).all() and (rp.x == rt.x).all()
        np.testing.assert_array_equal(lp.chain, lt.chain)
    for (sigma, low, high), pair in zip(channels, together):
        # the roi crops the left view; the right view's edgels are all returned
        for view, box, got in zip((scene.left, scene.right), (roi, None), pair):
            alone = detect_edgels(view, sigma=sigma, low=low, high=high, roi=box)
            assert len(got) == len(alone) > 0
            for field in ("x", "y", "col", "y_sub", "gx", "gy", "magnitude", "orientation"):
                np.testing.assert_array_equal(getattr(got, field), getattr(alone, field))
            # chains are numbered per band: compare the partition, not the ids
            _, a = np.unique(got.chain, return_inverse=True)
            _, b = np.unique(alone.chain, return_inverse=True)
            assert (a[:, None] == a[None, :]).sum() == (b[:, None] == b[None, :]).sum()


@pytest.mark.parametrize("kind", ["blurred", "small", "steep"])
def test_the_edge_kernel_is_opencvs_canny_exactly(kind):
    # Our thinning and hysteresis (stereo._kernels.edges_of) must give OpenCV's Canny
    # edges (L2 gradient) pixel for pixel, with one OpenCV thread (as the tuner runs
    # it: then OpenCV uses IPP's Canny) and with several.
    import cv2

    from stereo.edgels import _canny_thresholds, kernels

    rng = np.random.default_rng(["blurred", "small", "steep"].index(kind))
    threads = cv2.getNumThreads()
    edges_seen = 0
    try:
        for case in range(12):
            h, w = (int(v) for v in rng.integers(1, 70, 2))
            if kind == "blurred":
                img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0),
                                       1.2)
                dx = cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3, scale=2)
                dy = cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3, scale=2)
                low, high = sorted(rng.uniform(0, 8, 2))
            elif kind == "small":
                dx, dy = (rng.integers(-40, 41, (h, w)).astype(np.int16) for _ in range(2))
                low, high = sorted(rng.uniform(0, 3, 2))
            else:
                # Far steeper than images of 0-255 give (|dx| <= 2040).
                dx, dy = (rng.integers(-27000, 27001, (h, w)).astype(np.int16) for _ in range(2))
                low, high = sorted(rng.uniform(0, 255, 2))
            lo, hi = _canny_thresholds(low, high)
            rows = np.ones(h, np.int32)
            edges = np.empty((h, w), np.uint8)
            found = np.empty(h * w, np.int32)
            n = kernels().edges_of(dx, dy, lo * rows, hi * rows, rows, -rows, -rows,
                                   np.empty((h + 2) * (w + 2), np.uint8), found,
                                   np.empty(h * w, np.int32), edges)
            cv2.setNumThreads(1 if case % 2 else 4)
            want = cv2.Canny(dx, dy, max(low, 1e-3) * 16, high * 16, L2gradient=True)
            np.testing.assert_array_equal(edges, want)
            np.testing.assert_array_equal(found[:n], np.flatnonzero(want))
            edges_seen += n
    finally:
        cv2.setNumThreads(threads)
    assert edges_seen > 0
