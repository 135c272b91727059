"""Tests of the ``mgrs`` command line (mgrs_fmu.cli).

Most tests run the command line over stand-ins for the model modules, built on their
contract (``load_scenario``/``scenario_from_dict``/``Scenario.to_dict``, ``Plant.step``,
``systematics_report``, ``bench_plant``): they test the shell, not the physics.  The tests
at the end run the real modules.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys
import time
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest

from mgrs_fmu import cli
from mgrs_fmu.io import read_sensor_data
from mgrs_fmu.progress import progress_enabled

DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
MGRS = [sys.executable, "-m", "mgrs_fmu.cli"]


# ----------------------------------------------------------------------------- stand-ins
class FakeScenarioError(ValueError):
    pass


@dataclasses.dataclass(frozen=True)
class _Simulation:
    duration: float = 0.35
    seed: int = 1
    chunk_duration: float = 0.1

    def __post_init__(self):
        if not self.duration > 0:
            raise FakeScenarioError(f"simulation.duration must be > 0 s, got {self.duration}")


@dataclasses.dataclass(frozen=True)
class _Sensors:
    sample_rate: float = 1000.0


@dataclasses.dataclass(frozen=True)
class _Scenario:
    simulation: _Simulation
    sensors: _Sensors

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def replace(self, section: str, **values) -> _Scenario:
        return dataclasses.replace(
            self, **{section: dataclasses.replace(getattr(self, section), **values)}
        )


def _scenario_to_toml(scenario: _Scenario) -> str:
    return "\n".join(
        f"[{section}]\n" + "".join(f"{key} = {value!r}\n" for key, value in values.items())
        for section, values in scenario.to_dict().items()
    )


class _Models:
    """The stand-in modules, and what the command line did with them."""

    def __init__(self) -> None:
        self.interrupt_at_step: int | None = None
        self.steps: list[int] = []
        self.loaded: list[Path | None] = []

    def scenario_from_dict(self, d: dict) -> _Scenario:
        self.loaded.append(None)
        return _Scenario(_Simulation(**d.get("simulation", {})), _Sensors(**d.get("sensors", {})))

    def load_scenario(self, path) -> _Scenario:
        with open(path, "rb") as f:
            d = tomllib.load(f)
        scenario = self.scenario_from_dict(d)
        self.loaded[-1] = Path(path)
        return scenario

    def plant(self, scenario: _Scenario, *, seed: int | None = None):
        models = self

        class Plant:
            sample_rate = scenario.sensors.sample_rate
            n_sensors = DIRS.shape[0]
            sensor_directions = DIRS
            metadata = {"model": "stand-in", "sample_rate": scenario.sensors.sample_rate}

            def __init__(self) -> None:
                self._rng = np.random.default_rng(scenario.simulation.seed if seed is None else seed)
                self._i = 0

            def step(self, n: int) -> types.SimpleNamespace:
                models.steps.append(n)
                if len(models.steps) == models.interrupt_at_step:
                    raise KeyboardInterrupt
                t = (self._i + np.arange(n)) / self.sample_rate
                self._i += n
                return types.SimpleNamespace(
                    time=t,
                    z=self._rng.normal(scale=1e-9, size=(n, self.n_sensors)),
                    p=np.zeros((n, 3)),
                    spin_frequency=np.full(n, 10.0),
                    spin_phase=(2 * np.pi * 10.0 * t) % (2 * np.pi),
                )

        return Plant()

    @staticmethod
    def systematics_report(scenario: _Scenario) -> dict:
        return {
            "mc_bias": {"value": 1.234e-12, "unit": "m", "description": "mass-centre bias"},
            "spin_rate_error": {"value": 2e-9, "unit": "1", "description": "relative"},
        }


@pytest.fixture
def models(monkeypatch) -> _Models:
    """Put the stand-ins in place of models.scenario, models.plant, models.systematics and
    mgrs_fmu.bench for this test."""
    fake = _Models()
    modules = {
        "models.scenario": {"load_scenario": fake.load_scenario,
                            "scenario_from_dict": fake.scenario_from_dict,
                            "scenario_to_toml": _scenario_to_toml,
                            "ScenarioError": FakeScenarioError},
        "models.plant": {"Plant": fake.plant},
        "models.systematics": {"systematics_report": fake.systematics_report},
        "mgrs_fmu.bench": {"bench_plant": lambda: {"samples_per_second": np.float64(2.5e6)}},
    }
    for name, content in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(content)
        monkeypatch.setitem(sys.modules, name, module)
    return fake


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    path = tmp_path / "run.toml"
    path.write_text("[simulation]\nduration = 0.35\nseed = 4\nchunk_duration = 0.1\n")
    return path


def _error_line(stderr: str) -> str:
    """The single line a user error prints; fail on anything more."""
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("mgrs: error: ")
    return lines[0]


# ----------------------------------------------------------------------------- simulate
def test_simulate_writes_the_file_in_chunks(models, scenario_file, tmp_path, capsys):
    out = tmp_path / "data.h5"
    assert cli.main(["simulate", str(scenario_file), "-o", str(out), "--json"]) == 0
    # 0.35 s at 1 kHz in chunks of 0.1 s: three full chunks and the rest
    assert models.steps == [100, 100, 100, 50]
    stdout, stderr = capsys.readouterr()
    assert stderr == ""  # no progress bar off a terminal
    summary = json.loads(stdout)
    assert summary["samples"] == 350 and summary["sensors"] == 6 and summary["seed"] == 4
    assert summary["duration"] == pytest.approx(0.35) and summary["output"] == str(out)
    assert summary["real_time_factor"] == pytest.approx(0.35 / summary["wall_time"])

    data = read_sensor_data(out)
    assert data.n_samples == 350 and data.sample_rate == 1000.0
    assert set(data.truth) == {"p", "spin_frequency", "spin_phase"}
    assert data.attrs["seed"] == 4 and data.attrs["model"] == "stand-in"
    assert data.attrs["software"].startswith("mgrs-fmu ")
    assert tomllib.loads(data.attrs["scenario"])["simulation"]["duration"] == 0.35
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "run.toml"]  # no temporary file left


def test_duration_and_seed_override_the_scenario(models, scenario_file, tmp_path, capsys):
    out = tmp_path / "data.h5"
    args = ["simulate", str(scenario_file), "-o", str(out), "--duration", "0.2", "--seed", "9"]
    assert cli.main(args) == 0
    data = read_sensor_data(out)
    assert data.n_samples == 200 and data.attrs["seed"] == 9
    stored = tomllib.loads(data.attrs["scenario"])["simulation"]
    assert stored["duration"] == 0.2 and stored["seed"] == 9  # the file reproduces itself
    stdout = capsys.readouterr().out
    assert f"wrote {out}" in stdout and "200 x 6 sensors at 1000 Hz" in stdout
    assert "seed 9" in stdout and "real time" in stdout


def test_same_seed_same_data(models, scenario_file, tmp_path):
    for name in ("a.h5", "b.h5"):
        assert cli.main(["-q", "simulate", str(scenario_file), "-o", str(tmp_path / name)]) == 0
    a, b = read_sensor_data(tmp_path / "a.h5"), read_sensor_data(tmp_path / "b.h5")
    assert a.z.tobytes() == b.z.tobytes()


def test_interrupt_exits_130_and_leaves_previous_output(models, scenario_file, tmp_path, capsys):
    out = tmp_path / "data.h5"
    out.write_bytes(b"previous run")
    models.interrupt_at_step = 3
    assert cli.main(["simulate", str(scenario_file), "-o", str(out)]) == 130
    assert capsys.readouterr().err == "mgrs: interrupted\n"
    assert out.read_bytes() == b"previous run"
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "run.toml"]


def test_scenario_error_is_one_line(models, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\nduration = -1.0\n")
    assert cli.main(["simulate", str(bad), "-o", str(tmp_path / "d.h5")]) == 2
    line = _error_line(capsys.readouterr().err)
    assert line == "mgrs: error: simulation.duration must be > 0 s, got -1.0"
    assert not (tmp_path / "d.h5").exists()


def test_toml_syntax_error_is_one_line(models, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation\n")
    assert cli.main(["simulate", str(bad), "-o", str(tmp_path / "d.h5")]) == 2
    assert "Expected ']'" in _error_line(capsys.readouterr().err)


def test_missing_scenario_is_one_line(models, tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    assert cli.main(["simulate", str(missing), "-o", str(tmp_path / "d.h5")]) == 2
    assert _error_line(capsys.readouterr().err) == (
        f"mgrs: error: {missing}: No such file or directory"
    )


def test_duration_shorter_than_a_sample_is_one_line(models, scenario_file, tmp_path, capsys):
    argv = ["simulate", str(scenario_file), "-o", str(tmp_path / "d.h5"), "--duration", "1e-4"]
    assert cli.main(argv) == 2
    assert _error_line(capsys.readouterr().err) == (
        "mgrs: error: simulation.duration: expected at least one sample period "
        "1/sample_rate = 0.001 s, got 0.0001 s"
    )
    assert models.steps == [] and not (tmp_path / "d.h5").exists()


def test_missing_output_directory_is_one_line(models, scenario_file, tmp_path, capsys):
    out = tmp_path / "nowhere" / "d.h5"
    assert cli.main(["simulate", str(scenario_file), "-o", str(out)]) == 2
    assert "output directory" in _error_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        ([], "the following arguments are required: COMMAND"),
        (["simulate"], "the following arguments are required: SCENARIO.toml, -o/--output"),
        (["simulate", "s.toml", "-o", "d.h5", "--duration", "-1"],
         "argument --duration: expected a finite number > 0, got -1"),
        (["simulate", "s.toml", "-o", "d.h5", "--duration", "nan"], "expected a finite number > 0"),
        (["simulate", "s.toml", "-o", "d.h5", "--seed", "x"], "argument --seed: expected an integer"),
        (["simulate", "s.toml", "-o", "d.h5", "--seed", "-3"], "expected an integer >= 0, got -3"),
        (["bench", "estimator"], "argument target: invalid choice: 'estimator'"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_bad_arguments_are_one_line(argv, match, capsys):
    assert cli.main(argv) == 2
    line = _error_line(capsys.readouterr().err)
    assert match in line and "--help" in line


def test_help_and_version_exit_0(capsys):
    assert cli.main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("mgrs-fmu ")


def test_verbosity_sets_and_restores_the_project_loggers(models, scenario_file, tmp_path, capsys):
    logger = logging.getLogger("mgrs_fmu")
    before = (logger.level, list(logger.handlers))
    assert cli.main(["-v", "simulate", str(scenario_file), "-o", str(tmp_path / "d.h5")]) == 0
    assert "mgrs: INFO: simulating 350 samples x 6 sensors" in capsys.readouterr().err
    assert cli.main(["simulate", "-q", str(scenario_file), "-o", str(tmp_path / "d.h5")]) == 0
    assert capsys.readouterr().err == ""
    assert (logger.level, list(logger.handlers)) == before


def test_debug_shows_the_traceback_of_a_user_error(models, tmp_path, capsys):
    assert cli.main(["-vv", "systematics", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.splitlines()[-1].startswith("mgrs: error: ")


class _Terminal:
    def isatty(self) -> bool:
        return True


def test_progress_only_on_a_terminal_outside_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    assert progress_enabled(_Terminal())
    assert not progress_enabled(open(os.devnull, "w"))
    monkeypatch.setenv("CI", "true")
    assert not progress_enabled(_Terminal())


# ----------------------------------------------------------------------------- systematics, bench
def test_systematics_table(models, scenario_file, capsys):
    assert cli.main(["systematics", str(scenario_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["name", "value", "unit", "description"]
    assert lines[1].split()[:3] == ["mc_bias", "1.23e-12", "m"]
    assert lines[2].split()[:3] == ["spin_rate_error", "2e-09", "1"]
    assert lines[0].index("unit") == lines[1].index(" m ") + 1 == lines[2].index(" 1 ") + 1
    assert models.loaded == [scenario_file]


def test_systematics_json(models, scenario_file, capsys):
    assert cli.main(["systematics", str(scenario_file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == models.systematics_report(None)


def test_systematics_default_is_the_paper_file(models, monkeypatch, tmp_path, scenario_file):
    monkeypatch.setattr(cli, "PAPER_SCENARIO", scenario_file)
    assert cli.main(["systematics"]) == 0
    assert models.loaded == [scenario_file]


def test_systematics_falls_back_to_the_built_in_paper_configuration(models, monkeypatch, tmp_path):
    monkeypatch.setattr(cli, "PAPER_SCENARIO", tmp_path / "not-installed.toml")
    assert cli.main(["systematics"]) == 0
    assert models.loaded == [None]  # scenario_from_dict({})


def test_explicit_missing_scenario_does_not_fall_back(models, tmp_path, capsys):
    assert cli.main(["systematics", str(tmp_path / "typo.toml")]) == 2
    assert "typo.toml: No such file or directory" in _error_line(capsys.readouterr().err)


def test_bench_plant_prints_json(models, capsys):
    assert cli.main(["bench", "plant"]) == 0
    assert json.loads(capsys.readouterr().out) == {"samples_per_second": 2.5e6}


# ----------------------------------------------------------------------------- as a program
def test_console_script_and_module_run(tmp_path):
    script = Path(sys.executable).with_name("mgrs")
    assert script.exists(), "the console script of pyproject.toml is not installed"
    for command in ([str(script)], MGRS):
        done = subprocess.run([*command, "--help"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and "simulate" in done.stdout
        done = subprocess.run([*command, "simulate"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert "required" in _error_line(done.stderr)


# ----------------------------------------------------------------------------- real models
def test_bad_scenario_path_in_a_subprocess(tmp_path):
    done = subprocess.run(
        [*MGRS, "simulate", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "d.h5")],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 2
    assert "missing.toml" in _error_line(done.stderr)
    assert os.listdir(tmp_path) == []


def test_real_bad_scenario_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\nduration = -1.0\n")
    assert cli.main(["simulate", str(bad), "-o", str(tmp_path / "d.h5")]) == 2
    assert "simulation.duration" in _error_line(capsys.readouterr().err)


def test_real_simulate_short_run(tmp_path, capsys):
    outputs = [tmp_path / "a.h5", tmp_path / "b.h5"]
    for out in outputs:
        argv = ["simulate", str(cli.PAPER_SCENARIO), "-o", str(out), "--duration", "0.2",
                "--seed", "3", "--json"]
        assert cli.main(argv) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    a, b = (read_sensor_data(out) for out in outputs)
    assert a.n_samples == summary["samples"] == round(0.2 * a.sample_rate)
    assert a.n_sensors == summary["sensors"]
    assert set(a.truth) == {"p", "spin_frequency", "spin_phase"}
    assert a.attrs["seed"] == 3
    assert tomllib.loads(a.attrs["scenario"])["simulation"] == {
        "duration": 0.2, "seed": 3, "chunk_duration": 10.0,
    }
    assert a.z.tobytes() == b.z.tobytes()  # same seed, same samples


def test_real_simulate_terminated_leaves_no_file(tmp_path):
    out = tmp_path / "long.h5"
    child = subprocess.Popen(
        [*MGRS, "simulate", str(cli.PAPER_SCENARIO), "-o", str(out), "--duration", "1e5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not os.listdir(tmp_path):  # the temporary file: writing has begun
            assert child.poll() is None, child.stderr.read()
            assert time.monotonic() < deadline, "the simulation wrote nothing in 120 s"
            time.sleep(0.05)
        time.sleep(0.5)
        child.send_signal(signal.SIGTERM)
        _, stderr = child.communicate(timeout=60)
    finally:
        child.kill()
    assert child.returncode == 130, stderr
    assert stderr.splitlines()[-1] == "mgrs: interrupted" and "Traceback" not in stderr
    assert os.listdir(tmp_path) == []


def test_real_systematics(capsys):
    assert cli.main(["systematics", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report and all({"value", "unit", "description"} <= set(v) for v in report.values())
    assert cli.main(["systematics"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert len(table) == len(report) + 1 and all(line.split()[0] in report for line in table[1:])
