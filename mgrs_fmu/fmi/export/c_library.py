"""The FMUs' native C library (``native/mgrs_fmi.c``), compiled for this machine.

One C source serves both FMI versions (``-DMGRS_FMI_VERSION=2`` or ``3``) and every FMU
kind: it names no Python symbol and finds the FMU's Python at run time (see the source's
notes), so it needs only a C compiler and the FMI headers that fmpy ships — not Python's.
It is compiled once per process and version, on first use.
"""

from __future__ import annotations

import atexit
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["NativeBuildError", "binary_dir", "library", "SOURCE"]

SOURCE = Path(__file__).with_name("native") / "mgrs_fmi.c"
_BUILT: dict[int, Path] = {}
_WORK: list[str] = []


class NativeBuildError(OSError):
    """The native library could not be compiled; the message says what to install."""


def binary_dir(fmi_version: int) -> str:
    """The FMU's ``binaries/`` folder for this machine (FMI 2.0 and 3.0 names)."""
    if not sys.platform.startswith("linux"):
        raise NativeBuildError(f"platform: expected Linux (the native library uses dlopen and ELF), got {sys.platform}")
    machine = platform.machine()
    if fmi_version == 2:
        return "linux64" if sys.maxsize > 2**32 else "linux32"
    return {"x86_64": "x86_64-linux", "AMD64": "x86_64-linux", "aarch64": "aarch64-linux",
            "arm64": "aarch64-linux"}.get(machine, f"{machine}-linux")


def _headers() -> Path:
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    if not (headers / "fmi3Functions.h").is_file():
        raise NativeBuildError(f"FMI headers: expected fmi2Functions.h and fmi3Functions.h in {headers} (fmpy's c-code)")
    return headers


def library(fmi_version: int) -> Path:
    """Path of the compiled library for ``fmi_version`` (2 or 3)."""
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    if fmi_version in _BUILT and _BUILT[fmi_version].is_file():
        return _BUILT[fmi_version]
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise NativeBuildError("C compiler: expected cc or gcc on PATH (or CC set) to compile the FMU's native "
                               "library; install one (e.g. apt-get install gcc)")
    if not _WORK:
        _WORK.append(tempfile.mkdtemp(prefix="mgrs_native_"))
        atexit.register(shutil.rmtree, _WORK[0], True)
    out = Path(_WORK[0]) / f"mgrs_fmi{fmi_version}.so"
    command = [cc, "-std=c11", "-O2", "-fPIC", "-shared", "-fvisibility=default", "-Wall", "-Wno-format-truncation",
               f"-DMGRS_FMI_VERSION={fmi_version}", "-I", str(_headers()), str(SOURCE), "-o", str(out),
               "-ldl", "-lpthread"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise NativeBuildError(f"compiling the FMU's native library failed ({' '.join(command)}):\n{done.stderr}")
    _BUILT[fmi_version] = out
    return out
