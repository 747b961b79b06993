"""The expert system end to end: real engine, real SQLite store, analytic evaluator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine.inference.loader import engine_class
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.errors import UsageError
from knowledge_base.store import Store

REPO = Path(__file__).resolve().parents[3]


def _run(analytic, store, **kw):
    cfg = TuneConfig(**{"budget": 120, "seed": 3, **kw})
    return Tuner(cfg, analytic, store).run()


def test_budget_is_never_exceeded_and_store_holds_every_test(analytic, store):
    out = _run(analytic, store)
    results = store.results(out.run)
    assert out.tests == 120
    assert len(results) == 120
    assert sorted(r.seq for r in results) == list(range(1, 121))
    assert store.run(out.run).status == "finished"
    assert out.selected is not None


def test_running_statistics_equal_the_stored_results(analytic, store):
    t = Tuner(TuneConfig(budget=100, seed=1), analytic, store)
    out = t.run()
    by_cid = {}
    for r in store.results(out.run):
        by_cid.setdefault(r.cid, []).append(r.quality)
    for cand in t.engine.candidates():
        qs = by_cid.get(cand["cid"], [])
        assert cand["n"] == len(qs)
        if qs:
            assert cand["mean"] == pytest.approx(sum(qs) / len(qs))


def test_candidates_are_generated_by_table_5_2_and_traced(analytic, store):
    out = _run(analytic, store, budget=200)
    cands = store.candidates(out.run)
    generated = [c for c in cands if not c.origin.startswith("seed")]
    assert generated, "no candidate was generated"
    loaded = {r.name for r in engine_class([])[1]}
    for c in generated:
        assert c.origin in loaded, f"C{c.cid}'s origin {c.origin!r} names no loaded rule"
        assert c.parent > 0 and c.episode > 0
        rules = [f.rule for f in store.firings(out.run, episode=c.episode)]
        assert c.origin in rules
        # an episode starts by choosing C_ref
        assert rules[0] in ("carry_out_generate", "start_without_well_tested",
                            "rule1_select_reference") or "rule1_select_reference" in rules \
            or "start_without_well_tested" in rules


def test_table_5_2_rules_fire_in_order_within_an_episode(analytic, store):
    out = _run(analytic, store, budget=240)
    order = ["rule1_select_reference", "rule2_prefer_better_neighbour",
             "rule3_fall_back_to_incumbent", "rule4_widest_neighbour", "rule5_basis_transform",
             "rule6_follow_basis", "rule7_random_transform"]
    episodes = {c.episode for c in store.candidates(out.run) if c.episode}
    seen_rule1 = False
    for e in episodes:
        fired = [f.rule for f in store.firings(out.run, episode=e) if f.rule in order]
        positions = [order.index(r) for r in fired]
        # rule 6 may hand over to rule 7, never the other way round
        assert positions == sorted(positions), fired
        seen_rule1 |= "rule1_select_reference" in fired
    assert seen_rule1


def test_selected_is_the_best_expected_score_of_the_last_stage(analytic, store):
    import numpy as np

    from engine.statistics.guidance import posterior_goodness

    t = Tuner(TuneConfig(budget=150, seed=2), analytic, store)
    out = t.run()
    alive = [c for c in t.engine.candidates(alive=True) if c["n"] > 0]
    mean, var = t.engine.pool_statistics(alive)
    n = np.array([c["n"] for c in alive])
    assert out.selected == alive[posterior_goodness(n, mean, var)]["cid"]


def test_scores_discount_the_images_a_candidate_has_seen():
    import numpy as np

    from engine.statistics.blocked import fit_additive

    rng = np.random.default_rng(0)
    mu = np.array([1.0, 1.2, 0.8])
    beta = rng.normal(0, 2.0, size=30)
    beta -= beta.mean()
    cand, image, q = [], [], []
    for c, tests in enumerate((30, 6, 12)):  # unequal prefixes of one image order
        for i in range(tests):
            cand.append(c)
            image.append(i)
            q.append(mu[c] + beta[i] + rng.normal(0, 0.01))
    est, _ = fit_additive(np.array(cand), np.array(image), np.array(q), n_cand=3, n_image=30)
    assert np.allclose(est, mu, atol=0.05)


def test_seeded_run_fires_identically_in_fresh_processes(tmp_path):
    code = (
        "import json,sys; from engine.algorithms.registry import stereo_space; "
        "from engine.algorithms.analytic import AnalyticEvaluator; "
        "from engine.run.tuning import TuneConfig, Tuner; from knowledge_base.store import Store; "
        "s = Store.open(sys.argv[1]); "
        "o = Tuner(TuneConfig(budget=90, seed=5), AnalyticEvaluator(stereo_space()), s).run(); "
        "print(json.dumps([(f.rule, f.cids) for f in s.firings(o.run)]))"
    )
    outs = []
    for i, hashseed in enumerate(("1", "987")):
        env = {"PYTHONHASHSEED": hashseed, "PATH": "/usr/bin:/bin"}
        res = subprocess.run([sys.executable, "-c", code, str(tmp_path / f"r{i}.db")],
                             capture_output=True, text=True, cwd=REPO, env=env, check=True)
        outs.append(json.loads(res.stdout))
    assert outs[0] == outs[1]
    assert len(outs[0]) > 100


def test_from_run_seeds_with_the_earlier_answer_first(analytic, store):
    first = _run(analytic, store, budget=100)
    selected = store.run(first.run).selected
    assert selected is not None
    cfg = TuneConfig(budget=160, seed=4, from_run=first.run)
    t = Tuner(cfg, analytic, store)
    carried = t._carried_over(first.run)
    # The earlier run's answer leads, then its best by score, at most seven in all.
    assert carried[0][1] == f"from:run{first.run}:C{selected}"
    assert 1 < len(carried) <= Tuner.CARRIED_OVER
    assert len({o for _, o in carried}) == len(carried)
    selected_params = analytic.space.parse(store.candidate(first.run, selected).text)
    assert selected_params in [p for p, _ in t.seed_params]
    outcome = t.run()
    assert store.run(outcome.run).status == "finished"


def test_budget_smaller_than_presample_is_a_usage_error(analytic, store):
    with pytest.raises(UsageError, match="presample"):
        Tuner(TuneConfig(budget=30), analytic, store)


def test_failed_tests_are_recorded_and_count_as_zero(space, store):
    from engine.algorithms.analytic import AnalyticEvaluator

    ev = AnalyticEvaluator(space, fail_images=frozenset(f"img{i:03d}" for i in range(0, 24, 3)))
    out = Tuner(TuneConfig(budget=80, seed=0), ev, store).run()
    failed = [r for r in store.results(out.run) if r.failure]
    assert failed and all(r.quality == 0 for r in failed)
    assert len(store.results(out.run)) == 80


def test_store_refuses_a_file_that_is_not_a_store(tmp_path):
    p = tmp_path / "x.db"
    p.write_text("hello, not sqlite")
    from knowledge_base.store import StoreError

    with pytest.raises(StoreError, match="not a TEACHER store"):
        Store.open(p)


def test_candidate_failing_on_most_images_is_dropped(space, store):
    from engine.algorithms.analytic import AnalyticEvaluator

    class FailsForOneChannel(AnalyticEvaluator):
        def evaluate(self, params, image):
            from knowledge_base.evaluator import Measurement

            if params.n_channels == 1:
                return Measurement.failed("one-channel candidates crash this algorithm")
            return super().evaluate(params, image)

    t = Tuner(TuneConfig(budget=100, seed=0), FailsForOneChannel(space), store)
    out = t.run()
    drops = [f for f in store.firings(out.run) if f.rule == "drop_failing_candidate"]
    assert drops and all("failed on" in f.note for f in drops)
    dropped = {c for f in drops for c in f.cids}
    for cid in dropped:
        assert t.engine.candidate(cid)["params"].n_channels == 1
        assert not t.engine.candidate(cid)["alive"]
    assert store.candidate(out.run, out.selected).channels > 1


def test_a_rule_that_raises_stops_the_run_cleanly(analytic, store, tmp_path):
    from engine.inference.host import RuleFailure

    rules = tmp_path / "rules"
    rules.mkdir()
    (rules / "broken.py").write_text(
        "from knowledge_base.expert import AS, MATCH, TEST, Rule\n"
        "from knowledge_base.facts import Candidate\n\n"
        "class Broken:\n"
        "    @Rule(Candidate(n=MATCH.n), TEST(lambda n: n == 3), salience=71)\n"
        "    def divide_by_tests(self, n):\n"
        "        '''Breaks on purpose.'''\n"
        "        return 1 / 0\n")
    t = Tuner(TuneConfig(budget=80, seed=0, rules_dirs=[str(rules)]), analytic, store)
    with pytest.raises(RuleFailure) as info:
        t.run()
    msg = str(info.value)
    assert "divide_by_tests" in msg and "broken.py" in msg and "ZeroDivisionError" in msg
    assert "Candidate(" in msg
    assert not t.engine.running
    run = store.latest_run()
    assert run.status == "failed"
    assert store.count_results(run.run) > 0  # what was measured is kept


def test_every_rule_test_uses_only_variables_bound_before_it():
    """Lint (EXPERTA.md defect 3): a TEST before the pattern that binds its variables
    never fires."""
    import inspect as insp

    from engine.inference.loader import load_rules
    from knowledge_base.expert import AND, NOT, TEST, Fact

    def bound_by(ce, acc):
        if isinstance(ce, Fact):
            for v in ce.values():
                name = getattr(v, "__bind__", None)
                if name:
                    acc.add(name)
            if ce.__bind__:
                acc.add(ce.__bind__)
        elif isinstance(ce, AND):
            for sub in ce:
                bound_by(sub, acc)

    mixins, _ = load_rules()
    checked = 0
    for cls in mixins:
        for name, rule in vars(cls).items():
            if not hasattr(rule, "_wrapped") or not isinstance(rule, tuple):
                continue
            bound: set[str] = set()
            for ce in rule:
                if isinstance(ce, TEST):
                    params = set(insp.signature(ce[0]).parameters)
                    missing = params - bound
                    assert not missing, f"{cls.__name__}.{name}: TEST uses unbound {missing}"
                    checked += 1
                elif isinstance(ce, NOT):
                    continue
                else:
                    bound_by(ce, bound)
            fn_params = set(insp.signature(rule._wrapped).parameters) - {"self"}
            assert fn_params <= bound, f"{cls.__name__}.{name}: action wants {fn_params - bound}"
    assert checked > 10


def test_no_candidate_repeats_an_image_it_has_seen(space, store):
    from collections import Counter

    from engine.algorithms.analytic import AnalyticEvaluator

    ev = AnalyticEvaluator(space, n_images=6)
    # the raw plan noise: few candidates with many tests each, so some reach all 6 images
    # (seed 0: with seed 1 the plan search's cells valuation gives the last stage three
    # candidates for its 7 tests, and none of them reaches all 6 images)
    out = Tuner(TuneConfig(budget=160, seed=0, plan_noise="raw"), ev, store).run()
    pairs = Counter((r.cid, r.image) for r in store.results(out.run))
    assert max(pairs.values()) == 1
    assert len(store.results(out.run)) <= 160
    notes = " ".join(f.note for f in store.firings(out.run, rule_prefix="decide_test"))
    assert "has seen all 6 images" in notes


def test_same_seed_and_width_give_the_same_tests_whatever_runs_them(space, tmp_path):
    from engine.algorithms.analytic import AnalyticEvaluator
    from engine.runners.executors import InlineRunner, process_runner

    ev = AnalyticEvaluator(space)
    outcomes = []
    for i, make in enumerate((lambda: InlineRunner(ev), lambda: process_runner(ev, 1),
                              lambda: process_runner(ev, 2))):
        store = Store.open(tmp_path / f"w{i}.db")
        out = Tuner(TuneConfig(budget=140, seed=6, width=2), ev, store, runner=make()).run()
        outcomes.append(([(r.seq, r.cid, r.image) for r in store.results(out.run)],
                         out.selected))
        store.close()
    assert outcomes[0][0] and outcomes[0] == outcomes[1] == outcomes[2]


def test_the_default_width_is_a_test_a_worker_or_ahead_a_worker_with_budget_enough():
    from engine.run.tuning import AHEAD_MIN_TESTS, default_width

    assert default_width(8, 1, 10_000) == 8  # a pool: one a worker, whatever the budget
    assert default_width(32, 2, AHEAD_MIN_TESTS * 64) == 64  # Dask, 8 tests a slot
    assert default_width(32, 2, AHEAD_MIN_TESTS * 64 - 1) == 32  # fewer: one a worker
    assert default_width(32, 2, None) == 32  # a deadline in seconds: one a worker


def test_a_signal_whose_exception_was_swallowed_still_ends_the_run(analytic, store):
    # The CLI's SIGTERM/SIGHUP handler records the signal before raising; if the code it
    # landed in swallowed the exception, the loop raises it again before its next step.
    import signal

    from knowledge_base.errors import PENDING_SIGNALS, Terminated

    PENDING_SIGNALS.append(signal.SIGHUP)
    try:
        with pytest.raises(Terminated) as got:
            Tuner(TuneConfig(budget=100, seed=1), analytic, store).run()
    finally:
        PENDING_SIGNALS.clear()
    assert got.value.signum == signal.SIGHUP
    assert store.latest_run().status == "interrupted"
