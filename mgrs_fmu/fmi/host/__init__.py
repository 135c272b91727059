"""Running FMUs: the fixed-step master (:mod:`.master`, any FMI 2.0 or 3.0 Co-Simulation FMU
through fmpy), libcosim runs (:mod:`.libcosim`), system files (:mod:`.system`) and SSP
archives (:mod:`.ssp`), a C host without Python (:mod:`.c_host`), and ``mgrs fmu check``
(:mod:`.check`). fmpy and libcosimpy are imported only when a run needs them."""

from .c_host import compile_c_host, run_c_host, unzip_fmu
from .check import check_fmu
from .libcosim import LibcosimFmu, run_libcosim
from .master import Connection, FmuComponent, FmuError, Master, PythonComponent
from .ssp import export_ssp, run_ssp
from .system import System, load_system, run_system

__all__ = ["Connection", "FmuComponent", "FmuError", "LibcosimFmu", "Master", "PythonComponent", "System",
           "check_fmu", "compile_c_host", "export_ssp", "load_system", "run_c_host", "run_libcosim", "run_ssp", "run_system",
           "unzip_fmu"]
