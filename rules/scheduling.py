"""Scheduling: what the tuner does next, decided and carried out as rules.

Knowledge held here: at the end of every quantum the scheduler chooses one of
test, generate, advance and terminate (thesis 3.2, 4.2).  Deciding rules
assert an Action fact; carrying-out rules act on it.  The order of decisions
is the order of their ranks: terminate at the deadline before anything else,
close a stage whose share of the budget is spent, generate while the stage
wants more candidates than the pool holds, and otherwise test the candidate
the stage's guidance strategy picks.
"""

from __future__ import annotations

import math

import numpy as np

from knowledge_base.expert import AS, MATCH, NOT, TEST, Rule
from knowledge_base.facts import (
    Action,
    Deadline,
    Episode,
    Pending,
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


def wanted_pool(n: int, start_pool: int, spent: int, tests: int) -> int:
    """How many candidates the stage wants once ``spent`` of its ``tests`` are issued."""
    if n <= start_pool:
        return n
    share = 1.0 if tests <= 0 else min(1.0, (spent + 1) / max(1.0, GROWTH_SHARE * tests))
    return start_pool + math.ceil((n - start_pool) * share)


def _out_of_budget(used, budget) -> bool:
    return used >= budget


class Scheduling:
    # ------------------------------------------------------------ decide

    # Deciding rules hold the lowest ranks of the rule base (knowledge_base/ranks.py):
    # they fire only when no Result waits to be folded, no Action to be carried out
    # and no generation episode is under way, because every rule that consumes those
    # facts ranks above them.  So they need no NOT(Action()), NOT(Result()),
    # NOT(Episode()) patterns of their own, which each fact change of every test would
    # otherwise run through (a quarter of the matcher's work).  They wait explicitly
    # only for what no rule consumes: tests in flight (Pending) and the selection.
    # Patterns that change with every test (Deadline) come last, so that their
    # changes reach only the last join of each rule.

    @Rule(
        NOT(Pending()), NOT(Selected()),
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
        NOT(Pending()),
        Stage(index=MATCH.index, opened=MATCH.opened, tests=MATCH.tests, last=False),
        Deadline(issued=MATCH.issued),
        TEST(lambda issued, opened, tests: issued - opened >= tests),
        salience=rank("decide_advance"),
    )
    def decide_advance(self, index, issued, opened, tests):
        """When a stage has spent its share of the budget and its tests are back, close it."""
        spent = issued - opened
        self.assert_fact(Action(kind="advance", reason=f"stage {index} spent {spent} of {tests} tests"))

    @Rule(
        Stage(n=MATCH.n, start_pool=MATCH.start, opened=MATCH.opened, tests=MATCH.tests),
        Pool(size=MATCH.size, barren=MATCH.barren),
        Deadline(used=MATCH.used, budget=MATCH.budget, issued=MATCH.issued),
        TEST(lambda used, budget: used < budget),
        TEST(lambda size, n, start, issued, opened, tests, barren:
             barren < BARREN_LIMIT and size < wanted_pool(n, start, issued - opened, tests)),
        salience=rank("decide_generate"),
    )
    def decide_generate(self, n, size, start, issued, opened, tests):
        """While the stage wants more candidates than the pool holds, generate one."""
        want = wanted_pool(n, start, issued - opened, tests)
        self.assert_fact(Action(kind="generate",
                                reason=f"stage wants {want} of its n={n}, pool holds {size}"))

    @Rule(
        AS.stage << Stage(index=MATCH.index, guidance=MATCH.guidance, opened=MATCH.opened,
                          tests=MATCH.tests),
        AS.deadline << Deadline(used=MATCH.used, budget=MATCH.budget, free=MATCH.free,
                                issued=MATCH.issued),
        TEST(lambda free: free > 0),
        TEST(lambda issued, opened, tests, used, budget:
             issued - opened < tests and used < budget),
        salience=rank("decide_test"),
    )
    def decide_test(self, stage, deadline, index, guidance, issued, opened, tests):
        """Test the candidate the stage's guidance strategy picks (thesis 4.2)."""
        spent = issued - opened
        alive = self.candidates(alive=True)
        if not alive:
            self.change(stage, tests=spent)
            self.note(f"stage {index} has no candidates left; closing it")
            return
        pending = {}
        for p in self.all_facts(Pending):
            pending[p["cid"]] = pending.get(p["cid"], 0) + 1
        # A candidate that has seen every image of the database is known exactly
        # (the objective is the mean over the database): another test would only
        # repeat one.  Spend the budget on new candidates instead.
        images = len(self.images)
        pool = [c for c in alive if c["n"] + pending.get(c["cid"], 0) < images]
        if not pool:
            barren = self.one_fact(Pool)["barren"]
            if barren < BARREN_LIMIT:
                self.change(stage, n=max(stage["n"], len(alive) + 1), start_pool=len(alive))
                self.note(f"every candidate of stage {index} has seen all {images} images; "
                          "the stage asks for one more candidate")
            else:
                self.change(stage, tests=spent)
                self.note(f"every candidate of stage {index} has seen all {images} images "
                          "and generation is barren; closing the stage")
            return
        # Pending tests count as taken, so parallel decisions spread out.
        n = np.array([c["n"] + pending.get(c["cid"], 0) for c in pool], dtype=int)
        mean, var = self.pool_statistics(pool)
        strategy = self.guidance_for(guidance)
        i = int(strategy.choose(n, mean, var, rng=self.rng, remaining=tests - spent))
        chosen = pool[i]
        image = self.image_for(chosen)
        self.tests_issued += 1
        seq = self.tests_issued
        self.current.cids.add(chosen["cid"])
        self.assert_fact(Action(kind="test", cid=chosen["cid"], image=image, seq=seq,
                                reason=f"{guidance} in stage {index}"))
        used = deadline["used"] + 1 if deadline["unit"] == "tests" else deadline["used"]
        self.change(deadline, used=used, issued=deadline["issued"] + 1,
                    free=deadline["free"] - 1)

    # ---------------------------------------------------------- carry out

    @Rule(
        AS.action << Action(kind="generate"),
        salience=rank("carry_out_generate"),
    )
    def carry_out_generate(self, action):
        """Open a generation episode: Table 5.2's rules take it from here."""
        self.retract(action)
        eid = self.next_episode
        self.next_episode += 1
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
        nxt = self.next_stage(index)
        pool = self.candidates(alive=True)
        score = dict(zip((c["cid"] for c in pool), self.pool_statistics(pool)[0]))
        ranked = sorted(pool, key=lambda c: (-score[c["cid"]], c["cid"]))
        keep = ranked[: nxt.n] if len(ranked) > nxt.n else ranked
        for c in ranked[len(keep):]:
            self.retire(c, f"not in the top {nxt.n} by score at the end of stage {index}")
        self.retract(stage)
        self.assert_fact(Stage(index=index + 1, name=nxt.name, guidance=nxt.guidance,
                               tests=nxt.tests, n=nxt.n, start_pool=len(keep),
                               last=nxt.last, opened=self.tests_issued))
        if self.store is not None:
            self.store.add_stage(self.run_id, index + 1, nxt.name, nxt.guidance, nxt.tests,
                                 nxt.n, self.tests_issued)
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
        reason = (f"highest expected quality (Eq 4.10, sample means shrunk by how little they "
                  f"are tested) among the {len(alive)} candidates of the last stage: score "
                  f"{mean[k]:.5g} on the average image (sample mean {best['mean']:.5g}) over "
                  f"{best['n']} tests")
        self.assert_fact(Selected(cid=best["cid"], reason=reason))
        self.note(f"selected C{best['cid']} ({best['text']}): {reason}", cids=[best["cid"]])
        self.halt()
