"""Writing the project's objects as FMI 2.0 and 3.0 Co-Simulation FMUs: one builder for every
kind (:mod:`.builder`), the slaves as modules (:mod:`.slaves`), the FMI rules once
(:mod:`.runtime`), the model description from the slaves' declarations
(:mod:`.description`), and the native library any host loads (``native/mgrs_fmi.c``,
compiled by :mod:`.c_library`)."""

from .builder import (FMI_VERSIONS, KINDS, build_controller_fmu, build_estimator_fmu, build_fmu, build_plant_fmu,
                      build_spacecraft_fmu)
from .c_library import NativeBuildError

__all__ = ["FMI_VERSIONS", "KINDS", "NativeBuildError", "build_controller_fmu", "build_estimator_fmu", "build_fmu",
           "build_plant_fmu", "build_spacecraft_fmu"]
