"""The one family of input checks: each kind of mistake its own type, one message grammar."""

import math

import numpy as np
import pytest

from models import validation as v


@pytest.mark.parametrize("call, kind, message", [
    (lambda: v.real("delay", "1", "s"), v.InputTypeError, "delay: expected a real number [s], got '1'"),
    (lambda: v.real("delay", True, "s"), v.InputTypeError, "delay: expected a real number [s], got True"),
    (lambda: v.real("delay", math.nan, "s"), v.InputValueError, "delay: expected a finite number [s], got nan"),
    (lambda: v.positive("sample_rate", -5, "Hz"), v.InputValueError,
     "sample_rate: expected a number > 0 [Hz], got -5"),
    (lambda: v.non_negative("asd", -1.0), v.InputValueError, "asd: expected a number >= 0, got -1.0"),
    (lambda: v.in_range("k1", 0.0, 0.0, 1.0, low_open=True), v.InputValueError,
     "k1: expected a number in (0, 1], got 0.0"),
    (lambda: v.integer("count", 2.0), v.InputTypeError, "count: expected an integer, got 2.0"),
    (lambda: v.integer("count", 2, minimum=6), v.InputValueError, "count: expected an integer >= 6, got 2"),
    (lambda: v.integer("l_max", 5, minimum=0, maximum=3), v.InputValueError,
     "l_max: expected an integer in [0, 3], got 5"),
    (lambda: v.choice("method", "xx", ("ls", "kf")), v.InputValueError, "method: expected 'ls' or 'kf', got 'xx'"),
    (lambda: v.real_array("z", [[1.0, 2.0]], (None, 3)), v.InputShapeError,
     "z: expected shape (n, 3), got shape (1, 2)"),
    (lambda: v.real_array("z", [1 + 1j]), v.InputTypeError, "z: expected an array of real numbers, got dtype complex128"),
    (lambda: v.real_array("z", [[0.0, np.inf]], allow_nan=True, unit="m"), v.InputValueError,
     "z: expected finite or NaN values [m], got z[0, 1] = inf"),
    (lambda: v.unit_vectors("sensor_direction", [[1, 0, 0], [0, 0, 0]], 1e-6), v.InputValueError,
     "sensor_direction: expected unit vectors (|norm - 1| <= 1e-06), got norm 0 in row 1"),
    (lambda: v.unit_vectors("sensor_direction", [[1, 0, 0], [-1, 0, 0], [0, 1, 0]], 1e-6, span_3d=True),
     v.InputValueError, "sensor_direction: expected directions spanning 3-D (rank 3), got rank 2"),
    (lambda: v.generator("rng", 1), v.InputTypeError,
     "rng: expected a numpy.random.Generator (numpy.random.default_rng(seed)), got int"),
])
def test_each_mistake_has_its_type_and_the_one_grammar(call, kind, message):
    with pytest.raises(kind) as caught:
        call()
    assert str(caught.value) == message
    assert isinstance(caught.value, ValueError)  # every InputError is a ValueError as well
    assert caught.value.name == message.split(":")[0]


def test_type_errors_are_type_errors_and_shape_errors_value_errors():
    assert issubclass(v.InputTypeError, TypeError)
    assert issubclass(v.InputShapeError, v.InputValueError)


def test_checks_return_clean_values():
    assert v.positive("x", np.float32(2.5)) == 2.5 and type(v.positive("x", 2)) is float
    assert type(v.integer("n", np.int64(3))) is int
    z = v.real_array("z", [[1, np.nan]], (1, 2), allow_nan=True)
    assert z.dtype == np.float64 and np.isnan(z[0, 1])
    assert v.choice("method", "kf", ("ls", "kf")) == "kf"

