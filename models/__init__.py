"""Physical models of the MGRS plant (paper Sec. II–VI).

Submodules: ``harmonics`` (spherical harmonics, Wigner d), ``testmass`` (shape A_lm),
``rigidbody`` (polhode motion of a symmetric body, Eq. 1–4), ``rotations`` (Euler angles,
matrices, quaternions), ``euler`` (the Euler equations integrated numerically),
``layouts`` (sensor layouts), ``sensors`` (S, S†, modes), ``noise`` (sensor noise,
drag-free residual, attitude jitter), ``noise_spectra`` (their model spectra),
``antialias`` (filter), ``readout`` (Eq. 10–14 and 20–21), ``damped_polhode`` (Eq. 11–12
along a decaying θ_p), ``plant`` (the streaming plant), ``systematics`` (Sec. V.B), ``budget`` (error budget), ``spacecraft``,
``controller`` and ``dragfree`` (the drag-free loop), ``scenario`` (TOML scenarios),
``phase`` (long-run phase arithmetic), ``validation`` (the input checks).

Every public name of the submodules is also a name of the package (``models.Plant``,
``models.pseudo_inverse``), imported from the module that defines it.
"""

from .validation import (
    choice, fail, generator, in_range, InputError, InputShapeError, InputTypeError, InputValueError, integer,
    non_negative, positive, real, real_array, show, unit_vectors,
)
from .harmonics import (
    evaluate_surface, legendre_columns, sph_harm_columns, wigner_d_columns,
)
from .testmass import (
    degree_norm, degree_rms, mc_offset, rough_shape, shape_from_table, TestMassShape,
)
from .rotations import (
    euler_from_rotation, quaternion_product, quaternion_to_rotation, rotation_from_euler, rotation_to_quaternion,
)
from .euler import (
    EulerSolution, initial_state, integrate_euler, STEPS_PER_SPIN_PERIOD, torque_free_rhs,
)
from .rigidbody import (
    approximate_polhode_rate, principal_moments, ratio_k2, symmetric_rates, SymmetricMotion,
)
from .layouts import (
    custom_layout, even_layout, icosahedral_layout, layout, MAX_CONDITION_NUMBER, octahedral_layout,
    UNIT_NORM_TOLERANCE,
)
from .sensors import (
    calibration_mode, DIRECTION_NORM_TOLERANCE, geometry_matrix, layout_anisotropy, mc_noise_floor,
    opposing_pairs, pseudo_inverse, science_geometry_matrix, science_mode,
)
from .noise_spectra import (
    drag_free_residual_psd, drag_free_residual_rms, psd_confidence_band, sensor_noise_psd, white_noise_sigma,
)
from .noise import (
    AttitudeJitter, DragFreeResidual, ScienceSignal, SensorNoise,
)
from .antialias import (
    anti_alias_filter, AntiAliasFilter, butterworth_response, FilterState, NoFilter,
)
from .readout import (
    direct_output, full_harmonics, full_output, inertial_frame, inertial_surface, LineSeries, mc_projection,
    polhode_average, polhode_band, precession_average, rotate_about, simplified_harmonics, simplified_output,
    UniformSpinSynth,
)
from .damped_polhode import (
    block_samples, block_terms, DampedLines, derivative_bound, filtered_taylor, TAYLOR_ORDER, taylor_harmonics,
)
from .plant import (
    build_shape, Plant, PlantChunk, sensor_direction, sensor_directions,
)
from .systematics import (
    angular_rate_limit, annual_attitude_rate, attitude_coupling, attitude_jitter_bound, attitude_mc_asd,
    attitude_mc_transfer, attitude_sensitivity, attitude_sensitivity_rss, harmonic_angular_size,
    legendre_at_zero, SCIENCE_BAND, SCIENCE_REQUIREMENT, slope_from_surface, systematics_report,
)
from .budget import (
    budget_requirements, BudgetInputs, Contribution, error_budget, OPTICAL_PATH_BUDGET,
)
from .spacecraft import (
    linear_plant, outfcn, RelativeMotion, saturate, spacecraft_nlsys, SpacecraftChunk, SpacecraftDisturbances,
    SpacecraftParameters, SpacecraftStepper, updfcn,
)
from .controller import (
    DiscreteController, HeldController,
)
from .dragfree import (
    design, DragFreeDesign, margins,
)
from .scenario import (
    AntiAliasConfig, AttitudeConfig, MotionConfig, Scenario, ScenarioError, ScenarioTypeError, SensorConfig,
    SignalLine, SimulationConfig, SpinConfig, TestMassConfig,
)
from .scenario_toml import (
    load_scenario, scenario_from_dict, scenario_to_toml,
)
from .phase import (
    split_rate, wrapped_phase,
)

