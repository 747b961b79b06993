"""The matcher's tunable parameters (thesis table 5.1) and hand-tuned seeds (table 6.1).

Plain data, so that ``stereo`` stays usable alone; TEACHER's engine turns it
into a ``knowledge_base.space.ParameterSpace``.
"""

from __future__ import annotations

# Per-channel parameters, table 5.1: name, low, high, unit, resolution, doc.
CHANNEL_PARAMETERS: tuple[dict, ...] = (
    dict(name="sigma", low=0.1, high=5.0, unit="px", resolution=0.1, scale=0.4,
         doc="width of the Gaussian blurring kernel"),
    dict(name="low", low=0.0, high=255.0, unit="intensity/px", resolution=0.1, scale=1.5,
         doc="low hysteresis threshold on gradient magnitude"),
    dict(name="high", low=1.0, high=255.0, unit="intensity/px", resolution=0.1, scale=2.5,
         doc="high hysteresis threshold on gradient magnitude"),
)

# The thesis's typical candidates had one to five channels.
MIN_CHANNELS = 1
MAX_CHANNELS = 5

# Hand-tuned seed candidates, table 6.1 (sigma-low-high per channel, coarse first).
SEEDS: dict[str, str] = {
    "seed1": "1.3-2.0-5.0",
    "seed2": "0.6-2.0-5.0",
    "seed3": "0.9-2.0-5.0/0.6-2.0-5.0",
    "seed4": "1.8-2.0-5.0/1.5-2.0-5.0",
    "seed5": "2.4-2.0-5.0/1.7-2.0-5.0/1.0-2.0-5.0",
    "seed6": "3.0-2.0-5.0/1.0-2.0-5.0/0.4-2.0-5.0",
    "seed7": "1.8-2.0-5.0/1.3-2.0-5.0/0.8-2.0-5.0/0.6-2.0-5.0",
}
