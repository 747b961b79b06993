"""Scheduling: what the tuner does next, decided and carried out as rules.

Knowledge held here: at the end of every quantum the scheduler chooses one of
test, generate, advance and terminate (thesis 3.2, 4.2).  Deciding rules
assert an Action fact; carrying-out rules act on it.  The order of decisions
is the order of their ranks: terminate at the deadline before anything else,
close a stage whose share of the budget is spent, generate while the stage
wants more candidates than the pool holds, and otherwise test the candidate
the stage's guidance strategy picks.  While a stage's last tests run, its free
slots go to tests the next stage would make anyway (decide_test_ahead), and the
stage closes once its own tests are back.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from knowledge_base.expert import AS, MATCH, NOT, TEST, Rule
from knowledge_base.facts import (
    Action,
    Candidate,
    Deadline,
    Episode,
    Pool,
    Selected,
    Stage,
)
from knowledge_base.ranks import rank

# Generation is spread over the whole stage, so that every new candidate is made
# from what the tests so far have shown (news makes it sooner: rules/generation.py).
GROWTH_SHARE = 1.0
# Consecutive generation episodes without a new candidate before a stage stops asking.
BARREN_LIMIT = 3
# Tests decided ahead also at the close of a stage after the presample (decide_test_ahead).
AHEAD_LATER = True


def wanted_pool(n: int, start_pool: int, spent: int, tests: int) -> int:
    """How many candidates the stage wants once ``spent`` of its ``tests`` are issued."""
    if n <= start_pool:
        return n
    share = 1.0 if tests <= 0 else min(1.0, (spent + 1) / max(1.0, GROWTH_SHARE * tests))
    return start_pool + math.ceil((n - start_pool) * share)


def _out_of_budget(used, budget) -> bool:
    return used >= budget


def _stage_back(spent: int, tests: int, in_flight: int) -> bool:
    """A stage that has issued ``spent`` of its ``tests`` has them all back: every test in
    flight is one decided ahead for the next stage (decide_test_ahead), the ``spent - tests``
    issued after the stage's own.  Results come back in test order, so no test decided
    ahead is folded before the last of the stage's own.  (The Deadline's counters may lag
    behind tests just decided; issued and in flight lag by the same count, which cancels.)"""
    return spent >= tests and in_flight <= spent - tests


def _generation_due(size: int, barren: int, n: int, start: int, spent: int, tests: int) -> bool:
    """decide_generate's condition: the stage wants more candidates than the pool holds."""
    return barren < BARREN_LIMIT and size < wanted_pool(n, start, spent, tests)


