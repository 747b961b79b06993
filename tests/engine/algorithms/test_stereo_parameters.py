"""Candidate strings: the seeds of table 6.1 and the ranges of table 5.1."""

from __future__ import annotations

import pytest

from engine.algorithms.registry import stereo_space
from knowledge_base.space import SpaceError
from stereo.parameters import SEEDS

SPACE = stereo_space()


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_every_seed_round_trips(name):
    params = SPACE.parse(name)
    text = SPACE.format(params)
    assert text == SEEDS[name]
    assert SPACE.parse(text) == params


def test_seed5_reads_as_three_channels():
    assert SPACE.parse("seed5").channels == ((2.4, 2.0, 5.0), (1.7, 2.0, 5.0), (1.0, 2.0, 5.0))


@pytest.mark.parametrize("text", [
    "", "seed9", "2.4-2.0", "2.4-2.0-5.0-1", "a-b-c", "2.4-6.0-5.0", "9.0-2.0-5.0",
    "0.0-2.0-5.0", "2.4-2.0-300", "1-2-3/", "/".join(["1.0-2.0-5.0"] * 6),
])
def test_malformed_or_out_of_range_candidates_are_rejected(text):
    with pytest.raises(SpaceError):
        SPACE.parse(text)


def test_seeds_are_table_6_1():
    # Table 6.1: seeds 1-2 have one channel, 3-4 two, 5-6 three, 7 four.
    counts = [SPACE.parse(f"seed{i}").n_channels for i in range(1, 8)]
    assert counts == [1, 1, 2, 2, 3, 3, 4]
