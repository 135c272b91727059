"""Physical models of the MGRS plant (paper Sec. II–VI).

Submodules: ``harmonics`` (spherical harmonics, Wigner d), ``testmass`` (shape A_lm),
``rigidbody`` (polhode motion of a symmetric body, Eq. 1–4), ``rotations`` (Euler angles,
matrices, quaternions), ``euler`` (the Euler equations integrated numerically),
``layouts`` (sensor layouts), ``sensors`` (S, S†, modes), ``noise`` (sensor noise,
drag-free residual, attitude jitter), ``noise_spectra`` (their model spectra),
``antialias`` (filter), ``readout`` (Eq. 10–14 and 20–21), ``plant`` (the streaming
plant), ``systematics`` (Sec. V.B), ``budget`` (error budget), ``spacecraft``,
``controller`` and ``dragfree`` (the drag-free loop), ``scenario`` (TOML scenarios),
``phase`` (long-run phase arithmetic), ``validation`` (the input checks).
"""

from .plant import Plant, PlantChunk, build_shape, sensor_direction, sensor_directions
from .scenario import (
    Scenario,
    ScenarioError,
    ScenarioTypeError,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)

__all__ = [
    "Plant",
    "PlantChunk",
    "Scenario",
    "ScenarioError",
    "ScenarioTypeError",
    "build_shape",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
    "sensor_direction",
    "sensor_directions",
]
