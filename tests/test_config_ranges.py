"""PARAM_RANGES covers every TrackerParams field; param_problems names every bad value."""

import math

import numpy as np
import pytest

from jaxsal.params import PARAM_OPEN_LOW, PARAM_RANGES, TrackerParams, param_problems


def test_every_field_has_a_range():
    assert set(PARAM_RANGES) == set(TrackerParams._fields)
    assert PARAM_OPEN_LOW <= set(PARAM_RANGES)
    for name, (low, high) in PARAM_RANGES.items():
        assert low <= high, name
        assert not math.isnan(low) and not math.isnan(high)


def test_defaults_are_valid():
    assert param_problems(TrackerParams()) == []
    assert param_problems({}) == []
    assert param_problems(TrackerParams()._asdict()) == []


def test_defaults_inside_ranges():
    for name, v in TrackerParams()._asdict().items():
        low, high = PARAM_RANGES[name]
        assert low <= v <= high, name
        if name in PARAM_OPEN_LOW:
            assert v > low, name


def test_numpy_scalars_accepted():
    p = TrackerParams(*(np.float32(v) for v in TrackerParams()))
    assert param_problems(p) == []
    assert param_problems({"lam": np.asarray(3.0), "svm_l": 1, "velocity": np.int64(1)}) == []


def test_example_message():
    assert param_problems({"sigma_pos": -0.1}) == ["sigma_pos = -0.1 is below its minimum 0"]
    assert param_problems({"velocity": 1.5}) == ["velocity = 1.5 is above its maximum 1"]
    assert param_problems({"pft_sigma": 0.0}) == ["pft_sigma = 0 must be above 0"]


def _violations():
    """(field, bad value) for every finite bound of every field."""
    for name, (low, high) in PARAM_RANGES.items():
        if math.isfinite(low):
            yield name, (low if name in PARAM_OPEN_LOW else low - 0.5)
            yield name, low - 1e-3
        if math.isfinite(high):
            yield name, high + 1e-3


@pytest.mark.parametrize(("name", "value"), list(_violations()))
def test_each_bound_violated_names_the_field(name, value):
    problems = param_problems(TrackerParams()._replace(**{name: value}))
    assert len(problems) == 1, problems
    assert problems[0].startswith(f"{name} = ")
    assert ("below its minimum" in problems[0]) or ("above its maximum" in problems[0]) or ("must be above" in problems[0])


@pytest.mark.parametrize("name", sorted(PARAM_RANGES))
def test_bounds_themselves_valid(name):
    low, high = PARAM_RANGES[name]
    if math.isfinite(low) and name not in PARAM_OPEN_LOW and name not in ("w_color", "w_intensity", "w_motion"):
        assert param_problems({name: low}) == []
    if math.isfinite(high):
        assert param_problems({name: high}) == []


@pytest.mark.parametrize("name", sorted(PARAM_RANGES))
@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (float("nan"), "is NaN"),
        (np.float32("nan"), "is NaN"),
        (math.inf, "is inf"),
        (-math.inf, "is -inf"),
        (True, "is a bool"),
        (np.bool_(False), "is a bool"),
        ("1.0", "not a real number"),
        (1 + 2j, "not a real number"),
        (None, "not a real number"),
        (np.ones(3), "not a scalar"),
    ],
)
def test_bad_values_caught(name, value, expected):
    problems = param_problems({name: value})
    assert len(problems) == 1, problems
    assert problems[0].startswith(name + " ")
    assert expected in problems[0]


def test_all_saliency_weights_zero():
    p = TrackerParams(w_color=0.0, w_intensity=0.0, w_motion=0.0)
    assert param_problems(p) == ["w_color, w_intensity, w_motion are all 0"]
    assert param_problems(p._replace(w_motion=0.1)) == []
    assert param_problems({"w_color": 0, "w_intensity": 0}) == []  # w_motion keeps its default


def test_several_problems_in_field_order():
    problems = param_problems({"redetect_below": 2.0, "lam": -1.0})
    assert [p.split()[0] for p in problems] == ["lam", "redetect_below"]


def test_unknown_name_and_wrong_type():
    assert param_problems({"lamda": 1.0}) == ["unknown parameter 'lamda'"]
    assert param_problems(3.0) == ["params must be a TrackerParams or a mapping, got float"]


def test_values_are_checked_at_the_trackers_float32_precision():
    assert param_problems({"lam": 1e39}) == ["lam = 1e+39 overflows float32 (the tracker's precision)"]
    assert param_problems({"pft_sigma": 1e-46}) == ["pft_sigma = 1e-46 must be above 0 in float32"]
    assert param_problems({"pft_sigma": 1e-6}) == []
