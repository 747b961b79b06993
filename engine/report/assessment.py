"""Chapter 6 on a stored run: full assessment (table 6.4), re-scoring (table 6.3).

**Full assessment.**  The thesis judged a run by evaluating *every* candidate it
generated on *every* image of the database afterwards: the performance loss
is the true best's objective minus the selected one's, the time gain what the
guided run saved against that exhaustive evaluation.  :func:`assess` does the
same for a stored run: each (candidate, tile) value is measured once with the
run's own evaluator (rebuilt from the run's record), in parallel, and cached in
the store's ``assessment`` table under a signature of that evaluator, so an
interrupted assessment resumes where it stopped and a second one is free.

**Re-scoring.**  A stereo result records its components -- density, error and
the charged time (with cpu, wall and work seconds in its diagnostics) -- so
its quality under another t0, q or e_max is arithmetic, not a new match:
:func:`rescore_result` recomputes q = d · a(e; e_max) · p(t; t0, q) (Eq
5.1-5.3) exactly as ``stereo.Objective.score`` does.  A result without those
components (a user's evaluator that records none) cannot be re-scored, and
:func:`rescore_run` says so.
"""

from __future__ import annotations

import json
import math
import multiprocessing
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from engine.algorithms import builder
from engine.statistics.blocked import fit_results, pool_scores
from engine.statistics.guidance import get_selection
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.store import RunRecord, Store
from stereo.objective import accuracy, penalty, quality

_TABLE = """
CREATE TABLE IF NOT EXISTS assessment (
    signature TEXT NOT NULL,          -- JSON: the evaluator options the value was measured with
    text TEXT NOT NULL,               -- the candidate string
    image TEXT NOT NULL,
    quality REAL NOT NULL,
    seconds REAL NOT NULL,
    components TEXT NOT NULL,         -- JSON
    diagnostics TEXT NOT NULL,        -- JSON
    failure TEXT,
    PRIMARY KEY (signature, text, image)
)
"""

# Options of a run's evaluator record that choose *which* tiles, not what a tile's value is.
_SUBSET_KEYS = ("tiles", "tile_seed")
RESCORE_COMPONENTS = ("density", "error", "time")


# ------------------------------------------------------------- evaluators


def run_evaluator(run: RunRecord, overrides: Mapping[str, object] | None = None):
    """The evaluator that made ``run``'s results, rebuilt from its record (plus ``overrides``)."""
    options = dict(run.config.get("evaluator") or {})
    if (overrides or {}).get("db") is not None:
        builder.check_database(options, str(overrides["db"]))
    options.update(overrides or {})
    return builder.build_evaluator(options)


def signature(run: RunRecord, overrides: Mapping[str, object] | None = None) -> str:
    """What a cached value depends on: the run's evaluator options less the tile subset."""
    options = dict(run.config.get("evaluator") or {})
    options.update(overrides or {})
    for k in _SUBSET_KEYS:
        options.pop(k, None)
    options["algorithm_label"] = run.algorithm
    return json.dumps(options, sort_keys=True, default=str)


# ------------------------------------------------------------------ cache


class AssessmentCache:
    """(signature, candidate, tile) -> Measurement, in the store file (table ``assessment``)."""

    def __init__(self, store: Store, sig: str):
        self.store = store
        self.sig = sig
        store.conn.execute(_TABLE)

    def known(self) -> dict[tuple[str, str], Measurement]:
        rows = self.store.conn.execute(
            "SELECT text, image, quality, seconds, components, diagnostics, failure "
            "FROM assessment WHERE signature=?", (self.sig,)).fetchall()
        return {(t, i): Measurement(q, json.loads(c), s, json.loads(d), f)
                for t, i, q, s, c, d, f in rows}

    def add(self, text: str, values: Iterable[tuple[str, Measurement]]) -> None:
        c = self.store.conn
        c.execute("BEGIN IMMEDIATE")
        try:
            for image, m in values:
                c.execute("INSERT OR REPLACE INTO assessment VALUES (?,?,?,?,?,?,?,?)",
                          (self.sig, text, image, float(m.quality), float(m.seconds),
                           json.dumps(dict(m.components), sort_keys=True),
                           json.dumps(dict(m.diagnostics), sort_keys=True), m.failure))
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise


