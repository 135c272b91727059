"""Files in and out: the HDF5 sensor-data and estimate files (the interchange format), atomic
writes, and the TOML helpers of the project's configuration files.

Modules
-------
``format``
    The format's names, attributes and dataset shapes; :class:`DataFileError`; the types the
    reader returns (:class:`SensorData`, :class:`SensorChunk`, :class:`Estimate`).
``reader``
    :func:`read_sensor_data`, :func:`iter_sensor_chunks`, :func:`read_estimate`: any file with
    the required items, whoever wrote it; a bad one is a :class:`DataFileError` naming the
    file and the item.
``writer``
    :class:`SensorDataWriter`, :class:`EstimateWriter`: chunked, streaming, atomic, and
    checked as the reader checks.
``atomic``
    Files built under a hidden ``.part`` name and renamed at the end; stale ``.part`` files
    of killed writers removed by the next writer of the same path.
``checks``
    The sample checks the reader and the writers share.
``tomlfiles``
    Reading the project's TOML files with one error format.

Nothing here installs signal handlers: a library user's process is left alone.
"""

from .atomic import AtomicH5Writer, atomic_path, remove_stale_parts, stale_parts
from .format import (
    DIRECTION_NORM_TOLERANCE,
    ESTIMATE_FORMAT,
    FORMAT_VERSION,
    SENSOR_DATA_FORMAT,
    TIME_TOLERANCE,
    DataFileError,
    Estimate,
    SensorChunk,
    SensorData,
)
from .reader import iter_sensor_chunks, read_estimate, read_sensor_data
from .writer import EstimateWriter, SensorDataWriter

__all__ = [
    "DIRECTION_NORM_TOLERANCE",
    "ESTIMATE_FORMAT",
    "FORMAT_VERSION",
    "SENSOR_DATA_FORMAT",
    "TIME_TOLERANCE",
    "AtomicH5Writer",
    "DataFileError",
    "Estimate",
    "EstimateWriter",
    "SensorChunk",
    "SensorData",
    "SensorDataWriter",
    "atomic_path",
    "iter_sensor_chunks",
    "read_estimate",
    "read_sensor_data",
    "remove_stale_parts",
    "stale_parts",
]
