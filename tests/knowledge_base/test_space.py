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