# --------------------------------------------------------- the evaluation

_WORKER_EVALUATOR = None


def _init_worker(evaluator) -> None:
    global _WORKER_EVALUATOR
    _WORKER_EVALUATOR = evaluator


def _measure(evaluator, text: str, images: Sequence[str]) -> list[tuple[str, Measurement]]:
    params = evaluator.space.parse(text)
    out = []
    for image in images:
        try:
            m = evaluator.evaluate(params, image)
        except UsageError:
            raise
        except Exception as exc:  # noqa: BLE001 -- as the runners: a failure is a value
            m = Measurement.failed(f"{type(exc).__name__}: {exc}".splitlines()[0])
        out.append((image, m.checked()))
    return out


def _worker_job(job: tuple[str, list[str]]) -> tuple[str, list[tuple[str, Measurement]]]:
    text, images = job
    return text, _measure(_WORKER_EVALUATOR, text, images)


def evaluate_all(evaluator, texts: Sequence[str], images: Sequence[str], cache: AssessmentCache,
                 *, workers: int = 0,
                 progress: Callable[[int, int], None] | None = None
                 ) -> dict[tuple[str, str], Measurement]:
    """Every text on every image; what ``cache`` lacks is measured (in ``workers`` processes)
    and stored a candidate at a time, so an interruption loses at most one candidate per
    worker."""
    known = cache.known()
    jobs = [(t, [i for i in images if (t, i) not in known]) for t in texts]
    jobs = [j for j in jobs if j[1]]
    total = len(jobs)
    if progress:
        progress(0, total)
    if jobs and workers and workers > 0:
        # spawn: a forked child of a process that has run OpenCV can hang
        with ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(evaluator,),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            for k, (text, values) in enumerate(pool.map(_worker_job, jobs), 1):
                cache.add(text, values)
                known.update({(text, i): m for i, m in values})
                if progress:
                    progress(k, total)
    else:
        for k, (text, missing) in enumerate(jobs, 1):
            values = _measure(evaluator, text, missing)
            cache.add(text, values)
            known.update({(text, i): m for i, m in values})
            if progress:
                progress(k, total)
    return {(t, i): known[(t, i)] for t in texts for i in images}


# ---------------------------------------------------------- the assessment


@dataclass
class CandidateTruth:
    cid: int
    text: str
    origin: str
    tests: int          # tests the run gave it
    in_run: float       # its score in the run (additive model, engine/blocked.py)
    sample_mean: float  # its plain sample mean in the run
    truth: float        # O(P) over every tile of the database
    rank: int = 0       # 1 = the true best


def in_run_scores(store: Store, run: int) -> dict[int, tuple[int, float, float]]:
    """cid -> (tests, score on the average image, sample mean) from the run's results."""
    results = store.results(run)
    fit = fit_results(results)
    per: dict[int, list[float]] = {}
    for r in results:
        per.setdefault(r.cid, []).append(r.quality)
    return {c: (len(q), fit.score(c), float(np.mean(q))) for c, q in sorted(per.items())}


def resolve_run(store: Store, run: int | None) -> RunRecord:
    rec = store.run(run) if run is not None else store.latest_run()
    return rec


