"""Settings of the Kalman-filter estimator (:class:`KalmanConfig`, see
:mod:`estimators.kalman` for their roles) and the MC output filter they give
(:func:`output_filter_taps`); both are re-exported by :mod:`estimators.kalman`."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from models.validation import choice, fail, in_range, integer, non_negative, positive

from .choices import ATTITUDE_MODES
from .fir import kaiser_lowpass

__all__ = ["KalmanConfig", "output_filter_taps"]

_MODELS = ("auto", "constant", "drift")


@dataclass(frozen=True)
class KalmanConfig:
    """Settings of the Kalman-filter estimator (see the module notes for their roles).

    Attributes
    ----------
    block_duration : float
        Phase-measurement block [s].
    output_rate : float
        Rate of the output rows [Hz]; must divide the sample rate.
    acquisition_duration : float
        Data used for the initial frequency and template [s], >= ``block_duration``.
    n_harmonics : int or None
        Harmonics of the template [1]; None: all below Nyquist.
    spin_model : str
        ``"auto"`` (both models, weighted), ``"constant"`` or ``"drift"``.
    drift_prior : float
        1σ prior of the spin-down rate [Hz/s].
    drift_model_probability : float
        Prior probability of the spin-down model in ``"auto"`` [1], in (0, 1).
    frequency_noise : float
        Random-walk density of the spin frequency [Hz/√s]; 0: none.
    band_edge : float
        Upper edge of the MC band, where the output transfer is flat [Hz].
    attenuation : float
        FIR stop-band attenuation and pass-band ripple [dB].
    template_interval : float
        Time between template re-solves [s].
    noise_memory : float
        Memory of the noise estimates [s].
    initial_frequency : float or None
        Start from this spin frequency (checked against the data) instead of the FFT
        acquisition [Hz].
    attitude : str
        The attitude stage (:mod:`estimators.attitude_stage`): ``"off"``, ``"on"`` or ``"auto"``
        (on when the acquisition shows a tilt).
    attitude_bandwidth : float or None
        Pass band of the tilt's per-sample fit [Hz]; None: the spin frequency plus
        ``band_edge`` (the tilt whose harmonic-1 lines alias onto the MC band).

    Raises
    ------
    InputError
        A setting outside its domain, named with what was expected.
    """

    block_duration: float = 1.0
    output_rate: float = 10.0
    acquisition_duration: float = 3.0
    n_harmonics: int | None = None
    spin_model: str = "auto"
    drift_prior: float = 1e-8
    drift_model_probability: float = 0.1
    frequency_noise: float = 0.0
    band_edge: float = 1.0
    attenuation: float = 100.0
    template_interval: float = 10.0
    noise_memory: float = 200.0
    initial_frequency: float | None = None
    attitude: str = "off"
    attitude_bandwidth: float | None = None

    def __post_init__(self) -> None:
        units = {"block_duration": "s", "output_rate": "Hz", "acquisition_duration": "s", "band_edge": "Hz",
                 "attenuation": "dB", "template_interval": "s", "noise_memory": "s"}
        for name, unit in units.items():
            positive(name, getattr(self, name), unit)
        if self.n_harmonics is not None:
            integer("n_harmonics", self.n_harmonics, minimum=1)
        choice("spin_model", self.spin_model, _MODELS)
        choice("attitude", self.attitude, ATTITUDE_MODES)
        if self.attitude_bandwidth is not None:
            positive("attitude_bandwidth", self.attitude_bandwidth, "Hz")
        positive("drift_prior", self.drift_prior, "Hz/s")
        in_range("drift_model_probability", self.drift_model_probability, 0.0, 1.0, low_open=True, high_open=True)
        non_negative("frequency_noise", self.frequency_noise, "Hz/sqrt(s)")
        if self.initial_frequency is not None:
            positive("initial_frequency", self.initial_frequency, "Hz")
        if self.acquisition_duration < self.block_duration:
            fail("acquisition_duration", f"a duration >= block_duration ({self.block_duration:g} s)",
                 self.acquisition_duration)

    @classmethod
    def from_dict(cls, values: dict) -> KalmanConfig:
        """The settings of ``values`` (names of the fields), the others at their defaults."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            fail("KalmanConfig", f"settings among {', '.join(sorted(known))}", unknown[0])
        return cls(**values)


def output_filter_taps(sample_rate: float, config: KalmanConfig, spin_frequency: float) -> np.ndarray:
    """Taps [1] of the MC output filter: flat to ``band_edge``, stop band from
    min(spin frequency, output rate) − band_edge [Hz] (see the module notes).

    Raises
    ------
    InputValueError
        No transition band is left below the spin frequency and the output rate.
    """
    stop = min(spin_frequency, config.output_rate) - config.band_edge
    if stop <= config.band_edge:
        fail("band_edge", f"a transition band below the spin frequency {spin_frequency:g} Hz and the output rate "
             f"{config.output_rate:g} Hz", config.band_edge)
    return kaiser_lowpass(sample_rate, config.band_edge, stop, config.attenuation)
