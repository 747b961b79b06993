"""The one tuning problem every contender of bench/peers.py is given.

Same parameter space (``engine.algorithms.registry.stereo_space``: per channel σ, low,
high, 1-5 channels, low <= high), same tuning tiles, same objective (Eq 5.1-5.3
with the deterministic work timer, so no contender wins by a noisy clock), and
the same budget counted in subtests: one candidate on one tile.  A contender
sees only :class:`Ledger`, which counts every subtest it asks for — cached or
not — and logs it; the answer it hands back is scored by :meth:`Problem.test_score`
on every tile of scenes it never saw.

Subtest results are cached per invocation on (candidate string, tile), so a
point a contender revisits (the table 6.1 seeds, above all) costs wall time once;
the ledger still charges the subtest and the evaluator seconds it first took.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.algorithms.stereo import DatabaseSpec, StereoEvaluator
from engine.cli.options import DEFAULT_EMAX, DEFAULT_Q, DEFAULT_T0
from knowledge_base.evaluator import Measurement
from knowledge_base.space import ParameterSpace, Params
from stereo import Objective
from stereo.database import TILE

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "middlebury"
TUNE_SCENES = ("tsukuba", "venus", "sawtooth", "map")
TEST_SCENES = ("barn1", "bull", "poster", "barn2")


class BudgetSpent(Exception):
    """A contender asked for a subtest after its budget was used up."""


@dataclass
class SubtestCache:
    """(candidate string, tile) -> (Measurement, evaluator seconds it took the first time)."""

    entries: dict[tuple[str, str], tuple[Measurement, float]] = field(default_factory=dict)
    hits: int = 0
    misses: int = 0

    def measure(self, evaluator: StereoEvaluator, params: Params, text: str,
                tile: str) -> tuple[Measurement, float]:
        key = (text, tile)
        got = self.entries.get(key)
        if got is not None:
            self.hits += 1
            return got
        self.misses += 1
        t0 = time.perf_counter()
        try:
            m = evaluator.evaluate(params, tile)
        except Exception as exc:  # noqa: BLE001 -- as InlineRunner: a failure is a value
            m = Measurement.failed(f"{type(exc).__name__}: {exc}")
        got = (m.checked(), time.perf_counter() - t0)
        self.entries[key] = got
        return got


@dataclass
class Problem:
    """The shared problem: space, tuning and test evaluators, and the caches."""

    space: ParameterSpace
    tune: StereoEvaluator
    test: StereoEvaluator
    tune_scenes: tuple[str, ...]
    test_scenes: tuple[str, ...]
    workdir: Path
    tune_cache: SubtestCache = field(default_factory=SubtestCache)
    test_cache: SubtestCache = field(default_factory=SubtestCache)

    @property
    def tune_tiles(self) -> list[str]:
        return list(self.tune.images())

    @property
    def test_tiles(self) -> list[str]:
        return list(self.test.images())

    @property
    def seeds(self) -> dict[str, str]:
        """Table 6.1's hand-tuned candidates, by name."""
        return dict(self.space.named)

    def canonical(self, params: Params) -> tuple[Params, str]:
        """``params`` repaired into the space (clip, quantise, low <= high) and its string."""
        p = self.space.check(self.space.repair(params))
        return p, self.space.format(p)

    def ledger(self, budget: int) -> Ledger:
        return Ledger(self, budget)

    def tune_score(self, text: str) -> float:
        """The mean quality over every tuning tile (cached; charged to no contender)."""
        p = self.space.parse(text)
        text = self.space.format(p)
        qs = [self.tune_cache.measure(self.tune, p, text, t)[0].quality for t in self.tune_tiles]
        return float(np.mean(qs))

    def test_score(self, text: str) -> float:
        """O(P, B_test) of Eq 5.3: the mean quality over every test tile (cached)."""
        p = self.space.parse(text)
        text = self.space.format(p)
        qs = [self.test_cache.measure(self.test, p, text, t)[0].quality for t in self.test_tiles]
        return float(np.mean(qs))


