"""Physical models of the MGRS plant (paper Sec. II–VI).

Submodules: ``harmonics`` (spherical harmonics, Wigner d), ``testmass`` (shape A_lm),
``rigidbody`` (polhode motion, Euler equations), ``sensors`` (layouts, S, modes),
``noise`` (sensor noise, drag-free residual, attitude jitter), ``antialias`` (filter),
``readout`` (Eq. 11–12 and 20–21), ``plant`` (the streaming plant), ``systematics``
(Sec. V.B), ``scenario`` (TOML scenarios), ``phase`` (long-run phase arithmetic).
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
