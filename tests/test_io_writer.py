"""Tests of mgrs_fmu.io's writers: sensor-data files read back bit for bit whatever the chunking,
the writer's checks, atomic replacement (also by a killed writer), and the estimate files.
The reader's checks of files from anywhere are in test_io_reader.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from _processes import GUARD, wait_for_line
from _sensor_files import DIRS, FS, K, same_bits, samples, write_chunks
from hypothesis import given, settings
from hypothesis import strategies as st

from mgrs_fmu.io import (
    DataFileError,
    EstimateWriter,
    SensorDataWriter,
    iter_sensor_chunks,
    read_estimate,
    read_sensor_data,
    stale_parts,
)
from models.validation import (
    InputError,
    InputTypeError,
    InputValueError,
)


# ----------------------------------------------------------------------------- round trip
def test_chunks_read_back_bit_identical(tmp_path):
    path = tmp_path / "data.h5"
    written = write_chunks(path, [100, 1, 257], attrs={"seed": 7, "scenario": '{"a": 1}', "ok": True})
    data = read_sensor_data(path)
    assert data.n_samples == 358 and data.n_sensors == K
    assert data.duration == 358 / FS  # N / sample_rate, exactly
    assert data.sample_rate == FS
    assert same_bits(data.time, written["time"])
    assert same_bits(data.z, written["z"])  # NaNs included
    assert np.isnan(data.z).any()
    for name in ("p", "spin_frequency", "spin_phase"):
        assert same_bits(data.truth[name], written[name])
    assert same_bits(data.sensor_direction, DIRS)
    assert data.attrs["format"] == "mgrs-sensor-data" and data.attrs["format_version"] == 1
    assert data.attrs["seed"] == 7 and data.attrs["scenario"] == '{"a": 1}' and data.attrs["ok"]


def test_without_truth_has_no_truth_group(tmp_path):
    path = tmp_path / "data.h5"
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS, truth=False) as out:
        s = samples(10)
        out.append(s["time"], s["z"])
    assert read_sensor_data(path).truth is None
    with h5py.File(path) as f:
        assert "truth" not in f


def test_iter_sensor_chunks_gives_the_whole_file_in_order(tmp_path):
    path = tmp_path / "data.h5"
    written = write_chunks(path, [100, 150])
    chunks = list(iter_sensor_chunks(path, 37))
    assert [c.start for c in chunks] == list(range(0, 250, 37))
    assert [len(c.time) for c in chunks] == [37] * 6 + [28]
    assert same_bits(np.concatenate([c.time for c in chunks]), written["time"])
    assert same_bits(np.concatenate([c.z for c in chunks]), written["z"])
    assert same_bits(np.concatenate([c.truth["p"] for c in chunks]), written["p"])


def test_load_false_reads_the_header_only(tmp_path):
    path = tmp_path / "data.h5"
    write_chunks(path, [50])
    data = read_sensor_data(path, load=False)
    assert data.time is None and data.z is None and data.truth is None
    assert data.n_samples == 50 and data.n_sensors == K and data.sample_rate == FS


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=6))
def test_file_content_does_not_depend_on_chunking(sizes):
    # The streaming principle: the same samples in any chunks make the same datasets.
    whole = samples(sum(sizes))
    whole["z"][0] = 1e-9  # no column of NaN only, which the writer refuses (tested below)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.h5"
        with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
            edges = np.cumsum([0, *sizes])
            for a, b in zip(edges[:-1], edges[1:]):
                out.append(**{name: value[a:b] for name, value in whole.items()})
        data = read_sensor_data(path)
    assert same_bits(data.z, whole["z"]) and same_bits(data.time, whole["time"])


def test_datasets_are_chunked_and_growable(tmp_path):
    # Bounded memory for a 1e5 s run at 1 kHz x 12 sensors: rows are appended to chunked,
    # unlimited datasets, never gathered in memory.
    path = tmp_path / "data.h5"
    write_chunks(path, [10])
    with h5py.File(path) as f:
        for name in ("time", "z", "truth/p", "truth/spin_frequency", "truth/spin_phase"):
            ds = f[name]
            assert ds.maxshape[0] is None and ds.chunks is not None
            assert 10 * 1024 <= np.prod(ds.chunks) * ds.dtype.itemsize <= 1024**2


# ----------------------------------------------------------------------------- writer checks
def test_append_outside_with_block_raises(tmp_path):
    out = SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS)
    with pytest.raises(RuntimeError, match="not open"):
        out.append(**samples(3))


def test_writer_is_single_use(tmp_path):
    out = SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS)
    with out:
        out.append(**samples(3))
    with pytest.raises(RuntimeError, match="used already"):
        with out:
            pass


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sample_rate": -5.0}, r"sample_rate: expected a number > 0 \[Hz\], got -5.0"),
        ({"sample_rate": True}, r"sample_rate: expected a real number \[Hz\], got True"),
        ({"sensor_direction": DIRS[:, :2]}, r"sensor_direction: expected shape \(K, 3\)"),
        ({"sensor_direction": 2 * DIRS}, r"sensor_direction: expected unit vectors.*row 0"),
        ({"attrs": {"sample_rate": 1.0}}, r"attrs: expected none of .* got \['sample_rate'\]"),
        ({"attrs": {"format": "x"}}, r"attrs: expected none of .* got \['format'\]"),
    ],
)
def test_writer_rejects_bad_arguments(tmp_path, kwargs, match):
    args = {"sample_rate": FS, "sensor_direction": DIRS, **kwargs}
    with pytest.raises(InputError, match=match):  # the models.validation family
        SensorDataWriter(tmp_path / "data.h5", **args)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"z": np.zeros((5, K - 1))}, r"z: expected shape \(n = 5, 6\) as in time, got \(5, 5\)"),
        ({"time": np.zeros((5, 1))}, r"time: expected shape \(n,\), got \(5, 1\)"),
        ({"p": np.zeros((5, 2))}, r"p: expected shape \(n = 5, 3\)"),
        ({"spin_phase": np.zeros(4)}, r"spin_phase: expected shape \(n = 5,\)"),
        ({"p": None}, r"truth=True: expected p, spin_frequency and spin_phase, got no p"),
        ({"time": np.arange(5) / FS + 1.0}, r"time: expected uniform samples .* time\[5\]"),
        ({"z": np.full((5, K), np.inf)}, r"z: expected finite values or NaN .* z\[5, 0\] = inf"),
    ],
)
def test_append_rejects_bad_arrays_and_writes_nothing_of_them(tmp_path, change, match):
    path = tmp_path / "data.h5"
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
        out.append(**samples(5))
        bad = {**samples(5, start=5), **change}
        with pytest.raises(InputError, match=match):
            out.append(**bad)
        assert out.n_samples == 5
        out.append(**samples(5, start=5))
    assert same_bits(read_sensor_data(path).time, np.arange(10) / FS)


def test_truth_false_refuses_truth_arrays(tmp_path):
    with SensorDataWriter(tmp_path / "d.h5", sample_rate=FS, sensor_direction=DIRS, truth=False) as out:
        with pytest.raises(ValueError, match=r"truth=False: expected no truth arrays, got p"):
            out.append(**{**samples(3), "spin_frequency": None, "spin_phase": None})
        out.append(**{**samples(3), "p": None, "spin_frequency": None, "spin_phase": None})


def test_attitude_truth_is_written_only_when_asked_and_read_back(tmp_path):
    """``attitude=True`` writes ``truth/attitude`` (n, 3), which every append must pass; without
    it an attitude is refused, and without truth the flag is."""
    rows = np.random.default_rng(5).normal(scale=3e-5, size=(6, 3))
    with SensorDataWriter(tmp_path / "a.h5", sample_rate=FS, sensor_direction=DIRS, attitude=True) as out:
        with pytest.raises(ValueError, match=r"truth=True, attitude=True: expected p, spin_frequency, spin_phase "
                                             r"and attitude, got no attitude"):
            out.append(**samples(3))
        out.append(**samples(3), attitude=rows[:3])
        out.append(**samples(3, start=3), attitude=rows[3:])
    data = read_sensor_data(tmp_path / "a.h5")
    assert data.truth["attitude"].shape == (6, 3) and same_bits(data.truth["attitude"], rows)
    with SensorDataWriter(tmp_path / "b.h5", sample_rate=FS, sensor_direction=DIRS) as out:
        with pytest.raises(ValueError, match=r"attitude=False: expected no attitude truth, got attitude"):
            out.append(**samples(3), attitude=rows[:3])
        out.append(**samples(3))
    assert "attitude" not in read_sensor_data(tmp_path / "b.h5").truth
    with pytest.raises(ValueError, match=r"attitude: expected False with truth=False, got True"):
        SensorDataWriter(tmp_path / "c.h5", sample_rate=FS, sensor_direction=DIRS, truth=False, attitude=True)


def test_simulated_files_carry_the_plants_attitude_input_when_there_is_jitter(tmp_path):
    """``mgrs simulate``'s file has ``truth/attitude``: the housing rotation the plant applied,
    the same bits as :meth:`Plant.step`'s ``attitude`` for the same seed; with no jitter the
    file has none (and is as before)."""
    from mgrs_fmu.runs.simulate import simulate_to_file
    from models.plant import Plant
    from models.scenario import scenario_from_dict

    jitter = scenario_from_dict({"testmass": {"l_max": 20}, "attitude": {"jitter_asd": 3e-5, "jitter_corner": 1.0},
                                 "simulation": {"duration": 2.0, "chunk_duration": 0.7, "seed": 11}})
    simulate_to_file(jitter, tmp_path / "j.h5")
    truth = read_sensor_data(tmp_path / "j.h5").truth
    chunk = Plant(jitter).step(2000)
    assert np.any(chunk.attitude != 0) and same_bits(truth["attitude"], chunk.attitude)
    simulate_to_file(jitter.replace("attitude", jitter_asd=0.0), tmp_path / "n.h5")
    assert "attitude" not in read_sensor_data(tmp_path / "n.h5").truth


@pytest.mark.parametrize(
    ("sizes", "nan_column", "match"),
    [
        ([], None, r"time: expected at least 1 sample, got 0 samples"),
        ([20, 20], 2, r"z: expected at least one finite sample .* column\(s\) \[2\]"),
    ],
)
def test_writer_refuses_to_commit_a_file_the_reader_would_reject(tmp_path, sizes, nan_column, match):
    path = tmp_path / "data.h5"
    path.write_bytes(b"previous run")
    with pytest.raises(ValueError, match=match):
        with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
            start = 0
            for n in sizes:
                s = samples(n, start)
                s["z"][:, nan_column] = np.nan
                out.append(**s)
                start += n
    assert path.read_bytes() == b"previous run"
    assert os.listdir(tmp_path) == ["data.h5"]


def test_unstorable_attribute_is_a_type_error_naming_it(tmp_path):
    with pytest.raises(TypeError, match=r"attrs\['scenario'\]: expected str.* got dict"):
        with SensorDataWriter(
            tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS, attrs={"scenario": {}}
        ):
            pass
    assert os.listdir(tmp_path) == []


def test_output_directory_must_exist(tmp_path):
    with pytest.raises(FileNotFoundError, match="output directory .*missing does not exist"):
        with SensorDataWriter(tmp_path / "missing" / "d.h5", sample_rate=FS, sensor_direction=DIRS):
            pass
    with pytest.raises(IsADirectoryError, match="is a directory"):
        with SensorDataWriter(tmp_path, sample_rate=FS, sensor_direction=DIRS):
            pass


# ----------------------------------------------------------------------------- atomicity
def test_file_appears_only_when_the_block_ends(tmp_path):
    path = tmp_path / "data.h5"
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
        out.append(**samples(10))
        assert not path.exists()
        assert len(os.listdir(tmp_path)) == 1  # the temporary file
    assert os.listdir(tmp_path) == ["data.h5"]


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_error_in_block_leaves_previous_file_untouched(tmp_path, error):
    path = tmp_path / "data.h5"
    path.write_bytes(b"previous run")
    with pytest.raises(type(error)):
        with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
            out.append(**samples(10))
            raise error
    assert path.read_bytes() == b"previous run"
    assert os.listdir(tmp_path) == ["data.h5"]


def test_a_library_writer_leaves_the_signal_handlers_alone(tmp_path):
    """Signal handling belongs to the program (the ``mgrs`` command), not to a library
    call: inside and after a writer's block SIGINT and SIGTERM have the handlers they had."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS) as out:
        out.append(**samples(10))
        assert {s: signal.getsignal(s) for s in before} == before
    assert {s: signal.getsignal(s) for s in before} == before
    assert os.listdir(tmp_path) == ["data.h5"]


