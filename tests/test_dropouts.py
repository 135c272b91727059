"""estimators/dropouts.py: the dropout schedule of the drag-free loop and the estimator FMU."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimators import DropoutSchedule


def test_parse_covers_and_total():
    s = DropoutSchedule.parse(" 3000:60, ,4000.5:1e-3,")  # blanks and empty items ignored
    assert s.intervals == ((3000.0, 60.0), (4000.5, 0.001)) and len(s) == 2 and s
    # half-open intervals [start, start + length)
    assert not s.covers(2999.999) and s.covers(3000.0) and s.covers(3059.999) and not s.covers(3060.0)
    assert s.covers(4000.5) and not s.covers(4000.5011)
    assert s.total == 60.001
    assert str(s) == format(s) == s.format() == "3000.0:60.0,4000.5:0.001"
    empty = DropoutSchedule.parse("")
    assert not empty and str(empty) == "" and empty == DropoutSchedule() and empty.total == 0.0
    assert not empty.covers(0.0)


def test_pairs_from_toml_and_from_a_schedule():
    s = DropoutSchedule([[2000, 1], [4000.0, 10.0]])  # a TOML list of lists, ints allowed
    assert s.intervals == ((2000.0, 1.0), (4000.0, 10.0)) and all(type(v) is float for v in s.intervals[0])
    assert DropoutSchedule(s) == s and list(s) == [(2000.0, 1.0), (4000.0, 10.0)]
    with pytest.raises(AttributeError):
        s.intervals = ()  # frozen


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
lengths = st.floats(min_value=5e-324, allow_nan=False, allow_infinity=False)


@given(st.lists(st.tuples(finite, lengths), max_size=5))
def test_text_round_trip_is_exact(pairs):
    # repr is the shortest text that reads back as the same float: no tolerance at all
    s = DropoutSchedule(pairs)
    assert DropoutSchedule.parse(str(s)) == s
    t = pairs[0][0] if pairs else 0.0
    assert s.covers(t) == any(a <= t < a + b for a, b in pairs)


@pytest.mark.parametrize("text", ["5", "a:1", "1:2:3", "1;2", "5:"])
def test_bad_text_names_the_field(text):
    with pytest.raises(ValueError, match=r"^dropouts: expected 'start:length,\.\.\.' in seconds, got " + repr(text)):
        DropoutSchedule.parse(text)


@pytest.mark.parametrize("text", ["5:0", "5:-1", "nan:1", "1:inf"])
def test_bad_values_in_text_name_the_field(text):
    with pytest.raises(ValueError, match=r"^dropouts: expected 'start:length,\.\.\.' in seconds with finite start "
                                         r"and length > 0, got " + repr(text)):
        DropoutSchedule.parse(text)


@pytest.mark.parametrize("intervals, got", [
    ([[5.0]], r"\[5\.0\] in item 0"),
    ([(1.0, 2.0), (3.0, 0.0)], r"\(3\.0, 0\.0\) in item 1"),
    ([(math.nan, 1.0)], r"\(nan, 1\.0\) in item 0"),
    ([(True, 1.0)], r"\(True, 1\.0\) in item 0"),
    (5, "5"),
])
def test_bad_pairs_name_the_field(intervals, got):
    with pytest.raises(ValueError, match=r"^dropouts: expected a list of \(start, length > 0\) pairs in seconds, "
                                         r"got " + got):
        DropoutSchedule(intervals)


def test_a_string_is_pointed_to_parse():
    with pytest.raises(ValueError, match=r"DropoutSchedule\.parse reads the text form"):
        DropoutSchedule("1:2")


def test_the_drag_free_configuration_holds_a_schedule():
    from pathlib import Path

    from mgrs_fmu.runs.loop import DragFreeConfig
    from models.scenario_toml import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml")
    cfg = DragFreeConfig(scenario, dropouts=[[3000, 60.0]])
    assert cfg.dropouts == DropoutSchedule([(3000.0, 60.0)]) and cfg.dropouts.covers(3000.0)
    with pytest.raises(ValueError, match=r"^loop\.dropouts: expected a list of \(start >= 0, length > 0\) pairs in "
                                         r"seconds, got \[-1\.0, 2\.0\] in item 0"):
        DragFreeConfig(scenario, dropouts=[[-1.0, 2.0]])
    with pytest.raises(ValueError, match=r"^loop\.dropouts: expected a list of \(start, length > 0\) pairs"):
        DragFreeConfig(scenario, dropouts=[[1.0, 0.0]])
