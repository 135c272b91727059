"""Property-based tests (hypothesis) of the input handling: bad input gets a clear error
naming the item, good input is taken as it is.

- Estimators (BatchLSEstimator, KalmanEstimator): a bad constructor argument or ``z``
  raises ValueError naming the argument, and a rejected ``step`` leaves no trace; any
  chunking of the same samples (NaN for missing ones) gives the same outputs bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from _properties import FEW, PAPER, SOME, numpy_warnings_are_errors
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from threadpoolctl import threadpool_limits

from estimators.batch_ls import BatchLSEstimator
from estimators.kalman import KalmanEstimator
from models.plant import Plant
from models.scenario_toml import load_scenario


def _unit_rows(rng: np.random.Generator, k: int) -> np.ndarray:
    d = rng.normal(size=(k, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# ============================================================================ estimators
_MAKERS = {"ls": BatchLSEstimator, "kf": KalmanEstimator}


@pytest.fixture(scope="module")
def samples() -> Iterator[dict[str, Any]]:
    """6 s of the paper's plant (l_max = 30), without and with missing samples, and both
    estimators' outputs for each in one call; one BLAS thread while the tests use them
    (blocks of ~1000 x 100: more threads only contend, 20-100x slower on 2 busy cores)."""
    limit = threadpool_limits(limits=1)
    sc = load_scenario(PAPER).replace("testmass", l_max=30).replace("spin", frequency=9.9173)
    plant = Plant(sc)
    clean = plant.step(6000).z
    missing = clean.copy()
    missing[2200:3100, 2] = np.nan  # a sensor without data for 0.9 s
    missing[[400, 1700, 4999], [5, 9, 0]] = np.nan  # single missing samples
    fs, directions = plant.sample_rate, plant.sensor_direction
    reference = {(kind, name): make(fs, directions).step(z) for kind, make in _MAKERS.items()
                 for name, z in (("clean", clean), ("missing", missing))}
    assert reference["ls", "clean"].time.size == 6 and reference["kf", "clean"].time.size > 20
    yield {"fs": fs, "directions": directions, "clean": clean, "missing": missing, "reference": reference}
    limit.restore_original_limits()


def _steps(samples: dict, kind: str, z: np.ndarray, sizes: list[int]) -> list:
    """The outputs of one estimator fed ``z`` in chunks of ``sizes`` (the rest last)."""
    edges = np.minimum(np.cumsum([0, *sizes]), z.shape[0]).tolist() + [z.shape[0]]
    est = _MAKERS[kind](samples["fs"], samples["directions"])
    return [est.step(z[a:b]) for a, b in zip(edges[:-1], edges[1:])]


def _same_outputs(parts: list, reference: list) -> None:
    """The rows of the outputs ``parts`` (Estimates) are those of ``reference``, bit for bit:
    the format's fields and every extra."""
    assert parts[0].extras.keys() == reference[0].extras.keys()
    columns = {name: lambda p, name=name: getattr(p, name)
               for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std")}
    columns.update({name: lambda p, name=name: p.extras[name] for name in reference[0].extras})
    for name, column in columns.items():
        got = np.concatenate([column(p) for p in parts])
        want = np.concatenate([column(p) for p in reference])
        assert got.shape == want.shape and np.array_equal(got, want, equal_nan=True), name


_CHUNKS = st.lists(st.integers(0, 2500), max_size=10)


@FEW
@given(case=st.sampled_from([("ls", "clean"), ("ls", "missing"), ("kf", "clean"), ("kf", "missing")]),
       sizes=_CHUNKS)
def test_any_chunking_gives_the_same_estimates(samples, case, sizes):
    kind, name = case
    _same_outputs(_steps(samples, kind, samples[name], sizes), [samples["reference"][case]])


def test_kalman_rows_without_a_sensor_do_not_depend_on_the_chunking(samples):
    # Found by the property above: the Kalman filter corrected the rows without some sensor
    # with the sensor offsets learnt up to the end of the step call, not up to the row's
    # block, so a split after the acquisition (3 s) moved p by 1 pm (and rows used offsets
    # learnt from later data). The offsets are now taken with the block.
    _same_outputs(_steps(samples, "kf", samples["missing"], [3000]), [samples["reference"]["kf", "missing"]])


@pytest.mark.parametrize("kind", ["ls", "kf"])
def test_chunks_of_one_sample_and_more_give_the_same_estimates_over_a_noise_refresh(kind):
    # 12 s: past the Kalman filter's first refresh of its sensor noise levels, which the
    # rows of a block must take from that block (and p̂ of full rows is formed row by row:
    # a matrix product of 1 row and of 50 rounds differently).
    sc = load_scenario(PAPER).replace("testmass", l_max=30).replace("spin", frequency=9.9173)
    plant = Plant(sc)
    z = plant.step(12000).z
    z[2200:3100, 2] = np.nan
    z[[400, 1700, 4999, 10500], [5, 9, 0, 3]] = np.nan
    fs, directions = plant.sample_rate, plant.sensor_direction
    reference = [_MAKERS[kind](fs, directions).step(z)]
    for size in (1, 137, 3001):
        est = _MAKERS[kind](fs, directions)
        _same_outputs([est.step(z[i:i + size]) for i in range(0, z.shape[0], size)], reference)


def _shapes_but(good: Callable[[tuple], bool]) -> st.SearchStrategy:
    return hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5).filter(lambda s: not good(s))


