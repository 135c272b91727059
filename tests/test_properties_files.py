"""Property-based tests (hypothesis) of the input handling: bad input gets a clear error
naming the item, good input is taken as it is.

- Sensor-data files (mgrs_fmu.io.read_sensor_data, iter_sensor_chunks): a valid minimal
  file written with plain h5py, re-encoded as other writers do (bytes for strings, doubles
  or 1-element arrays for numbers, float32 or big-endian data, chunked and compressed
  storage, unknown items) and given at most one defect drawn from a catalogue (a missing
  or unreadable item, a wrong shape, dtype or value, samples off the time grid, ±inf or an
  all-NaN sensor, K differing between ``z`` and ``sensor_direction``, not HDF5 at all).
  A valid file reads back as written; a bad one raises DataFileError whose message names
  the file and the defective item; nothing else is ever raised, and no numpy warning.
- ``mgrs estimate`` on those files (none can be estimated: too short, bad, or directions
  not spanning 3-D): exit status 2, one line on stderr naming the item, no traceback, no
  output file, a previous output file untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import string
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from _properties import FEW, SOME, numpy_warnings_are_errors
from hypothesis import given
from hypothesis import strategies as st

from mgrs_fmu import cli
from mgrs_fmu.io import DataFileError, iter_sensor_chunks, read_sensor_data


# ============================================================================ data files
_SAMPLE_RATES = (0.5, 1.0, 10.0, 100.0, 250.0, 1000.0, 1024.0, 4096.0)
"""Rates exact in float32, so that a float32 ``sample_rate`` attribute is the same rate."""

_ABSENT = object()
"""An item left out of the file."""

_Writer = Callable[[Any, str], None]


def _group(parent: h5py.Group, name: str) -> None:
    parent.create_group(name)


def _null_dataspace(parent: h5py.Group, name: str) -> None:
    parent.create_dataset(name, data=h5py.Empty("f8"))


def _dangling_link(parent: h5py.Group, name: str) -> None:
    parent[name] = h5py.SoftLink("/nowhere")


def _stored(array: np.ndarray, storage: str) -> _Writer:
    """Write ``array`` contiguous, chunked, or chunked and gzip-compressed."""
    def write(parent: h5py.Group, name: str) -> None:
        if storage == "contiguous" or array.size == 0:
            parent.create_dataset(name, data=array)
        else:
            parent.create_dataset(name, data=array, chunks=True,
                                  compression="gzip" if storage == "gzip" else None)
    return write


@dataclasses.dataclass
class _File:
    """A sensor-data file to write with plain h5py, and what a reader must make of it.

    ``items``: ``"@name"`` a root attribute, otherwise a dataset path; the value to store,
    a writer ``(parent, name)``, or _ABSENT.  ``bad``: the items a rejection may name
    (empty for a valid file).  ``time``, ``z``, ``direction``, ``truth``: what a reader
    returns for a valid file, as float64.
    """

    n: int
    k: int
    fs: float
    time: np.ndarray
    z: np.ndarray
    direction: np.ndarray
    items: dict[str, Any]
    truth: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    truth_group: bool = False
    text_attrs: dict[str, str] = dataclasses.field(default_factory=dict)
    bad: set[str] = dataclasses.field(default_factory=set)
    defect: str = ""
    raw: bytes | None = None  # write these bytes instead of an HDF5 file
    truncate: float | None = None  # keep this fraction of the file's bytes

    def write(self, path: Path) -> None:
        if self.raw is not None:
            path.write_bytes(self.raw)
            return
        with h5py.File(path, "w") as f:
            for name, value in self.items.items():
                if value is _ABSENT:
                    continue
                parent, key = (f.attrs, name[1:]) if name.startswith("@") else (f, name)
                if callable(value):
                    value(parent, key)
                else:
                    parent[key] = value
        if self.truncate is not None:
            data = path.read_bytes()
            path.write_bytes(data[: int(self.truncate * len(data))])


def _unit_rows(rng: np.random.Generator, k: int) -> np.ndarray:
    d = rng.normal(size=(k, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


_NAMES = st.text(alphabet=string.ascii_letters + string.digits + "_", min_size=1, max_size=10)


@st.composite
def _valid_files(draw) -> _File:
    """A valid file, in one of the encodings other writers use, with unknown items."""
    n = draw(st.integers(1, 40))
    k = draw(st.integers(1, 7))
    fs = draw(st.sampled_from(_SAMPLE_RATES))
    t0 = draw(st.one_of(st.sampled_from([0.0, 0.25, -2.0]), st.floats(-1e5, 1e5)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    coplanar = draw(st.booleans()) and k >= 3  # valid for the reader, not for an estimator
    if coplanar:
        angle = rng.uniform(0, 2 * np.pi, size=k)
        direction = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(k)])
    else:
        direction = _unit_rows(rng, k)
    z = rng.normal(scale=1e-9, size=(n, k))
    missing = rng.random((n, k)) < draw(st.sampled_from([0.0, 0.2, 0.7]))
    missing[rng.integers(0, n, size=k), np.arange(k)] = False  # a finite sample per sensor
    z[missing] = np.nan
    time = t0 + np.arange(n) / fs  # the reader's grid, to the bit

    storage = draw(st.sampled_from(["contiguous", "chunked", "gzip"]))
    time_types = ["<f8", ">f8"] + (["<f4"] if abs(t0) * fs + n <= 1000 else [])  # float32: 6e-8 relative
    time_w = time.astype(draw(st.sampled_from(time_types)))
    z_w = z.astype(draw(st.sampled_from(["<f8", ">f8", "<f4"])))
    dir_w = direction.astype(draw(st.sampled_from(["<f8", ">f8", "<f4"])))  # float32: norm off by 1e-7
    rates = [fs, np.float32(fs), np.array([fs])] + ([int(fs)] if fs.is_integer() else [])
    items: dict[str, Any] = {
        "@format": draw(st.sampled_from(["mgrs-sensor-data", np.bytes_(b"mgrs-sensor-data"),
                                         np.array([b"mgrs-sensor-data"])])),
        "@format_version": draw(st.sampled_from([1, 1.0, np.int32(1), np.uint8(1), np.array([1], np.int16)])),
        "@sample_rate": draw(st.sampled_from(rates)),
        "time": _stored(time_w, storage),
        "z": _stored(z_w, storage),
        "sensor_direction": dir_w,
    }
    f = _File(n, k, fs, time_w.astype(np.float64), z_w.astype(np.float64), dir_w.astype(np.float64), items)

    # Unknown items a reader must ignore, and the optional truth/ datasets.
    for attr in draw(st.lists(_NAMES.filter(lambda s: s not in ("format", "format_version", "sample_rate")),
                              max_size=3, unique=True)):
        value = draw(st.sampled_from(["text", "ünïcode", b"\xff\xfe", 7, 2.5, np.arange(4.0), h5py.Empty("f8")]))
        items["@" + attr] = value
        if isinstance(value, str):
            f.text_attrs[attr] = value
    for name in draw(st.lists(_NAMES.filter(lambda s: s not in ("time", "z", "sensor_direction", "truth")),
                              max_size=3, unique=True)):
        items[name] = draw(st.sampled_from([np.zeros(3), np.array([b"lab notes"]), _group, _dangling_link,
                                            h5py.SoftLink("/time")]))
    truth_shapes = {"p": (n, 3), "spin_frequency": (n,), "spin_phase": (n,)}
    for name in draw(st.lists(st.sampled_from([*truth_shapes, "polhode_angle"]), max_size=4, unique=True)):
        f.truth_group = True
        value = rng.normal(size=truth_shapes.get(name, (5,)))
        items[f"truth/{name}"] = value
        if name in truth_shapes:
            f.truth[name] = value
    return f


def _replace(f: _File, name: str, value: Any, *named: str) -> set[str]:
    f.items[name] = value
    return set(named) or {name.lstrip("@")}


# Each defect changes a valid file and returns the items a rejection may name: the changed
# one, or either of two that disagree (rows of time and z, K of z and sensor_direction).
def _missing_item(draw, f: _File) -> set[str]:
    name = draw(st.sampled_from(["@format", "@format_version", "@sample_rate", "time", "z", "sensor_direction"]))
    return _replace(f, name, _ABSENT)


def _bad_format(draw, f: _File) -> set[str]:
    value = draw(st.sampled_from(["mgrs-estimate", "", "MGRS-SENSOR-DATA", "mgrs-sensor-data ", 3, 1.5,
                                  np.array([b"mgrs-sensor-data", b"x"]), np.array([], dtype="S1"),
                                  h5py.Empty("S4")]))
    return _replace(f, "@format", value)


def _bad_version(draw, f: _File) -> set[str]:
    value = draw(st.sampled_from([2, 0, -1, 1.5, "1", True, np.nan, np.array([1, 1]), h5py.Empty("i4")]))
    return _replace(f, "@format_version", value)


def _bad_rate(draw, f: _File) -> set[str]:
    value = draw(st.sampled_from([0.0, -f.fs, np.nan, np.inf, -np.inf, "1000", True, complex(f.fs, 0.0),
                                  np.array([f.fs, f.fs]), h5py.Empty("f8")]))
    return _replace(f, "@sample_rate", value)


def _wrong_rate(draw, f: _File) -> set[str]:
    # A valid number that is not the rate of the samples: time is off its grid (N >= 2).
    factor = draw(st.floats(1.01, 1e3))
    rate = draw(st.sampled_from([f.fs * factor, f.fs / factor, 5e-324, 1e-310, 1e300]))
    return _replace(f, "@sample_rate", rate, "time", "sample_rate")


def _not_a_float_dataset(draw, f: _File) -> set[str]:
    name = draw(st.sampled_from(["time", "z", "sensor_direction"]))
    shape = {"time": f.time.shape, "z": f.z.shape, "sensor_direction": f.direction.shape}[name]
    strings = np.full(shape, "1.0", dtype=object)
    value = draw(st.sampled_from([
        _group, _null_dataspace, _dangling_link,
        np.ones(shape, np.int64), np.ones(shape, np.uint8), np.ones(shape, bool),
        np.ones(shape, np.complex128), np.full(shape, b"1.0"), np.zeros(shape, dtype=[("v", "f8")]),
        lambda parent, key: parent.create_dataset(key, data=strings, dtype=h5py.string_dtype()),
    ]))
    return _replace(f, name, value)


def _wrong_shape(draw, f: _File) -> set[str]:
    n, k = f.n, f.k
    choices = [
        ("time", np.zeros((n, 1))), ("time", np.float64(0.0)), ("time", np.zeros((n, 2))),
        ("z", np.zeros(n)), ("z", np.zeros((n, k, 1))),
        ("sensor_direction", np.zeros((k, 2))), ("sensor_direction", np.zeros((k, 4))),
        ("sensor_direction", np.zeros((k, 3, 1))),
    ]
    if k != n:
        choices.append(("z", np.ascontiguousarray(f.z.T)))  # column-major writers
    if k != 3:
        choices.append(("sensor_direction", np.ascontiguousarray(f.direction.T)))
    rows = [("time", f.time[0] + np.arange(n + 1) / f.fs), ("z", np.zeros((n + 1, k))), ("z", f.z[:-1])]
    name, value = draw(st.sampled_from(choices + rows))
    if any(value is v for _, v in rows):
        return _replace(f, name, value, "time", "z")
    return _replace(f, name, value)


def _k_mismatch(draw, f: _File) -> set[str]:
    rows = f.k + draw(st.sampled_from([-1, 1, 2]))
    direction = _unit_rows(np.random.default_rng(rows), rows)
    return _replace(f, "sensor_direction", direction, "sensor_direction", "z")


def _no_sensor(draw, f: _File) -> set[str]:
    f.items["sensor_direction"] = np.zeros((0, 3))
    return _replace(f, "z", np.zeros((f.n, 0)))


def _bad_direction(draw, f: _File) -> set[str]:
    direction = f.direction.copy()
    row = draw(st.integers(0, f.k - 1))
    scale = draw(st.one_of(st.floats(1 + 1e-5, 10.0), st.floats(0.01, 1 - 1e-5),
                           st.sampled_from([0.0, np.nan, np.inf, 1e200])))
    with np.errstate(invalid="ignore", over="ignore"):  # 0 x inf is the NaN wanted here
        direction[row] *= scale
    return _replace(f, "sensor_direction", direction)


def _bad_time(draw, f: _File) -> set[str]:
    time = f.time.copy()
    n = f.n
    kinds = ["non-finite"] + (["shifted", "swapped", "reversed", "repeated"] if n >= 2 else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "non-finite":
        time[draw(st.integers(0, n - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == "shifted":  # by 1 % to 10 sample periods: far beyond the 1e-3 tolerance
        time[draw(st.integers(1, n - 1))] += draw(st.sampled_from([-1, 1])) * draw(st.floats(0.01, 10.0)) / f.fs
    elif kind == "swapped":
        i, j = draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True))
        time[[i, j]] = time[[j, i]]
    elif kind == "reversed":
        time = time[::-1].copy()
    else:
        i = draw(st.integers(1, n - 1))
        time[i] = time[i - 1]
    return _replace(f, "time", time)


def _no_samples(draw, f: _File) -> set[str]:
    f.items["z"] = np.zeros((0, f.k))
    for name in [n for n in f.items if n.startswith("truth/")]:
        del f.items[name]
    return _replace(f, "time", np.zeros(0))


def _nan_sensor(draw, f: _File) -> set[str]:
    z = f.z.copy()
    z[:, draw(st.integers(0, f.k - 1))] = np.nan
    return _replace(f, "z", z)


def _infinite_sample(draw, f: _File) -> set[str]:
    z = f.z.copy()
    z[draw(st.integers(0, f.n - 1)), draw(st.integers(0, f.k - 1))] = draw(st.sampled_from([np.inf, -np.inf]))
    return _replace(f, "z", z)


def _bad_truth(draw, f: _File) -> set[str]:
    n = f.n
    name, value = draw(st.sampled_from([
        ("truth", np.zeros(3)), ("truth/p", np.zeros((n, 2))), ("truth/p", np.zeros((n + 1, 3))),
        ("truth/spin_frequency", np.ones(n, np.int32)), ("truth/spin_phase", _null_dataspace),
        ("truth/p", _dangling_link), ("truth/spin_phase", _group),
    ]))
    if name == "truth":
        for other in [n for n in f.items if n.startswith("truth/")]:
            del f.items[other]
    return _replace(f, name, value)


def _not_hdf5(draw, f: _File) -> set[str]:
    f.raw = draw(st.one_of(st.sampled_from([b"", b"time,z1\n0,1e-9\n", b"\x89HDF"]), st.binary(max_size=64)))
    return {"file"}


def _truncated(draw, f: _File) -> set[str]:
    f.truncate = draw(st.floats(0.0, 0.95))
    return {"file"}


_DEFECTS = (_missing_item, _bad_format, _bad_version, _bad_rate, _wrong_rate, _not_a_float_dataset, _wrong_shape,
            _k_mismatch, _no_sensor, _bad_direction, _bad_time, _no_samples, _nan_sensor, _infinite_sample,
            _bad_truth, _not_hdf5, _truncated)
_NEEDS_TWO_SAMPLES = (_wrong_rate,)


@st.composite
def sensor_files(draw, *, defect: bool | None = None) -> _File:
    """A valid file (``defect=False``), one with a defect (True), or either (None)."""
    f = draw(_valid_files())
    if defect is None:
        defect = draw(st.booleans())
    if defect:
        usable = [d for d in _DEFECTS if f.n >= 2 or d not in _NEEDS_TWO_SAMPLES]
        change = draw(st.sampled_from(usable))
        f.bad = change(draw, f)
        f.defect = change.__name__
    return f


def _named_item(error: DataFileError, path: Path) -> str:
    """The item a reader's message names: ``PATH: ITEM: expected ..., got ...``."""
    message = str(error)
    assert message.startswith(f"{path}: "), message
    rest = message[len(f"{path}: "):]
    assert ": expected " in rest and ", got " in rest, message
    return rest.split(": expected ", 1)[0]


