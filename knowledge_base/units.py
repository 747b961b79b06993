"""Quantities as a person writes them: durations (30ms, 2s), rates (200/s), pixels (2.5px).

Used by the command line (engine/cli/options.py) and the Python face
(engine/api.py); each raises UsageError naming the text and what to write.
"""

from __future__ import annotations

import math
import re

from knowledge_base.errors import UsageError

_UNITS = {"us": 1e-6, "µs": 1e-6, "ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0,
          "h": 3600.0}
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"


def parse_duration(text: str) -> float:
    """Seconds in ``text``: a number with an optional unit (us, ms, s, min, h); 30ms, 2s, 1.5min.

    A bare number is seconds.  Raises UsageError for anything else or a negative time.
    """
    m = re.fullmatch(rf"\s*({_NUMBER})\s*([a-zµ]*)\s*", str(text))
    if not m or m.group(2) not in ("", *_UNITS):
        raise UsageError(f"time {text!r} is not a duration; write e.g. 30ms, 2s or 1.5min")
    value = float(m.group(1)) * (_UNITS[m.group(2)] if m.group(2) else 1.0)
    if not math.isfinite(value) or value < 0:
        raise UsageError(f"time {text!r} must be a duration >= 0")
    return value


def parse_rate(text: str) -> float:
    """A rate in 1/second: ``300``, ``300/s``, ``0.3/ms``.  Must be > 0."""
    m = re.fullmatch(rf"\s*({_NUMBER})\s*(?:/\s*([a-zµ]+))?\s*", str(text))
    if not m or (m.group(2) and m.group(2) not in _UNITS):
        raise UsageError(f"q {text!r} is not a rate; write e.g. 300 (per second) or 0.3/ms")
    value = float(m.group(1)) / (_UNITS[m.group(2)] if m.group(2) else 1.0)
    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"q {text!r} must be > 0 (the penalty's steepness, 1/second)")
    return value


def parse_pixels(text: str) -> float:
    """A positive number of pixels (``5``, ``2.5px``)."""
    m = re.fullmatch(rf"\s*({_NUMBER})\s*(?:px)?\s*", str(text))
    if not m:
        raise UsageError(f"e_max {text!r} is not a number of pixels; write e.g. 5 or 2.5px")
    value = float(m.group(1))
    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"e_max {text!r} must be > 0 px")
    return value
