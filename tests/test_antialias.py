"""Tests of models.antialias: analog response, digital equivalent, streaming state."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from models.antialias import (
    AntiAliasFilter,
    FilterState,
    NoFilter,
    anti_alias_filter,
    butterworth_response,
)
from models.validation import InputShapeError, InputTypeError, InputValueError

FS = 1000.0  # [Hz]
FC = 100.0  # [Hz], a cutoff at fs/10
ORDERS = range(1, 9)


# ----------------------------------------------------------------- analog response
@pytest.mark.parametrize("order", ORDERS)
def test_magnitude_at_cutoff_and_dc(order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    # Product of n unit-modulus-ratio factors: rounding ~ n ulp.
    assert abs(flt.response(FC)) == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-14)
    assert flt.response(0.0) == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize("order", ORDERS)
def test_butterworth_magnitude_and_rolloff(order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    f = np.geomspace(0.1, 1e5, 200)
    h = flt.response(f)
    # The defining property |H|^2 = 1/(1 + (f/fc)^2n); relative rounding ~ 2n ulp.
    assert np.allclose(np.abs(h) ** 2, 1.0 / (1.0 + (f / FC) ** (2 * order)), rtol=1e-13)
    # Roll-off between 10 fc and 100 fc: exactly 10 log10((1 + 10^2n) / (1 + 10^4n)) dB,
    # which is -20 n dB per decade to within 10 log10(1 + 10^-2n) <= 0.043 dB.
    slope = 20.0 * math.log10(abs(flt.response(100 * FC)) / abs(flt.response(10 * FC)))
    exact = 10.0 * math.log10((1.0 + 10.0 ** (2 * order)) / (1.0 + 10.0 ** (4 * order)))
    assert slope == pytest.approx(exact, abs=1e-9)
    assert slope == pytest.approx(-20.0 * order, abs=0.05)


@pytest.mark.parametrize("order", [1, 3, 6])
def test_response_matches_scipy_zpk(order: int) -> None:
    f = np.linspace(0.0, 4 * FC, 101)
    z, p, k = signal.butter(order, 2 * math.pi * FC, analog=True, output="zpk")
    _, ref = signal.freqs_zpk(z, p, k, worN=2 * math.pi * f)
    assert np.allclose(AntiAliasFilter(order, FC, FS).response(f), ref, rtol=1e-12, atol=0.0)
    assert np.allclose(butterworth_response(f, order, FC), ref, rtol=1e-12, atol=0.0)


def test_response_shapes_and_symmetry() -> None:
    flt = AntiAliasFilter(4, FC, FS)
    f = np.linspace(1.0, 300.0, 12).reshape(3, 4)
    h = flt.response(f)
    assert h.shape == (3, 4) and h.dtype == np.complex128
    assert np.allclose(flt.response(-f), np.conj(h), rtol=1e-15)
    assert np.ndim(flt.response(10.0)) == 0


@pytest.mark.parametrize("order", ORDERS)
def test_group_delay_at_dc(order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    tau = flt.group_delay_at_dc()
    # Independent: -Re(1/p) summed over the poles.
    assert tau == pytest.approx(float(np.sum(-np.real(1.0 / flt.poles))), rel=1e-13)
    # And the phase slope: phase = -w tau + O(w^3); at w = 2 pi fc 1e-4 the cubic term
    # is ~1e-8 relative, central difference error is smaller still.
    df = 1e-4 * FC
    phase = np.angle(flt.response(np.array([-df, df])))
    assert -(phase[1] - phase[0]) / (2 * 2 * math.pi * df) == pytest.approx(tau, rel=1e-7)
    assert AntiAliasFilter(1, FC, FS).group_delay_at_dc() == pytest.approx(
        1 / (2 * math.pi * FC), rel=1e-15)


# ---------------------------------------------------------------- digital equivalent
@pytest.mark.parametrize("order", ORDERS)
def test_digital_is_prewarped_bilinear(order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    sos = flt.digital_sos()
    assert sos.shape == ((order + 1) // 2, 6)
    f = np.linspace(0.0, 0.49 * FS, 300)
    hd = flt.digital_response(f)
    # Exact identity of the prewarped bilinear map: H_d(f) = H_a(f_w),
    # f_w = fc tan(pi f/fs)/tan(pi fc/fs). Rounding in sosfreqz ~ 1e-15.
    fw = FC * np.tan(math.pi * f / FS) / math.tan(math.pi * FC / FS)
    assert np.allclose(hd, flt.response(fw), rtol=0.0, atol=1e-12)
    assert abs(flt.digital_response(np.array([FC]))[0]) == pytest.approx(2**-0.5, rel=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_digital_agrees_with_analog_below_quarter_cutoff(order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    f = np.linspace(0.0, FC / 4, 200)
    ha, hd = flt.response(f), flt.digital_response(f)
    # The warp compresses frequency by at most delta = 1 - (pi fc/fs)/tan(pi fc/fs) = 3.3%.
    delta = 1.0 - (math.pi * FC / FS) / math.tan(math.pi * FC / FS)
    # Magnitude: d|H|/d ln f = -n x^2n / (1 + x^2n)^(3/2) with x = f/fc <= 1/4, so
    # | |H_d| - |H_a| | <= n 4^-2n delta  (2e-3 for n = 1, 6e-11 for n = 8).
    assert np.max(np.abs(np.abs(hd) - np.abs(ha))) <= order * 0.25 ** (2 * order) * delta
    # Complex difference is the phase error: delta times a phase of at most ~1.3 rad at
    # fc/4 (n = 8) -> <= 0.043; 0.05 is stated for every n <= 8.
    assert np.max(np.abs(hd - ha)) <= 0.05


# ------------------------------------------------------------------------ streaming
@settings(max_examples=20, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=3000), min_size=0, max_size=6),
       order=st.integers(min_value=1, max_value=8))
def test_streaming_equals_one_shot_sosfilt(cuts: list[int], order: int) -> None:
    flt = AntiAliasFilter(order, FC, FS)
    x = np.random.default_rng(order).standard_normal((3000, 5))
    sos = flt.digital_sos()
    ref, _ = signal.sosfilt(sos, x, axis=0, zi=np.zeros((sos.shape[0], 2, 5)))
    state = flt.new_state(5)
    edges = [0, *sorted(cuts), 3000]
    y = np.concatenate([state.apply(x[a:b]) for a, b in zip(edges[:-1], edges[1:])], axis=0)
    # Same kernel, same sequential arithmetic: bit-identical.
    assert np.array_equal(y, ref)


@pytest.mark.parametrize(("order", "match"), [(4, "cutoff"), (7, "dc")])
def test_one_sample_at_a_time_is_the_chunk_bit_for_bit(order: int, match: str) -> None:
    # apply_sample is sosfilt's recursion in Python floats: the same operations in the
    # same order, so the same output and state as apply() on the whole chunk.
    flt = AntiAliasFilter(order, FC, FS)
    x = np.random.default_rng(order).standard_normal((400, 3))
    one, chunk = flt.new_state(3, match=match), flt.new_state(3, match=match)
    rows = np.array([one.apply_sample(tuple(float(v) for v in row)) for row in x])
    assert np.array_equal(rows, chunk.apply(x)) and np.array_equal(one.zi, chunk.zi)
    assert NoFilter().new_state(3).apply_sample((1.0, -2.0, 0.5)) == [1.0, -2.0, 0.5]


def test_streaming_steady_state_start() -> None:
    flt = AntiAliasFilter(4, FC, FS)
    level = np.array([20e-3, -5e-3, 1e-9])  # sensor gaps ~ 20 mm: no startup transient
    state = flt.new_state(3, initial=level)
    y = state.apply(np.tile(level, (500, 1)))
    # Unit DC gain of the sections; rounding ~ 1e-16 relative.
    assert np.allclose(y, level, rtol=1e-13, atol=0.0)
    state.reset()
    assert np.all(state.zi == 0.0)


def test_filter_state_from_sos_and_empty_chunk() -> None:
    sos = AntiAliasFilter(3, FC, FS).digital_sos()
    state = FilterState(sos, 2)
    assert state.apply(np.zeros((0, 2))).shape == (0, 2)
    assert state.n_channels == 2 and state.sos.shape == (2, 6)
    with pytest.raises(ValueError):
        state.sos[0, 0] = 1.0  # read-only view


# ------------------------------------------------------------------------ disabled
@pytest.mark.parametrize("order", [0, None])
def test_disabled_filter(order) -> None:
    flt = anti_alias_filter(order, None, FS)
    assert isinstance(flt, NoFilter) and not flt.enabled and flt.order == 0
    f = np.linspace(0.0, 400.0, 7)
    assert np.array_equal(flt.response(f), np.ones(7, dtype=complex))
    assert flt.group_delay_at_dc() == 0.0
    x = np.random.default_rng(0).standard_normal((10, 4))
    assert np.array_equal(flt.new_state(4).apply(x), x)
    y, _ = signal.sosfilt(flt.digital_sos(), x, axis=0, zi=np.zeros((1, 2, 4)))
    assert np.array_equal(y, x)
    assert isinstance(anti_alias_filter(2, FC, FS), AntiAliasFilter)


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("args", "kind", "match"),
    [
        ((0, FC, FS), InputValueError, r"^order: expected an integer >= 1, got 0$"),
        ((2.5, FC, FS), InputTypeError, r"^order: expected an integer, got 2\.5$"),
        ((True, FC, FS), InputTypeError, r"^order: expected an integer, got True$"),
        ((4, 0.0, FS), InputValueError, r"^cutoff: expected a number in \(0, 500\) \[Hz\], got 0\.0$"),
        ((4, 500.0, FS), InputValueError, r"^cutoff: expected a number in \(0, 500\) \[Hz\], got 500\.0$"),
        ((4, math.nan, FS), InputValueError, r"^cutoff: expected a finite number \[Hz\], got nan$"),
        ((4, "300", FS), InputTypeError, r"^cutoff: expected a real number \[Hz\], got '300'$"),
        ((4, FC, -1.0), InputValueError, r"^sample_rate: expected a number > 0 \[Hz\], got -1\.0$"),
    ],
)
def test_filter_rejects_bad_parameters(args, kind, match: str) -> None:
    with pytest.raises(kind, match=match):
        AntiAliasFilter(*args)


def test_filter_state_rejects_bad_input() -> None:
    flt = AntiAliasFilter(2, FC, FS)
    with pytest.raises(InputValueError, match=r"^n_channels: expected an integer >= 1, got 0$"):
        flt.new_state(0)
    with pytest.raises(InputShapeError, match=r"^initial: expected shape \(3,\), got shape \(2,\)$"):
        flt.new_state(3, initial=[1.0, 2.0])
    state = flt.new_state(3)
    with pytest.raises(InputShapeError, match=r"^x: expected shape \(n, 3\), got shape \(10, 2\)$"):
        state.apply(np.zeros((10, 2)))
    with pytest.raises(InputShapeError, match=r"^sos: expected shape \(n, 6\), got shape \(2, 5\)$"):
        FilterState(np.zeros((2, 5)), 1)
    with pytest.raises(InputShapeError, match=r"^x: expected shape \(n, 2\), got shape \(4,\)$"):
        NoFilter().new_state(2).apply(np.zeros(4))


def test_low_frequency_sections_keep_the_analog_delay() -> None:
    """Without prewarping the digital filter matches the analog one at low frequency:
    same DC group delay and the same response to 1e-6 at 1 Hz; the prewarped one is
    shorter by 2πf_c/(2fs tan(πf_c/fs))."""
    flt = AntiAliasFilter(8, 300.0, 1000.0)
    f = np.array([0.1, 1.0])
    _, h = signal.sosfreqz(flt.low_frequency_sos(), worN=f, fs=1000.0)
    np.testing.assert_allclose(h, flt.response(f), rtol=0, atol=1e-6)
    w = 2 * np.pi * 1e-3
    _, hd = signal.sosfreqz(flt.low_frequency_sos(), worN=[1e-3], fs=1000.0)
    assert -np.angle(hd[0]) / w == pytest.approx(flt.group_delay_at_dc(), rel=1e-6)
    _, hp = signal.sosfreqz(flt.digital_sos(), worN=[1e-3], fs=1000.0)
    ratio = 2 * np.pi * 300.0 / (2 * 1000.0 * np.tan(np.pi * 300.0 / 1000.0))
    assert -np.angle(hp[0]) / w == pytest.approx(flt.group_delay_at_dc() * ratio, rel=1e-4)