def _read_all(path: Path, chunk: int) -> tuple[Any, list]:
    with numpy_warnings_are_errors():
        return read_sensor_data(path), list(iter_sensor_chunks(path, chunk))


@SOME
@given(sensor_files(), st.integers(1, 50))
def test_a_reader_takes_a_valid_file_as_written_and_names_the_item_of_a_bad_one(f, chunk):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.h5"
        f.write(path)
        if f.bad:
            with numpy_warnings_are_errors():
                with pytest.raises(DataFileError) as whole:
                    read_sensor_data(path)
                assert _named_item(whole.value, path) in f.bad, f.defect
                with pytest.raises(DataFileError) as streamed:
                    list(iter_sensor_chunks(path, chunk))
                assert _named_item(streamed.value, path) in f.bad, f.defect
                # The header-only read makes every check but the sample checks.
                try:
                    read_sensor_data(path, load=False)
                except DataFileError as error:
                    assert str(error) == str(whole.value)
                else:
                    assert _named_item(whole.value, path) in ("time", "z")
            return
        data, chunks = _read_all(path, chunk)
        header = read_sensor_data(path, load=False)

    n, k = f.n, f.k
    assert data.n_samples == n and data.n_sensors == k and header.n_samples == n
    assert isinstance(data.sample_rate, float) and data.sample_rate == f.fs == header.sample_rate
    for got, want, shape in ((data.time, f.time, (n,)), (data.z, f.z, (n, k)), (data.sensor_direction, f.direction, (k, 3)),
                             (header.sensor_direction, f.direction, (k, 3))):
        assert got.dtype == np.float64 and got.shape == shape
        assert np.array_equal(got, want, equal_nan=True)  # float32 widens exactly
    if f.truth_group:
        assert set(data.truth) == set(f.truth)
        for name, want in f.truth.items():
            assert np.array_equal(data.truth[name], want)
    else:
        assert data.truth is None
    assert data.attrs["format"] == "mgrs-sensor-data" and data.attrs["format_version"] == 1
    for name, value in f.text_attrs.items():
        assert data.attrs[name] == value
    assert [c.start for c in chunks] == list(range(0, n, chunk))
    assert np.array_equal(np.concatenate([c.time for c in chunks]), data.time)
    assert np.array_equal(np.concatenate([c.z for c in chunks]), data.z, equal_nan=True)


