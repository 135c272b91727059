"""models/controller.py: the discrete controller the controller FMU runs."""

import numpy as np
import pytest

from models.controller import DiscreteController


def test_step_is_the_state_space_recursion():
    a, b, c, d = np.array([[0.5]]), np.array([[1.0, 0.0]]), np.array([[2.0], [0.0]]), np.eye(2)
    ctrl = DiscreteController(a, b, c, d, 0.1)
    y1 = ctrl.step([1.0, 3.0])  # y0 = C·0 + D u0
    y2 = ctrl.step([0.0, 0.0])  # x1 = B u0 = 1 → y1 = C x1
    np.testing.assert_array_equal(y1, [1.0, 3.0])
    np.testing.assert_array_equal(y2, [2.0, 0.0])
    assert DiscreteController.from_json(ctrl.to_json()).a.tolist() == [[0.5]]


@pytest.mark.parametrize("kwargs, match", [
    (dict(a=np.ones((2, 3))), "a: expected a square matrix"),
    (dict(b=np.ones((3, 1))), "b, c, d: expected shapes"),
    (dict(dt=0.0), "dt: expected a period > 0 s"),
    (dict(d=np.array([[np.nan]])), "expected finite entries"),
])
def test_bad_matrices_are_named(kwargs, match):
    base = dict(a=np.eye(2), b=np.ones((2, 1)), c=np.ones((1, 2)), d=np.zeros((1, 1)), dt=0.1)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        DiscreteController(**base)


def test_from_json_names_a_missing_key():
    with pytest.raises(ValueError, match="missing 'dt'"):
        DiscreteController.from_json('{"a": [[1]], "b": [[1]], "c": [[1]], "d": [[0]]}')