@st.composite
def bad_directions(draw) -> Any:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    k = draw(st.integers(3, 8))
    kind = draw(st.sampled_from(["shape", "non-finite", "not unit", "plane", "line", "not numbers"]))
    if kind == "shape":
        return draw(hnp.arrays(np.float64, _shapes_but(lambda s: len(s) == 2 and s[1] == 3 and s[0] >= 3),
                               elements=st.floats(-1, 1)))
    if kind == "non-finite":
        d = _unit_rows(rng, k)
        d[draw(st.integers(0, k - 1)), draw(st.integers(0, 2))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return d
    if kind == "not unit":  # a spanning layout with one row scaled (or zero)
        d = _unit_rows(rng, max(k, 4))
        while np.linalg.matrix_rank(d) < 3:
            d = _unit_rows(rng, max(k, 4))
        d[draw(st.integers(0, d.shape[0] - 1))] *= draw(st.sampled_from([0.0, 0.5, 1.0 + 1e-5, 2.0, -3.0]))
        return d
    if kind == "plane":  # unit vectors, all perpendicular to one normal: rank 2
        # A coordinate plane, its axes permuted and signed (exact operations), so the rank is
        # exactly 2. Random rows projected onto a random plane were not: a row nearly along the
        # normal kept mostly round-off and, normalised, left the plane by up to ~1e-10, which
        # spans 3-D by matrix_rank (1.3% of such draws; one failed this test in CI).
        angle = rng.uniform(0.0, 2.0 * np.pi, size=k)
        d = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(k)])
        return d[:, rng.permutation(3)] * rng.choice([-1.0, 1.0], size=3)
    if kind == "line":
        return np.outer(rng.choice([-1.0, 1.0], size=k), _unit_rows(rng, 1)[0])
    return draw(st.sampled_from(["icosahedral", None, [[1, 0, 0], [0, 1, 0], [0, 0]],
                                 np.eye(3) * (1 + 1j), np.array([["1", "0", "0"]] * 3)]))


_NOT_FINITE_NUMBERS = st.one_of(st.sampled_from([np.nan, np.inf, -np.inf]), st.none(), st.text(max_size=4),
                                st.just(np.array([0.0])), st.complex_numbers())


@SOME
@given(kind=st.sampled_from(["ls", "kf"]), data=st.data())
def test_a_bad_estimator_argument_is_a_value_error_naming_it(samples, kind, data):
    fs, directions = samples["fs"], samples["directions"]
    args: dict[str, Any] = {"sample_rate": fs, "sensor_direction": directions, "delay": 0.0, "start_time": 0.0}
    name = data.draw(st.sampled_from(list(args)))
    args[name] = data.draw({
        "sample_rate": st.one_of(st.floats(max_value=0.0), st.booleans(), _NOT_FINITE_NUMBERS),
        "sensor_direction": bad_directions(),
        "delay": _NOT_FINITE_NUMBERS,
        "start_time": _NOT_FINITE_NUMBERS,
    }[name])
    with numpy_warnings_are_errors(), pytest.raises(ValueError, match=rf"^{name}: expected .*, got "):
        _MAKERS[kind](args.pop("sample_rate"), args.pop("sensor_direction"), **args)


@st.composite
def bad_samples(draw, k: int, z: np.ndarray) -> Any:
    n = draw(st.integers(0, 50))
    kind = draw(st.sampled_from(["shape", "infinite", "not numbers"]))
    if kind == "shape":
        return draw(hnp.arrays(np.float64, _shapes_but(lambda s: len(s) == 2 and s[1] == k)))
    if kind == "infinite":  # NaN (missing) around it is legal, ±inf is not
        bad = z[: max(n, 1)].copy()
        i, j = draw(st.integers(0, bad.shape[0] - 1)), draw(st.integers(0, k - 1))
        bad[i, j] = draw(st.sampled_from([np.inf, -np.inf]))
        return bad
    return draw(st.sampled_from([z[:n].astype(complex), z[:n].astype(str), np.full((n, k), None),
                                 z[:n] > 0, [[0.0] * k, [0.0]]]))


@pytest.mark.slow
@FEW
@given(kind=st.sampled_from(["ls", "kf"]), cut=st.integers(0, 6000), data=st.data())
def test_a_rejected_step_names_z_and_leaves_no_trace(samples, kind, cut, data):
    z, k = samples["missing"], samples["directions"].shape[0]
    bad = data.draw(bad_samples(k, z))
    est = _MAKERS[kind](samples["fs"], samples["directions"])
    first = est.step(z[:cut])
    with numpy_warnings_are_errors(), pytest.raises(ValueError, match=r"^z: expected .*, got "):
        est.step(bad)
    # as the same samples without the bad call between them: the whole record's outputs in
    # one call (any chunking gives those, bit for bit: the test above)
    _same_outputs([first, est.step(z[cut:])], [samples["reference"][kind, "missing"]])
