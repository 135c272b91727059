"""Sec. V.B systematics (models.systematics)."""

import math

import numpy as np
import pytest

from models.scenario import Scenario
from models.systematics import (
    angular_rate_limit,
    annual_attitude_rate,
    attitude_coupling,
    attitude_jitter_bound,
    attitude_mc_asd,
    attitude_mc_transfer,
    attitude_sensitivity,
    attitude_sensitivity_rss,
    harmonic_angular_size,
    legendre_at_zero,
    slope_from_surface,
    systematics_report,
)
from models.testmass import rough_shape
from scipy.special import eval_legendre


def test_paper_figures_reproduced():
    # Eq. 18: ~300 nm/rad for the rough model to l = 1000; the paper's own precision is a
    # factor 2 (an order-of-magnitude RSS). From it the 30 µrad/√Hz bound (same factor),
    # and the 6 mrad / 0.6 µrad/s rate limit (2π/1000 and 2π/1000 × 0.1 mHz, paper rounds).
    rss = attitude_sensitivity_rss()
    assert 150e-9 <= rss <= 600e-9  # the paper's ~300 nm/rad within its factor 2
    bound = attitude_jitter_bound(rss)
    assert 15e-6 <= bound <= 60e-6  # its 30 µrad/√Hz within the same factor
    # The model's own value, pinned: a deterministic sum of 1000 squares (numpy's pairwise
    # sum, no BLAS), whose round-off is ~√1000·eps ≈ 1e-14 relative; 1e-12 allows for other
    # CPUs' libm in the powers l^(−1) and the square root.
    assert rss == pytest.approx(2.5938169045610535e-07, rel=1e-12)
    assert bound == pytest.approx(3.85532224052348e-05, rel=1e-12)
    assert harmonic_angular_size(1000) == pytest.approx(6e-3, rel=0.05)
    assert angular_rate_limit(1000) == pytest.approx(0.6e-6, rel=0.05)
    assert annual_attitude_rate() == pytest.approx(0.2e-6, rel=0.05)
    assert annual_attitude_rate() < angular_rate_limit(1000)


def test_eq17_equals_the_slope_of_the_spin_averaged_surface():
    # Eq. 17 (P_l'(0) = l P_{l−1}(0)) against a central difference of Eq. 15's z(ξ):
    # step 1e-6 rad gives truncation ~ l² 1e-12 ≈ 1e-8 relative at l = 300.
    shape = rough_shape(radius=0.0375, l_max=300, rng=np.random.default_rng(2))
    assert slope_from_surface(shape) == pytest.approx(attitude_sensitivity(shape), rel=1e-6)


def test_legendre_at_zero():
    l = np.arange(40)
    np.testing.assert_allclose(legendre_at_zero(39), eval_legendre(l, 0.0), atol=1e-15)


def test_report_has_units_and_descriptions():
    report = systematics_report(Scenario().replace("testmass", l_max=200))
    for name, item in report.items():
        assert set(item) == {"value", "unit", "description"}
        assert math.isfinite(item["value"])
    assert report["angular_rate_limit"]["value"] == pytest.approx(2 * math.pi / 200 * 1e-4)


def test_attitude_coupling_is_the_plants_spin_averaged_gradient():
    # Eq. 16 for a whole layout, with the axis tilted off the housing z: the closed form
    # (Legendre derivatives, d cos ξ = (e_j × ŝ)·ê) against the plant's n = 0 gradient
    # terms, which come from central differences of Eq. 21 at rotated directions.
    from models.plant import Plant
    from models.scenario import scenario_from_dict

    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    sc = scenario_from_dict({"testmass": {"l_max": 60}, "spin": {"axis": axis.tolist()},
                             "sensors": {"layout": "icosahedral", "count": 12}, "antialias": {"enabled": False}})
    plant = Plant(sc, attitude_input=True)
    coeff = plant.readout.series.coefficients  # (1 + 3, K, N+1, 1): z = −Σ lines
    from_plant = -coeff[1:, :, 0, 0].real.T  # (K, 3)
    closed = attitude_coupling(plant.shape, plant.sensor_direction, axis)
    np.testing.assert_allclose(closed, from_plant, rtol=1e-6, atol=1e-6 * np.abs(closed).max())
    # rotation about the spin axis itself changes no ξ
    np.testing.assert_allclose(closed @ axis, 0.0, atol=1e-9 * np.abs(closed).max())
    transfer = attitude_mc_transfer(plant.shape, plant.sensor_direction, axis)
    assert transfer.shape == (3, 3)
    asd = attitude_mc_asd(transfer, 30e-6)
    np.testing.assert_allclose(asd, 30e-6 * np.sqrt(np.sum(transfer**2, axis=1)))
