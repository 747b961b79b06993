"""Drive a tuning run to its deadline.

The driver sets up working memory (deadline, policy, presample stage, the
seed candidates), then alternates between letting the rules fire and
collecting finished tests from the test runner.  Each finished test is
committed to the store before working memory sees it as a Result.  The run
ends when a rule selects a candidate and halts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from engine.inference.loader import engine_class
from engine.run.journal import Journal
from engine.run.planner import StagePlanner, presample_stage
from engine.runners.executors import (
    CANCELLED_AT_DEADLINE,
    Finished,
    InlineRunner,
    RunnerLost,
    expected_seconds,
)
from engine.statistics.blocked import ROUNDS, BlockedScores, result_scores
from engine.statistics.guidance import DEFAULT_SELECTION, get_guidance, get_selection
from knowledge_base.errors import PENDING_SIGNALS, TeacherError, Terminated, UsageError
from knowledge_base.evaluator import Evaluator
from knowledge_base.facts import Action, Deadline, Policy, Pool, Result, Selected, Shape, Stage
from knowledge_base.host import Services
from knowledge_base.space import Params
from knowledge_base.store import Store

# Well-tested when P(|x̄ - μ| < DELTA |x̄|) >= GAMMA (thesis 5.5); neighbourhood radius
# in parameter scales (knowledge_base.space).
DEFAULT_DELTA = 0.25
DEFAULT_GAMMA = 0.8
DEFAULT_RADIUS = 1.5
DEFAULT_STRATEGY = "minimum-risk"
PLAN_NOISES = ("raw", "residual")
DEFAULT_PLAN_NOISE = "residual"
# What a run stored before it recorded its plan noise planned with.
STORED_PLAN_NOISE = "raw"
# Bounds of the options, far beyond any sensible run, so that absurd values are refused
# with one line instead of failing deep inside (SQLite integers, plans, memory).
MAX_BUDGET = 10**8
MAX_RADIUS = 1e3
MAX_DELTA = 1e3
MAX_STAGES = 100
MAX_WIDTH = 10**4
# A runner that asks for ``ahead`` tests per worker (Dask) gets them only with at least this
# many tests of budget per test decided ahead: bench/width.py (30 seeds) found width 64 no
# worse than width 32 at 512 and 800 tests (8 and 12 a slot), but at 200 tests (3 a slot)
# every width from 16 up lost 0.3-1.9% against width 1.
AHEAD_MIN_TESTS = 8


def default_width(workers: int, ahead: int, budget: int | None) -> int:
    """Tests decided ahead of their results when --width is not given: one per worker, or
    ``ahead`` per worker for a runner that asks (its round trip would idle the workers)
    when the budget in tests is at least AHEAD_MIN_TESTS per slot.  A deadline in seconds
    gets one per worker: how many tests it holds is not known at the start."""
    wide = workers * max(ahead, 1)
    if ahead > 1 and budget is not None and budget >= AHEAD_MIN_TESTS * wide:
        return min(wide, MAX_WIDTH)
    return workers


@dataclass(frozen=True)
class TuneConfig:
    """Everything a run is given; stored with the run (``runs.config``), so resume rebuilds it.

    The command line builds one from its options (engine/cli/tune.py), a resume
    from the stored run, a program directly (``from engine import TuneConfig``).

    budget            deadline as a number of tests (None: use deadline_seconds)
    deadline_seconds  deadline as seconds of the run's clock (None: use budget)
    seeds             seed names of the space or candidate strings (empty: all named seeds)
    seed              random seed: the same seed (and width) gives the same run
    strategy          guidance of the last stage: minimum-risk, greedy or round-robin
    stages            stages after the presample
    delta, gamma      well-tested when P(|mean - mu| < delta |mean|) >= gamma (thesis 5.5)
    radius            neighbourhood radius in parameter scales (knowledge_base.space)
    rules_dirs        more folders of rule files to load besides rules/
    from_run          also seed with the best candidates of this earlier run of the store
    workers           recorded for the report: processes that ran the tests
    width             tests decided ahead of their results (None: as many as the runner
                      runs at once); the same seed and width give the same tests whatever
                      executes them
    evaluator         how the evaluator was built (engine/algorithms/builder.py's settings:
                      algorithm, database, objective), so resume and `teacher evaluate`,
                      `compare` and `picture` build the same one again
    space, direction  filled in by the Tuner (below)
    """

    budget: int | None = 200
    deadline_seconds: float | None = None
    seeds: list[str] = field(default_factory=list)
    seed: int = 0
    strategy: str = DEFAULT_STRATEGY
    stages: int = 2
    # A fixed share of the tests for stage 1 of 2 (thesis ch. 6: f = 0.5); None = planned.
    split: float | None = None
    # The rule that selects at the end (engine.guidance.SELECTIONS).
    selection: str = DEFAULT_SELECTION
    # The noise the stage plan assumes: "residual" (what is left after the blocked
    # design's image effects: the noise the scores compare) or "raw" (each candidate's
    # sample variance, the thesis's; issue 13 measured it starves generation).
    plan_noise: str = DEFAULT_PLAN_NOISE
    delta: float = DEFAULT_DELTA
    gamma: float = DEFAULT_GAMMA
    radius: float = DEFAULT_RADIUS
    rules_dirs: list[str] = field(default_factory=list)
    # Built-in rule files left out, by name (``domain``: Table 5.2 alone; ``turns``: no
    # yield meta-rule).
    rules_off: list[str] = field(default_factory=list)
    from_run: int | None = None
    workers: int = 1
    width: int | None = None
    evaluator: dict = field(default_factory=dict)
    # Filled in by the Tuner from the evaluator, so that reports can name parameters
    # and orient values without the algorithm: the space (ParameterSpace.to_dict) and
    # the direction (quality >= 0, maximize or minimize, engine/algorithms/registry.py).
    space: dict = field(default_factory=dict)
    direction: str = "quality"

    @classmethod
    def from_stored(cls, stored: dict) -> TuneConfig:
        """The configuration a run stored (unknown keys of other versions ignored)."""
        known = {f.name for f in fields(cls)}
        config = {k: v for k, v in stored.items() if k in known}
        # A run stored before --plan-noise existed planned with the raw noise; resuming it
        # under today's default would plan its remaining stages differently.
        config.setdefault("plan_noise", STORED_PLAN_NOISE)
        return cls(**config)

    def check(self) -> None:
        for name, flag in (("delta", "--delta"), ("gamma", "--gamma"), ("radius", "--radius")):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UsageError(f"{flag} {value}: give a finite number")
        if self.deadline_seconds is not None and not math.isfinite(self.deadline_seconds):
            raise UsageError("--deadline must be a finite duration such as 90s or 5min")
        if not 0 <= self.seed < 2**63:
            raise UsageError(f"--seed {self.seed}: give a whole number from 0 to 2^63 - 1")
        if self.budget is not None and self.budget > MAX_BUDGET:
            raise UsageError(f"--budget {self.budget}: at most {MAX_BUDGET:,} tests; for a "
                             "longer run give --deadline")
        if self.radius > MAX_RADIUS:
            raise UsageError(f"--radius {self.radius}: at most {MAX_RADIUS:g} parameter "
                             "scales (the space is smaller than that)")
        if self.delta > MAX_DELTA:
            raise UsageError(f"--delta {self.delta}: at most {MAX_DELTA:g} (a tolerance "
                             "relative to the mean)")
        if self.stages > MAX_STAGES:
            raise UsageError(f"--stages {self.stages}: at most {MAX_STAGES}")
        if self.width is not None and self.width > MAX_WIDTH:
            raise UsageError(f"--width {self.width}: at most {MAX_WIDTH} tests decided at a "
                             "time")
        if self.from_run is not None and not 1 <= self.from_run < 2**63:
            raise UsageError(f"--from {self.from_run}: give a run number from `teacher runs`")
        if self.budget is None and self.deadline_seconds is None:
            raise UsageError("give --budget N (tests) or --deadline D (a duration such as 90s)")
        if self.budget is not None and self.budget <= 0:
            raise UsageError(f"--budget {self.budget}: the budget must be a positive number of tests")
        if self.deadline_seconds is not None and self.deadline_seconds <= 0:
            raise UsageError("--deadline must be a positive duration such as 90s or 5min")
        if not 0 < self.gamma < 1:
            raise UsageError(f"--gamma {self.gamma}: give a confidence between 0 and 1")
        if self.delta <= 0:
            raise UsageError(f"--delta {self.delta}: give a positive relative tolerance")
        if self.radius <= 0:
            raise UsageError(f"--radius {self.radius}: give a positive distance")
        if self.stages < 1:
            raise UsageError(f"--stages {self.stages}: give at least 1")
        if self.width is not None and self.width < 1:
            raise UsageError(f"--width {self.width}: give at least 1 test decided at a time")
        if self.split is not None and not 0 < self.split < 1:
            raise UsageError(f"--split {self.split}: give the share of stage 1, between 0 and 1")
        if self.split is not None and self.stages != 2:
            raise UsageError(f"--split divides two stages; give --stages 2, not {self.stages}")
        get_guidance(self.strategy)
        get_selection(self.selection)
        if self.plan_noise not in PLAN_NOISES:
            raise UsageError(f"--plan-noise {self.plan_noise!r}: choose {' or '.join(PLAN_NOISES)}")
        from engine.inference.loader import BUILTIN_RULES

        builtin = sorted(p.stem for p in BUILTIN_RULES.glob("*.py") if not p.name.startswith("_"))
        for name in self.rules_off:
            if name.removesuffix(".py") not in builtin:
                raise UsageError(f"--rules-off {name}: no built-in rule file of that name; "
                                 f"choose from {', '.join(builtin)}")


@dataclass(frozen=True)
class _Committed(Finished):
    """A result of a burst committed by Tuner._record: folded, never written again."""

    recorded: bool = True


@dataclass
class RunOutcome:
    run: int
    selected: int | None
    text: str | None
    tests: int
    wall: float
    evaluation: float
    summary: dict



# Young objects the cyclic garbage collector lets pile up before it looks (CPython's
# default is 700).  A run allocates many short-lived facts, tokens and dicts a test; at
# the default the collector ran ~330 times in 2,000 zero-cost tests.
RUN_GC_THRESHOLD = 10_000


@contextlib.contextmanager
def collector_for_a_run():
    """Run the loop with the garbage collector set for it, then put it back as it was.

    What exists when the loop starts (the rules, the images, the space, the imports)
    lives as long as the run, so it is frozen out of the collector's scans; and the
    youngest generation is collected less often.  Both change only when memory is
    reclaimed, never what the rules see: seeded firings are the same either way.
    Measured (bench/engine.py's one_run, 2,000 zero-cost tests, alternating, 3 repeats
    each): the engine's CPU per test 3.16-3.20 ms with CPython's defaults, 2.84-3.06
    with a frozen start and a higher threshold."""
    old = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(RUN_GC_THRESHOLD, *old[1:])
    try:
        yield
    finally:
        gc.set_threshold(*old)
        gc.unfreeze()

class Tuner:
    """One tuning run: builds the engine, injects its services and drives it."""

    def __init__(self, config: TuneConfig, evaluator: Evaluator, store: Store, *,
                 runner=None, on_event: Callable[[str, dict], None] | None = None,
                 algorithm: str = "stereo", resume: int | None = None):
        config.check()
        self.config = config
        self.evaluator = evaluator
        self.space = evaluator.space
        self.store = store
        self.runner = runner or InlineRunner(evaluator)
        self.on_event = on_event or (lambda kind, data: None)
        self.algorithm = algorithm
        self.resume = resume
        self.planner: StagePlanner | None = None
        self.seed_params = self._seed_points()
        images = list(evaluator.images())
        if not images:
            raise UsageError("the image database holds no test images; check --db")
        self.presample = presample_stage(config.budget, len(self.seed_params))
        self.cls, self.rules = engine_class(config.rules_dirs, config.rules_off)
        rng = np.random.default_rng(config.seed)
        order = rng.permutation(len(images))
        self.images = [images[i] for i in order]
        self.rng = rng
        self.test_seconds: list[float] = []
        self.direction = str(getattr(evaluator, "direction", None) or "quality")
        self.worst_quality: float | None = None

    # -------------------------------------------------------------- setup

    def _seed_points(self) -> list[tuple[Params, str]]:
        out: list[tuple[Params, str]] = []
        names = self.config.seeds or list(self.space.named)
        for name in names:
            origin = f"seed:{name}" if name in self.space.named else "seed"
            out.append((self.space.parse(name), origin))
        if self.config.from_run is not None:
            out.extend(self._carried_over(self.config.from_run))
        unique: list[tuple[Params, str]] = []
        seen = set()
        for p, o in out:
            if p not in seen:
                seen.add(p)
                unique.append((p, o))
        if not unique:
            raise UsageError("no seed candidates; give --seeds NAMES or candidate strings")
        return unique

    # How many of an earlier run's candidates `--from RUN` carries over.
    CARRIED_OVER = 7

    def _carried_over(self, from_run: int) -> list[tuple[Params, str]]:
        """The earlier run's answer first, then its best by score.

        The answer is the candidate that run selected.  The rest are ranked by
        their score on the average image (the additive model over all that run's
        results), not by raw sample means, which favour candidates lucky on
        their few first images (the winner's curse).
        """
        run = self.store.run(from_run)
        cids: list[int] = []
        if run.selected is not None:
            cids.append(int(run.selected))
        scores = result_scores([r for r in self.store.results(run.run) if r.failure is None],
                               rounds=ROUNDS)
        ranked = sorted(scores, key=lambda c: (-scores[c], c))
        cids.extend(c for c in ranked if c not in cids)
        out = []
        for cid in cids[: self.CARRIED_OVER]:
            rec = self.store.candidate(run.run, cid)
            out.append((self.space.parse(rec.text), f"from:run{run.run}:C{cid}"))
        return out

    @property
    def plan(self) -> list:
        """The stages planned after the presample (engine/run/planner.py; empty before)."""
        return self.planner.plan if self.planner is not None else []

    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    # ---------------------------------------------------------------- run

    def run(self) -> RunOutcome:
        cfg = replace(self.config, workers=int(getattr(self.runner, "width", 1)),
                      space=self.space.to_dict(), direction=self.direction)
        if self.resume is not None:
            # A resumed run keeps its own width, whatever runs its tests now.
            stored = self.store.run(self.resume).config
            cfg = replace(cfg, width=int(stored.get("width") or stored.get("workers", 1)))
            self.config = cfg
            self._reopen(self.resume)
        else:
            if cfg.width is None:
                cfg = replace(cfg, width=default_width(cfg.workers,
                                                       int(getattr(self.runner, "ahead", 1)),
                                                       cfg.budget))
            self.config = cfg
            self.journal = Journal.new_run(self.store, seed=cfg.seed, algorithm=self.algorithm,
                                           config=asdict(cfg))
            self.run_id = self.journal.run
        eng = self.cls()
        self.engine = eng
        scores = BlockedScores(self.images)
        self.planner = StagePlanner(cfg, self.presample, scores=scores, clock=self.elapsed,
                                    test_seconds=self.test_seconds,
                                    width=int(getattr(self.runner, "width", 1)))
        eng.use(Services(space=self.space, rng=self.rng, images=self.images, tests=self.runner,
                         scores=scores, guidance_for=get_guidance,
                         goodness=get_selection(cfg.selection), clock=self.elapsed,
                         on_event=self.on_event, journal=self.journal,
                         plan_stage=self.planner.after))
        eng.rule_files = {r.name: f"{r.file.rsplit('/', 1)[-1]}" for r in self.rules}
        self.started = time.perf_counter()
        self.waiting = 0.0  # wall seconds the driver spent waiting for test results
        eng.reset()
        unit = "tests" if cfg.budget is not None else "seconds"
        budget = cfg.budget if cfg.budget is not None else cfg.deadline_seconds
        # The rules decide up to ``width`` tests ahead of their results; the runner
        # queues what its workers cannot start yet, and hands results back in test
        # order, so the decisions depend on the width, not on the workers.
        width = int(cfg.width)
        eng.assert_fact(Deadline(budget=budget, used=0, unit=unit, issued=0, free=width,
                                 width=width))
        eng.assert_fact(Policy(delta=cfg.delta, gamma=cfg.gamma, radius=cfg.radius))
        eng.assert_fact(Shape.of(self.space))
        eng.assert_fact(Pool(size=0, barren=0))
        for params, origin in self.seed_params:
            eng.add_candidate(params, origin=origin)
        ps = self.presample
        eng.assert_fact(Stage(index=0, name=ps.name, guidance=ps.guidance, tests=ps.tests,
                              n=ps.n, start_pool=len(self.seed_params), last=False))
        self.journal.stage(0, ps.name, ps.guidance, ps.tests, ps.n, 0)
        self.on_event("start", {"run": self.run_id, "budget": budget, "unit": unit,
                                "seeds": len(self.seed_params), "presample_tests": ps.tests})
        status = "failed"
        try:
            with collector_for_a_run():
                self._loop(eng)
            status = "finished"
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        except RunnerLost as exc:
            # Nowhere left to run tests: stop, keeping the run resumable (the tests in
            # flight were not recorded and run again on resume), not a spent budget.
            status = "interrupted"
            raise RunnerLost(
                f"{exc}; run {self.run_id} stops with {self.store.count_results(self.run_id)} "
                f"results recorded and {self.runner.pending()} tests in flight unrecorded; "
                f"resume it with `teacher tune --resume {self.run_id}` once the cluster is "
                f"back") from None
        finally:
            self.journal.flush()
            sel = eng.one_fact(Selected)
            summary = self._summary(eng)
            self.journal.finish(status=status, selected=sel["cid"] if sel else None,
                                summary=summary)
            self.runner.close()
        sel = eng.one_fact(Selected)
        cand = eng.candidate(sel["cid"]) if sel else None
        return RunOutcome(self.run_id, sel["cid"] if sel else None,
                          cand["text"] if cand else None, eng.tests_issued, self.elapsed(),
                          summary["evaluation_seconds"], summary)

    def _reopen(self, run: int) -> None:
        """Resume ``run``: replay its recorded results, then go on live (engine/run/resume.py)."""
        from engine.run.resume import ReplayRunner

        rec = self.store.run(run)
        if rec.status == "finished":
            raise UsageError(f"run {run} is finished; there is nothing to resume "
                             f"(`teacher show {run}` prints its report)")
        recorded = self.store.results(run)
        self.journal = Journal.reopen(self.store, run)
        self.run_id = run
        self.runner = ReplayRunner(recorded, self.runner)
        self.on_event("resume", {"run": run, "recorded": len(recorded)})

    def _loop(self, eng) -> None:
        deadline_s = self.config.deadline_seconds
        backlog: deque[Finished] = deque()
        while True:
            if PENDING_SIGNALS:  # a SIGTERM/SIGHUP/SIGINT whose exception was swallowed
                raise Terminated(PENDING_SIGNALS[-1])
            if deadline_s is not None:
                self._update_clock(eng)
            eng.run()
            if eng.one_fact(Selected) is not None:
                return
            if backlog:
                # One result, then the rules: the engine decides after each result, as it
                # would with one worker, so the decisions do not depend on batch sizes.
                self._commit(eng, backlog.popleft())
                continue
            wait = None
            if deadline_s is not None:
                wait = deadline_s - self.elapsed()
                if wait <= 0 and self.runner.pending():
                    # Tests still running at the deadline are stopped and recorded as such;
                    # those already back are results like any other.
                    stopped = self.runner.cancel(CANCELLED_AT_DEADLINE)
                    backlog.extend(self._record(eng, self.runner.completed(wait=False)))
                    for f in stopped:
                        self._commit(eng, f, cancelled=True)
                    continue
            t_wait = time.perf_counter()
            finished = self.runner.completed(wait=True, timeout=wait)
            self.waiting += time.perf_counter() - t_wait
            if not finished and not self.runner.pending():
                if deadline_s is not None and self.elapsed() >= deadline_s:
                    # Past the deadline with nothing to select from: every test issued was
                    # still running (workers starting, a slow first test) and was stopped.
                    n = eng.tests_issued
                    raise TeacherError(
                        f"--deadline {deadline_s:g}s: no test finished before the deadline "
                        f"({n} test{'' if n == 1 else 's'} stopped at it; the workers' start "
                        f"counts too); give a longer --deadline, or --budget N to count tests")
                raise TeacherError(
                    "the rules reached no decision with budget left (no test pending, no rule "
                    "active); check the rule files given with --rules"
                )
            backlog.extend(self._record(eng, finished))

    def _update_clock(self, eng) -> None:
        # The rules see the time at which a test started now would end, so no test is
        # started that cannot finish before the deadline (from the observed test times).
        d = eng.one_fact(Deadline)
        ahead = expected_seconds(self.test_seconds)
        used = min(self.elapsed() + ahead, self.config.deadline_seconds)
        if d["used"] != used:
            eng.sync_deadline(d, used=used)

    def _record(self, eng, finished: list) -> list:
        """Commit a burst of results to the store in one transaction, before working
        memory sees any of them; returns them, each marked as recorded, for the rules to
        fold one at a time (``_commit``).

        What each row holds is what a commit per result would have written: the stage
        is the one the test was decided for (a stage closes only once its own tests are
        folded, and tests decided ahead for the next one come back after them), and a
        failure's worst-quality stand-in depends only on the results before it, in test
        order."""
        rows, out = [], []
        stage = eng.one_fact(Stage)
        stage_index = stage["index"] if stage else -1
        for f in finished:
            # A test decided ahead for the next stage while this one's last tests ran
            # (rules/scheduling.py's decide_test_ahead) is the next stage's, whichever
            # burst brings it back.
            f_stage = (stage_index + 1 if stage and not stage["last"]
                       and f.seq > stage["opened"] + stage["tests"] else stage_index)
            recorded = getattr(f, "recorded", False)
            m = f.measurement
            if self.direction != "quality":
                # A value of any sign has no natural "nothing": a failed test counts as
                # the worst value of the run so far (results come back in test order, so
                # this is the same whatever runs the tests; a replayed result has it
                # stored).
                if m.failure and not recorded:
                    m = dataclasses.replace(m, quality=self.worst_quality or 0.0)
                elif not m.failure:
                    q = float(m.quality)
                    self.worst_quality = (q if self.worst_quality is None
                                          else min(self.worst_quality, q))
            if recorded:
                out.append(f)
                continue
            rows.append(dict(seq=f.seq, cid=f.cid, image=f.image, stage=f_stage,
                             quality=m.quality, seconds=m.seconds,
                             components=dict(m.components),
                             diagnostics=dict(m.diagnostics), failure=m.failure))
            out.append(_Committed(f.cid, f.image, f.seq, m, f.wall))
        if rows:
            self.journal.results(rows)
        return out

    def _commit(self, eng, f: Finished, *, cancelled: bool = False) -> None:
        m = f.measurement
        if cancelled:
            stage = eng.one_fact(Stage)
            stage_index = stage["index"] if stage else -1
            # Recorded apart from the results: a stopped test measured nothing, and
            # must not count in any candidate's statistics.
            self.journal.cancelled(seq=f.seq, cid=f.cid, image=f.image, stage=stage_index,
                                   seconds=f.wall, reason=m.failure or CANCELLED_AT_DEADLINE)
            for a in list(eng.all_facts(Action)):
                if a["kind"] == "test" and a["seq"] == f.seq:
                    eng.retract(a)
                    eng.sync_deadline()
            self.on_event("cancelled", {"cid": f.cid, "image": f.image, "seq": f.seq,
                                        "reason": m.failure, "issued": eng.tests_issued})
            return
        # The store first: a result is committed before working memory sees it (its
        # burst was committed by _record; a result replayed from the store is there).
        self.test_seconds.append(f.wall)
        eng.assert_fact(Result(cid=f.cid, image=f.image, seq=f.seq, quality=float(m.quality),
                               seconds=float(m.seconds), failure=m.failure or "",
                               diagnostics=dict(m.diagnostics)))
        self.on_event("result", {"cid": f.cid, "image": f.image, "seq": f.seq,
                                 "quality": m.quality, "failure": m.failure,
                                 "issued": eng.tests_issued})

    # ------------------------------------------------------------ summary

    def _summary(self, eng) -> dict:
        wall = self.elapsed()
        busy = float(getattr(self.runner, "busy", 0.0))
        # The engine's share is the driver's own time: its wall time less the time it
        # waited for workers, less the tests it ran itself (in-process). Workers' busy
        # seconds overlap the driver's and each other, and are not subtracted.
        live = getattr(self.runner, "live", self.runner)
        inline = getattr(getattr(live, "backend", None), "name", "") == "inline"
        engine = wall - getattr(self, "waiting", 0.0) - (float(getattr(live, "busy", 0.0))
                                                          if inline else 0.0)
        cands = eng.candidates()
        by_origin: dict[str, int] = {}
        for c in cands:
            by_origin[c["origin"]] = by_origin.get(c["origin"], 0) + 1
        sel = eng.one_fact(Selected)
        return {
            "tests": eng.tests_issued,
            "wall_seconds": wall,
            "evaluation_seconds": busy,
            "engine_seconds": min(wall, max(0.0, engine)),
            "firings": eng.fire_count,
            "candidates": len(cands),
            "by_origin": by_origin,
            "yield": _yield_table(eng),
            "selected": sel["cid"] if sel else None,
            "selected_reason": sel["reason"] if sel else None,
            "plan": [asdict(p) for p in self.plan],
            "presample": asdict(self.presample),
        }


def _yield_table(eng) -> list[dict]:
    """Every generating rule's yield (Yield facts), by group and rule."""
    from knowledge_base.facts import Yield

    rows = [{"rule": f["rule"], "group": f["group"], "made": f["made"], "tested": f["tested"],
             "better": f["better"], "gain": float(f["gain"])} for f in eng.all_facts(Yield)]
    return sorted(rows, key=lambda r: (r["group"], r["rule"]))


def tune(config: TuneConfig, evaluator: Evaluator, store: Store, **kw) -> RunOutcome:
    return Tuner(config, evaluator, store, **kw).run()