__all__ = [
    "InputError",
    "InputTypeError",
    "InputValueError",
    "InputShapeError",
    "show",
    "fail",
    "real",
    "positive",
    "non_negative",
    "in_range",
    "integer",
    "choice",
    "real_array",
    "unit_vectors",
    "generator",
    "evaluate_surface",
    "legendre_columns",
    "sph_harm_columns",
    "wigner_d_columns",
    "TestMassShape",
    "degree_norm",
    "degree_rms",
    "mc_offset",
    "rough_shape",
    "shape_from_table",
    "euler_from_rotation",
    "quaternion_product",
    "quaternion_to_rotation",
    "rotation_from_euler",
    "rotation_to_quaternion",
    "STEPS_PER_SPIN_PERIOD",
    "EulerSolution",
    "initial_state",
    "integrate_euler",
    "torque_free_rhs",
    "SymmetricMotion",
    "TAYLOR_ORDER",
    "DampedLines",
    "block_samples",
    "block_terms",
    "derivative_bound",
    "filtered_taylor",
    "taylor_harmonics",
    "approximate_polhode_rate",
    "principal_moments",
    "ratio_k2",
    "symmetric_rates",
    "MAX_CONDITION_NUMBER",
    "UNIT_NORM_TOLERANCE",
    "custom_layout",
    "even_layout",
    "icosahedral_layout",
    "layout",
    "octahedral_layout",
    "DIRECTION_NORM_TOLERANCE",
    "geometry_matrix",
    "pseudo_inverse",
    "mc_noise_floor",
    "layout_anisotropy",
    "opposing_pairs",
    "science_mode",
    "calibration_mode",
    "science_geometry_matrix",
    "drag_free_residual_psd",
    "drag_free_residual_rms",
    "psd_confidence_band",
    "sensor_noise_psd",
    "white_noise_sigma",
    "SensorNoise",
    "DragFreeResidual",
    "AttitudeJitter",
    "ScienceSignal",
    "AntiAliasFilter",
    "FilterState",
    "NoFilter",
    "anti_alias_filter",
    "butterworth_response",
    "LineSeries",
    "mc_projection",
    "UniformSpinSynth",
    "direct_output",
    "full_harmonics",
    "full_output",
    "inertial_frame",
    "inertial_surface",
    "polhode_average",
    "polhode_band",
    "precession_average",
    "rotate_about",
    "simplified_harmonics",
    "simplified_output",
    "Plant",
    "PlantChunk",
    "build_shape",
    "sensor_direction",
    "sensor_directions",
    "legendre_at_zero",
    "attitude_sensitivity",
    "attitude_sensitivity_rss",
    "attitude_jitter_bound",
    "angular_rate_limit",
    "harmonic_angular_size",
    "annual_attitude_rate",
    "slope_from_surface",
    "attitude_coupling",
    "attitude_mc_transfer",
    "attitude_mc_asd",
    "systematics_report",
    "SCIENCE_REQUIREMENT",
    "SCIENCE_BAND",
    "OPTICAL_PATH_BUDGET",
    "BudgetInputs",
    "Contribution",
    "budget_requirements",
    "error_budget",
    "RelativeMotion",
    "SpacecraftChunk",
    "SpacecraftDisturbances",
    "SpacecraftParameters",
    "SpacecraftStepper",
    "linear_plant",
    "outfcn",
    "saturate",
    "spacecraft_nlsys",
    "updfcn",
    "DiscreteController",
    "HeldController",
    "DragFreeDesign",
    "design",
    "margins",
    "AntiAliasConfig",
    "AttitudeConfig",
    "MotionConfig",
    "Scenario",
    "ScenarioError",
    "ScenarioTypeError",
    "SensorConfig",
    "SignalLine",
    "SimulationConfig",
    "SpinConfig",
    "TestMassConfig",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
    "split_rate",
    "wrapped_phase",
]
