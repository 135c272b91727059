"""A C host for FMUs (``native/fmi_host.c``): what a C or C++ tool sees of an FMU.

It has no Python of its own and opens each FMU's library with ``dlopen(RTLD_NOW |
RTLD_LOCAL)``, as FMI Library, fmuCheck and OMSimulator do; :func:`run_c_host` can start it
with an empty environment (``env -i``). The tests run the project's FMUs in it, and
``mgrs bench fmu`` times the plant through it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["CHostRun", "HostedFmu", "compile_c_host", "run_c_host", "unzip_fmu"]

SOURCE = Path(__file__).with_name("native") / "fmi_host.c"
_KERNEL_CHOICE = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def compile_c_host(directory: str | Path) -> Path:
    """Compile the host into ``directory``; return the program's path."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("C compiler: expected cc or gcc on PATH to compile the C host")
    program = Path(directory) / "fmi_host"
    subprocess.run([cc, "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"), str(SOURCE), "-o", str(program),
                    "-ldl", "-lpthread"], check=True, capture_output=True, text=True)
    return program


@dataclass
class HostedFmu:
    """An FMU as the host takes it: the unzipped directory, its version and model
    identifier, its token, the Reals to set before initialisation and to print."""

    directory: Path
    version: int
    model: str
    token: str
    set_reals: dict[int, float] = field(default_factory=dict)
    set_integers: dict[int, int] = field(default_factory=dict)
    outputs: list[int] = field(default_factory=list)

    def spec(self) -> str:
        items = [str(self.version), str(self.directory), self.model, self.token]
        items += [f"r{vr}={value!r}" for vr, value in self.set_reals.items()]
        items += [f"i{vr}={int(value)}" for vr, value in self.set_integers.items()]
        return ",".join(items + [str(vr) for vr in self.outputs])


def unzip_fmu(path: str | Path, directory: str | Path | None = None) -> tuple[HostedFmu, dict[str, int]]:
    """Unzip the FMU at ``path`` (into ``directory``, default a new temporary one); return it
    as the host takes it, with no outputs listed yet, and its value references by name."""
    from fmpy import read_model_description

    md = read_model_description(str(path))
    target = Path(directory) if directory is not None else Path(tempfile.mkdtemp(prefix="mgrs_c_host_"))
    with zipfile.ZipFile(path) as archive:
        archive.extractall(target)
    version = 3 if md.fmiVersion.startswith("3") else 2
    fmu = HostedFmu(target.resolve(), version, md.coSimulation.modelIdentifier, md.guid)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


@dataclass
class CHostRun:
    """What one run printed: the exit status, each line of outputs as floats, the FMUs'
    messages and the host's own lines (stderr), and the wall time of the stepping loop [s]."""

    returncode: int
    rows: list[list[float]]
    stderr: str
    freed: bool
    step_wall: float | None


def run_c_host(program: str | Path, fmus: list[HostedFmu], step: float, steps: int, *, empty_environment: bool = True,
               quiet: bool = False, timeout: float = 300.0, environment: dict[str, str] | None = None,
               threads: bool = False) -> CHostRun:
    """Run ``program`` on ``fmus`` for ``steps`` steps of ``step`` [s]; with
    ``empty_environment`` under ``env -i`` plus ``environment``, if given, and this
    process's OpenBLAS kernel choice (``OPENBLAS_CORETYPE``, ``OPENBLAS_L2_SIZE``, where
    set), so that the host's numbers come from the same kernels as this process's. With
    ``threads`` each FMU lives in a thread of its own, all at once (see the host's notes)."""
    command = [str(program)] + (["-q"] if quiet else []) + (["-t"] if threads else []) + [repr(float(step)),
                                                                                       str(int(steps))]
    command += [f.spec() for f in fmus]
    if empty_environment:
        kept = {k: os.environ[k] for k in _KERNEL_CHOICE if k in os.environ}
        command = ["env", "-i"] + [f"{k}={v}" for k, v in {**kept, **(environment or {})}.items()] + command
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    lines = done.stdout.splitlines()
    freed = bool(lines) and lines[-1] == "freed"
    rows = [[float(x) for x in line.split()] for line in (lines[:-1] if freed else lines) if line.strip()]
    wall = None
    for line in done.stderr.splitlines():
        if line.startswith("stepped "):
            wall = float(line.split(" in ")[1].split()[0])
    return CHostRun(done.returncode, rows, done.stderr, freed, wall)
