"""A sleeping evaluator: tests that cost wall time and no CPU.

``SleepingEvaluator`` answers like the analytic evaluator (engine/algorithms/analytic.py:
a known quality landscape over table 5.1's space, deterministic in the
candidate and the tile) but each test first sleeps.  The sleep is ``seconds``
long, times ``1 + spread * g`` where ``g`` is a standard normal drawn from a
stable hash of the candidate and the tile (clipped at zero), so a test always
takes the same time and a seeded run repeats.  A worker that sleeps uses no
CPU, so one small machine can host dozens of workers and measure what the
driver alone can keep busy (bench/scaling.py).

From the command line: ``teacher tune --algorithm sleep:50ms`` (every test
50 ms) or ``--algorithm sleep:500ms:20%`` (a spread of 20% of the mean).
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass, field

from engine.algorithms.analytic import AnalyticEvaluator, _gauss
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.space import ParameterSpace, Params
from knowledge_base.units import parse_duration


@dataclass
class SleepingEvaluator:
    """Sleeps ``seconds`` (spread ``spread``, relative) per test, then scores analytically."""

    space: ParameterSpace
    seconds: float
    spread: float = 0.0
    n_images: int = 24
    algorithm: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not self.seconds >= 0 or not self.spread >= 0:
            raise UsageError(f"sleep {self.seconds!r} s, spread {self.spread!r}: give times >= 0")
        self.inner = AnalyticEvaluator(self.space, n_images=self.n_images)
        if not self.algorithm:
            self.algorithm = f"sleep:{self.seconds * 1e3:g}ms:{self.spread:.0%}"

    def images(self) -> list[str]:
        return self.inner.images()

    def duration(self, params: Params, image: str) -> float:
        """The seconds a test of ``params`` on ``image`` sleeps (the same every time)."""
        g = _gauss("time:" + self.space.format(params) + "@" + image)
        return self.seconds * max(0.0, 1.0 + self.spread * g)

    def evaluate(self, params: Params, image: str) -> Measurement:
        t = self.duration(params, image)
        time.sleep(t)
        m = self.inner.evaluate(params, image)
        return dataclasses.replace(m, seconds=t, components={**m.components, "time": t})


_SPEC = re.compile(r"sleep:([^:]+)(?::([0-9.]+)%)?")


def sleeping_from_spec(spec: str, space: ParameterSpace) -> SleepingEvaluator:
    """``sleep:50ms`` or ``sleep:500ms:20%`` -> a SleepingEvaluator; UsageError otherwise."""

    m = _SPEC.fullmatch(spec.strip())
    if not m:
        raise UsageError(f"--algorithm {spec!r}: write sleep:TIME or sleep:TIME:SPREAD%, "
                         f"e.g. sleep:50ms or sleep:500ms:20%")
    try:
        seconds = parse_duration(m.group(1))
    except UsageError as exc:
        raise UsageError(f"--algorithm {spec!r}: {exc}") from None
    spread = float(m.group(2)) / 100 if m.group(2) else 0.0
    if seconds > 3600:
        raise UsageError(f"--algorithm {spec!r}: a test of more than an hour is not a benchmark")
    return SleepingEvaluator(space, seconds, spread, algorithm=spec.strip())
