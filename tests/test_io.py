"""Tests of mgrs_fmu.io: the HDF5 sensor-data and estimate files of the interchange format."""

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

FS = 1000.0
DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
K = DIRS.shape[0]


def _samples(n: int, start: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """n samples from index ``start``: nm-scale z with a few NaN, and truth."""
    rng = np.random.default_rng(seed)
    z = rng.normal(scale=1e-9, size=(n, K))
    z[rng.random((n, K)) < 0.02] = np.nan
    return {
        "time": (start + np.arange(n)) / FS,
        "z": z,
        "p": rng.normal(scale=3e-7, size=(n, 3)),
        "spin_frequency": 10.0 + rng.normal(scale=1e-6, size=n),
        "spin_phase": rng.uniform(0, 2 * np.pi, size=n),
    }


def _write(path: Path, sizes: list[int], **kwargs) -> dict[str, np.ndarray]:
    """Write chunks of ``sizes`` samples; return everything written, concatenated."""
    chunks = []
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS, **kwargs) as out:
        start = 0
        for i, n in enumerate(sizes):
            chunks.append(_samples(n, start, seed=i))
            out.append(**chunks[-1])
            start += n
    return {name: np.concatenate([c[name] for c in chunks]) for name in chunks[0]}


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ----------------------------------------------------------------------------- round trip
def test_chunks_read_back_bit_identical(tmp_path):
    path = tmp_path / "data.h5"
    written = _write(path, [100, 1, 257], attrs={"seed": 7, "scenario": '{"a": 1}', "ok": True})
    data = read_sensor_data(path)
    assert data.n_samples == 358 and data.n_sensors == K
    assert data.duration == 358 / FS  # N / sample_rate, exactly
    assert data.sample_rate == FS
    assert _same_bits(data.time, written["time"])
    assert _same_bits(data.z, written["z"])  # NaNs included
    assert np.isnan(data.z).any()
    for name in ("p", "spin_frequency", "spin_phase"):
        assert _same_bits(data.truth[name], written[name])
    assert _same_bits(data.sensor_direction, DIRS)
    assert data.attrs["format"] == "mgrs-sensor-data" and data.attrs["format_version"] == 1
    assert data.attrs["seed"] == 7 and data.attrs["scenario"] == '{"a": 1}' and data.attrs["ok"]


def test_without_truth_has_no_truth_group(tmp_path):
    path = tmp_path / "data.h5"
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS, truth=False) as out:
        s = _samples(10)
        out.append(s["time"], s["z"])
    assert read_sensor_data(path).truth is None
    with h5py.File(path) as f:
        assert "truth" not in f


def test_iter_sensor_chunks_gives_the_whole_file_in_order(tmp_path):
    path = tmp_path / "data.h5"
    written = _write(path, [100, 150])
    chunks = list(iter_sensor_chunks(path, 37))
    assert [c.start for c in chunks] == list(range(0, 250, 37))
    assert [len(c.time) for c in chunks] == [37] * 6 + [28]
    assert _same_bits(np.concatenate([c.time for c in chunks]), written["time"])
    assert _same_bits(np.concatenate([c.z for c in chunks]), written["z"])
    assert _same_bits(np.concatenate([c.truth["p"] for c in chunks]), written["p"])


def test_load_false_reads_the_header_only(tmp_path):
    path = tmp_path / "data.h5"
    _write(path, [50])
    data = read_sensor_data(path, load=False)
    assert data.time is None and data.z is None and data.truth is None
    assert data.n_samples == 50 and data.n_sensors == K and data.sample_rate == FS


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=6))
def test_file_content_does_not_depend_on_chunking(sizes):
    # The streaming principle: the same samples in any chunks make the same datasets.
    whole = _samples(sum(sizes))
    whole["z"][0] = 1e-9  # no column of NaN only, which the writer refuses (tested below)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.h5"
        with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
            edges = np.cumsum([0, *sizes])
            for a, b in zip(edges[:-1], edges[1:]):
                out.append(**{name: value[a:b] for name, value in whole.items()})
        data = read_sensor_data(path)
    assert _same_bits(data.z, whole["z"]) and _same_bits(data.time, whole["time"])


