"""The edgel matcher with its similarity thresholds and search window tuned too.

:class:`MatcherStereoEvaluator` is engine/algorithms/stereo.py's StereoEvaluator
with two additions, made by wrapping rather than by changing it:

* with ``tune_matcher`` its space carries the matcher's gradient and
  orientation similarity thresholds, vertical tolerance and initial search
  window as shared parameters (engine/algorithms/registry.py, MATCHER_PARAMETERS), and
  each test hands a candidate's values to the matcher;
* every measurement's diagnostics also say what domain rules need to judge
  the numbers in proportion: ``pixels`` (the tile's area), ``time`` (the time
  charged to the test) and ``t0`` (the objective's time limit, same unit).

Without ``tune_matcher`` the space is table 5.1's and the quality of every
test is the StereoEvaluator's own.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping

from engine.algorithms.registry import stereo_space
from engine.algorithms.stereo import StereoEvaluator
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.space import Params
from stereo import StereoInputError


class MatcherStereoEvaluator(StereoEvaluator):
    """StereoEvaluator whose candidates may set the matcher's options (``:gradient=10,...``)."""

    algorithm = "stereo"

    def __init__(self, database=None, objective=None, *, matcher: Mapping | None = None,
                 tune_matcher: bool = False) -> None:
        super().__init__(database, objective, matcher=matcher)
        self.tune_matcher = tune_matcher
        self.space = stereo_space(tune_matcher, self.matcher)
        if tune_matcher:
            self.algorithm = "stereo+matcher"

    @classmethod
    def wrapping(cls, base: StereoEvaluator, *, tune_matcher: bool = False):
        """The same database, objective and fixed matcher options as ``base``."""
        return cls(base.database, base.objective, matcher=base.matcher, tune_matcher=tune_matcher)

    def options(self, params: Params, image: str) -> dict:
        """match_pair options for ``params`` on ``image``: the run's, then the candidate's."""
        opts = dict(self.matcher)
        if not self.space.shared:
            return opts
        values = dict(zip((p.name for p in self.space.shared), params.shared))
        try:
            search = self.db.views(image).search
        except StereoInputError as exc:
            raise UsageError(str(exc)) from None
        window = values.pop("window")
        values["vertical"] = round(values["vertical"])
        opts.update(values, search=max(1.0, window * search))
        return opts

    def evaluate(self, params: Params, image: str) -> Measurement:
        """Match ``image`` with ``params`` (channels and matcher options) and score it."""
        twin = copy.copy(self)
        twin.matcher = self.options(params, image)
        m = StereoEvaluator.evaluate(twin, Params(params.channels), image)
        x0, y0, x1, y1 = self.db.views(image).tile.roi
        extra = {"pixels": float((x1 - x0) * (y1 - y0)), "t0": float(self.objective.t0)}
        if m.failure is None:
            extra["time"] = float(m.seconds)
        return dataclasses.replace(m, diagnostics={**m.diagnostics, **extra})

    def __repr__(self) -> str:
        return super().__repr__().replace("StereoEvaluator", type(self).__name__, 1)
