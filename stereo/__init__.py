"""The multi-channel edgel stereo matcher under tuning (thesis 5.1).

Usable alone: it imports nothing else of TEACHER's::

    from stereo import match_pair
    result = match_pair(left, right, channels=[(2.4, 2.0, 5.0), (1.7, 2.0, 5.0)], search=64)
    result.disparity, result.dense, result.channels

Its parts: ``edgels`` (one channel's Canny edgels), ``matching`` (coarse-to-fine
matching), ``objective`` (Eq 5.1-5.3), ``database`` (scenes and tiles),
``synthetic`` (scenes with exact ground truth), ``parameters`` (table 5.1 and
the seeds of table 6.1 as plain data).
"""

from stereo.database import (
    BUILTIN,
    Database,
    Scene,
    Tile,
    TileViews,
    builtin_scene,
    load_scene,
    load_scenes,
    make_scene,
    read_disparity,
    read_image,
    read_pfm,
)
from stereo.edgels import Edgels, detect_edgels
from stereo.errors import StereoInputError
from stereo.matching import (
    ChannelDiagnostics,
    Matches,
    MatchResult,
    match_pair,
    nearest_fill,
    prepare,
)
from stereo.objective import Objective, TileScore, accuracy, objective, penalty, quality

__all__ = [
    "BUILTIN",
    "ChannelDiagnostics",
    "Database",
    "Edgels",
    "MatchResult",
    "Matches",
    "Objective",
    "Scene",
    "StereoInputError",
    "Tile",
    "TileScore",
    "TileViews",
    "accuracy",
    "builtin_scene",
    "detect_edgels",
    "load_scene",
    "load_scenes",
    "make_scene",
    "match_pair",
    "nearest_fill",
    "objective",
    "penalty",
    "prepare",
    "quality",
    "read_disparity",
    "read_image",
    "read_pfm",
]