def test_datasets_are_chunked_and_growable(tmp_path):
    # Bounded memory for a 1e5 s run at 1 kHz x 12 sensors: rows are appended to chunked,
    # unlimited datasets, never gathered in memory.
    path = tmp_path / "data.h5"
    _write(path, [10])
    with h5py.File(path) as f:
        for name in ("time", "z", "truth/p", "truth/spin_frequency", "truth/spin_phase"):
            ds = f[name]
            assert ds.maxshape[0] is None and ds.chunks is not None
            assert 10 * 1024 <= np.prod(ds.chunks) * ds.dtype.itemsize <= 1024**2


# ----------------------------------------------------------------------------- writer checks
def test_append_outside_with_block_raises(tmp_path):
    out = SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS)
    with pytest.raises(RuntimeError, match="not open"):
        out.append(**_samples(3))


def test_writer_is_single_use(tmp_path):
    out = SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS)
    with out:
        out.append(**_samples(3))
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
        out.append(**_samples(5))
        bad = {**_samples(5, start=5), **change}
        with pytest.raises(InputError, match=match):
            out.append(**bad)
        assert out.n_samples == 5
        out.append(**_samples(5, start=5))
    assert _same_bits(read_sensor_data(path).time, np.arange(10) / FS)


def test_truth_false_refuses_truth_arrays(tmp_path):
    with SensorDataWriter(tmp_path / "d.h5", sample_rate=FS, sensor_direction=DIRS, truth=False) as out:
        with pytest.raises(ValueError, match=r"truth=False: expected no truth arrays, got p"):
            out.append(**{**_samples(3), "spin_frequency": None, "spin_phase": None})
        out.append(**{**_samples(3), "p": None, "spin_frequency": None, "spin_phase": None})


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
                s = _samples(n, start)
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
        out.append(**_samples(10))
        assert not path.exists()
        assert len(os.listdir(tmp_path)) == 1  # the temporary file
    assert os.listdir(tmp_path) == ["data.h5"]


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_error_in_block_leaves_previous_file_untouched(tmp_path, error):
    path = tmp_path / "data.h5"
    path.write_bytes(b"previous run")
    with pytest.raises(type(error)):
        with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS) as out:
            out.append(**_samples(10))
            raise error
    assert path.read_bytes() == b"previous run"
    assert os.listdir(tmp_path) == ["data.h5"]


