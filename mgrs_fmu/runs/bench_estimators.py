"""Estimator speed benchmarks (``mgrs bench estimate``): real-time factors on one core, each
beside the floor of its arithmetic.

Timed figures belong here, not in the test suite. The plant makes the data first (not
timed); each estimator is warmed up, then timed on the rest of the data.

The floor
---------
A real-time factor alone says as much about the machine as about the code: a machine's
speed changes between spells (its clock, what else runs on it). So each figure comes with
the time the estimator's arithmetic would take at the machine's BLAS rate, measured in the
same process, on one thread, just before the timing:

- ``flops_per_second_of_data`` [1/s]: the floating-point operations (an add, subtract,
  multiply, divide or comparison of two doubles; a multiply-add is two) the algorithm needs
  per second of data, counted by :func:`batch_ls_flops` and :func:`kalman_flops` (per batch
  or block; each docstring argues its count) and divided by the batch or block length.
  What an implementation could avoid is not counted: a triangular factor is applied as a
  triangle, a symmetric product is formed as one triangle.
- ``blas_gflops`` [1e9/s]: the rate of one-thread double-precision matrix products of the
  estimator's dominant shapes and layouts (:func:`blas_rate`), the least disturbed of
  several repeats, as the plant's floor takes its rates (:mod:`mgrs_fmu.runs._floor`).
- ``floor_real_time_factor`` [1]: seconds of data per second of arithmetic at that rate,
  ``blas_gflops·1e9 / flops_per_second_of_data``: the real-time factor of an implementation
  that did nothing but its arithmetic, all of it at the speed of its best-suited product.
- ``floor_ratio`` [1]: ``floor_real_time_factor / real_time_factor``, the measured time over
  the floor time (1 = at the floor). Both are measured in the same run on the same core, so
  the ratio moves far less than either with the machine's speed.

The process is pinned to one core for the rate and the timing (``core``, with the CPU model
in ``cpu``). The timing is the shortest of ``timed_repeats`` runs over the same data, each
from a copy of the warmed-up estimator (their estimates equal bit for bit, checked), as the
rate is the shortest of its repeats (and the higher of the rates measured before and after
the runs); ``real_time_factor_median`` is the median run's.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from models.plant import Plant
from models.scenario import scenario_from_dict

from ._floor import cpu_model, one_core, shortest

__all__ = ["batch_ls_flops", "bench_estimate", "blas_rate", "floor_figures", "kalman_flops"]

_RATE_REPEATS = 9  # timed repeats of the BLAS rate (the shortest is taken)
_RATE_SECONDS = 0.03  # each repeat's length [s]
_TIMED_REPEATS = 5  # timed runs of the estimator from copies of its warmed-up state (the shortest is taken)


def bench_estimate(*, method: str = "ls", duration: float = 300.0, n_harmonics: int = 50) -> dict[str, object]:
    """Estimator speed: K = 12, 1 kHz; ``ls`` with 1 s batches and ``n_harmonics``
    harmonics, ``kf`` with its defaults (1 s blocks, all harmonics below Nyquist, 10 Hz
    output), with the floor of each (see the module notes).

    The plant makes the data first (not timed); the estimator is warmed up on the first
    100 s (acquisition and the early refactorisations), the BLAS rate of its dominant
    products measured, and the estimator timed on the rest.

    Returns
    -------
    dict
        ``real_time_factor`` [1] and the floor's figures ``flops_per_second_of_data``
        [1/s], ``blas_gflops`` [1e9/s], ``floor_real_time_factor`` [1], ``floor_ratio`` [1],
        with the settings and counts of the run.
    """
    if method == "kf":
        return _bench_kalman(duration)
    if method != "ls":
        raise ValueError(f"method: expected 'ls' or 'kf', got {method!r}")
    from estimators.batch_ls import BatchLSConfig, BatchLSEstimator

    def make(fs, directions):
        return BatchLSEstimator(fs, directions, config=BatchLSConfig(n_harmonics=n_harmonics))

    def shapes(est):
        n, m, k = est.n_harmonics, est.batch_samples, est.n_sensors
        return [((2 * n + 1, m), "C", (m, k))]

    est, out, (wall, median), timed, plant, refits, floor = _time_estimator(make, duration, shapes)
    n, m, k = est.n_harmonics, est.batch_samples, est.n_sensors
    refits = est.refits - refits
    per_batch = sum(batch_ls_flops(m, k, n).values())
    flops = per_batch * out.time.size + refits * _ls_refit_flops(m, n)
    return {
        "benchmark": "estimate",
        "method": "ls",
        "sensors": 12,
        "sample_rate_hz": plant.sample_rate,
        "block_duration_s": 1.0,
        "n_harmonics": n_harmonics,
        "real_time_factor": timed / wall,
        "real_time_factor_median": timed / median,
        "timed_repeats": _TIMED_REPEATS,
        "timed_seconds_of_data": timed,
        "batches": int(out.time.size),
        "refactorisations_while_timed": refits,
        "threads": 1,
        "core": floor["core"],
        "cpu": cpu_model(),
        **floor_figures(flops / timed, floor["rate"], timed / wall),
    }


def floor_figures(flops_per_second: float, rate: float, real_time_factor: float) -> dict[str, float]:
    """The floor's figures of a run (see the module notes).

    Parameters
    ----------
    flops_per_second : float
        Operations the estimator needs per second of data [1/s].
    rate : float
        BLAS rate [flop/s].
    real_time_factor : float
        Measured seconds of data per second of wall time [1].

    Returns
    -------
    dict
        ``flops_per_second_of_data``, ``blas_gflops``, ``floor_real_time_factor`` = rate /
        flops_per_second and ``floor_ratio`` = floor_real_time_factor / real_time_factor
        (measured time over floor time).
    """
    floor = rate / flops_per_second
    return {
        "flops_per_second_of_data": float(flops_per_second),
        "blas_gflops": rate / 1e9,
        "floor_real_time_factor": floor,
        "floor_ratio": floor / real_time_factor,
    }


def batch_ls_flops(m: int, k: int, n: int) -> dict[str, int]:
    """Operations of one batch of the batch least-squares estimator, by term [1].

    M samples, K sensors, N harmonics, P = 2N + 1 coefficients:

    - ``coefficients``: c = R⁻¹Qᵀ Z, one (P × M)(M × K) product, 2PMK (the product with the
      precomputed R⁻¹Qᵀ is the least the fit needs: Qᵀ Z alone is already PMK multiply-adds).
    - ``residual``: ‖Z‖² − ‖R c‖² per sensor: ‖Z‖² 2MK, R c with R triangular P(P+1)K, ‖R c‖²
      2PK.
    - ``glitch_screen``: the first differences MK, and at least MK comparisons each for the
      median of |Δz| and for the test of the largest |Δz| against its threshold: 3MK.

    Left out, below 0.1% of the total at the bench's sizes: the per-sensor scalars of each
    batch (p̂ = S† z₀, its covariance, the first-harmonic phases and the frequency average,
    ~60K). A refactorisation is not part of a batch (see :func:`_ls_refit_flops`).
    """
    p = 2 * n + 1
    return {
        "coefficients": 2 * p * m * k,
        "residual": 2 * m * k + p * (p + 1) * k + 2 * p * k,
        "glitch_screen": 3 * m * k,
    }


def _ls_refit_flops(m: int, n: int) -> int:
    """A new factorisation of the (M × P) design: Householder QR 2MP² − 2P³/3, R⁻¹ by
    triangular solve P³/3, R⁻¹Qᵀ with Q formed 2MP² (R⁻¹ triangular: MP² by halves, counted
    with Q's formation)."""
    p = 2 * n + 1
    return int(2 * m * p * p - 2 * p**3 / 3 + p**3 / 3 + 2 * m * p * p)


def kalman_flops(m: int, k: int, n: int, basis: int, taps: int, decimation: int, solve_every: int) -> dict[str, int]:
    """Operations of one block of the Kalman-filter estimator, by term [1].

    M samples, K sensors, N harmonics (2N template coefficients), a low-frequency basis of
    ``basis`` columns b, an output FIR of L = ``taps`` taps decimated by D = ``decimation``
    (M/D outputs a block), template re-solves every S = ``solve_every`` blocks:

    - ``glitch_screen``: 3MK, as :func:`batch_ls_flops`.
    - ``projection``: z̃ = z − Q(Qᵀz), 4MbK + MK.
    - ``phasors``: Xᵀz̃ with the cached base design (2N × M)(M × K), 4MNK, and its rotation to
      the block's phase, 6NK (four products and two sums per harmonic and sensor).
    - ``gram``: RᵀG̃R for the block's rotation R, symmetric: one triangle of two rotations,
      12N², and its sum into the normal equations, 2N².
    - ``measurement``: ρ = Xᵀz̃ − G̃c, 8N²K + 2NK; G̃c_D, 8N²K; the weighted sums c_DᵀWρ and
      c_DᵀWG̃c_D, 12NK; the weights 1/σ², NK.
    - ``noise``: the phase-corrected phasors, their deviation from the mean and the updates of
      the mean and of the variance per harmonic, 16NK.
    - ``template_free``: the template and its derivative at every sample, X[c, c_D] with the
      rotation, 8MNK + 12NK, and u = z − T − D(a + bτ), 3MK + 2M.
    - ``output_fir``: M/D outputs of 2LK each.
    - ``output_noise``: per output, the cross-sensor residual z₀ − S S†z₀ and its energy, 16K;
      p̂ = S†z₀ and S†ΣS†ᵀ, 33K.
    - ``template_solve``: every S blocks an LU of the 2N × 2N normal matrix, (2/3)(2N)³, and
      K solves, 2(2N)²K, with the frozen-rotation correction, 8NK.

    Left out, below 0.1% of the total at the bench's sizes: the two Kalman filters (two and
    three states, ~500) and the block's reference phase. A rebuilt base design is not part
    of a block (:func:`_kf_base_flops`).
    """
    outputs = m / decimation
    return {
        "glitch_screen": 3 * m * k,
        "projection": 4 * m * basis * k + m * k,
        "phasors": 4 * m * n * k + 6 * n * k,
        "gram": 12 * n * n + 2 * n * n,
        "measurement": 16 * n * n * k + 2 * n * k + 12 * n * k + n * k,
        "noise": 16 * n * k,
        "template_free": 8 * m * n * k + 12 * n * k + 3 * m * k + 2 * m,
        "output_fir": round(outputs * 2 * taps * k),
        "output_noise": round(outputs * (16 + 33) * k),
        "template_solve": round(((2 / 3) * (2 * n) ** 3 + 2 * (2 * n) ** 2 * k + 8 * n * k) / solve_every),
    }


def _kf_base_flops(m: int, n: int, basis: int) -> int:
    """A rebuilt base design: e^{inφ_j} by doubling (one complex product, 6 flops, per sample
    and harmonic), XᵀQ 4MNb, the closed-form Gram O(N) and its projection (2N)²b (symmetric)."""
    return 6 * m * n + 4 * m * n * basis + 4 * n * n * basis


def blas_rate(shapes: Sequence[tuple[tuple[int, int], str, tuple[int, int]]], *,
              repeats: int = _RATE_REPEATS, seconds: float = _RATE_SECONDS) -> float:
    """One-thread rate of double-precision matrix products of the given shapes [flop/s].

    Parameters
    ----------
    shapes : sequence of ((rows, inner), layout, (inner, columns))
        The products A B, with A's layout ``"C"`` (row-major) or ``"T"`` (the transpose of a
        row-major (inner, rows) array, as ``Xᵀz`` is formed), B row-major.
    repeats : int
        Timed repeats; the rate of the shortest is returned [1].
    seconds : float
        Length of a repeat [s], the products run in turn.

    Returns
    -------
    float
        Total operations (2·rows·inner·columns per product) over their time, in the least
        disturbed repeat. Call within ``threadpool_limits(1)``.
    """
    rng = np.random.default_rng(0)
    work = []
    for (rows, inner), layout, (inner_b, cols) in shapes:
        if inner != inner_b:
            raise ValueError(f"shapes: inner dimensions {inner} and {inner_b} differ")
        a = rng.standard_normal((rows, inner)) if layout == "C" else rng.standard_normal((inner, rows)).T
        b = rng.standard_normal((inner, cols))
        work.append((a, b, np.empty((rows, cols)), 2 * rows * inner * cols))
    flops_round = sum(w[3] for w in work)
    for a, b, c, _ in work:  # warm the caches and the code paths
        np.matmul(a, b, out=c)
    t0 = time.perf_counter()
    for a, b, c, _ in work:
        np.matmul(a, b, out=c)
    per_round = max(time.perf_counter() - t0, 1e-7)
    rounds = max(1, round(seconds / per_round))

    def run() -> None:
        for _ in range(rounds):
            for a, b, c, _f in work:
                np.matmul(a, b, out=c)

    return rounds * flops_round / shortest(run, repeats)


def _time_estimator(make, duration: float, shapes, repeats: int = _TIMED_REPEATS):
    """Data from the K = 12 plant (not timed); the estimator warmed up on the first 100 s,
    the BLAS rate of its ``shapes(est)`` measured, and the estimator timed on the rest, all
    on one thread and one core.

    The timed part runs ``repeats`` times, each on a copy of the warmed-up estimator, and the
    shortest wall time is the figure, as the BLAS rate is the shortest of its repeats: a
    figure and its floor both from the least disturbed runs. The rate is measured before
    and after the timed runs and the higher taken (a slow spell over one of them would
    lower the floor). The median run is returned too. The copies' outputs are those of one
    run, bit for bit (checked).
    """
    sc = scenario_from_dict({"spin": {"frequency": 10.0037}, "sensors": {"layout": "icosahedral", "count": 12}})
    plant = Plant(sc)
    z = plant.step(round(duration * plant.sample_rate)).z
    warm = round(100.0 * plant.sample_rate)
    walls, runs = [], []
    with threadpool_limits(limits=1), one_core() as core:
        warmed = make(plant.sample_rate, plant.sensor_direction)
        warmed.step(z[:warm])
        refits = getattr(warmed, "refits", 0)
        rate = blas_rate(shapes(warmed))
        for _ in range(repeats):
            est = copy.deepcopy(warmed)
            t0 = time.perf_counter()
            runs.append(est.step(z[warm:]))
            walls.append(time.perf_counter() - t0)
        rate = max(rate, blas_rate(shapes(warmed)))  # the rate of the less disturbed spell
    out = runs[0]
    for run in runs[1:]:
        if not (np.array_equal(run.p, out.p) and np.array_equal(run.spin_frequency, out.spin_frequency)):
            raise RuntimeError("bench: the timed repeats' estimates differ; the estimator is not deterministic")
    timed = (z.shape[0] - warm) / plant.sample_rate
    return est, out, (min(walls), float(np.median(walls))), timed, plant, refits, {"rate": rate, "core": core}


def _bench_kalman(duration: float) -> dict[str, object]:
    from estimators.kalman import KalmanEstimator

    builds_before: list[int] = []

    def shapes(est):
        builds_before.append(est.base_builds)  # at the end of the warm-up
        m, k, n = est.block_samples, est.n_sensors, est.n_harmonics
        return [((2 * n, m), "T", (m, k)), ((m, 2 * n), "C", (2 * n, 2 * k))]

    est, out, (wall, median), timed, plant, _, floor = _time_estimator(KalmanEstimator, duration, shapes)
    m, k, n = est.block_samples, est.n_sensors, est.n_harmonics
    blocks = round(timed * plant.sample_rate / m)
    basis = est.low_frequency_columns
    per_block = sum(kalman_flops(m, k, n, basis, est.output_filter.size, est.decimation,
                                 est.template_interval_blocks).values())
    builds = est.base_builds - builds_before[0]
    flops = per_block * blocks + builds * _kf_base_flops(m, n, basis)
    return {
        "benchmark": "estimate",
        "method": "kf",
        "sensors": 12,
        "sample_rate_hz": plant.sample_rate,
        "block_duration_s": est.block_samples / plant.sample_rate,
        "output_rate_hz": plant.sample_rate / est.decimation,
        "n_harmonics": est.n_harmonics,
        "real_time_factor": timed / wall,
        "real_time_factor_median": timed / median,
        "timed_repeats": _TIMED_REPEATS,
        "timed_seconds_of_data": timed,
        "rows": int(out.time.size),
        "base_rebuilds_while_timed": builds,
        "threads": 1,
        "core": floor["core"],
        "cpu": cpu_model(),
        **floor_figures(flops / timed, floor["rate"], timed / wall),
    }