def assess(store: Store, run: int | None = None, *, workers: int = 0,
           overrides: Mapping[str, object] | None = None,
           progress: Callable[[int, int], None] | None = None) -> dict:
    """Every candidate of ``run`` on every tile of its database (table 6.4's full evaluation).

    Returns a dict: run, tiles, tests (the run's), full_tests, rows (CandidateTruth,
    best first), selected (its row or None), best, loss, loss_share, time_gain,
    speedup, estimate_error, spearman, best_seed.
    """
    rec = resolve_run(store, run)
    cands = store.candidates(rec.run)
    if not cands:
        raise UsageError(f"run {rec.run} has no candidates to assess; see `teacher show {rec.run}`")
    evaluator = run_evaluator(rec, overrides)
    images = list(evaluator.images())
    if not images:
        raise UsageError(f"the database of run {rec.run} holds no tiles; give another --db")
    for c in cands:  # a candidate the evaluator cannot read fails here, before any work
        try:
            evaluator.space.parse(c.text)
        except UsageError as exc:
            raise UsageError(f"C{c.cid} of run {rec.run} does not fit this algorithm "
                             f"({exc})") from None
    cache = AssessmentCache(store, signature(rec, overrides))
    texts = [c.text for c in cands]
    values = evaluate_all(evaluator, texts, images, cache, workers=workers, progress=progress)
    inrun = in_run_scores(store, rec.run)
    rows = []
    for c in cands:
        n, score, mean = inrun.get(c.cid, (0, math.nan, math.nan))
        truth = float(np.mean([values[(c.text, i)].quality for i in images]))
        rows.append(CandidateTruth(c.cid, c.text, c.origin, n, score, mean, truth))
    rows.sort(key=lambda r: (-r.truth, r.cid))
    for k, r in enumerate(rows, 1):
        r.rank = k
    best = rows[0]
    selected = next((r for r in rows if r.cid == rec.selected), None)
    tests = store.count_results(rec.run)
    full = len(cands) * len(images)
    seeds = [r for r in rows if r.origin.startswith("seed")]
    tested = [r for r in rows if r.tests >= 2 and math.isfinite(r.in_run)]
    spearman = math.nan
    if len(tested) >= 3:
        from scipy import stats  # ~0.5 s to import: only an assessment pays it

        spearman = float(stats.spearmanr([r.in_run for r in tested],
                                         [r.truth for r in tested]).statistic)
    loss = best.truth - selected.truth if selected else math.nan
    return {
        "run": rec.run, "status": rec.status, "tiles": len(images), "tests": tests,
        "candidates": len(cands), "full_tests": full, "rows": rows, "selected": selected,
        "best": best, "loss": loss,
        "loss_share": loss / best.truth if selected and best.truth else math.nan,
        "time_gain": 1.0 - tests / full if full else math.nan,
        "speedup": full / tests if tests else math.nan,
        "estimate_error": (selected.in_run - selected.truth) if selected else math.nan,
        "spearman": spearman, "spearman_over": len(tested),
        "best_seed": seeds[0] if seeds else None,
        "evaluator": repr(evaluator),
        "database": (overrides or {}).get("db") if overrides else None,
    }


# -------------------------------------------------------------- re-scoring


def rescore_result(components: Mapping[str, float], diagnostics: Mapping[str, float] | None,
                   *, t0: float, q: float, e_max: float, time: str | None = None) -> float:
    """q = d · a · p of Eq 5.1-5.3 from a result's recorded components under another objective.

    ``time`` None charges the time the result was charged (``components['time']``);
    cpu, wall or work charge that clock's seconds from its diagnostics instead.
    """
    density = components.get("density")
    error = components.get("error")
    seconds = components.get("time") if time is None else (diagnostics or {}).get(time)
    if density is None or seconds is None:
        raise KeyError("density" if density is None else "time")
    error = math.inf if error is None else float(error)
    return quality(float(density), accuracy(error, e_max), penalty(float(seconds), t0, q))


def can_rescore(components: Mapping[str, float]) -> bool:
    return all(k in components for k in RESCORE_COMPONENTS)


def last_stage_pool(store: Store, run: int) -> list[int]:
    """The candidates a run's terminate rule chose among, in cid order.

    carry_out_terminate selects among the tested candidates still in the pool at the
    deadline (every tested one, if none is): a candidate leaves the pool once, with a
    ``dropped`` event (a stage cut or failing), and never comes back.
    """
    tested = sorted({r.cid for r in store.results(run)})
    dropped = {ev.cid for ev in store.events(run, "dropped")}
    return [c for c in tested if c not in dropped] or tested


@dataclass(frozen=True)
class _Rescored:
    cid: int
    image: str
    quality: float


def select_as_the_run(results, pool: Sequence[int], rule: str) -> tuple[int, float, float]:
    """The run's own selection over ``results``: ``rule`` (its ``--selection``) applied to
    the blocked model's scores and residual variances of the ``pool`` candidates, as
    carry_out_terminate does.  Returns (cid, score, residual variance)."""
    counts: dict[int, int] = {}
    for r in results:
        counts[r.cid] = counts.get(r.cid, 0) + 1
    n = np.array([counts.get(c, 0) for c in pool], dtype=int)
    mean, var = pool_scores(results, pool)
    k = int(get_selection(rule)(n, mean, var))
    return pool[k], float(mean[k]), float(var[k])


