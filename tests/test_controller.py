"""models/controller.py: the discrete controller the controller FMU runs, and its hold."""

import copy

import numpy as np
import pytest

from models.controller import DiscreteController, HeldController
from models.validation import InputTypeError, InputValueError


def test_step_is_the_state_space_recursion():
    a, b, c, d = np.array([[0.5]]), np.array([[1.0, 0.0]]), np.array([[2.0], [0.0]]), np.eye(2)
    ctrl = DiscreteController(a, b, c, d, 0.1)
    y1 = ctrl.step([1.0, 3.0])  # y0 = C·0 + D u0
    y2 = ctrl.step([0.0, 0.0])  # x1 = B u0 = 1 → y1 = C x1
    np.testing.assert_array_equal(y1, [1.0, 3.0])
    np.testing.assert_array_equal(y2, [2.0, 0.0])
    assert DiscreteController.from_json(ctrl.to_json()).a.tolist() == [[0.5]]


@pytest.mark.parametrize("kwargs, match", [
    (dict(a=np.ones((2, 3))), r"^a: expected a square matrix, got shape \(2, 3\)$"),
    (dict(b=np.ones((3, 1))), r"^b, c, d: expected shapes \(2, m\), \(p, 2\), \(p, m\), got \(3, 1\), \(1, 2\), \(1, 1\)$"),
    (dict(dt=0.0), r"^dt: expected a number > 0 \[s\], got 0\.0$"),
    (dict(d=np.array([[np.nan]])), r"^d: expected finite values, got d\[0, 0\] = nan$"),
])
def test_bad_matrices_are_named(kwargs, match):
    base = dict(a=np.eye(2), b=np.ones((2, 1)), c=np.ones((1, 2)), d=np.zeros((1, 1)), dt=0.1)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        DiscreteController(**base)


def test_from_json_names_a_missing_key():
    with pytest.raises(InputValueError, match=r"^controller: expected keys a, b, c, d, dt, got no 'dt'"):
        DiscreteController.from_json('{"a": [[1]], "b": [[1]], "c": [[1]], "d": [[0]]}')


def _integrator(dt=0.1):
    """y_k = x_k + u_k, x_{k+1} = x_k + u_k: each output tells how many updates it saw."""
    return DiscreteController(np.eye(1), np.eye(1), np.eye(1), np.eye(1), dt)


def test_held_controller_updates_on_the_first_substep_of_each_period():
    held = HeldController(_integrator())
    out = [held.substep([1.0], 0, ratio=4)[0] for _ in range(12)]
    # three periods of four communication steps: 1, 2, 3 updates, each held over its period
    assert out == [1.0] * 4 + [2.0] * 4 + [3.0] * 4
    assert held.updated is False  # the last substep held
    held.reset()
    assert held.output.tolist() == [0.0] and held.substep([5.0], ratio=4).tolist() == [5.0] and held.updated


def test_held_controller_holds_output_and_state_without_a_new_input():
    held = HeldController(_integrator(), hold_without_new_input=True)
    counts = [0, 0, 1, 1, 1, 2, 3, 3, 5]
    out = [held.substep([1.0], c)[0] for c in counts]
    # 0 before the first update (count 0 = "none yet"); updates where the count moved, and
    # the state did not advance through the holds (the integrator counts updates only)
    assert out == [0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 3.0, 3.0, 4.0]
    assert held.last_input_count == 5


def test_held_controller_is_the_controller_slaves_step():
    # The controller FMU slave's step (mgrs_fmu/fmi/export/builder.py, _CONTROLLER_SLAVE)
    # written out, on a 2-state law, random inputs and an input count that sometimes stalls;
    # equal bit for bit.
    rng = np.random.default_rng(1)
    a = np.array([[0.9, 0.1], [0.0, 0.8]])
    ctrl = DiscreteController(a, rng.normal(size=(2, 3)), rng.normal(size=(3, 2)), rng.normal(size=(3, 3)), 0.1)
    inputs = rng.normal(size=(200, 3))
    counts = np.cumsum(rng.random(200) < 0.05)  # stalls for most periods
    ref_ctrl = DiscreteController(ctrl.a, ctrl.b, ctrl.c, ctrl.d, ctrl.dt)
    y, count, last, ref = [0.0] * 3, 0, 0, []
    for u, c in zip(inputs, counts):
        if count == 0 and c != last:
            y = ref_ctrl.step(u).tolist()
            last = c
        count = (count + 1) % 5
        ref.append(y)
    held = HeldController(ctrl, hold_without_new_input=True)
    got = [held.substep(u, c, ratio=5).tolist() for u, c in zip(inputs, counts)]
    assert got == ref and len({tuple(r) for r in ref}) > 3  # several distinct outputs compared


def test_held_controller_copy_and_errors():
    held = HeldController(_integrator())
    held.substep([2.0], ratio=2)
    saved = copy.deepcopy(held)  # the FMU state
    assert [held.substep([1.0], ratio=2)[0] for _ in range(3)] == [saved.substep([1.0], ratio=2)[0] for _ in range(3)]
    with pytest.raises(InputValueError, match=r"^ratio: expected an integer >= 1, got 0$"):
        held.substep([1.0], ratio=0)
    with pytest.raises(InputTypeError, match=r"^controller: expected a DiscreteController, got list$"):
        HeldController([[1.0]])
