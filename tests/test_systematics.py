"""Sec. V.B systematics (models.systematics)."""

import math

import numpy as np
import pytest

from models.scenario import Scenario, scenario_from_dict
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


def _tilt_plant(**sections):
    """The paper's 12 sensors, a shape to l = 30 (every spin harmonic below Nyquist, so no line
    aliases), no noise, no drag-free motion, attitude taken as an input."""
    from models.plant import Plant

    config = {"testmass": {"l_max": 30, "shape_seed": 4}, "sensors": {"noise_asd": 0.0},
              "motion": {"residual_asd": 0.0}, "simulation": {"duration": 10.0}}
    for name, values in sections.items():
        config[name] = {**config.get(name, {}), **values}
    return Plant(scenario_from_dict(config), attitude_input=True)


def _bound_of(plant):
    from models.systematics import scenario_tilt_bound

    return scenario_tilt_bound(plant.scenario.replace("sensors", noise_asd=3e-12))


@pytest.mark.parametrize("axis", [(0.0, 0.0, 1.0), (0.3, -0.2, 0.93)])
def test_tilt_information_is_that_of_the_plants_own_output(axis):
    """The information of :func:`tilt_bound` is Σ_k mean_t X_a X_b of the harmonic part X_a of the
    plant's output per radian of housing rotation about axis a, found by running the plant
    with a small static rotation and without (the n = 0 part removed by the mean over whole
    spin periods). The output is linear in the rotation, so they agree to the round-off of
    that difference (1e-16 of z over 1e-6 rad: ~1e-10 relative; 1e-7 asked)."""
    plant = _tilt_plant(spin={"axis": list(axis), "frequency": 10.0})
    m = 10_000  # 100 whole spin periods at 10 Hz, 1 kHz
    base = plant.step(m).z
    eps = 1e-6
    columns = []
    for a in range(3):
        other = _tilt_plant(spin={"axis": list(axis), "frequency": 10.0})
        rotation = np.zeros((m, 3))
        rotation[:, a] = eps
        x = (other.step(m, attitude=rotation).z - base) / eps
        columns.append(x - x.mean(axis=0))
    numeric = np.array([[np.sum(ca * cb) / m for cb in columns] for ca in columns])
    bound = _bound_of(plant)
    np.testing.assert_allclose(bound.information, numeric, rtol=1e-7, atol=1e-7 * np.abs(numeric).max())
    assert np.allclose(bound.axes @ bound.spin_axis, 0.0, atol=1e-15)
    assert np.all(np.isfinite(bound.asd)) and bound.asd[0] <= bound.asd[1]


def test_the_tilt_bound_drops_the_rotation_about_the_spin_axis():
    """The rotation about the spin axis (a change of spin phase) is a nuisance: adding to a tilt
    axis's gradient any multiple of the spin-axis gradient, or scaling that gradient, leaves
    the bound as it is (Schur complement; 1e-12 relative for round-off), while another tilt
    gradient changes it."""
    from models.systematics import tilt_bound

    rng = np.random.default_rng(2)
    g = rng.normal(size=(3, 12, 8, 1)) + 1j * rng.normal(size=(3, 12, 8, 1))
    f = np.arange(8.0)[:, None] * 10.0
    axis = np.array([0.0, 0.0, 1.0])
    one = tilt_bound(g, f, axis, 3e-12, 1000.0)
    mixed, scaled, other = g.copy(), g.copy(), g.copy()
    mixed[0] += 0.7 * g[2]
    scaled[2] *= 5.0
    other[0] = rng.normal(size=g[0].shape)
    for same in (tilt_bound(mixed, f, axis, 3e-12, 1000.0), tilt_bound(scaled, f, axis, 3e-12, 1000.0)):
        np.testing.assert_allclose(same.asd, one.asd, rtol=1e-12)
    assert not np.allclose(tilt_bound(other, f, axis, 3e-12, 1000.0).asd, one.asd, rtol=1e-3, atol=0.0)


def test_the_report_gives_the_tilt_bound_of_the_scenario_inside_the_jitter_bound():
    """``mgrs systematics`` lists the tilt bound of both axes, in the order best, worst, and on
    the default (paper-like) scenario it is far inside the jitter that the zonal systematic
    allows (the harmonics read the tilt better than the MC requirement needs it held)."""
    from models.systematics import scenario_tilt_bound, systematics_report

    scenario = scenario_from_dict({"testmass": {"l_max": 60}})
    report = systematics_report(scenario)
    best, worst = report["tilt_bound_best_axis"]["value"], report["tilt_bound_worst_axis"]["value"]
    assert [best, worst] == scenario_tilt_bound(scenario).asd.tolist()
    assert 0 < best <= worst < report["attitude_jitter_bound_rss"]["value"] / 10