class Scheduling:
    # ------------------------------------------------------------ decide

    # Deciding rules hold the lowest ranks of the rule base (knowledge_base/ranks.py):
    # they fire only when no Result waits to be folded, no Action to be carried out
    # and no generation episode is under way, because every rule that consumes those
    # facts ranks above them.  So they need no NOT(Result()), NOT(Episode()) patterns
    # of their own, which each fact change of every test would otherwise run through.
    # They wait explicitly only for what no rule consumes at once: tests in flight
    # (an Action(kind="test") stays in working memory until its result is folded) and
    # the selection.  Patterns that change with every test (Deadline) come last, so
    # that their changes reach only the last join of each rule.
    #
    # Deadline's counters (issued, used, free) change once per test: the fold of a
    # result brings them up to date (host.sync_deadline), which is what wakes the deciding
    # rules.  decide_test issues as many tests in one firing as would be decided one
    # after the other anyway, and brings Deadline up to date itself only when another
    # decision may follow before the next result (a free slot left, or generation due).

    @Rule(
        NOT(Action(kind="test")), NOT(Selected()),
        Stage(opened=MATCH.opened, tests=MATCH.tests, last=MATCH.last),
        Deadline(used=MATCH.used, budget=MATCH.budget, issued=MATCH.issued),
        TEST(lambda used, budget, last, issued, opened, tests:
             _out_of_budget(used, budget) or (last and issued - opened >= tests)),
        salience=rank("decide_terminate"),
    )
    def decide_terminate(self, used, budget, last, issued, opened, tests):
        """At the deadline (or when the last stage can spend no more), with no test in
        flight, decide to terminate and select."""
        why = (f"deadline reached ({used:g} of {budget:g})" if _out_of_budget(used, budget)
               else f"the last stage closed after {issued - opened} tests")
        self.assert_fact(Action(kind="terminate", reason=why))

    @Rule(
        Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests, last=False),
        Deadline(issued=MATCH.issued, free=MATCH.free, width=MATCH.width),
        TEST(lambda issued, opened, tests, free, width:
             _stage_back(issued - opened, tests, width - free)),
        salience=rank("decide_advance"),
    )
    def decide_advance(self, index, issued, opened, tests):
        """When a stage has spent its share of the budget and its tests are back, close it.

        Tests decided ahead for the next stage (decide_test_ahead) may still be in flight."""
        spent = issued - opened
        self.assert_fact(Action(kind="advance", reason=f"stage {index} spent {spent} of {tests} tests"))

    @Rule(
        Stage(n=MATCH.n, start_pool=MATCH.start, opened=MATCH.opened, tests=MATCH.tests),
        Pool(size=MATCH.size, barren=MATCH.barren),
        Deadline(used=MATCH.used, budget=MATCH.budget, issued=MATCH.issued),
        # the test that is false most of the time first: it stops a change soonest
        TEST(lambda size, n, start, issued, opened, tests, barren:
             _generation_due(size, barren, n, start, issued - opened, tests)),
        TEST(lambda used, budget: used < budget),
        salience=rank("decide_generate"),
    )
    def decide_generate(self, n, size, start, issued, opened, tests):
        """While the stage wants more candidates than the pool holds, generate one."""
        want = wanted_pool(n, start, issued - opened, tests)
        self.assert_fact(Action(kind="generate",
                                reason=f"stage wants {want} of its n={n}, pool holds {size}"))

    # The test decision, one rule per case: no candidate left, every candidate has
    # seen every image (with generation still fruitful, or barren), and the test the
    # stage's guidance picks.  They share the conditions of a test decision: a free
    # slot, and budget left in the stage and the run.

    # The rare cases' NOT comes first: while it blocks (candidates are left, or images),
    # the changes of Pool and Deadline stop at the rule's first join instead of running
    # through its tests to the NOT (the same activations, InitialFact among their facts).

    @Rule(
        NOT(Candidate(alive=True)),
        AS.stage << Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests),
        Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free, issued=MATCH.issued),
        TEST(lambda free: free > 0),
        TEST(lambda issued, opened, tests, used, budget:
             issued - opened < tests and used < budget),
        salience=rank("decide_test_no_candidates"),
    )
    def decide_test_no_candidates(self, stage, index, issued, opened):
        """A stage without candidates tests nothing more: close it."""
        self.change(stage, tests=issued - opened)
        self.note(f"stage {index} has no candidates left; closing it")

    @Rule(
        NOT(Candidate(alive=True, exhausted=False)),
        AS.stage << Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests),
        Pool(barren=MATCH.barren),
        Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free, issued=MATCH.issued),
        TEST(lambda free: free > 0),
        TEST(lambda issued, opened, tests, used, budget:
             issued - opened < tests and used < budget),
        TEST(lambda barren: barren < BARREN_LIMIT),
        salience=rank("decide_test_all_images_seen"),
    )
    def decide_test_all_images_seen(self, stage, index):
        """A candidate that has seen every image of the database is known exactly (the
        objective is the mean over the database): another test would only repeat one.
        When every candidate has, the stage asks for one more candidate instead."""
        alive = len(self.candidates(alive=True))
        self.change(stage, n=max(stage["n"], alive + 1), start_pool=alive)
        self.note(f"every candidate of stage {index} has seen all {len(self.images)} images; "
                  "the stage asks for one more candidate")

    @Rule(
        NOT(Candidate(alive=True, exhausted=False)),
        AS.stage << Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests),
        Pool(barren=MATCH.barren),
        Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free, issued=MATCH.issued),
        TEST(lambda free: free > 0),
        TEST(lambda issued, opened, tests, used, budget:
             issued - opened < tests and used < budget),
        TEST(lambda barren: barren >= BARREN_LIMIT),
        salience=rank("decide_test_all_images_seen_barren"),
    )
    def decide_test_all_images_seen_barren(self, stage, index, issued, opened):
        """Every candidate has seen every image and generation is barren: close the stage."""
        self.change(stage, tests=issued - opened)
        self.note(f"every candidate of stage {index} has seen all {len(self.images)} images "
                  "and generation is barren; closing the stage")

    @Rule(
        AS.stage << Stage(index=MATCH.index, guidance=MATCH.guidance, opened=MATCH.opened,
                          tests=MATCH.tests, n=MATCH.n, start_pool=MATCH.start),
        Pool(size=MATCH.size, barren=MATCH.barren),
        AS.deadline << Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free,
                                issued=MATCH.issued),
        TEST(lambda free: free > 0),
        TEST(lambda issued, opened, tests, used, budget:
             issued - opened < tests and used < budget),
        salience=rank("decide_test"),
    )
    def decide_test(self, stage, deadline, index, guidance, issued, opened, tests, n, start,
                    size, barren, free, used, budget):
        """Test the candidate the stage's guidance strategy picks (thesis 4.2).

        Up to ``free`` tests are decided in this one firing, each its own Action, for as
        long as no other decision would come first: the same tests, in the same order,
        as deciding them one firing at a time."""
        spent = issued - opened
        room = min(free, tests - spent)
        if deadline["unit"] == "tests":
            room = min(room, int(math.ceil(budget - used)))
        strategy = self.guidance_for(guidance)
        images = self.images
        # The alive candidates' statistics as arrays (cid order), and their tests in flight.
        cids, n_tested, raw_mean, raw_var = self.alive_arrays()
        flight = self._in_flight(cids)
        # Scores and residual variances of every alive candidate: no result is folded
        # during this firing, so they hold for every test it decides (elementwise in cid).
        score, svar = self.scores.arrays(cids, raw_mean, raw_var)
        issued_now = 0
        while issued_now < room:
            if issued_now and _generation_due(size, barren, n, start, spent + issued_now, tests):
                break
            # A candidate that has seen every image (tests in flight count as seen) is
            # not tested again: that would only repeat one.
            taken = n_tested + flight
            pool = np.flatnonzero(taken < len(images))
            if not len(pool):
                if not issued_now:
                    self.note(f"every candidate of stage {index} with images left to see "
                              "has them in flight; waiting for results")
                break
            # Tests in flight count as taken, so parallel decisions spread out.
            i = int(strategy.choose(taken[pool], score[pool], svar[pool], rng=self.rng,
                                    remaining=tests - spent - issued_now))
            k = int(pool[i])
            # The run's common image order (host.image_for): the candidate's tests so far,
            # in flight included, index it.
            self.issue_test(int(cids[k]), images[int(taken[k]) % len(images)],
                            reason=f"{guidance} in stage {index}")
            flight[k] += 1
            issued_now += 1
        if issued_now and (issued_now < free or _generation_due(
                size, barren, n, start, spent + issued_now, tests)):
            # Another decision may come before the next result: let the rules see it.
            self.sync_deadline(deadline)

    # A stage closes only when all its tests are back (its close ranks its pool, and the
    # presample's plans the rest of the run from them), so while its last tests run the
    # slots they free would stay empty: with K workers, up to a round of K tests at each
    # stage's end.  Those slots are given to the next stage's first tests instead, on
    # candidates it keeps anyway.  After the presample: one more test of each presampled
    # candidate, in the presample's own order, the best scored first (the stage after it
    # plans for n far above the presample's few, and keeps all of them).  After a later
    # stage (AHEAD_LATER): the next stage's guidance on the candidates it would keep if
    # the stage closed now.  These tests are the next stage's (the store records them
    # under it; after the presample the plan is made for the budget left after them,
    # after a later stage the next stage's share is reduced by them) and their results
    # are folded after the stage's own, in test order, so the close sees the same
    # results whatever the workers.  With one slot no test is ever decided ahead: a slot
    # is free only when nothing is in flight.

    @Rule(
        Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests, last=False),
        AS.deadline << Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free,
                                issued=MATCH.issued, width=MATCH.width),
        # the test that is false most of the time (the stage's own tests not all issued)
        # first: it stops a change soonest
        TEST(lambda issued, opened, tests, free, width, used, budget:
             used < budget and issued - opened >= tests
             and not _stage_back(issued - opened, tests, width - free)),
        TEST(lambda free: free > 0),
        TEST(lambda index: index == 0 or AHEAD_LATER),
        salience=rank("decide_test_ahead"),
    )
    def decide_test_ahead(self, deadline, index, opened, tests, issued, free, used, budget):
        """While a stage's last tests run, give each free slot to a test the next stage
        would make anyway.  After the presample: one more test of each presampled
        candidate, the best scored first.  After a later stage: the next stage's guidance
        on the candidates it would keep, by score, were the stage to close now."""
        ahead = issued - opened - tests
        room = free
        if deadline["unit"] == "tests":
            room = min(room, int(math.ceil(budget - used)))
        images = len(self.images)
        cids, n_tested, raw_mean, raw_var = self.alive_arrays()
        if not len(cids):
            return
        flight = self._in_flight(cids)
        score, svar = self.scores.arrays(cids, raw_mean, raw_var)
        if index == 0:
            # One more test each: at most as many as the presampled candidates.
            room = min(room, len(cids) - ahead)
            keep = np.arange(len(cids))
            strategy, left, why = None, 0, "round-robin, one more test ahead of stage 1"
        else:
            nxt, _ = self.plan_stage(index, (), issued)  # later stages: the plan made already
            room = min(room, nxt.tests - ahead)
            by = np.lexsort((cids, -np.where(np.isfinite(score), score, -np.inf)))
            keep = np.sort(by[: nxt.n])
            strategy = self.guidance_for(nxt.guidance)
            left = nxt.tests - ahead
            why = f"{nxt.guidance}, ahead of stage {index + 1}"
        rank_score = np.where(np.isfinite(score), score, -np.inf)
        issued_now = 0
        while issued_now < room:
            taken = n_tested + flight
            pool = keep[taken[keep] < images]
            if not len(pool):
                break
            if strategy is None:
                # fewest taken, then best score, then lowest cid (cids are sorted)
                k = int(pool[np.lexsort((pool, -rank_score[pool], taken[pool]))[0]])
            else:
                k = int(pool[int(strategy.choose(taken[pool], score[pool], svar[pool],
                                                 rng=self.rng,
                                                 remaining=left - issued_now))])
            self.issue_test(int(cids[k]), self.images[int(taken[k]) % images], reason=why)
            flight[k] += 1
            issued_now += 1
        if issued_now and issued_now < free:
            self.sync_deadline(deadline)

    def _in_flight(self, cids: np.ndarray) -> np.ndarray:
        """Tests in flight of each of ``cids`` (sorted), from the Action(kind="test") facts."""
        flying = [a["cid"] for a in self.all_facts(Action) if a["kind"] == "test"]
        flight = np.zeros(len(cids), dtype=np.int64)
        if flying and len(cids):
            at = np.searchsorted(cids, flying)
            ok = at < len(cids)
            ok[ok] = cids[at[ok]] == np.asarray(flying)[ok]
            np.add.at(flight, at[ok], 1)
        return flight

    # ---------------------------------------------------------- carry out

    @Rule(
        AS.action << Action(kind="generate"),
        salience=rank("carry_out_generate"),
    )
    def carry_out_generate(self, action):
        """Open a generation episode: Table 5.2's rules take it from here."""
        self.retract(action)
        eid = self.new_episode()
        self.assert_fact(Episode(eid=eid, step="select"))
        self.note(f"generation episode {eid}: {action['reason']}", episode=eid)

    @Rule(
        AS.action << Action(kind="advance"),
        AS.stage << Stage(index=MATCH.index),
        salience=rank("carry_out_advance"),
    )
    def carry_out_advance(self, action, stage, index):
        """Close the stage: keep the top n of the next stage (thesis 4.2), ranked by score,
        the sample mean discounted for the images each candidate happened to see.

        After the presample, plan the remaining stages from its estimates.
        """
        self.retract(action)
        pool = self.candidates(alive=True)
        nxt, planned = self.plan_stage(index, pool, self.tests_issued)
        if planned:
            self.note(planned)
        ahead = self.tests_issued - stage["opened"] - stage["tests"]
        if index > 0 and ahead > 0:
            # The next stage's first tests were decided ahead (decide_test_ahead) from a
            # share planned before them.  (After the presample the plan is made for the
            # budget left after them.)
            nxt = dataclasses.replace(nxt, tests=max(0, nxt.tests - ahead))
        score = dict(zip((c["cid"] for c in pool), self.pool_statistics(pool)[0]))
        ranked = sorted(pool, key=lambda c: (-score[c["cid"]], c["cid"]))
        keep = ranked[: nxt.n] if len(ranked) > nxt.n else ranked
        for c in ranked[len(keep):]:
            self.retire(c, f"not in the top {nxt.n} by score at the end of stage {index}")
        self.retract(stage)
        self.open_stage(index + 1, nxt, start_pool=len(keep))
        self.note(f"{nxt.name}: kept {len(keep)} of {len(pool)}; {nxt.guidance}, "
                  f"{nxt.tests} tests, n={nxt.n}", cids=[c["cid"] for c in keep])
        self.on_event("stage", {"index": index + 1, "name": nxt.name, "kept": len(keep),
                                "of": len(pool), "n": nxt.n, "tests": nxt.tests,
                                "guidance": nxt.guidance})

    @Rule(
        AS.action << Action(kind="terminate"),
        salience=rank("carry_out_terminate"),
    )
    def carry_out_terminate(self, action):
        """Select the best candidate by the goodness function and halt."""
        self.retract(action)
        pool = [c for c in self.candidates() if c["n"] > 0]
        alive = [c for c in pool if c["alive"]] or pool
        if not alive:
            self.note("no candidate was tested; nothing to select")
            self.halt()
            return
        n = np.array([c["n"] for c in alive], dtype=int)
        mean, var = self.pool_statistics(alive)
        k = int(self.goodness(n, mean, var))
        best = alive[k]
        rule = getattr(self.goodness, "reason", "highest expected quality (Eq 4.10, sample "
                       "means shrunk by how little they are tested)")
        reason = (f"{rule} among the {len(alive)} candidates of the last stage: score "
                  f"{mean[k]:.5g} on the average image (sample mean {best['mean']:.5g}) over "
                  f"{best['n']} tests")
        self.assert_fact(Selected(cid=best["cid"], reason=reason))
        self.event("selected", best["cid"], reason=reason)
        self.note(f"selected C{best['cid']} ({best['text']}): {reason}", cids=[best["cid"]],
                  event="selected")
        self.halt()
