"""The streaming plant (models.plant): determinism, filtering, attitude coupling."""

import math

import numpy as np
import pytest

from models.antialias import AntiAliasFilter
from models.plant import Plant
from models.readout import simplified_harmonics
from models.scenario import ScenarioError, scenario_from_dict
from models.systematics import attitude_sensitivity
from models.validation import InputShapeError, InputValueError


def _small(**sections):
    base = {"testmass": {"l_max": 120}, "simulation": {"seed": 3}}
    for k, v in sections.items():
        base.setdefault(k, {}).update(v)
    return scenario_from_dict(base)


@pytest.mark.parametrize("model,theta", [("simplified", 0.0), ("full", 0.02)])
def test_same_seed_same_samples_whatever_the_chunking(model, theta):
    sc = _small(sensors={"model": model}, spin={"polhode_angle": theta}, attitude={"jitter_asd": 1e-6})
    a = Plant(sc)
    one = a.step(3000)
    b = Plant(sc)
    parts = [b.step(n) for n in (1, 999, 7, 1993)]
    for name in ("z", "p", "attitude", "spin_phase", "time"):
        joined = np.concatenate([getattr(c, name) for c in parts])
        assert np.array_equal(joined, getattr(one, name)), name
    other = Plant(sc, seed=4).step(3000)
    assert not np.array_equal(other.z, one.z)


def test_a_reseeded_copy_draws_as_the_plant_of_its_seed_and_a_quiet_copy_has_no_noise():
    # The copies share the template's line tables; their streams are those of a plant built
    # with that seed, or with sensors.noise_asd = 0 (residual and jitter drawn the same).
    sc = _small(sensors={"model": "full"}, spin={"polhode_angle": 0.02}, attitude={"jitter_asd": 1e-6})
    template = Plant(sc)
    assert np.array_equal(template.reseeded(4).step(3000).z, Plant(sc, seed=4).step(3000).z)
    quiet, ref = template.without_noise().step(3000), Plant(sc.replace("sensors", noise_asd=0.0)).step(3000)
    assert np.array_equal(quiet.z, ref.z) and np.array_equal(quiet.p, ref.p)
    assert not np.array_equal(quiet.z, Plant(sc).step(3000).z)
    template.step(1)
    with pytest.raises(ValueError, match=r"^plant: expected an unstepped plant, got 1 samples done$"):
        template.reseeded(4)


def test_the_readout_names_its_synthesis_and_the_direct_model_has_no_line_table():
    assert Plant(_small()).readout.synthesis == "uniform"
    assert Plant(_small(sensors={"model": "full"}, spin={"polhode_angle": 0.02})).readout.synthesis == "body"
    assert Plant(_small(spin={"frequency_drift": 1e-6})).readout.synthesis == "series"
    direct = Plant(_small(sensors={"model": "direct"}, testmass={"l_max": 10}))
    assert direct.readout.synthesis == "direct" and direct.readout.series is None
    with pytest.raises(ValueError, match=r"^line_amplitudes: expected a line model \('full' or 'simplified'\), got 'direct'$"):
        direct.readout.line_amplitudes()


def test_sensor_sees_p_through_the_filter_and_noise_has_its_level():
    # No shape, no residual: z = F[p]·ŝ + noise. A constant p passes the filter with unit DC
    # gain once its transient is over; the noise has σ = ASD·√(fs/2) (67 pm at 3 pm/√Hz).
    sc = _small(testmass={"mc_offset_rms": 0.0, "shape_amplitude": 0.0}, motion={"residual_asd": 0.0})
    plant = Plant(sc)
    p = np.tile([1e-9, -2e-9, 0.5e-9], (20000, 1))
    chunk = plant.step(20000, p=p)
    noise = chunk.z[1000:] - p[1000:] @ plant.sensor_direction.T
    assert abs(noise.mean()) < 5 * 67e-12 / math.sqrt(noise.size)
    assert noise.std() == pytest.approx(3e-12 * math.sqrt(500.0), rel=0.01)  # 228000 samples: ±0.3% at 1σ