def test_a_library_writer_leaves_the_signal_handlers_alone(tmp_path):
    """Signal handling belongs to the program (the ``mgrs`` command), not to a library
    call: inside and after a writer's block SIGINT and SIGTERM have the handlers they had."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with SensorDataWriter(tmp_path / "data.h5", sample_rate=FS, sensor_direction=DIRS) as out:
        out.append(**_samples(10))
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
    _write(path, [10])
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
    _write(path, [5])
    assert sorted(os.listdir(tmp_path)) == sorted(["data.h5", mine.name, other.name])


# ----------------------------------------------------------------------------- reader checks
_N = 50


def _raw(path: Path, changes: dict | None = None) -> None:
    """A valid minimal sensor-data file written with h5py alone, with ``changes``:
    ``"@name"`` for a root attribute, a path for a dataset, None to leave an item out,
    ``h5py.Group`` to put an empty group there."""
    rng = np.random.default_rng(1)
    items = {
        "@format": "mgrs-sensor-data",
        "@format_version": 1,
        "@sample_rate": FS,
        "time": np.arange(_N) / FS,
        "z": rng.normal(scale=1e-9, size=(_N, K)),
        "sensor_direction": DIRS,
    }
    items.update(changes or {})
    with h5py.File(path, "w") as f:
        for name, value in items.items():
            if value is None:
                continue
            if name.startswith("@"):
                f.attrs[name[1:]] = value
            elif value is h5py.Group:
                f.create_group(name)
            else:
                f[name] = value


def _with(name: str, edit) -> np.ndarray:
    """The valid value of dataset ``name`` of :func:`_raw`, changed by ``edit``."""
    rng = np.random.default_rng(1)
    base = {"time": np.arange(_N) / FS, "z": rng.normal(scale=1e-9, size=(_N, K))}[name]
    edit(base)
    return base


def _set(index, value):
    def edit(array):
        array[index] = value

    return edit


_BAD_FILES = {
    "no format": ({"@format": None}, r"format: expected a root attribute, got none"),
    "no format_version": ({"@format_version": None}, r"format_version: expected a root attribute"),
    "no sample_rate": ({"@sample_rate": None}, r"sample_rate: expected a root attribute"),
    "wrong format": (
        {"@format": "mgrs-estimate"}, r"format: expected 'mgrs-sensor-data', got 'mgrs-estimate'"
    ),
    "format_version 2": ({"@format_version": 2}, r"format_version: expected 1, got 2"),
    "negative sample_rate": (
        {"@sample_rate": -5.0}, r"sample_rate: expected a finite number > 0 \[Hz\], got -5.0"
    ),
    "text sample_rate": ({"@sample_rate": "fast"}, r"sample_rate: expected .*, got 'fast'"),
    "no time": ({"time": None}, r"time: expected a dataset, got nothing"),
    "no z": ({"z": None}, r"z: expected a dataset, got nothing"),
    "no sensor_direction": ({"sensor_direction": None}, r"sensor_direction: expected a dataset"),
    "time is a group": ({"time": h5py.Group}, r"time: expected a dataset, got a Group"),
    "time 2-D": ({"time": np.zeros((_N, 1))}, r"time: expected shape \(N,\), got \(50, 1\)"),
    "z 1-D": ({"z": np.zeros(_N)}, r"z: expected shape \(N, K\) with N = 50 as in time, got \(50,\)"),
    "z rows": ({"z": np.zeros((_N - 1, K))}, r"z: expected shape \(N, K\) .* got \(49, 6\)"),
    "z transposed": ({"z": np.zeros((K, _N))}, r"z: expected shape .* got \(6, 50\) \(transposed\?"),
    "z no column": ({"z": np.zeros((_N, 0)), "sensor_direction": np.zeros((0, 3))},
                    r"z: expected at least 1 sensor column"),
    "K mismatch": (
        {"sensor_direction": DIRS[:4]},
        r"sensor_direction: expected shape \(K, 3\) with K = 6 as in z, got \(4, 3\)",
    ),
    "integer z": ({"z": np.ones((_N, K), dtype=np.int64)},
                  r"z: expected floating-point values, got dtype int64"),
    "string time": ({"time": np.array([b"t"] * _N)}, r"time: expected floating-point values, got dtype \|S1"),
    "complex direction": ({"sensor_direction": DIRS.astype(complex)},
                          r"sensor_direction: expected floating-point values, got dtype complex128"),
    "non-unit direction": (
        {"sensor_direction": DIRS * [[1.001], [1], [1], [1], [1], [1]]},
        r"sensor_direction: expected unit vectors \(\|norm - 1\| <= 1e-06\), got norm 1.001.* row 0",
    ),
    "NaN direction": ({"sensor_direction": np.where(DIRS == 1, np.nan, DIRS)},
                      r"sensor_direction: expected unit vectors.*got norm nan"),
    "skipped sample": (
        {"time": _with("time", _set(slice(20, None), np.arange(20, _N) / FS + 1 / FS))},
        r"time: expected uniform samples at 1/sample_rate = 0.001 s .* time\[20\] = 0.02 s, got 0.021 s",
    ),
    "sample_rate off": ({"@sample_rate": 1001.0}, r"time: expected uniform samples at 1/sample_rate"),
    "NaN time": ({"time": _with("time", _set(7, np.nan))}, r"time: expected uniform .* got nan s"),
    "all-NaN column": (
        {"z": _with("z", _set((slice(None), 3), np.nan))},
        r"z: expected at least one finite sample in every sensor column, got only NaN in column\(s\) \[3\]",
    ),
    "inf in z": ({"z": _with("z", _set((9, 1), -np.inf))}, r"z: expected finite values or NaN .* z\[9, 1\] = -inf"),
    "no samples": ({"time": np.zeros(0), "z": np.zeros((0, K))}, r"time: expected at least 1 sample"),
    "truth a dataset": ({"truth": np.zeros(3)}, r"truth: expected a group, got a Dataset"),
    "truth/p shape": ({"truth/p": np.zeros((_N, 2))}, r"truth/p: expected shape \(N = 50, 3\), got \(50, 2\)"),
    "truth/spin_phase rows": ({"truth/spin_phase": np.zeros(_N + 1)},
                              r"truth/spin_phase: expected shape \(N = 50,\), got \(51,\)"),
    "truth/p integer": ({"truth/p": np.zeros((_N, 3), dtype=np.int32)},
                        r"truth/p: expected floating-point values, got dtype int32"),
}


@pytest.mark.parametrize(("changes", "match"), _BAD_FILES.values(), ids=_BAD_FILES.keys())
def test_bad_file_is_rejected_naming_the_item(tmp_path, changes, match):
    path = tmp_path / "bad.h5"
    _raw(path, changes)
    with pytest.raises(DataFileError, match=match) as caught:
        read_sensor_data(path)
    assert str(caught.value).startswith(f"{path}: ")
    # one error family with models.validation; the file and the item are attributes too
    assert isinstance(caught.value, InputError) and isinstance(caught.value, ValueError)
    assert caught.value.path == str(path)
    assert str(caught.value) == f"{path}: {caught.value.item}: expected {caught.value.expected}, got {caught.value.got}"
    with pytest.raises(DataFileError, match=match):  # the streaming reader checks as much
        for _ in iter_sensor_chunks(path, 16):
            pass


def test_load_false_leaves_sample_checks_to_the_chunk_reader(tmp_path):
    path = tmp_path / "bad.h5"
    _raw(path, _BAD_FILES["all-NaN column"][0])
    assert read_sensor_data(path, load=False).n_samples == _N
    with pytest.raises(DataFileError, match="only NaN"):
        list(iter_sensor_chunks(path, 16))


def test_not_hdf5_is_rejected(tmp_path):
    path = tmp_path / "data.h5"
    path.write_text("time,z1\n0,1\n")
    with pytest.raises(DataFileError, match=r"data.h5: file: expected an HDF5 file, got a file without"):
        read_sensor_data(path)


def test_truncated_hdf5_is_rejected(tmp_path):
    path = tmp_path / "data.h5"
    _write(path, [2000])
    path.write_bytes(path.read_bytes()[:4096])
    with pytest.raises(DataFileError, match=r"file: expected a readable HDF5 file, got .*truncated"):
        read_sensor_data(path)


def test_missing_file_is_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_sensor_data(tmp_path / "nothing.h5")
    with pytest.raises(IsADirectoryError):
        read_sensor_data(tmp_path)


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_iter_sensor_chunks_needs_a_positive_integer(tmp_path, n):
    with pytest.raises(InputError, match=r"n: expected an integer( >= 1)?, got"):
        iter_sensor_chunks(tmp_path / "not-even-opened.h5", n)


# ----------------------------------------------------------------------------- other writers
def test_minimal_file_from_plain_h5py_is_accepted(tmp_path):
    path = tmp_path / "lab.h5"
    _raw(path)
    data = read_sensor_data(path)
    assert data.n_samples == _N and data.n_sensors == K and data.truth is None
    assert _same_bits(data.time, np.arange(_N) / FS)


@pytest.mark.parametrize(
    "changes",
    [
        # what other writers store: fixed-length byte strings, doubles for every number
        # (MATLAB), 1-element arrays, an integer rate, single precision data
        {"@format": np.bytes_(b"mgrs-sensor-data"), "@format_version": 1.0},
        {"@format_version": np.array([1], dtype=np.int32), "@sample_rate": np.array([FS])},
        {"@sample_rate": 1000},
        {"z": np.random.default_rng(2).normal(size=(_N, K)).astype(np.float32),
         "sensor_direction": DIRS.astype(np.float32), "time": np.arange(_N, dtype=np.float32) / FS},
        # six decimals typed by hand: the norm is off by 5e-7
        {"sensor_direction": np.array([[0.57735] * 3, [-0.57735] * 3, *DIRS[2:]])},
    ],
    ids=["bytes-and-double", "arrays", "int-rate", "float32", "six-decimals"],
)
def test_other_writers_encodings_are_accepted(tmp_path, changes):
    path = tmp_path / "lab.h5"
    _raw(path, changes)
    data = read_sensor_data(path)
    assert data.sample_rate == FS and data.z.dtype == np.float64
    if "z" in changes:  # float32 widens exactly
        assert np.array_equal(data.z, changes["z"].astype(np.float64))


def test_unknown_items_are_ignored(tmp_path):
    path = tmp_path / "lab.h5"
    _raw(path, {
        "@operator": "night shift",
        "@temperature": np.array([293.1, 293.2]),
        "housing_temperature": np.zeros(7),
        "lab/notes": np.array([b"x"]),
        "lab/more": h5py.Group,
        "truth/spin_phase": np.zeros(_N),
        "truth/polhode_angle": np.zeros(3),  # unknown truth item, any shape
    })
    data = read_sensor_data(path)
    assert data.attrs["operator"] == "night shift"
    assert list(data.truth) == ["spin_phase"]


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
        assert _same_bits(getattr(est, name), np.concatenate([p[name] for p in parts]))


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
