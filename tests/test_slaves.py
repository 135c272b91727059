"""The FMU slaves as plain Python objects (mgrs_fmu/fmi/export/slaves), and the FMI rules
around them (runtime.Instance), without building an FMU."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mgrs_fmu.fmi.export.description import model_description
from mgrs_fmu.fmi.export.runtime import DISCARD, ERROR, LOG_PENDING, OK, WARNING, Instance
from mgrs_fmu.fmi.export.slave import StepRefused
from mgrs_fmu.fmi.export.slaves.controller_slave import ControllerSlave
from mgrs_fmu.fmi.export.slaves.estimator_slave import EstimatorSlave
from mgrs_fmu.fmi.export.slaves.plant_slave import PlantSlave
from mgrs_fmu.fmi.export.slaves.spacecraft_slave import SpacecraftSlave
from models.plant import Plant
from models.scenario import scenario_from_dict
from models.scenario_toml import scenario_to_toml

SCENARIO = scenario_from_dict({"sensors": {"count": 6, "layout": "octahedral"}, "simulation": {"seed": 4}})


def _plant_slave(tmp_path):
    (tmp_path / "scenario.toml").write_text(scenario_to_toml(SCENARIO))
    start = {"spin_frequency": SCENARIO.spin.frequency, "shape_seed": SCENARIO.testmass.shape_seed,
             "noise_asd": SCENARIO.sensors.noise_asd, "seed": SCENARIO.simulation.seed,
             "sample_rate": SCENARIO.sensors.sample_rate}
    return PlantSlave({"start": start, "n_sensors": 6}, tmp_path)


def _estimator_slave(method="kf", block=1.0):
    plant = Plant(SCENARIO)
    start = {"method": method, "sample_rate": 1000.0, "output_rate": 10.0,
             "delay": plant.readout_delay, "block_duration": block,
             "attenuation": 100.0, "dropouts": ""}
    return EstimatorSlave({"start": start, "directions": plant.sensor_direction.tolist()}, ".")


def test_the_plant_slave_is_the_library_plant(tmp_path):
    slave = _plant_slave(tmp_path)
    slave.initialise()
    rng = np.random.default_rng(3)
    p, att = 1e-9 * rng.normal(size=(50, 3)), 1e-7 * rng.normal(size=(50, 3))
    z = [list(slave.z)]
    for i in range(1, 50):
        slave.p[:], slave.attitude[:] = p[i].tolist(), att[i].tolist()
        slave.step((i - 1) * 1e-3, 1e-3)
        z.append(list(slave.z))
    # sample 0 from the initial inputs (0), sample i from the inputs held over step i
    p[0], att[0] = 0.0, 0.0
    lib = Plant(SCENARIO, attitude_input=True).step(50, p=p, attitude=att)
    assert np.array_equal(np.array(z), lib.z)
    with pytest.raises(StepRefused, match=r"communication step 0\.002 s refused"):
        slave.step(0.05, 2e-3)


def test_the_model_description_comes_from_the_declaration(tmp_path):
    slave = _plant_slave(tmp_path)
    xml2 = model_description(slave, fmi_version=2, model_name="MgrsPlant", token="{t}", version="0")
    xml3 = model_description(slave, fmi_version=3, model_name="MgrsPlant", token="{t}", version="0")
    # value references in declaration order from 1: five parameters, p, attitude, then z[1..6]
    assert b'name="z[6]" valueReference="17"' in xml2 and b'<Float64 name="z[6]" valueReference="17"' in xml3
    assert f'start="{SCENARIO.sensors.noise_asd!r}"'.encode() in xml2  # exact: repr of the float
    assert b'causality="independent"' in xml3 and b'causality="independent"' not in xml2


def test_a_kf_estimator_with_blocks_longer_than_the_default_acquisition_runs():
    """The estimator FMU and mgrs estimate share one factory: a 5 s Kalman block raises the
    acquisition to 5 s in both (KalmanConfig refuses an acquisition shorter than a block;
    the estimator FMU's own factory used to fail there)."""
    slave = _estimator_slave("kf", block=5.0)
    slave.initialise()
    z = Plant(SCENARIO).step(12000).z
    for i in range(12000):
        slave.z[:] = z[i].tolist()
        slave.step(i * 1e-3, 1e-3)
    assert slave.estimates > 0 and math.isfinite(slave.spin_frequency)
    assert abs(slave.spin_frequency - SCENARIO.spin.frequency) < 1e-3 * SCENARIO.spin.frequency


def test_the_instance_rules(tmp_path):
    """Modes, statuses and messages of runtime.Instance around a slave."""
    inst = Instance("plant", 2, logging_on=False)
    inst.open(_plant_slave(tmp_path))
    vr = {v.name: v.value_reference for v in inst.slave.variables}
    # a step before initialisation: Error with the reason
    assert inst.do_step(0.0, 1e-3) == ERROR | LOG_PENDING
    assert "not initialised" in inst.take_log()[0][2]
    assert inst.setup_experiment(0.0, 0.01) == OK
    assert inst.enter_initialization() == OK
    assert inst.set_real([vr["noise_asd"]], [2e-12]) == OK
    assert inst.exit_initialization() == OK
    # a fixed parameter after initialisation: refused, the value kept
    assert inst.set_real([vr["noise_asd"]], [1e-12]) == ERROR | LOG_PENDING
    assert "noise_asd: a fixed parameter is set before exitInitializationMode" in inst.take_log()[0][2]
    assert inst.get_real([vr["noise_asd"]]) == [2e-12]
    # wrong type and unknown references
    assert inst.get_integer([vr["noise_asd"]]) == ERROR | LOG_PENDING
    assert inst.get_real([9999]) == ERROR | LOG_PENDING
    assert "no variable has value reference 9999" in inst.take_log()[-1][2]
    # a non-finite input: Warning, not taken; the next step Discard; then on
    before = inst.get_real([vr["p.x"]])
    assert inst.set_real([vr["p.x"]], [math.inf]) == WARNING | LOG_PENDING
    assert inst.get_real([vr["p.x"]]) == before
    assert inst.do_step(0.0, 1e-3) & 0xFF == DISCARD
    inst.take_log()  # (the library drains the messages after each call)
    assert inst.do_step(0.0, 1e-3) == OK
    # state: saved, stepped, restored, the same step gives the same samples
    state = inst.get_state()
    assert inst.do_step(1e-3, 1e-3) == OK
    after = inst.get_real([vr["z[1]"]])
    assert inst.set_state(state) == OK
    assert inst.do_step(1e-3, 1e-3) == OK and inst.get_real([vr["z[1]"]]) == after
    # a sliver at the stop time: nothing; the same sliver earlier: refused
    assert inst.do_step(0.002, 5e-10) & 0xFF == ERROR
    inst.take_log()
    inst.stop_time = 0.002 + 5e-10
    z = inst.get_real([vr["z[1]"]])
    assert inst.do_step(0.002, 5e-10) == OK and inst.get_real([vr["z[1]"]]) == z
    # reset: back to instantiation, parameters at their start values
    assert inst.reset() == OK and inst.mode == "instantiated"
    assert inst.get_real([vr["noise_asd"]]) == [SCENARIO.sensors.noise_asd]


def test_a_parameter_out_of_range_fails_initialisation_with_its_name(tmp_path):
    inst = Instance("plant", 3, logging_on=False)
    inst.open(_plant_slave(tmp_path))
    vr = {v.name: v.value_reference for v in inst.slave.variables}
    inst.enter_initialization()
    inst.set_real([vr["sample_rate"]], [-5.0])
    assert inst.exit_initialization() == ERROR | LOG_PENDING
    status, category, text = inst.take_log()[0]
    assert (status, category) == (ERROR, "logStatusError")
    assert "initialisation failed: sensors.sample_rate" in text and "got -5.0" in text
    assert inst.do_step(0.0, 1e-3) == ERROR | LOG_PENDING  # every later step, with that reason
    assert "refused: initialisation failed" in inst.take_log()[0][2]


def test_the_controller_and_spacecraft_slaves_are_the_library_objects(tmp_path):
    import control

    from models.controller import DiscreteController, HeldController
    from models.spacecraft import SpacecraftParameters, SpacecraftStepper

    ctrl = DiscreteController.from_statespace(control.ss(np.diag([0.5, 0.2, -0.3]), np.eye(3), np.eye(3),
                                                         0.1 * np.eye(3), 0.1))
    (tmp_path / "controller.json").write_text(ctrl.to_json())
    names = [[f"p_hat.{a}", "m"] for a in "xyz"], [[f"thrust.{a}", "N"] for a in "xyz"]
    slave = ControllerSlave({"inputs": names[0], "outputs": names[1], "period": 0.1, "hold": True}, tmp_path)
    slave.initialise()
    held = HeldController(DiscreteController.load(tmp_path / "controller.json"), hold_without_new_input=True)
    rng = np.random.default_rng(5)
    for i in range(40):
        slave.u[:] = rng.normal(size=3).tolist()
        slave.input_count = i // 3  # a new estimate every third sub-step
        slave.step(i * 0.02, 0.02)
        assert slave.y == held.substep(np.array(slave.u), i // 3, ratio=5).tolist()
    with pytest.raises(StepRefused, match="must divide it"):
        slave.step(0.8, 0.03)

    prm = SpacecraftParameters()
    from dataclasses import asdict

    start = {**asdict(prm), "srp_direction": list(prm.srp_direction), "seed": 3, "sample_rate": 1000.0}
    sc = SpacecraftSlave({"start": start}, ".")
    sc.initialise()
    ref = SpacecraftStepper(prm, 1000.0, seed=3)
    assert sc.attitude == ref.attitude.tolist()
    for i in range(30):
        sc.thrust[:] = (1e-5 * rng.normal(size=3)).tolist()
        sc.step(i * 1e-3, 1e-3)
        ref.step(np.array(sc.thrust))
        assert sc.p == ref.p.tolist() and sc.attitude == ref.attitude.tolist()