def test_spin_lines_carry_the_analog_filter_response_and_alias():
    # 10 Hz spin at 1 kHz: 100 samples per period, so a 1 s DFT at harmonic n collects the
    # line n·f and its aliases n + 100k and 100k − n (conjugated). Each line is
    # H_n · H_aa(n f) (Eq. 21 times the analog Butterworth response at the line).
    # Noise and motion off: agreement to rounding.
    sc = _small(sensors={"noise_asd": 0.0}, motion={"residual_asd": 0.0})
    plant = Plant(sc)
    z = plant.step(1000).z
    spin = plant.phases(np.arange(1000))[0]
    n_top = plant.n_harmonics
    assert n_top > 100  # lines above Nyquist are kept, so aliasing is exercised
    h = simplified_harmonics(plant.shape, plant.sensor_direction @ plant.frame.T, n_top)
    aa = AntiAliasFilter(8, 300.0, 1000.0)
    line = h * aa.response(-np.arange(n_top + 1) * 10.0)[None, :]
    for n in (1, 7, 25, 33, 45):
        measured = 2 * np.mean(-z * np.exp(1j * n * spin)[:, None], axis=0)
        expected = np.zeros(plant.n_sensors, complex)
        for m in range(1, n_top + 1):
            if (m - n) % 100 == 0:
                expected += 2 * line[:, m]
            elif (m + n) % 100 == 0:
                expected += 2 * np.conj(line[:, m])
        np.testing.assert_allclose(measured, expected, rtol=0, atol=1e-18)


def test_attitude_gradient_at_the_equator_is_eq17():
    # A sensor in the spin equator (ξ = π/2): tilting the housing about the axis normal to
    # the sensor and the spin axis changes ξ one for one, so the spin-averaged (n = 0)
    # gradient is dz/dξ of Eq. 17 for this shape (sign included: z = −H_0).
    dirs = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    sc = _small(sensors={"layout": "custom", "sensor_direction": dirs, "noise_asd": 0.0},
                spin={"axis": [0.0, 0.0, 1.0]}, motion={"residual_asd": 0.0}, antialias={"enabled": False},
                testmass={"l_max": 200})
    plant = Plant(sc, attitude_input=True)
    coeff = plant.readout.series.coefficients  # (Q, K, N+1, 1); q = 1..3 about housing x, y, z
    # Sensor 0 at +x: a rotation by +α about housing y moves it towards −z, i.e. ξ grows by α.
    dz_dxi = -coeff[2, 0, 0, 0].real
    assert dz_dxi == pytest.approx(attitude_sensitivity(plant.shape), rel=1e-6)


def test_invalid_combinations_are_reported():
    with pytest.raises(ScenarioError, match=r"^spin\.polhode_damping_rate: expected 0 with sensors\.model = 'simplified' "
                       r"\(a damped polhode needs model 'full' or 'direct'\), got 0\.001$"):
        Plant(_small(sensors={"model": "simplified"}, spin={"polhode_damping_rate": 1e-3}))
    with pytest.raises(ScenarioError, match=r"^spin\.frequency_drift: expected 0 with a damped polhode "
                       r"\(torque-free motion\), got 1e-06$"):
        Plant(_small(sensors={"model": "full"}, spin={"polhode_angle": 0.01, "polhode_damping_rate": 1e-3,
                                                      "frequency_drift": 1e-6}))
    plant = Plant(_small())
    with pytest.raises(InputShapeError, match=r"^p: expected shape \(5, 3\), got shape \(4, 3\)$"):
        plant.step(5, p=np.zeros((4, 3)))
    with pytest.raises(InputValueError, match=r"^attitude: expected zeros unless Plant\(\.\.\., attitude_input=True\)"):
        plant.step(5, attitude=np.ones((5, 3)) * 1e-6)