class Ledger:
    """A contender's view of the problem: every subtest counted, logged and cached.

    It also meets ``knowledge_base.evaluator.Evaluator`` (``space``, ``images``,
    ``evaluate``), so TEACHER's Tuner can run on it unchanged.
    """

    def __init__(self, problem: Problem, budget: int):
        self.problem = problem
        self.space = problem.space
        self.budget = budget
        self.used = 0
        self.eval_seconds = 0.0
        self.log: dict[str, dict[str, float]] = {}  # candidate -> tile -> quality

    # the Evaluator protocol
    def images(self) -> Sequence[str]:
        return self.problem.tune_tiles

    def evaluate(self, params: Params, image: str) -> Measurement:
        p, text = self.problem.canonical(params)
        return self.subtest(p, text, image)

    # for the peers
    @property
    def left(self) -> int:
        return self.budget - self.used

    def subtest(self, params: Params, text: str, tile: str) -> Measurement:
        """One candidate on one tuning tile; charged even when the cache answers."""
        if self.used >= self.budget:
            raise BudgetSpent(f"budget of {self.budget} subtests used up")
        m, seconds = self.problem.tune_cache.measure(self.problem.tune, params, text, tile)
        self.used += 1
        self.eval_seconds += seconds
        self.log.setdefault(text, {})[tile] = m.quality
        return m

    def quality(self, text: str, tile: str) -> float:
        p = self.space.parse(text)
        return self.subtest(p, self.space.format(p), tile).quality

    def best_tested(self, *, full: int | None = None) -> str:
        """The candidate with the highest tuning mean, among those tested on ``full`` tiles if any."""
        pool = {t: list(q.values()) for t, q in self.log.items()}
        if full is not None:
            done = {t: q for t, q in pool.items() if len(q) >= full}
            if done:
                pool = done
            else:
                most = max(len(q) for q in pool.values())
                pool = {t: q for t, q in pool.items() if len(q) == most}
        return max(pool, key=lambda t: (float(np.mean(pool[t])), -len(t)))


def random_candidate(space: ParameterSpace, rng: np.random.Generator) -> Params:
    """A point drawn uniformly: channel count, then σ, low, high per channel (low <= high)."""
    n = int(rng.integers(space.min_channels, space.max_channels + 1))
    sigma, low, high = space.channel
    chans = []
    for _ in range(n):
        s = rng.uniform(sigma.low, sigma.high)
        a, b = rng.uniform(low.low, low.high), rng.uniform(high.low, high.high)
        chans.append((s, min(a, b), max(a, b)))
    return space.repair(Params(tuple(chans)))


def build_problem(*, data: Path = DATA, tune_scenes: Sequence[str] = TUNE_SCENES,
                  test_scenes: Sequence[str] = TEST_SCENES, tiles: int | None = None,
                  tile_size: int = TILE,
                  t0: float = DEFAULT_T0, q: float = DEFAULT_Q,
                  e_max: float = DEFAULT_EMAX) -> Problem:
    """Symlink the two scene sets into a temp dir (the data stay where they are) and open them.

    ``tiles`` keeps that many tuning tiles (and as many test tiles), spread evenly.
    The objective's t0, q and e_max default to the product's (``engine.cli.options``).
    """
    work = Path(tempfile.mkdtemp(prefix="teacher-peers-"))
    for part, names in (("tune", tune_scenes), ("test", test_scenes)):
        (work / part).mkdir()
        for name in names:
            src = data / name
            if not (src / "meta.json").exists():
                raise SystemExit(f"scene {name!r} not found under {data}")
            (work / part / name).symlink_to(src, target_is_directory=True)
    objective = Objective(t0=t0, q=q, e_max=e_max, time="work")
    tune = StereoEvaluator(DatabaseSpec(str(work / "tune"), tile_size, tiles), objective)
    test = StereoEvaluator(DatabaseSpec(str(work / "test"), tile_size, tiles), objective)
    tune.images()
    test.images()
    return Problem(tune.space, tune, test, tuple(tune_scenes), tuple(test_scenes), work)


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of its Student t confidence interval."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return float(x.mean()) if x.size else math.nan, math.nan
    half = stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)
