"""The contract between TEACHER and an algorithm under tuning.

An evaluator runs one subtest: one candidate parameter set on one test image,
and says how good it was.  TEACHER's engine, rules, statistics and reports
know nothing else about the algorithm.  The built-in evaluators (the edgel
stereo matcher, OpenCV's SGBM) and a user's own callable all meet it.

An evaluator is picklable (it is shipped to worker processes) and holds the
image database it tests on; ``images()`` names the test images in a stable
order.  ``evaluate`` never raises for a bad outcome of the algorithm: it
returns a Measurement whose ``failure`` says what went wrong, and the engine
records it as a failed subtest with quality 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from knowledge_base.space import ParameterSpace, Params


@dataclass(frozen=True)
class Measurement:
    """The outcome of one subtest.

    quality      q(i, P) of Eq 5.2, >= 0 (0 for a failure)
    components   named parts of the quality (density, error, accuracy, ...)
    seconds      the time charged to the test, in the evaluator's time unit
    diagnostics  numbers about the algorithm's internals that domain rules
                 may read (edgels found, ambiguous matches, ...)
    failure      None, or why the subtest failed
    """

    quality: float
    components: Mapping[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    failure: str | None = None

    @classmethod
    def failed(cls, reason: str, seconds: float = 0.0) -> Measurement:
        return cls(quality=0.0, seconds=seconds, failure=reason)

    def checked(self, *, signed: bool = False) -> Measurement:
        """This measurement, or a failure if its quality is not a finite number (>= 0
        unless ``signed``: an evaluator with a direction maximises any real number)."""
        if self.failure is not None:
            return self
        q = self.quality
        if not isinstance(q, (int, float)) or not math.isfinite(q) or (q < 0 and not signed):
            return Measurement.failed(f"evaluator returned quality {q!r}", self.seconds)
        return self


@runtime_checkable
class Evaluator(Protocol):
    """What the engine needs from an algorithm under tuning."""

    space: ParameterSpace

    def images(self) -> Sequence[str]:
        """Stable ids of the test images, in database order."""
        ...

    def evaluate(self, params: Params, image: str) -> Measurement:
        """Run the algorithm with ``params`` on ``image`` and score it."""
        ...
