"""The one salience table: every rule's rank, highest fires first.

experta breaks ties between activations of equal salience by hash order,
which differs between processes; a distinct rank per rule makes a seeded run
fire in the same order every time (../shared/EXPERTA.md, defect 2).  The
loader refuses two rules with one rank.

Bands, from the top: bookkeeping (fold results, well-tested flags, known
transforms, neighbourhoods) 100-85; rules acting at a generation episode's
first step ``select`` (the turn, re-tuning, the model rule, the start, rule 1) 84-80;
domain knowledge 79-71 (free for user rule files: use ``rank("mine", 75)``
or any unused number in 71-79 and 1-29); generation episode (Table 5.2)
70-55; carrying out decided actions 54-50; deciding the next action 40-30.

Table 5.2's own rules (rules 1-7) take their ranks from the one table of
their order, ``TABLE_5_2`` in rules/generation.py (rule 1 at 80, rules
2-7 at 66-61); the numbers are reserved here and listed by ``teacher rules``.
"""

from __future__ import annotations

RANK: dict[str, int] = {
    # bookkeeping
    "fold_result": 100,
    "drop_failing_candidate": 96,
    "lower_well_tested": 92,
    "raise_well_tested": 91,
    "judge_cut_child": 87,
    "record_transform": 86,
    "link_neighbourhood": 85,
    # step "select": whose turn (rules/turns.py), the model rule (rules/model_proposals.py),
    # the start; rule 1 is 80 (rules/generation.py)
    "allot_generation_turn": 84,
    # re-tuning a candidate that lost a channel takes the episode before rule 1 does
    # (rules/prune.py)
    "retune_pruned": 83,
    "model_propose_from_good_density": 82,
    "start_without_well_tested": 81,
    # domain knowledge (rules/domain.py); 71 is left for a user's first rule
    "domain_drop_finest_over_limit": 79,
    "domain_drop_idle_finest": 78,
    "domain_blur_slow_channel": 77,
    "domain_raise_busy_thresholds": 76,
    "domain_coarser_channel_in_front": 75,
    "domain_tighter_similarity": 74,
    "domain_looser_similarity": 73,
    "domain_less_blur_dissimilar": 72,
    # generation episode; rules 2-7 hold 66-61 (TABLE_5_2 in rules/generation.py)
    "admit_proposal": 70,
    "survey_neighbourhood": 69,
    # a channel removed, at rule 4's turn (rules/prune.py; above rule 4's 64)
    "prune_channel": 68,
    "episode_step_passes": 56,
    # carrying out decided actions
    "carry_out_terminate": 54,
    "carry_out_advance": 53,
    "carry_out_generate": 52,
    "run_test": 50,
    # deciding the next action
    "decide_terminate": 40,
    "decide_advance": 39,
    "decide_generate": 38,
    # the test decision, one rule per case (rules/scheduling.py); generation on news first
    "decide_generate_on_news": 37,
    "decide_test_no_candidates": 36,
    "decide_test_all_images_seen": 35,
    "decide_test_all_images_seen_barren": 34,
    "decide_test": 33,
    # a stage's free slots while its last tests run (rules/scheduling.py)
    "decide_test_ahead": 32,
}

_USER: dict[str, int] = {}


def rank(name: str, default: int | None = None) -> int:
    """The salience of rule ``name``; a user rule may claim ``default``."""
    if name in RANK:
        return RANK[name]
    if default is None:
        raise KeyError(f"rule {name!r} has no rank in knowledge_base/ranks.py; pass one")
    _USER[name] = default
    return default
