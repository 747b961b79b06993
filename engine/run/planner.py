"""The run's stage plan: the presample, and the stages planned from it (thesis 4.3.3).

A run starts with the presample (:func:`presample_stage`).  When a stage
closes, rules/scheduling.py's ``carry_out_advance`` asks the host's
``plan_stage`` service, which is :meth:`StagePlanner.after`, for the stage after
it, handing over what the planner needs (the alive pool and the tests issued).
After the presample the planner plans the remaining stages from the
presample's estimates (engine/statistics/planning.py); later stages come from
that plan.  The planner reads only what it is given and the run's fixed
settings: it never calls back into the engine or the Tuner.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from engine.statistics import planning
from engine.statistics.planning import StageSpec
from knowledge_base.errors import UsageError

# Fewest tests per candidate a non-final stage plans for.
MIN_TESTS_PER_CANDIDATE = 3
# Most tests per candidate the well-tested floor asks of a non-final stage: twice the
# presample's, the plan's own measure of what a candidate's estimate needs.  Leaders that
# would need more cannot be made well-tested by a stage that also generates without giving
# up most of its candidates; the plain floor is kept and the sentence says so.
MAX_TESTS_PER_CANDIDATE = 2 * planning.PRESAMPLE_TESTS


def well_tested_floor(pool: Sequence, results: Callable[[int], Sequence[float]], *,
                      delta: float, gamma: float) -> tuple[int, int | None]:
    """Tests per candidate a non-final stage must plan for so that its leaders can become
    well-tested (rules/well_tested.py) while the stage runs, and the test at which the
    quickest leader would be (None: not within MAX_TESTS_PER_CANDIDATE).

    Every candidate walks the same image order (a blocked design), so a new candidate's
    k-th test is on the image the presampled candidates' k-th tests were on, and their
    first k results show whether k tests will make its mean trusted.  The floor is the
    test at which the quickest of the top third of the presampled candidates by sample
    mean (the ones rule 1 draws C_ref from) would be well-tested
    (planning.tests_to_well_tested: from its results in turn, then holding its mean and
    variance), at least MIN_TESTS_PER_CANDIDATE.  With fewer tests per candidate (the
    noise the stage plan compares, the blocked design's residual, can be far smaller than
    a candidate's spread over images) rules 1-6 would have nothing well-tested until the
    stage was nearly over.  When no leader would be well-tested within
    MAX_TESTS_PER_CANDIDATE tests, the plain MIN_TESTS_PER_CANDIDATE is kept.
    """
    tested = [c for c in pool if c["n"] >= 2]
    if not tested:
        return MIN_TESTS_PER_CANDIDATE, None
    ranked = sorted(tested, key=lambda c: (-c["mean"], c["cid"]))
    top = ranked[: max(1, -(-len(ranked) // 3))]
    need = [planning.tests_to_well_tested(results(c["cid"]), delta=delta, gamma=gamma,
                                          most=MAX_TESTS_PER_CANDIDATE) for c in top]
    reach = [k for k in need if k is not None]
    if not reach:
        return MIN_TESTS_PER_CANDIDATE, None
    quickest = min(reach)
    return max(MIN_TESTS_PER_CANDIDATE, quickest), quickest


def presample_stage(budget: int | None, seeds: int) -> StageSpec:
    """The presample of a run with ``budget`` tests (None: a duration) and ``seeds`` seeds."""
    each = planning.PRESAMPLE_TESTS
    if budget is not None:
        spec = planning.presample_plan(budget)
        n = max(spec.n, seeds)
        if n * each > budget // 2:
            need = 2 * n * each
            raise UsageError(
                f"budget {budget} is smaller than the presample needs "
                f"({each} tests on each of {n} seeds, at most half the budget): "
                f"give --budget {need} or more, or fewer --seeds"
            )
    else:
        n = max(2, seeds)
    return StageSpec("presample", "round-robin", n * each, n, False)


class StagePlanner:
    """Plans a run's stages after its presample.

    ``config`` is the run's TuneConfig (budget or deadline_seconds, strategy,
    stages, split, plan_noise, width); ``scores`` the run's blocked score model
    (for ``plan_noise="residual"``); ``clock`` the run's elapsed seconds and
    ``test_seconds`` the wall seconds of the tests so far (the run appends to
    it), for a deadline in seconds; ``width`` the tests the runner runs at once.
    """

    def __init__(self, config, presample: StageSpec, *, scores, clock: Callable[[], float],
                 test_seconds: Sequence[float], width: int):
        self.config = config
        self.presample = presample
        self.scores = scores
        self.clock = clock
        self.test_seconds = test_seconds
        self.width = width
        self.plan: list[StageSpec] = []

    def after(self, index: int, pool: Sequence, issued: int) -> tuple[StageSpec, str]:
        """The stage after stage ``index``, and a sentence saying what was planned ("" when
        nothing was).  ``pool``: the alive Candidate facts; ``issued``: tests issued."""
        said = ""
        if index == 0:
            self.plan, said = self._plan_after_presample(pool, issued)
        return self.plan[min(index, len(self.plan) - 1)], said

    def _plan_after_presample(self, pool: Sequence, issued: int) -> tuple[list[StageSpec], str]:
        cfg = self.config
        tested = [c for c in pool if c["n"] >= 2]
        if cfg.budget is not None:
            left = cfg.budget - issued
        else:
            per = float(np.mean(self.test_seconds)) if self.test_seconds else 1.0
            width = min(int(self.width), int(cfg.width or 1))
            left = max(1, int(width * (cfg.deadline_seconds - self.clock()) / max(per, 1e-6)))
        specs: list = []
        said = ""
        floor, quickest = well_tested_floor(tested, self.scores.results, delta=cfg.delta,
                                            gamma=cfg.gamma)
        if tested and left >= 2:
            means = np.array([c["mean"] for c in tested])
            variances = np.array([c["var"] for c in tested])
            if cfg.plan_noise == "residual":
                # What the scores compare: quality on the average image, and the noise
                # left once the image effects of the blocked design are taken out.
                raw_var = [c["var"] if c["n"] >= 2 else float("nan") for c in tested]
                means, variances = self.scores.arrays([c["cid"] for c in tested],
                                                      [c["mean"] for c in tested], raw_var)
            mu0, s0, mv = planning.presample_estimates(np.asarray(means), np.asarray(variances))
            try:
                specs = planning.plan_stages(left, mu0=mu0, sigma0_sq=s0, mean_var=mv,
                                             strategy=cfg.strategy, stages=cfg.stages,
                                             split=cfg.split)
            except UsageError:
                specs = []
            lead = (f"the quickest leader would be well-tested after {quickest} tests"
                    if quickest is not None else "no leader would be well-tested within "
                    f"{MAX_TESTS_PER_CANDIDATE} tests")
            said = (f"presample estimates: μ0 = {mu0:.4g}, σ0² = {s0:.3g}, "
                    f"mean σ² = {mv:.3g}; {left} tests left to plan, at least {floor} "
                    f"a candidate before the last stage ({lead})")
        if not specs:
            specs = [StageSpec("stage 1", cfg.strategy, max(left, 0), max(1, len(tested)))]
        out: list[StageSpec] = []
        for i, s in enumerate(specs):
            last = i == len(specs) - 1
            tests = s.tests
            n = max(1, int(s.n))
            if not last:
                # Generation refers only to well-tested candidates, which takes a few tests
                # each; a plan that tests most candidates once would leave rules 1-6 idle.
                n = max(1, min(n, tests // floor))
            if out:
                n = min(n, out[-1].n)
            if last and cfg.budget is None:
                tests = 10**9  # a duration deadline ends the last stage, not a count
            out.append(StageSpec(s.name, s.guidance, int(tests), n, last))
        return out, said