def test_direct_model_equals_full_model_for_a_symmetric_body():
    # Two independent paths for the same physics: direct evaluation of Eq. 5 along the
    # analytic attitude (SymmetricMotion) and the Wigner-d series of Eq. 11-12.
    # Unfiltered, noise-free; l_max = 30, θ_p = 0.2 rad: rounding only (~1e-20 m).
    common = {"testmass": {"l_max": 30}, "spin": {"polhode_angle": 0.2, "initial_phase": 0.3, "polhode_phase": 0.7},
              "antialias": {"enabled": False}, "motion": {"residual_asd": 0.0}}
    full = _small(sensors={"model": "full", "noise_asd": 0.0, "line_tolerance": 1e-22}, **common)
    direct = _small(sensors={"model": "direct", "noise_asd": 0.0}, **common)
    a, b = Plant(full).step(500), Plant(direct).step(500)
    assert np.abs(a.z - b.z).max() < 1e-18
    assert np.abs(np.angle(np.exp(1j * (a.spin_phase - b.spin_phase)))).max() < 1e-12


def test_asymmetric_and_damped_bodies_stream():
    # k3 > 0: the attitude is integrated chunk by chunk (Gauss-Legendre); chunked and
    # one-shot runs agree to the integrator's rounding (not bit for bit: the step is
    # re-derived per chunk). Damped polhode: θ_p decays at constant L, so the spin
    # frequency −(ω_p+Ω_p)/2π = (L/2πI1)(1 − (I3−I1)/I3 cos θ_p) falls towards L/(2π I3).
    asym = _small(testmass={"l_max": 20, "k3": 1e-3}, spin={"polhode_angle": 0.2},
                  sensors={"model": "direct", "noise_asd": 0.0}, antialias={"enabled": False},
                  motion={"residual_asd": 0.0})
    one = Plant(asym).step(600).z
    p = Plant(asym)
    parts = np.concatenate([p.step(250).z, p.step(350).z])
    assert np.abs(parts - one).max() < 1e-19
    damped = _small(testmass={"l_max": 20}, spin={"polhode_angle": 0.3, "polhode_damping_rate": 0.5},
                    sensors={"model": "direct"}, antialias={"enabled": False})
    plant = Plant(damped)
    chunk = plant.step(3000)
    assert np.all(np.diff(chunk.spin_frequency) < 0)
    limit = plant.motion.symmetric_motion.angular_momentum / (2 * np.pi * plant.moments[2])
    assert chunk.spin_frequency[-1] > limit
    assert chunk.spin_frequency[-1] - limit < 0.1 * (chunk.spin_frequency[0] - limit)


def test_user_motion_callable():
    sc = _small(motion={"residual_asd": 0.0})
    a = Plant(sc).step(100, p=lambda t: np.stack([t * 1e-9, 0 * t, 0 * t], axis=1))
    assert np.allclose(a.p[:, 0], np.arange(100) / 1000.0 * 1e-9)


def test_full_model_is_bit_identical_across_processes():
    # The full model's non-uniform FFT must not depend on process state (FFTW planning by
    # timing did): two fresh processes with different memory layouts give the same bytes.
    import hashlib
    import subprocess
    import sys

    code = (
        "import sys, hashlib, numpy as np\n"
        "junk = [np.empty(int(sys.argv[1])) for _ in range(3)]\n"
        "from models.scenario import scenario_from_dict\n"
        "from models.plant import Plant\n"
        "sc = scenario_from_dict({'sensors': {'model': 'full'}, 'spin': {'polhode_angle': 0.01},"
        " 'testmass': {'l_max': 120}, 'attitude': {'jitter_asd': 1e-6}})\n"
        "print(hashlib.sha1(Plant(sc).step(3000).z.tobytes()).hexdigest())\n"
    )
    hashes = {subprocess.run([sys.executable, "-c", code, str(n)], capture_output=True, text=True,
                             check=True).stdout.strip() for n in (1, 4099, 77777)}
    assert len(hashes) == 1, hashes
    assert hashlib.sha1(b"").hexdigest() not in hashes


