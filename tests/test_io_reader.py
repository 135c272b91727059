"""Tests of mgrs_fmu.io's sensor-data reader on files from anywhere: a file that does not follow
the interchange format is rejected with an error naming the item (by the whole-file and the
streaming reader alike), and what other writers store (plain h5py, MATLAB's doubles, byte
strings, single precision, unknown items) is accepted."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from _sensor_files import DIRS, FS, K, same_bits, write_chunks

from mgrs_fmu.io import DataFileError, iter_sensor_chunks, read_sensor_data
from models.validation import InputError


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
    write_chunks(path, [2000])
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
    assert same_bits(data.time, np.arange(_N) / FS)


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
