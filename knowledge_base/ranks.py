"""The one salience table: every rule's rank, highest fires first.

experta breaks ties between activations of equal salience by hash order,
which differs between processes; a distinct rank per rule makes a seeded run
fire in the same order every time (../shared/EXPERTA.md, defect 2).  The
loader refuses two rules with one rank.

Bands, from the top: bookkeeping (fold results, well-tested flags,
neighbourhoods) 100-80; domain knowledge 79-71 (free for user rule files:
use ``rank("mine", 75)`` or any unused number in 71-79 and 1-29); generation
episode (Table 5.2) 70-55; carrying out decided actions 54-50; deciding the
next action 40-30.
"""

from __future__ import annotations

RANK: dict[str, int] = {
    # bookkeeping
    "fold_result": 100,
    "drop_failing_candidate": 96,
    "lower_well_tested": 92,
    "raise_well_tested": 91,
    "link_neighbourhood": 85,
    # opt-in (docs/examples/rules/model_proposals.py): a generation episode's first step,
    # ahead of Table 5.2's rule 1
    "model_propose_from_good_density": 80,
    # domain knowledge (rules/domain.py); 71 is left for a user's first rule
    "domain_drop_finest_over_limit": 79,
    "domain_drop_idle_finest": 78,
    "domain_blur_slow_channel": 77,
    "domain_raise_busy_thresholds": 76,
    "domain_coarser_channel_in_front": 75,
    "domain_tighter_similarity": 74,
    "domain_looser_similarity": 73,
    "domain_less_blur_dissimilar": 72,
    # generation episode, Table 5.2, in firing order
    "admit_proposal": 70,
    "survey_neighbourhood": 69,
    "start_without_well_tested": 68,
    "rule1_select_reference": 67,
    "rule2_prefer_better_neighbour": 66,
    "rule3_fall_back_to_incumbent": 65,
    "rule4_widest_neighbour": 64,
    "rule5_basis_transform": 63,
    "rule6_follow_basis": 62,
    "rule7_random_transform": 61,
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
    # the test decision, one rule per case (rules/scheduling.py)
    "decide_test_no_candidates": 37,
    "decide_test_all_images_seen": 36,
    "decide_test_all_images_seen_barren": 35,
    "decide_test": 34,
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
