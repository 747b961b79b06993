"""A fast analytic evaluator: a known quality landscape instead of an algorithm.

It meets the same Evaluator contract as the stereo matcher, so the engine,
rules, statistics and reports can be exercised (and soaked, and simulated)
in milliseconds.  Quality is a smooth function of the parameters with a
single optimum, multiplied by a per-image difficulty shared by all
candidates and a per-(candidate, image) noise, both derived from stable
hashes so that a subtest always returns the same number.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field

from knowledge_base.evaluator import Measurement
from knowledge_base.space import ParameterSpace, Params


def _unit(text: str) -> float:
    """A stable pseudo-random number in [0, 1) from ``text``."""
    return (zlib.crc32(text.encode()) & 0xFFFFFFFF) / 2**32


def _gauss(text: str) -> float:
    u1 = max(_unit(text + "#1"), 1e-12)
    u2 = _unit(text + "#2")
    return math.sqrt(-2 * math.log(u1)) * math.cos(2 * math.pi * u2)


@dataclass
class AnalyticEvaluator:
    """Quality peaks at ``optimum`` (a channel tuple repeated per channel count).

    ``channel_bonus[k]`` multiplies the quality of a candidate with k channels.
    ``noise`` is the relative per-test noise, ``image_spread`` the relative
    spread of image difficulty.  ``fail_images`` always fail (for fault tests).
    """

    space: ParameterSpace
    n_images: int = 24
    optimum: Sequence[float] = (1.6, 3.5, 7.0)
    width: float = 3.0
    channel_bonus: Sequence[float] = (0.7, 0.9, 1.0, 0.95, 0.85)
    noise: float = 0.15
    image_spread: float = 0.3
    fail_images: frozenset = field(default_factory=frozenset)

    def images(self) -> list[str]:
        return [f"img{i:03d}" for i in range(self.n_images)]

    def true_quality(self, params: Params) -> float:
        scales = [p.scale for p in self.space.channel]
        d2 = 0.0
        for ch in params.channels:
            d2 += sum(((v - o) / s) ** 2 for v, o, s in zip(ch, self.optimum, scales))
        d2 /= max(1, params.n_channels)
        k = min(params.n_channels, len(self.channel_bonus)) - 1
        return self.channel_bonus[k] * math.exp(-d2 / (2 * self.width**2))

    def evaluate(self, params: Params, image: str) -> Measurement:
        if image in self.fail_images:
            return Measurement.failed(f"image {image} cannot be read")
        text = self.space.format(params)
        difficulty = 1 + self.image_spread * _gauss("image:" + image)
        noise = 1 + self.noise * _gauss(text + "@" + image)
        q = max(0.0, self.true_quality(params) * difficulty * noise)
        edgels = 1000.0 * params.n_channels
        return Measurement(
            quality=q,
            components={"density": q, "accuracy": 1.0, "error": 0.0, "time": 0.001},
            seconds=0.001,
            diagnostics={"edgels": edgels, "matched": edgels * q, "ambiguous": 10.0,
                         "dissimilar": 5.0},
        )
