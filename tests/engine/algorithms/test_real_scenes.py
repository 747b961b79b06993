"""The seeds on real Middlebury tiles give plausible densities and errors.

Bounds were measured (seed 5, 128x128 tiles, every matched pixel scored) and
widened by a margin; the shared data lives next to the repository, in
../shared/data, and these tests skip cleanly where it is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator
from stereo import Objective

DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "middlebury"

# scene: (density low, density high, mean error high in px) over the tiles, seed 5.
BOUNDS = {
    "venus": (0.02, 0.25, 1.0),
    "tsukuba": (0.08, 0.30, 1.2),
}


@pytest.fixture(scope="module", params=sorted(BOUNDS))
def measured(request):
    folder = DATA / request.param
    if not folder.is_dir():
        pytest.skip(f"shared Middlebury data not found at {folder}")
    ev = StereoEvaluator(DatabaseSpec(str(folder)), Objective(time="work"))
    params = ev.space.parse("seed5")
    return request.param, [ev.evaluate(params, image) for image in ev.images()]


def test_seed5_density_is_plausible(measured):
    scene, ms = measured
    lo, hi, _ = BOUNDS[scene]
    dens = [m.components["density"] for m in ms]
    assert all(m.failure is None for m in ms)
    assert lo <= min(dens) and max(dens) <= hi


def test_seed5_error_is_plausible(measured):
    scene, ms = measured
    _, _, err = BOUNDS[scene]
    errors = [m.components["error"] for m in ms]
    assert max(errors) < err
    assert np.mean([m.components["accuracy"] for m in ms]) > 1 - err / 5.0


def test_more_channels_match_more(measured):
    scene, _ = measured
    ev = StereoEvaluator(DatabaseSpec(str(DATA / scene), limit=2), Objective(time="work"))
    one, four = ev.space.parse("seed1"), ev.space.parse("seed7")
    for image in ev.images():
        assert (ev.evaluate(four, image).components["density"]
                > ev.evaluate(one, image).components["density"])
