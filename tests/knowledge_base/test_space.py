"""Integer, log-scale, categorical and negative parameters through the space's text,
geometry and transforms (knowledge_base/space.py)."""

from __future__ import annotations

import math

import pytest

from knowledge_base.space import Parameter, ParameterSpace, Params, SpaceError


@pytest.fixture
def space():
    return ParameterSpace("mixed", channel=(
        Parameter("x", -5.0, 5.0),
        Parameter("k", -10, -2, integer=True),
        Parameter.log_scale("lr", 1e-5, 1e-1),
        Parameter.categorical("kind", ["relu", "tanh", "gelu"]),
    ))


def test_text_round_trips_negative_log_and_categorical(space):
    p = space.parse("-1.5--3-0.00012-tanh")
    assert space.by_name(p) == {"x": -1.5, "k": -3, "lr": pytest.approx(0.00012, rel=1e-3),
                                "kind": "tanh"}
    assert space.parse(space.format(p)) == p
    assert space.format(space.parse("0.0--2-0.00001-relu")) == "0.0--2-0.00001-relu"


def test_log_values_are_held_in_decades(space):
    lr = space.channel[2]
    assert (lr.low, lr.high) == (pytest.approx(-5), pytest.approx(-1))
    assert lr.to_user(lr.to_internal(0.003)) == pytest.approx(0.003, rel=1e-3)
    with pytest.raises(SpaceError):
        space.parse("0.0--3-0-relu")  # a log-scale value must be positive


def test_categorical_values_are_names_moved_as_indices(space):
    p = space.parse("0.0--3-0.001-relu")
    step = space.transform(p, space.parse("0.0--3-0.001-gelu"))
    assert step.channels[0][3] == 2.0
    moved = space.apply(p, step.scaled(0.6))  # rounds to the nearest choice
    assert space.by_name(moved)["kind"] == "tanh"
    beyond = space.apply(space.parse("0.0--3-0.001-gelu"), step)  # clipped to the last
    assert beyond is None or space.by_name(beyond)["kind"] == "gelu"
    with pytest.raises(SpaceError):
        space.parse("0.0--3-0.001-sigmoid")


def test_integer_and_negative_ranges_repair_into_the_space(space):
    p = space.repair(Params(((-7.3, -1.4, -0.2, 5.0),)))
    assert p == Params(((-5.0, -2.0, -1.0, 2.0),))
    assert space.by_name(p) == {"x": -5.0, "k": -2, "lr": pytest.approx(0.1), "kind": "gelu"}


def test_neighbourhoods_and_distances_use_scales(space):
    a = space.parse("0.0--5-0.001-relu")
    near = space.parse("0.5--5-0.0012-relu")   # 0.5 of x's scale 1.0, 0.08 decades
    far = space.parse("0.0--5-0.001-gelu")      # two choices away
    assert space.distance(a, near) < 1.0 < space.distance(a, far)
    assert space.neighbours(a, [near, far], radius=1.5) == [near]
    assert space.unexplored(space.parse("4.0--5-0.001-relu"), [a, near], radius=1.5)
    assert space.in_direction(a, space.transform(a, near), [near, far]) == [near]


def test_space_survives_its_dict_form(space):
    again = ParameterSpace.from_dict(space.to_dict())
    assert again == space
    p = space.parse("1.0--4-0.0003-gelu")
    assert again.format(p) == space.format(p)


def test_categorical_choices_must_be_names():
    with pytest.raises(SpaceError):
        Parameter.categorical("mode", ["a-b", "c"])
    with pytest.raises(SpaceError):
        Parameter.categorical("mode", ["only"])
    with pytest.raises(SpaceError):
        Parameter.log_scale("lr", 0.0, 1.0)
    assert math.isclose(Parameter.log_scale("lr", 1e-3, 1.0, default=0.01).default, -2.0)


# ---------------------------------------------------------------- multi-channel spaces

@pytest.fixture
def stereo():
    """A space shaped like the edgel matcher's: 1-3 channels of an ordered pair."""
    return ParameterSpace("chan", channel=(
        Parameter("sigma", 0.1, 5.0, resolution=0.1, scale=0.4),
        Parameter("low", 0.0, 255.0, resolution=0.1, scale=1.5),
        Parameter("high", 1.0, 255.0, resolution=0.1, scale=2.5),
    ), min_channels=1, max_channels=3, ordered=(("low", "high"),),
        named={"one": "1.3-2.0-5.0"})


def test_channels_round_trip_and_count(stereo):
    p = stereo.parse("2.4-2.0-5.0/1.0-2.0-5.0")
    assert p.n_channels == 2 and p.channels[1] == (1.0, 2.0, 5.0)
    assert stereo.format(p) == "2.4-2.0-5.0/1.0-2.0-5.0"
    assert stereo.parse("one") == stereo.parse("1.3-2.0-5.0")


@pytest.mark.parametrize("channels, words", [
    (((2.4, 6.0, 5.0),), "low 6 is above high 5"),            # the ordered pair
    (((9.0, 2.0, 5.0),), "sigma"),                             # out of its range
    (((1.0, 2.0, 5.0),) * 4, "1..3 channels"),                 # too many channels
    (((1.0, 2.0),), "expected 3"),                             # too few values
])
def test_check_refuses_with_one_line_naming_the_problem(stereo, channels, words):
    with pytest.raises(SpaceError, match=words) as err:
        stereo.check(Params(channels))
    assert "\n" not in str(err.value)


def test_repair_clips_quantises_and_restores_the_order(stereo):
    p = stereo.repair(Params(((9.99, 7.04, 3.0),)))
    assert p.channels[0][0] == 5.0
    low, high = p.channels[0][1], p.channels[0][2]
    assert low <= high and stereo.check(p) == p


def test_distance_is_in_scales_and_infinite_across_channel_counts(stereo):
    a = stereo.parse("1.0-2.0-5.0")
    b = stereo.parse("1.4-2.0-7.5")          # one scale in sigma, one in high
    assert stereo.distance(a, b) == pytest.approx(math.sqrt(2))
    assert stereo.distance(a, stereo.parse("1.0-2.0-5.0/1.0-2.0-5.0")) == math.inf
    assert stereo.neighbours(a, [a, b], 1.5) == [b]
    assert not stereo.unexplored(a, [b], 1.5) and stereo.unexplored(a, [b], 1.0)


def test_a_transform_carries_one_candidate_to_another(stereo):
    a = stereo.parse("1.0-2.0-5.0/2.0-3.0-9.0")
    b = stereo.parse("1.4-2.0-5.0/2.0-4.5-9.0")
    t = stereo.transform(a, b)
    assert stereo.apply(a, t) == b
    assert stereo.apply(a, t.scaled(0.0)) is None          # nothing moved
    assert stereo.magnitude(t) == pytest.approx(math.sqrt(2))
    # b lies along t from a; a point off to the side does not.
    side = stereo.parse("1.0-2.0-7.5/2.0-3.0-9.0")
    assert stereo.in_direction(a, t, [b, side]) == [b]
    with pytest.raises(SpaceError):
        stereo.transform(a, stereo.parse("1.0-2.0-5.0"))


def test_a_point_hashes_as_its_fields_and_its_kept_hash_is_not_pickled():
    import pickle

    p = Params(((1.0, 2.5), (3.0, -1.0)), (0.5,))
    assert hash(p) == hash((p.channels, p.shared)) == hash(p)
    copy = pickle.loads(pickle.dumps(p))
    assert copy == p and "_hash" not in vars(copy) and hash(copy) == hash(p)
