"""Serialised FMU states (``canSerializeFMUstate``): every kind, both FMI versions.

A run is saved after some steps (get, serialise), goes on, and is compared with a fresh
instance that deserialises the bytes, sets them and takes the same steps with the same
inputs: in this process, and for every kind in another process too. The outputs must be
the same bit for bit. Bytes that are not a state of this FMU are refused with an Error.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from _state_driver import Driven
from mgrs_fmu.fmi.export.builder import (build_controller_fmu, build_estimator_fmu, build_passthrough_fmu,
                                         build_plant_fmu, build_spacecraft_fmu)

KINDS = ("plant", "estimator", "controller", "spacecraft", "passthrough")
#: steps before the state is saved and after it; the estimator's first estimates (1 s
#: blocks at 1 kHz) come in the second part
BEFORE, AFTER = {"estimator": 700}, {"estimator": 900}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    import control

    from models.controller import DiscreteController
    from models.scenario import scenario_from_dict

    root = tmp_path_factory.mktemp("states")
    scenario = scenario_from_dict({"testmass": {"l_max": 60}, "sensors": {"count": 6, "layout": "octahedral"},
                                   "simulation": {"seed": 5}})
    other = scenario.replace("simulation", seed=6)  # another build: another bundle digest
    controller = DiscreteController.from_statespace(
        control.ss(np.diag([0.5, 0.2, -0.3]), np.eye(3), np.eye(3), 0.1 * np.eye(3), 0.01))
    built = {}
    for version in (2, 3):
        out = root / f"v{version}"
        built["plant", version] = build_plant_fmu(out, scenario, fmi_version=version)
        built["estimator", version] = build_estimator_fmu(out, scenario, method="kf", fmi_version=version)
        built["controller", version] = build_controller_fmu(out, controller, fmi_version=version)
        built["spacecraft", version] = build_spacecraft_fmu(out, seed=7, fmi_version=version)
        built["passthrough", version] = build_passthrough_fmu(out, width=3, fmi_version=version)
        built["other plant", version] = build_plant_fmu(out / "other", other, fmi_version=version)
    return built


def _saved_run(path, kind):
    before, after = BEFORE.get(kind, 60), AFTER.get(kind, 60)
    run = Driven(path, "first")
    run.run(0, before)
    data = run.save()
    rest = run.run(before, after)
    run.close()
    return data, rest, before, after


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
def test_a_restored_state_goes_on_as_the_uninterrupted_run(fmus, kind, version):
    """Saved after some steps, freed, a fresh instance restores it and takes the same steps
    with the same inputs: the outputs equal the uninterrupted run's bit for bit."""
    assert read_model_description(str(fmus[kind, version])).coSimulation.canSerializeFMUstate
    data, rest, before, after = _saved_run(fmus[kind, version], kind)
    again = Driven(fmus[kind, version], "second", initialise=False)
    again.restore(data)
    replay = again.run(before, after)
    again.close()
    assert np.all(np.isfinite(rest)) and np.array_equal(replay, rest)


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_a_state_handed_to_another_process_goes_on_the_same(fmus, kind, tmp_path):
    """The bytes written to a file and restored by a new Python process (FMI 2.0): bit for bit."""
    data, rest, before, after = _saved_run(fmus[kind, 2], kind)
    (tmp_path / "state.bin").write_bytes(data)
    done = subprocess.run([sys.executable, str(Path(__file__).with_name("_state_driver.py")), str(fmus[kind, 2]),
                           str(tmp_path / "state.bin"), str(before), str(after), str(tmp_path / "out.npy")],
                          capture_output=True, text=True, timeout=300, cwd=str(Path(__file__).parent))
    assert done.returncode == 0, done.stderr[-2000:]
    assert np.array_equal(np.load(tmp_path / "out.npy"), rest)


@pytest.mark.parametrize("version", [2, 3])
def test_bytes_that_are_not_this_fmus_state_are_refused(fmus, version, capsys):
    """Another kind's state, another build's, a cut one, an altered one, plain bytes: each an
    Error with its reason in the log (fmpy's logger prints it), and the instance goes on."""
    plant_state = Driven(fmus["plant", version], "p")
    data = plant_state.save()
    plant_state.close()
    other = Driven(fmus["other plant", version], "o")
    other_data = other.save()
    estimator = Driven(fmus["estimator", version], "e")
    cases = {"another kind": (estimator, data, "a state of the MgrsPlant FMU, this FMU is the MgrsEstimator"),
             "another build": (other, data, "a state of another build"),
             "cut short": (other, other_data[: len(other_data) // 2], "cut short"),
             "altered": (other, other_data[:-1] + bytes([other_data[-1] ^ 1]), "altered"),
             "not a state": (other, b"\x00" * 64, "not a serialised state")}
    seen = []
    for name, (target, given, reason) in cases.items():
        with pytest.raises(FMICallException):
            target.fmu.deserializeFMUState(given)
        seen.append((name, reason))
    log = capsys.readouterr().out
    for name, reason in seen:
        assert reason in log, (name, reason, log[-2000:])
    assert np.all(np.isfinite(other.run(0, 5)))  # refused bytes changed nothing
    other.close()
    estimator.close()


@pytest.mark.parametrize("version", [2, 3])
def test_a_step_from_another_time_is_refused_naming_both(fmus, version, capsys):
    """currentCommunicationPoint 5.0 s while the FMU is at 0.001 s: an Error naming both (the
    Reference FMUs refuse it too); the FMU goes on from where it is, and after a restored
    state from the state's time."""
    run = Driven(fmus["plant", version], "t")
    run.run(0, 1)
    with pytest.raises(FMICallException):
        run.fmu.doStep(5.0, run.step)
    assert "doStep at t = 5.0 s refused: the FMU is at t = 0.001 s" in capsys.readouterr().out
    data = run.save()
    assert np.all(np.isfinite(run.run(1, 3)))
    run.restore(data)
    with pytest.raises(FMICallException):
        run.fmu.doStep(0.004, run.step)
    assert "the FMU is at t = 0.001 s" in capsys.readouterr().out
    run.run(1, 1)
    run.close()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
def test_out_of_process_the_numbers_and_states_are_those_in_process(fmus, kind, version, monkeypatch):
    """MGRS_FMU_OUT_OF_PROCESS=1: the instance is served by the FMU's Python in a child process
    (every FMI call over a socket). Its outputs equal the in-process run's bit for bit; a state
    serialised in process restores out of process and goes on the same, and one serialised out
    of process restores in process."""
    before, after = BEFORE.get(kind, 60), AFTER.get(kind, 60)
    here = Driven(fmus[kind, version], "here")
    first = here.run(0, before)
    data = here.save()
    rest = here.run(before, after)
    more = here.run(before + after, 5)
    here.close()
    monkeypatch.setenv("MGRS_FMU_OUT_OF_PROCESS", "1")
    child = Driven(fmus[kind, version], "child")
    assert np.array_equal(child.run(0, before), first)
    child.restore(data)
    assert np.array_equal(child.run(before, after), rest)
    saved_there = child.save()
    child.close()
    monkeypatch.delenv("MGRS_FMU_OUT_OF_PROCESS")
    back = Driven(fmus[kind, version], "back", initialise=False)
    back.restore(saved_there)
    assert np.array_equal(back.run(before + after, 5), more)
    back.close()