def test_mc_motion_lags_by_the_stated_delay() -> None:
    """A slow p seen through the readout is p(t − antialias_group_delay)."""
    from models.scenario import scenario_from_dict

    sc = scenario_from_dict({"testmass": {"l_max": 20, "mc_offset_rms": 0.0, "shape_amplitude": 0.0},
                             "sensors": {"layout": "octahedral", "count": 6, "noise_asd": 1e-19}})
    plant = Plant(sc)
    f0 = 0.5

    def motion(t):
        return 1e-9 * np.stack([np.sin(2 * np.pi * f0 * t), np.zeros_like(t), np.zeros_like(t)], axis=1)

    ch = plant.step(4000, p=motion)
    delay = plant.metadata["antialias_group_delay"]
    expected = motion(ch.time - delay) @ plant.sensor_direction.T
    np.testing.assert_allclose(ch.z[2000:], expected[2000:], rtol=0, atol=1e-15)
    # A 0.86 ms shorter delay (the prewarped filter's) would be off by ~3e-12 m.
    wrong = motion(ch.time - 0.685 * delay) @ plant.sensor_direction.T
    assert np.max(np.abs(ch.z[2000:] - wrong[2000:])) > 1e-12


@pytest.mark.parametrize("model, zero_attitude", [("simplified", False), ("simplified", True), ("full", False)])
@pytest.mark.parametrize("layout, count", [("octahedral", 6), ("icosahedral", 12), ("even", 18)])
def test_sample_stepper_equals_step(model, zero_attitude, layout, count) -> None:
    """One sample at a time with the parts ahead computed in blocks: the same bits, for any
    number of sensors (p·ŝ is not a BLAS product, whose rounding can depend on the rows)."""
    from models.scenario import scenario_from_dict

    sc = scenario_from_dict({"testmass": {"l_max": 40}, "sensors": {"layout": layout, "count": count, "model": model},
                             "spin": {"axis": [1.0, 2.0, 2.0], "polhode_angle": 0.0}})
    rng = np.random.default_rng(3)
    p = 1e-9 * rng.normal(size=(250, 3))
    att = np.zeros((250, 3)) if zero_attitude else 1e-6 * rng.normal(size=(250, 3))
    ref = Plant(sc, attitude_input=True).step(250, p=p, attitude=att)
    stepper = Plant(sc, attitude_input=True).sample_stepper(block=64)
    out = [stepper.step(p[i], att[i]) for i in range(250)]
    np.testing.assert_array_equal(np.array([o[0] for o in out]), ref.z)
    np.testing.assert_array_equal(np.array([o[1] for o in out]), ref.spin_phase)
    np.testing.assert_array_equal(np.array([o[2] for o in out]), ref.spin_frequency)


def test_plants_that_differ_only_in_their_noise_share_the_shape():
    """Two plants whose scenarios differ in the noise seed and level hold one TestMassShape
    (its A_lm is read-only), so many instances of a Monte Carlo cost one shape; another shape
    seed gives another shape, and a deep copy (an FMU state) shares it too."""
    import copy

    from models.scenario import scenario_from_dict

    base = {"testmass": {"l_max": 80}, "sensors": {"count": 6, "layout": "octahedral"}}
    a = Plant(scenario_from_dict({**base, "simulation": {"seed": 1}}))
    b = Plant(scenario_from_dict({**base, "simulation": {"seed": 2},
                                  "sensors": {"count": 6, "layout": "octahedral", "noise_asd": 5e-12}}))
    c = Plant(scenario_from_dict({**base, "testmass": {"l_max": 80, "shape_seed": 99}}))
    assert a.shape is b.shape and a.shape is not c.shape
    assert not a.shape.alm.flags.writeable
    assert copy.deepcopy(a).shape is a.shape
    assert not np.array_equal(a.step(50).z, b.step(50).z)  # the noise is their own