_WRITE_FOREVER = textwrap.dedent(
    """
    import itertools, signal, sys, time
    import numpy as np
    from mgrs_fmu.io import SensorDataWriter

    # As in a terminal: a child of a non-interactive shell may inherit SIGINT ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with SensorDataWriter(sys.argv[1], sample_rate=1000.0, sensor_direction=np.eye(3),
                          truth=False) as out:
        for i in itertools.count():  # until the signal comes (the test's guard kills it otherwise)
            out.append((100 * i + np.arange(100)) / 1000.0, np.ones((100, 3)))
            if i == 2:
                print("writing", flush=True)  # three chunks appended: the test signals now
            time.sleep(0.01)  # paces the writes; no wait depends on it
    """
)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_killed_writer_process_leaves_no_partial_file(tmp_path, signum):
    """Ctrl-C (KeyboardInterrupt) removes the temporary file; a process ended by a signal
    it does not handle (SIGTERM in a plain Python process, SIGKILL) leaves it, never a
    partial file at the path, and the next writer of that path removes it."""
    path = tmp_path / "data.h5"
    path.write_bytes(b"previous run")
    child = subprocess.Popen(
        [sys.executable, "-c", _WRITE_FOREVER, str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        wait_for_line(child, "writing")
        assert len(os.listdir(tmp_path)) == 2  # the old file and the temporary one
        child.send_signal(signum)
        try:
            _, stderr = child.communicate(timeout=GUARD)
        except subprocess.TimeoutExpired:
            child.kill()
            pytest.fail(f"the writer still runs {GUARD:g} s after {signal.Signals(signum).name}; "
                        f"stderr:\n{child.communicate()[1]}")
    finally:
        child.kill()
        child.wait()
    assert child.returncode != 0
    assert path.read_bytes() == b"previous run"
    if signum == signal.SIGINT:
        assert "KeyboardInterrupt" in stderr
        assert os.listdir(tmp_path) == ["data.h5"]
        return
    assert child.returncode == -signum
    left = [name for name in os.listdir(tmp_path) if name != "data.h5"]
    assert len(left) == 1 and left[0].startswith(".data.h5.") and left[0].endswith(".part"), left
    write_chunks(path, [10])
    assert os.listdir(tmp_path) == ["data.h5"]
    assert read_sensor_data(path).n_samples == 10


def test_stale_part_files_are_only_those_of_dead_writers(tmp_path):
    path = tmp_path / "data.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".data.h5.{dead_pid}.0badcafe.part"
    mine = tmp_path / f".data.h5.{os.getpid()}.12345678.part"  # a writer that still runs
    other = tmp_path / f".other.h5.{dead_pid}.0badcafe.part"  # another output's
    for p in (stale, mine, other):
        p.write_bytes(b"half")
    assert stale_parts(path) == [stale]
    write_chunks(path, [5])
    assert sorted(os.listdir(tmp_path)) == sorted(["data.h5", mine.name, other.name])


# ----------------------------------------------------------------------------- estimates
def _estimates(m: int, start: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(start)
    a = rng.normal(size=(m, 3, 3))
    return {
        "time": start + 0.5 + np.arange(m),
        "p": rng.normal(scale=3e-7, size=(m, 3)),
        "p_covariance": 1e-24 * (a @ a.transpose(0, 2, 1)),
        "spin_frequency": 10 + rng.normal(scale=1e-6, size=m),
        "spin_frequency_std": np.full(m, 1e-6),
    }


def test_estimate_round_trip(tmp_path):
    path = tmp_path / "est.h5"
    parts = [_estimates(3), _estimates(4, start=3)]
    with EstimateWriter(path, method="ls", attrs={"block_duration": 1.0}) as out:
        for part in parts:
            out.append(**part)
        assert out.n_estimates == 7
    est = read_estimate(path)
    assert est.method == "ls" and est.attrs["block_duration"] == 1.0
    for name in parts[0]:
        assert same_bits(getattr(est, name), np.concatenate([p[name] for p in parts]))


def test_estimate_writer_is_atomic_and_checks_shapes(tmp_path):
    path = tmp_path / "est.h5"
    with pytest.raises(ValueError, match=r"p_covariance: expected shape \(n = 2, 3, 3\)"):
        with EstimateWriter(path, method="kf") as out:
            out.append(**{**_estimates(2), "p_covariance": np.zeros((2, 3))})
    assert os.listdir(tmp_path) == []
    with pytest.raises(InputValueError, match="method: expected a non-empty string, got ''"):
        EstimateWriter(path, method="")
    with pytest.raises(InputTypeError, match="method: expected a non-empty string, got 3"):
        EstimateWriter(path, method=3)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"@format": "mgrs-sensor-data"}, r"format: expected 'mgrs-estimate', got 'mgrs-sensor-data'"),
        ({"@method": None}, r"method: expected a root attribute, got none"),
        ({"@method": 3}, r"method: expected a string, got 3"),
        ({"p_covariance": np.zeros((4, 9))}, r"p_covariance: expected shape \(M = 4, 3, 3\), got \(4, 9\)"),
        ({"spin_frequency_std": None}, r"spin_frequency_std: expected a dataset, got nothing"),
    ],
)
def test_bad_estimate_file_is_rejected(tmp_path, change, match):
    path = tmp_path / "est.h5"
    items = {"@format": "mgrs-estimate", "@format_version": 1, "@method": "ls",
             **_estimates(4), **change}
    with h5py.File(path, "w") as f:
        for name, value in items.items():
            if value is not None:
                if name.startswith("@"):
                    f.attrs[name[1:]] = value
                else:
                    f[name] = value
    with pytest.raises(DataFileError, match=match):
        read_estimate(path)