def rescore_run(store: Store, run: int | None, objectives: Sequence[tuple[float, float, float]],
                *, time: str | None = None, use_assessment: bool = True) -> dict:
    """The run's results (and its full assessment, where cached) under other objectives.

    ``objectives`` are (t0, q, e_max) triples.  For each, every recorded result is
    re-scored, and the cell's answer is picked the way the run picked: among its last
    stage's pool, by its selection rule (Eq 4.10 unless it ran with another
    ``--selection``) over the blocked model's scores of the re-scored values.  Under
    the run's own objective that is the run's own answer.  Where the run has been
    assessed with the same evaluator, the cell also has the truth: every candidate's
    mean over every tile, re-scored, and the answer's rank by it.
    """
    rec = resolve_run(store, run)
    results = store.results(rec.run)
    if not results:
        raise UsageError(f"run {rec.run} has no results to re-score")
    ok = [r for r in results if r.failure or can_rescore(r.components)]
    if len(ok) < len(results):
        bad = next(r for r in results if not (r.failure or can_rescore(r.components)))
        raise UsageError(
            f"run {rec.run}'s results hold no {'/'.join(RESCORE_COMPONENTS)} components "
            f"(test {bad.seq} has {sorted(bad.components) or 'none'}); re-scoring needs an "
            "evaluator that records them, as the built-in stereo and sgbm ones do")
    if time is not None:
        missing = next((r for r in results if not r.failure and time not in r.diagnostics),
                       None)
        if missing is not None:
            raise UsageError(f"test {missing.seq} of run {rec.run} recorded no {time} seconds; "
                             "re-score with the run's own clock (leave out --time)")
    cands = {c.cid: c for c in store.candidates(rec.run)}
    rule = rec.config.get("selection", "expected")
    pool = last_stage_pool(store, rec.run)
    full: dict[tuple[str, str], Measurement] = {}
    if use_assessment:
        cache = AssessmentCache(store, signature(rec))
        full = cache.known()
    texts = [cands[c].text for c in sorted(cands)]
    full_images = sorted({i for (_, i) in full})
    complete = bool(full_images) and all((t, i) in full for t in texts for i in full_images)
    cells = []
    for t0, qq, e_max in objectives:
        per: dict[int, list[float]] = {}
        again = []
        for r in results:
            v = 0.0 if r.failure else rescore_result(r.components, r.diagnostics, t0=t0, q=qq,
                                                      e_max=e_max, time=time)
            per.setdefault(r.cid, []).append(v)
            again.append(_Rescored(r.cid, r.image, v))
        cid, score, _ = select_as_the_run(again, pool, rule)
        cell = {"t0": t0, "q": qq, "e_max": e_max, "selected": cid,
                "selected_text": cands[cid].text, "selected_score": score,
                "selected_mean": float(np.mean(per[cid])), "selected_tests": len(per[cid]),
                "values": {c: per[c] for c in sorted(per)}}
        if complete:
            truth = {}
            for c in sorted(cands):
                vals = []
                for i in full_images:
                    m = full[(cands[c].text, i)]
                    vals.append(0.0 if m.failure else rescore_result(
                        m.components, m.diagnostics, t0=t0, q=qq, e_max=e_max, time=time))
                truth[c] = float(np.mean(vals))
            best = max(truth, key=lambda c: (truth[c], -c))
            cell.update(true_best=best, true_best_text=cands[best].text,
                        true_best_value=truth[best], selected_truth=truth[cid],
                        true_rank=1 + sum(v > truth[cid] for v in truth.values()))
        cells.append(cell)
    return {"run": rec.run, "tests": len(results), "candidates": len(cands),
            "pool": len(pool), "selection": rule, "run_selected": rec.selected,
            "assessed_tiles": len(full_images) if complete else 0, "cells": cells,
            "time": time or rec.config.get("evaluator", {}).get("time", "cpu")}