@FEW
@given(sensor_files(defect=False))
def test_other_encodings_and_unknown_items_read_as_the_plain_file(f):
    # What the format allows (data-format.md: any writer, unknown items ignored) changes
    # nothing of what is read: the same values written plainly (float64, str attributes,
    # only the required items and truth/) read back the same, bit for bit.
    plain = _File(f.n, f.k, f.fs, f.time, f.z, f.direction, {
        "@format": "mgrs-sensor-data", "@format_version": 1, "@sample_rate": float(f.fs),
        "time": f.time, "z": f.z, "sensor_direction": f.direction,
        **{f"truth/{name}": value for name, value in f.truth.items()},
    })
    with tempfile.TemporaryDirectory() as tmp:
        f.write(Path(tmp) / "lab.h5")
        plain.write(Path(tmp) / "plain.h5")
        lab, _ = _read_all(Path(tmp) / "lab.h5", 7)
        ours, _ = _read_all(Path(tmp) / "plain.h5", 7)
    assert lab.sample_rate == ours.sample_rate and lab.n_samples == ours.n_samples
    for name in ("time", "z", "sensor_direction"):
        a, b = getattr(lab, name), getattr(ours, name)
        assert a.dtype == b.dtype == np.float64 and a.tobytes() == b.tobytes(), name
    assert (lab.truth or {}).keys() == (ours.truth or {}).keys()
    for name in f.truth:
        assert lab.truth[name].tobytes() == ours.truth[name].tobytes()


