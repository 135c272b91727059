"""Tests of the ``mgrs`` command line (mgrs_fmu.cli) over the real models and real files.

Every test runs the real ``models.scenario``, ``models.plant`` and ``models.systematics``
on scenario TOML files written here with small settings (l_max = 20, six sensors, runs of
a fraction of a second), and reads back the real HDF5 files the command writes.  Where a
test needs to see the chunking, it wraps the real ``Plant.step`` (the wrapper still calls
it).  ``mgrs bench`` takes 15–60 s for real and is only checked for its argument handling;
``mgrs estimate`` is tested in test_estimate_cli.py, an interrupted command in
test_cli_interrupts.py.
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from _cli import MGRS, REAL_STEP, error_line, run_simulate, scenario_file, steps  # noqa: F401 (fixtures)

from mgrs_fmu.cli import commands as cli
from mgrs_fmu.cli import parser as cli_parser
from mgrs_fmu.cli.progress import progress_enabled
from mgrs_fmu.io import read_sensor_data
from models.layouts import layout
from models.plant import Plant
from models.scenario import scenario_from_dict
from models.scenario_toml import load_scenario
from models.systematics import systematics_report


# ----------------------------------------------------------------------------- simulate
def test_simulate_writes_the_file_in_chunks(steps, scenario_file, tmp_path, capsys):
    out = tmp_path / "data.h5"
    assert run_simulate(scenario_file, out, "--json") == 0
    # 0.35 s at 1 kHz in chunks of 0.1 s: three full chunks and the rest
    assert steps.sizes == [100, 100, 100, 50]
    stdout, stderr = capsys.readouterr()
    assert stderr == ""  # no progress bar off a terminal
    summary = json.loads(stdout)
    assert summary["samples"] == 350 and summary["sensors"] == 6 and summary["seed"] == 4
    assert summary["sample_rate"] == 1000.0 and summary["output"] == str(out)
    assert summary["duration"] == 350 / 1000.0  # N / fs, exactly
    assert summary["real_time_factor"] == summary["duration"] / summary["wall_time"]
    assert 0 < summary["setup_time"] <= summary["wall_time"]

    data = read_sensor_data(out)
    assert data.n_samples == 350 and data.sample_rate == 1000.0 and data.z.shape == (350, 6)
    np.testing.assert_array_equal(data.sensor_direction, layout("octahedral", 6))
    np.testing.assert_array_equal(data.time, np.arange(350) / 1000.0)
    assert set(data.truth) == {"p", "spin_frequency", "spin_phase"}
    assert data.attrs["seed"] == 4 and data.attrs["l_max"] == 20
    assert data.attrs["sensor_model"] == "simplified"  # the plant's own metadata
    assert data.attrs["software"].startswith("mgrs-fmu ")
    # the stored scenario is the one run, as TOML that reads back to the same values
    assert scenario_from_dict(tomllib.loads(data.attrs["scenario"])) == load_scenario(scenario_file)
    assert sorted(os.listdir(tmp_path)) == ["data.h5", "run.toml"]  # no temporary file left

    # Cross-check: the chunked file holds exactly what one unchunked run of the real plant
    # gives (its outputs depend only on the sample index: "any chunking of step gives
    # bit-identical samples", models/plant.py).
    whole = REAL_STEP(Plant(load_scenario(scenario_file)), 350)
    assert data.z.tobytes() == whole.z.tobytes()
    for name in ("p", "spin_frequency", "spin_phase"):
        assert data.truth[name].tobytes() == getattr(whole, name).tobytes(), name


def test_duration_and_seed_override_the_scenario(steps, scenario_file, tmp_path, capsys):
    out = tmp_path / "data.h5"
    assert run_simulate(scenario_file, out, "--duration", "0.2", "--seed", "9") == 0
    assert steps.sizes == [100, 100]
    stdout = capsys.readouterr().out
    assert f"wrote {out}" in stdout and "200 x 6 sensors at 1000 Hz" in stdout
    assert "0.2 s simulated, seed 9" in stdout and "real time" in stdout
    data = read_sensor_data(out)
    assert data.n_samples == 200 and data.attrs["seed"] == 9
    stored = tomllib.loads(data.attrs["scenario"])
    assert stored["simulation"] == {"duration": 0.2, "seed": 9, "chunk_duration": 0.1}
    assert stored["testmass"]["l_max"] == 20  # the rest of the scenario file is kept

    # The file reproduces itself: its stored scenario, run again, gives the same samples.
    again = tmp_path / "again.toml"
    again.write_text(data.attrs["scenario"])
    assert run_simulate(again, tmp_path / "again.h5") == 0
    assert read_sensor_data(tmp_path / "again.h5").z.tobytes() == data.z.tobytes()


def test_same_seed_same_data(scenario_file, tmp_path):
    for name, seed in (("a.h5", "4"), ("b.h5", "4"), ("c.h5", "5")):
        assert cli.main(["-q", "simulate", str(scenario_file), "-o", str(tmp_path / name), "--seed", seed]) == 0
    a, b, c = (read_sensor_data(tmp_path / name) for name in ("a.h5", "b.h5", "c.h5"))
    assert a.z.tobytes() == b.z.tobytes()
    assert a.truth["p"].tobytes() == b.truth["p"].tobytes()
    # Another seed draws other noise: with 3 pm/√Hz at 1 kHz (about 0.07 pm RMS per
    # sample) no sample of 2100 agreeing exactly is the expected outcome.
    assert not np.any(a.z == c.z)


def test_the_cli_writes_the_librarys_samples(scenario_file, tmp_path):
    """mgrs simulate --seed 4 and Plant(scenario, seed=4) one step at once: the same bits."""
    assert cli.main(["-q", "simulate", str(scenario_file), "-o", str(tmp_path / "a.h5"), "--seed", "4"]) == 0
    data = read_sensor_data(tmp_path / "a.h5")
    scenario = load_scenario(scenario_file)
    lib = Plant(scenario, seed=4).step(data.z.shape[0])
    assert data.z.tobytes() == lib.z.tobytes()
    assert data.truth["p"].tobytes() == lib.p.tobytes()


# ----------------------------------------------------------------------------- user errors
@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[simulation]\nduration = -1.0\n", "simulation.duration: expected a number > 0 [s], got -1.0"),
        ("[simulation]\nduraton = 1.0\n",
         "simulation.duraton: unknown key (did you mean 'duration'?); "
         "expected one of: duration, seed, chunk_duration"),
        ('[simulation]\nseed = "x"\n', "simulation.seed: expected an integer, got 'x'"),
        ('[sensors]\nlayout = "octahedral"\ncount = 12\n',
         "sensors.count: expected 6 for layout 'octahedral', got 12"),
        ("[spin]\nfrequency = 300.0\n", "spin.frequency: expected a frequency below Nyquist/2 = 250 Hz, got 300.0"),
    ],
    ids=["value", "unknown-key", "type", "layout", "cross-check"],
)
def test_scenario_error_is_one_line(toml, message, steps, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(toml)
    assert run_simulate(bad, tmp_path / "d.h5") == 2
    assert error_line(capsys.readouterr().err) == f"mgrs: error: {bad}: {message}"
    assert steps.sizes == [] and not (tmp_path / "d.h5").exists()


def test_toml_syntax_error_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation\n")
    assert run_simulate(bad, tmp_path / "d.h5") == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith(f"mgrs: error: {bad}: not valid TOML: ") and "Expected ']'" in line


def test_missing_scenario_is_one_line(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    assert run_simulate(missing, tmp_path / "d.h5") == 2
    assert error_line(capsys.readouterr().err) == f"mgrs: error: scenario file not found: {missing}"
    assert os.listdir(tmp_path) == []


def test_duration_shorter_than_a_sample_is_one_line(steps, scenario_file, tmp_path, capsys):
    assert run_simulate(scenario_file, tmp_path / "d.h5", "--duration", "1e-4") == 2
    assert error_line(capsys.readouterr().err) == (
        "mgrs: error: simulation.duration: expected at least one sample period "
        "1/sample_rate = 0.001 s, got 0.0001 s"
    )
    assert steps.sizes == [] and not (tmp_path / "d.h5").exists()


@pytest.mark.parametrize("method", ["ls", "kf"])
def test_a_record_too_short_for_an_estimate_names_the_estimators_need(method, scenario_file, tmp_path, capsys):
    """The error gives the samples a record needs (the estimator's own: shorter than the
    polhode stage's 4 s acquisition, a record goes to it undecided; the message said 4000)
    and a record that long gives estimates."""
    from estimators.factory import make_estimator

    plant = Plant(load_scenario(scenario_file))
    need = make_estimator(method, plant.sample_rate, plant.sensor_direction, polhode="off").samples_needed
    assert need < 4000
    short, enough = tmp_path / "short.h5", tmp_path / "enough.h5"
    assert run_simulate(scenario_file, short, "--duration", str((need - 1) / plant.sample_rate)) == 0
    assert run_simulate(scenario_file, enough, "--duration", str(need / plant.sample_rate)) == 0
    capsys.readouterr()
    assert cli.main(["estimate", str(short), "-o", str(tmp_path / "e.h5"), "--method", method]) == 2
    assert error_line(capsys.readouterr().err) == (
        f"mgrs: error: {short}: z: expected at least {need} samples for one estimate with method {method!r}, "
        f"got {need - 1}")
    assert not (tmp_path / "e.h5").exists()
    assert cli.main(["estimate", str(enough), "-o", str(tmp_path / "e.h5"), "--method", method]) == 0


@pytest.mark.parametrize(("options", "message"), [  # --rate: tests/test_estimate_cli.py
    (["--block-duration", "0.0005"], "--block-duration: expected at least 16 samples per block at 1000 Hz, got 0 "
                                     "samples (0.0005 s)"),
])
def test_estimate_settings_are_named_as_options(options, message, scenario_file, tmp_path, capsys):
    data = tmp_path / "d.h5"
    assert run_simulate(scenario_file, data) == 0
    capsys.readouterr()
    assert cli.main(["estimate", str(data), "-o", str(tmp_path / "e.h5"), *options]) == 2
    assert error_line(capsys.readouterr().err) == f"mgrs: error: {message}"
    assert not (tmp_path / "e.h5").exists()


def test_output_errors_are_one_line(steps, scenario_file, tmp_path, capsys):
    nowhere = tmp_path / "nowhere" / "d.h5"
    assert run_simulate(scenario_file, nowhere) == 2
    assert error_line(capsys.readouterr().err) == (
        f"mgrs: error: output directory {nowhere.parent} does not exist"
    )
    assert run_simulate(scenario_file, tmp_path) == 2
    assert error_line(capsys.readouterr().err) == f"mgrs: error: output path {tmp_path} is a directory"
    assert steps.sizes == [] and sorted(os.listdir(tmp_path)) == ["run.toml"]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        ([], "the following arguments are required: COMMAND"),
        (["simulate"], "the following arguments are required: SCENARIO.toml, -o/--output"),
        (["simulate", "s.toml", "-o", "d.h5", "--duration", "-1"],
         "argument --duration: expected a finite number > 0, got -1"),
        (["simulate", "s.toml", "-o", "d.h5", "--duration", "nan"], "expected a finite number > 0"),
        (["simulate", "s.toml", "-o", "d.h5", "--duration", "inf"], "expected a finite number > 0"),
        (["simulate", "s.toml", "-o", "d.h5", "--seed", "x"], "argument --seed: expected an integer"),
        (["simulate", "s.toml", "-o", "d.h5", "--seed", "-3"], "expected an integer >= 0, got -3"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_bad_arguments_are_one_line(argv, match, capsys):
    assert cli.main(argv) == 2
    stdout, stderr = capsys.readouterr()
    line = error_line(stderr)
    assert match in line and "--help" in line and stdout == ""


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["bench", "estimator"], "argument target: invalid choice: 'estimator' (choose from 'plant', 'estimate', 'fmu', 'loop', 'sweep')"),
        (["bench"], "the following arguments are required: target"),
    ],
)
def test_bench_rejects_an_unknown_target(argv, match, capsys):
    # argparse rejects it before anything is timed (the real targets take 15-60 s).
    start = time.perf_counter()
    assert cli.main(argv) == 2
    stdout, stderr = capsys.readouterr()
    assert match in error_line(stderr) and stdout == ""
    assert time.perf_counter() - start < 5


def test_help_and_version_exit_0(capsys):
    assert cli.main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out
    assert cli.main(["simulate", "--help"]) == 0
    assert "--duration" in capsys.readouterr().out
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("mgrs-fmu ")


# ----------------------------------------------------------------------------- logging
def test_verbosity_sets_and_restores_the_project_loggers(scenario_file, tmp_path, capsys):
    loggers = [logging.getLogger(name) for name in ("mgrs_fmu", "models", "estimators")]
    before = [(logger.level, list(logger.handlers)) for logger in loggers]
    assert cli.main(["-v", "simulate", str(scenario_file), "-o", str(tmp_path / "d.h5")]) == 0
    assert "mgrs: INFO: simulating 350 samples x 6 sensors in chunks of 100" in capsys.readouterr().err
    assert cli.main(["simulate", "-q", str(scenario_file), "-o", str(tmp_path / "d.h5")]) == 0
    assert capsys.readouterr().err == ""
    assert [(logger.level, list(logger.handlers)) for logger in loggers] == before
    # also after an error
    assert cli.main(["-vv", "simulate", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "d.h5")]) == 2
    capsys.readouterr()
    assert [(logger.level, list(logger.handlers)) for logger in loggers] == before


def test_debug_shows_the_traceback_of_a_user_error(tmp_path, capsys):
    assert cli.main(["-vv", "systematics", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "ScenarioError" in err
    assert err.splitlines()[-1] == f"mgrs: error: scenario file not found: {tmp_path / 'missing.toml'}"


class _Terminal:
    def isatty(self) -> bool:
        return True


def test_progress_only_on_a_terminal_outside_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    assert progress_enabled(_Terminal())
    with open(os.devnull, "w") as devnull:
        assert not progress_enabled(devnull)
    monkeypatch.setenv("CI", "true")
    assert not progress_enabled(_Terminal())


# ----------------------------------------------------------------------------- systematics
def test_systematics_table(scenario_file, capsys):
    assert cli.main(["systematics", str(scenario_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    report = systematics_report(load_scenario(scenario_file))
    assert lines[0].split() == ["name", "value", "unit", "description"]
    assert len(report) >= 5 and len(lines) == len(report) + 1  # every figure, and a table of some
    unit_column = lines[0].index("unit")
    for line, (name, entry) in zip(lines[1:], report.items()):
        assert line.split()[:3] == [name, f"{entry['value']:.3g}", entry["unit"]]
        assert line[unit_column:].startswith(entry["unit"] + " ")  # aligned under "unit"
        assert line.endswith(entry["description"])
    # the scenario file was read: the finest harmonic is l = 20, not the paper's 1000
    size = next(line for line in lines if line.startswith("harmonic_angular_size"))
    assert size.split()[1] == f"{2 * math.pi / 20:.3g}"


def test_systematics_json(scenario_file, capsys):
    assert cli.main(["systematics", str(scenario_file), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report == systematics_report(load_scenario(scenario_file))
    assert report["harmonic_angular_size"]["value"] == pytest.approx(2 * math.pi / 20, rel=1e-12)


def test_systematics_default_is_the_paper_file(capsys):
    assert cli.PAPER_SCENARIO.is_file()  # scenarios/paper.toml of the checkout
    assert cli.main(["-v", "systematics", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == systematics_report(load_scenario(cli.PAPER_SCENARIO))
    assert f"mgrs: INFO: scenario: {cli.PAPER_SCENARIO}" in err


def test_systematics_default_follows_paper_scenario(monkeypatch, scenario_file, capsys):
    monkeypatch.setattr(cli_parser, "PAPER_SCENARIO", scenario_file)
    assert cli.main(["systematics", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["harmonic_angular_size"]["value"] == pytest.approx(2 * math.pi / 20, rel=1e-12)


def test_systematics_falls_back_to_the_built_in_paper_configuration(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(cli_parser, "PAPER_SCENARIO", tmp_path / "not-installed.toml")
    assert cli.main(["-v", "systematics", "--json"]) == 0
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert report == systematics_report(scenario_from_dict({}))
    assert report["harmonic_angular_size"]["value"] == pytest.approx(2 * math.pi / 1000, rel=1e-12)
    assert "built-in paper configuration" in err and "not-installed.toml not found" in err


def test_explicit_missing_scenario_does_not_fall_back(tmp_path, capsys):
    typo = tmp_path / "typo.toml"
    assert cli.main(["systematics", str(typo)]) == 2
    stdout, stderr = capsys.readouterr()
    assert stdout == ""
    assert error_line(stderr) == f"mgrs: error: scenario file not found: {typo}"


# ----------------------------------------------------------------------------- as a program
def test_console_script_and_module_run(tmp_path):
    script = Path(sys.executable).with_name("mgrs")
    assert script.exists(), "the console script of pyproject.toml is not installed"
    for command in ([str(script)], MGRS):
        done = subprocess.run([*command, "--help"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and "simulate" in done.stdout
        done = subprocess.run([*command, "simulate"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert "required" in error_line(done.stderr)


def test_bad_scenario_path_in_a_subprocess(tmp_path):
    missing = tmp_path / "missing.toml"
    done = subprocess.run(
        [*MGRS, "simulate", str(missing), "-o", str(tmp_path / "d.h5")],
        capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert error_line(done.stderr) == f"mgrs: error: scenario file not found: {missing}"
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------------- habits
_HEAVY = ("scipy.signal", "h5py", "matplotlib", "control", "fmpy", "dask", "filterpy")

_IMPORTS_AFTER_HELP = """
import contextlib, io, json, sys
import mgrs_fmu.cli.commands as commands
parser = commands.build_parser()
for argv in (["--help"], ["simulate", "--help"]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        parser.parse_args(argv)
print(json.dumps(sorted(sys.modules)))
"""


def test_help_imports_no_heavy_module():
    """``mgrs --help`` answers at once: building the parser and parsing --help import none
    of the slow packages (scipy.signal alone takes about a second)."""
    done = subprocess.run([sys.executable, "-c", _IMPORTS_AFTER_HELP], capture_output=True, text=True,
                          timeout=60, check=True)
    loaded = set(json.loads(done.stdout))
    assert "mgrs_fmu.cli.parser" in loaded  # the parser was built
    assert not [name for name in _HEAVY if name in loaded], sorted(set(_HEAVY) & loaded)


def test_every_command_that_prints_figures_takes_json():
    parser = cli.build_parser()
    for argv in (["simulate", "s.toml", "-o", "d.h5"], ["estimate", "d.h5", "-o", "e.h5"], ["compare", "d.h5"],
                 ["systematics"], ["budget", "b.toml"], ["sweep", "s.toml", "-o", "r"], ["dragfree", "d.toml"],
                 ["cosim", "s.toml"], ["fmu", "check", "x.fmu"], ["fmu", "build", "plant", "-o", "x"],
                 ["bench", "plant"], ["bench", "estimate"], ["bench", "fmu"]):
        assert parser.parse_args([*argv, "--json"]).json is True, argv
        assert parser.parse_args(argv).json is False, argv


@pytest.fixture
def data_file(scenario_file, tmp_path) -> Path:
    out = tmp_path / "data.h5"
    assert cli.main(["-q", "simulate", str(scenario_file), "-o", str(out)]) == 0
    return out


@pytest.mark.parametrize("spelling", ["same", "dot", "symlink", "parent"])
@pytest.mark.parametrize("command", ["estimate", "compare", "simulate"])
def test_an_output_that_would_overwrite_the_input_is_refused(command, spelling, data_file, scenario_file,
                                                             tmp_path, capsys, monkeypatch):
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)
    victim = scenario_file if command == "simulate" else data_file
    before = victim.read_bytes()
    target = {"same": victim, "dot": Path(".") / victim.name, "parent": Path("sub") / ".." / victim.name,
              "symlink": tmp_path / "link"}[spelling]
    if spelling == "symlink":
        target.symlink_to(victim)
    if spelling == "parent":
        (tmp_path / "sub").mkdir()
    if command == "simulate":
        argv = ["simulate", str(victim), "-o", str(target)]
    elif command == "estimate":
        argv = ["estimate", str(victim), "-o", str(target), "--method", "ls"]
    else:
        # compare writes DIR/estimate_<method>.h5: the input must not be one of those
        victim = data_file.rename(tmp_path / "estimate_ls.h5")
        target = {"same": tmp_path, "dot": Path("."), "parent": Path("sub") / "..", "symlink": tmp_path / "link"}[
            spelling]
        if spelling == "symlink":
            target.unlink()
            target.symlink_to(tmp_path, target_is_directory=True)
        argv = ["compare", str(victim), "-o", str(target), "--methods", "ls"]
    assert cli.main(argv) == 2
    stdout, stderr = capsys.readouterr()
    line = error_line(stderr)
    assert line.startswith("mgrs: error: --output: expected a file other than the input ") and "the same file" in line
    assert stdout == ""
    assert victim.read_bytes() == before


def test_the_block_duration_has_one_spelling(capsys):
    from mgrs_fmu.cli.parser import UsageError

    parser = cli.build_parser()
    new = parser.parse_args(["estimate", "d.h5", "-o", "e.h5", "--block-duration", "0.5"])
    assert new.block_duration == 0.5 and capsys.readouterr().err == ""
    with pytest.raises(UsageError, match=r"^unrecognized arguments: --batch 0\.5 "):
        parser.parse_args(["estimate", "d.h5", "-o", "e.h5", "--batch", "0.5"])


def test_the_packages_export_their_public_names():
    """``mgrs_fmu.io``, ``mgrs_fmu.runs`` and ``mgrs_fmu.cli`` list their public names in
    ``__all__``, and each resolves (``runs`` imports its modules on first use)."""
    import importlib

    import mgrs_fmu.runs

    assert sorted(mgrs_fmu.runs.__all__) == sorted(mgrs_fmu.runs._EXPORTS)
    for package in ("mgrs_fmu.io", "mgrs_fmu.runs", "mgrs_fmu.cli"):
        module = importlib.import_module(package)
        assert module.__all__, package
        for name in module.__all__:
            assert getattr(module, name) is not None, (package, name)


def test_bench_prints_its_figures_as_text_or_one_json_line(monkeypatch, capsys):
    # the timing itself takes 15-60 s: a stand-in result shows the two forms of output
    from mgrs_fmu.runs import bench

    figures = {"simplified": {"real_time_factor": 2345.678, "setup_seconds": 0.35}, "cores": 1}
    monkeypatch.setattr(bench, "bench_plant", lambda: figures)
    assert cli.main(["bench", "plant"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text == ["simplified.real_time_factor  2346", "simplified.setup_seconds     0.35",
                    "cores                        1"]
    assert cli.main(["bench", "plant", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == figures




def test_the_parsers_estimator_names_are_the_estimators_lists():
    """The parser's method and polhode-mode choices are estimators.METHODS and
    estimators.POLHODE_MODES, in their order, and a refusal lists them."""
    from estimators import METHODS, POLHODE_MODES
    from mgrs_fmu.cli.parser import UsageError

    listed = ", ".join(map(repr, METHODS))
    for argv in (["estimate", "d.h5", "-o", "e.h5", "--method"], ["bench", "estimate", "--method"],
                 ["fmu", "build", "estimator", "-o", "x", "--method"]):
        with pytest.raises(UsageError, match=rf"invalid choice: 'x' \(choose from {listed}\)"):
            cli.build_parser().parse_args([*argv, "x"])
    for argv in (["estimate", "d.h5", "-o", "e.h5"], ["compare", "d.h5"]):
        with pytest.raises(UsageError, match=rf"choose from {', '.join(map(repr, POLHODE_MODES))}\)"):
            cli.build_parser().parse_args([*argv, "--polhode", "x"])