# ============================================================================ mgrs estimate
def _estimate_item(f: _File) -> set[str]:
    """What ``mgrs estimate --method ls`` may name for ``f``: its defect, else why it
    cannot be estimated: directions not spanning 3-D, a rate giving fewer than 16 samples
    per 1 s batch, or fewer samples than one batch (every file here has at most 40)."""
    flat = f.k < 3 or np.linalg.matrix_rank(f.direction) < 3
    why = {"sensor_direction"} if flat else {"block_duration"} if f.fs < 16 else {"z"}
    if f.bad:  # the estimator is made at the first chunk, before the checks at the end
        return f.bad | (why - {"z"})
    return why


@FEW
@given(sensor_files(), st.booleans())
def test_mgrs_estimate_on_a_bad_file_is_one_line_exit_2_and_no_output(f, previous):
    with tempfile.TemporaryDirectory() as tmp:
        data_dir, out_dir = Path(tmp) / "in", Path(tmp) / "out"
        data_dir.mkdir()
        out_dir.mkdir()
        path, out = data_dir / "bad.h5", out_dir / "est.h5"
        f.write(path)
        if previous:
            out.write_bytes(b"previous estimate")
        stderr, stdout = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(stdout):
            status = cli.main(["estimate", str(path), "--method", "ls", "--output", str(out)])
        err = stderr.getvalue()
        assert status == 2, err
        assert err.startswith("mgrs: error: ") and err.count("\n") == 1 and "Traceback" not in err
        message = err[len("mgrs: error: "):].rstrip("\n")
        if message.startswith(f"{path}: "):
            message = message[len(f"{path}: "):]
        assert re.match(r"[\w/]+", message).group(0) in _estimate_item(f), (f.defect, err)
        assert sorted(p.name for p in out_dir.iterdir()) == (["est.h5"] if previous else [])
        if previous:
            assert out.read_bytes() == b"previous estimate"
