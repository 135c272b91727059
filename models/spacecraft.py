"""Spacecraft (housing) translation relative to the free test mass, with its disturbances.

State per axis: p = x_TM − x_housing (the MC position relative to the housing, what the
sensors read, paper Eq. 24) and its rate. With spacecraft mass M, thrust command u, solar
radiation pressure f_srp and thruster noise f_n on the spacecraft, TM acceleration noise a_tm
and a parasitic TM–housing stiffness ω_s² (per unit TM mass; negative for the usual
electrostatic negative stiffness)::

    p̈ = −ω_s² p + a_tm − (u + f_srp + f_n) / M

:func:`updfcn` / :func:`outfcn` have python-control's ``nlsys`` form
``updfcn(t, x, u, params)`` with x = [p (3), ṗ (3)] and inputs u = [thrust (3) N,
disturbance force (3) N, TM acceleration (3) m/s²]; :func:`spacecraft_nlsys` returns the
``control.nlsys`` and :func:`linear_plant` the per-axis transfer function thrust → p,
G(s) = −1/(M (s² + ω_s²)).

Disturbance models (:class:`SpacecraftDisturbances`, drawn with seeded generators, one
stream per source so the same seed gives the same numbers):

- solar radiation pressure: mean force ``srp_force`` along ``srp_direction`` (default
  13.5 µN ≈ 4.5 µN/m² × 3 m², absorbing) plus a fluctuation of relative ASD
  ``srp_relative_asd`` (default 1e-3/√Hz, white: a conservative flat model of the solar
  irradiance fluctuation at mHz frequencies);
- thruster noise: white, ``thruster_asd`` per axis (default 0.1 µN/√Hz, colloid thrusters,
  ST7-DRS);
- TM acceleration noise: white, ``tm_acceleration_asd`` (default 3e-15 m/s²/√Hz, LISA);
- attitude jitter: the housing's small rotation vector [rad], one-sided ASD
  ``attitude_asd`` per axis (default 5 nrad/√Hz, the LISA instrument default), white or,
  with ``attitude_corner`` > 0, rolling off as f⁻² above it (``models.noise.AttitudeJitter``);
  it enters the sensor model through ξ^k, η^k (the plant's attitude input).

Thrust commands are limited per axis to ``[−thrust_max, thrust_max]`` (default 100 µN) by
:func:`saturate`, which also reports whether it clipped.

:class:`SpacecraftStepper` puts these together as a sampled system — the spacecraft FMU
(``MgrsSpacecraft``) steps it one sample at a time, the library drag-free loop
(``mgrs_fmu.runs.loop.run_dragfree``) one control period at a time. Sample i (time
t_i = i/fs) applies the limited command held over [t_i, t_{i+1}) with disturbance sample i
and ends at p(t_{i+1}); the attitude advances to sample i + 1. Both forms give the same
numbers bit for bit (the disturbance streams and ``RelativeMotion`` are chunk-invariant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .validation import fail, integer, non_negative, positive, real, real_array

__all__ = [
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
]


@dataclass(frozen=True)
class SpacecraftParameters:
    """Spacecraft and disturbance parameters (SI units; see the module notes).

    Attributes
    ----------
    mass : float
        Spacecraft mass M [kg].
    stiffness : float
        ω_s² of the TM-to-spacecraft coupling per unit TM mass; negative: destabilising [1/s²].
    thrust_max : float
        Thrust limit per axis [N].
    srp_force : float
        Mean solar radiation pressure force [N].
    srp_direction : tuple of 3 float
        Its direction in the housing frame, any non-zero length [1].
    srp_relative_asd : float
        Relative fluctuation of the SRP force [1/√Hz].
    thruster_asd : float
        Thruster noise per axis [N/√Hz].
    tm_acceleration_asd : float
        Stray acceleration noise of the TM [m/s²/√Hz].
    attitude_asd : float
        Attitude jitter per axis [rad/√Hz].
    attitude_corner : float
        Roll-off frequency of the jitter; 0: white [Hz].
    """

    mass: float = 480.0
    stiffness: float = -1e-6
    thrust_max: float = 100e-6
    srp_force: float = 13.5e-6
    srp_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    srp_relative_asd: float = 1e-3
    thruster_asd: float = 0.1e-6
    tm_acceleration_asd: float = 3e-15
    attitude_asd: float = 5e-9
    attitude_corner: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("mass", "kg"), ("thrust_max", "N")):
            positive(f"spacecraft.{name}", getattr(self, name), unit)
        for name, unit in (("srp_force", "N"), ("srp_relative_asd", "1/√Hz"), ("thruster_asd", "N/√Hz"),
                           ("tm_acceleration_asd", "m/s²/√Hz"), ("attitude_asd", "rad/√Hz"), ("attitude_corner", "Hz")):
            non_negative(f"spacecraft.{name}", getattr(self, name), unit)
        real("spacecraft.stiffness", self.stiffness, "1/s²")
        d = real_array("spacecraft.srp_direction", self.srp_direction, (3,))
        if np.linalg.norm(d) == 0:
            fail("spacecraft.srp_direction", "a non-zero 3-vector", list(self.srp_direction))


def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict | None = None) -> np.ndarray:
    """ẋ for x = [p, ṗ] (6,) and u = [thrust (3), force (3), a_tm (3)] (9,)."""
    params = params or {}
    mass = float(params.get("mass", SpacecraftParameters.mass))
    stiffness = float(params.get("stiffness", SpacecraftParameters.stiffness))
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    p, v = x[:3], x[3:6]
    thrust, force, a_tm = u[:3], u[3:6], u[6:9]
    return np.concatenate([v, -stiffness * p + a_tm - (thrust + force) / mass])


def outfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict | None = None) -> np.ndarray:
    """The MC position p (3,) [m]."""
    return np.asarray(x, dtype=float)[:3]


def spacecraft_nlsys(parameters: SpacecraftParameters | None = None):
    """The dynamics as a ``control.nlsys``: states p_x… v_z, inputs thrust_x…, force_x…,
    a_tm_x… (python-control allows no '.' in signal names), outputs p_x, p_y, p_z."""
    import control

    prm = parameters or SpacecraftParameters()
    axes = "xyz"
    return control.nlsys(
        updfcn, outfcn, states=[f"p_{a}" for a in axes] + [f"v_{a}" for a in axes],
        inputs=[f"thrust_{a}" for a in axes] + [f"force_{a}" for a in axes] + [f"a_tm_{a}" for a in axes],
        outputs=[f"p_{a}" for a in axes], params={"mass": prm.mass, "stiffness": prm.stiffness},
        name="spacecraft")


def linear_plant(parameters: SpacecraftParameters | None = None):
    """Per-axis transfer function thrust [N] → p [m]: −1/(M (s² + ω_s²))."""
    import control

    prm = parameters or SpacecraftParameters()
    return control.tf([-1.0 / prm.mass], [1.0, 0.0, prm.stiffness])


def saturate(command: np.ndarray, thrust_max: float) -> tuple[np.ndarray, bool]:
    """Clip each axis to ±``thrust_max`` [N]; also say whether any axis was clipped."""
    c = np.asarray(command, dtype=float)
    clipped = np.clip(c, -thrust_max, thrust_max)
    return clipped, bool(np.any(clipped != c))


@dataclass
class SpacecraftDisturbances:
    """Seeded disturbance streams at ``sample_rate`` [Hz] (see the module notes).

    :meth:`draw` returns (force on the spacecraft (n, 3) [N], TM acceleration (n, 3)
    [m/s²]); white noise of one-sided ASD A has per-sample deviation A·√(fs/2).
    :meth:`attitude` returns the next attitude angles (n, 3) [rad] from a stream of its own.

    Attributes
    ----------
    parameters : SpacecraftParameters
    sample_rate : float
        Rate of the streams [Hz].
    seed : int
        Seed of the four streams, one per source: solar-pressure fluctuation, thruster noise, TM
        acceleration, attitude [1].
    """

    parameters: SpacecraftParameters
    sample_rate: float
    seed: int
    _rngs: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        positive("sample_rate", self.sample_rate, "Hz")
        from .noise import AttitudeJitter

        children = np.random.SeedSequence(int(self.seed)).spawn(4)  # SRP, thrusters, TM acceleration, attitude
        self._rngs = [np.random.Generator(np.random.SFC64(c)) for c in children]
        prm = self.parameters
        if prm.attitude_corner >= 0.5 * self.sample_rate:
            fail("spacecraft.attitude_corner", f"a frequency below Nyquist = {0.5 * self.sample_rate:g} Hz",
                 prm.attitude_corner)
        self._attitude = AttitudeJitter(self.sample_rate, prm.attitude_asd, corner_frequency=prm.attitude_corner,
                                        rng=self._rngs[3])

    def attitude(self, n: int) -> np.ndarray:
        """The next ``n`` attitude samples, (n, 3) [rad]."""
        return self._attitude.draw(n)

    def draw(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        prm = self.parameters
        scale = math.sqrt(0.5 * self.sample_rate)
        direction = np.asarray(prm.srp_direction, dtype=float)
        direction = direction / np.linalg.norm(direction)
        srp_rel = 1.0 + prm.srp_relative_asd * scale * self._rngs[0].standard_normal(n)
        force = prm.srp_force * srp_rel[:, None] * direction[None, :]
        force = force + prm.thruster_asd * scale * self._rngs[1].standard_normal((n, 3))
        a_tm = prm.tm_acceleration_asd * scale * self._rngs[2].standard_normal((n, 3))
        return force, a_tm


class RelativeMotion:
    """p per axis from the acceleration a = a_tm − (u + f)/M held over each sample: the
    exact zero-order-hold discretisation of p̈ = −ω_s² p + a at ``sample_rate``, streamed
    (any chunking gives the same numbers). Starts at rest at ``p0`` [m]."""

    def __init__(self, parameters: SpacecraftParameters, sample_rate: float, p0: np.ndarray | None = None) -> None:
        from scipy import signal

        # scipy's zero-order hold directly (what control.c2d calls): the stepper, and the
        # spacecraft FMU, need no python-control
        num, den, _ = signal.cont2discrete(([1.0], [1.0, 0.0, parameters.stiffness]), 1.0 / sample_rate, method="zoh")
        self._b = np.trim_zeros(np.atleast_2d(np.asarray(num, dtype=float))[0], "f")
        self._a = np.asarray(den, dtype=float)
        self._b = np.concatenate([np.zeros(self._a.size - self._b.size), self._b])
        p0 = np.zeros(3) if p0 is None else np.asarray(p0, dtype=float)
        # initial conditions for a constant p0 with zero input
        self._zi = np.stack([signal.lfiltic(self._b, self._a, y=[p0[i]] * (self._a.size - 1)) for i in range(3)], axis=1)

    def step(self, acceleration: np.ndarray) -> np.ndarray:
        """p at the ends of the next samples, (n, 3) [m], for accelerations (n, 3) [m/s²]."""
        from scipy import signal

        a = np.asarray(acceleration, dtype=float)
        out, self._zi = signal.lfilter(self._b, self._a, a, axis=0, zi=self._zi)
        return out


class SpacecraftChunk(NamedTuple):
    """What :meth:`SpacecraftStepper.step_chunk` returns for n samples i … i + n − 1.

    p : (n, 3) [m], p(t_{i+1}) … p(t_{i+n}), the position at the end of each sample;
    attitude : (n, 3) [rad], attitude samples i … i + n − 1, the attitude at the start of
    each sample (what :attr:`SpacecraftStepper.attitude` showed before each single step).
    """

    p: np.ndarray
    attitude: np.ndarray


class SpacecraftStepper:
    """The spacecraft as a sampled system: thrust in, TM position and attitude out.

    Owns :class:`SpacecraftDisturbances` ``(parameters, sample_rate, seed=seed)``,
    :class:`RelativeMotion` ``(parameters, sample_rate)`` (at rest at p = 0) and the thrust
    limit (:func:`saturate`). Disturbance and attitude samples are drawn ``block`` at a time
    and buffered; the streams are chunk-invariant, so ``block`` changes nothing but when
    the draws happen. Supports ``copy.deepcopy`` (generators, filter states and buffers
    are copied: a copy continues bit for bit as the original would).

    Parameters
    ----------
    parameters : SpacecraftParameters
        Spacecraft and disturbance parameters (SI units).
    sample_rate : float
        Samples per second [Hz], > 0.
    seed : int
        Seed of the disturbance and attitude streams (keyword-only).
    block : int
        Disturbance samples drawn at once [1], >= 1 (default 1000, the FMU's).

    Attributes
    ----------
    p : numpy.ndarray
        (3,) [m], TM mass centre relative to the housing at the current time t_i (0 at the start).
    attitude : numpy.ndarray
        (3,) [rad], attitude sample i, the housing rotation vector at t_i (sample 0 at construction).
    saturated_steps : int
        Samples whose command was clipped by the thrust limit [1].
    index : int
        i, the number of samples stepped [1].

    Raises
    ------
    ValueError
        ``sample_rate`` not > 0, ``block`` not an integer >= 1, an attitude corner at or
        above Nyquist (from :class:`SpacecraftDisturbances`).
    """

    def __init__(self, parameters: SpacecraftParameters, sample_rate: float, *, seed: int, block: int = 1000) -> None:
        self._block = integer("block", block, minimum=1)
        self.parameters = parameters
        self._dist = SpacecraftDisturbances(parameters, sample_rate, seed=seed)
        self._motion = RelativeMotion(parameters, sample_rate)
        self._force = np.zeros((0, 3))
        self._a_tm = np.zeros((0, 3))
        self._att = np.zeros((0, 3))
        self._next = 0  # buffer row of sample i
        self._p = np.zeros(3)  # at rest
        self.saturated_steps = 0
        self.index = 0
        self._buffer(1)  # attitude sample 0

    @property
    def p(self) -> np.ndarray:
        """(3,) [m], p(t_i): the TM mass centre relative to the housing (a copy)."""
        return self._p.copy()

    @property
    def attitude(self) -> np.ndarray:
        """(3,) [rad], attitude sample i (a copy)."""
        return self._att[self._next].copy()

    def _buffer(self, n: int) -> None:
        """Hold at least ``n`` samples from sample i on, drawing whole blocks as needed."""
        have = self._att.shape[0] - self._next
        if have >= n:
            return
        count = -(-(n - have) // self._block) * self._block
        force, a_tm = self._dist.draw(count)
        att = self._dist.attitude(count)
        k = self._next
        self._force = np.concatenate([self._force[k:], force])
        self._a_tm = np.concatenate([self._a_tm[k:], a_tm])
        self._att = np.concatenate([self._att[k:], att])
        self._next = 0

    def step_chunk(self, thrust: np.ndarray, n: int) -> SpacecraftChunk:
        """Step ``n`` samples with one command held over them.

        Parameters
        ----------
        thrust : numpy.ndarray
            (3,) thrust command [N], finite; clipped per axis to ±``thrust_max``.
        n : int
            Samples to step [1], >= 0.

        Returns
        -------
        SpacecraftChunk
            p (n, 3) [m] at the end of each sample and the attitude (n, 3) [rad] at its
            start. Afterwards :attr:`p` is p(t_{i+n}), :attr:`attitude` sample i + n and
            :attr:`saturated_steps` has grown by n if the command was clipped.

        Raises
        ------
        ValueError
            ``thrust`` not 3 finite numbers, ``n`` not an integer >= 0.
        """
        n = integer("n", n, minimum=0)
        command = real_array("thrust", thrust, (3,), "N")
        applied, hit = saturate(command, self.parameters.thrust_max)
        self._buffer(n + 1)  # samples i … i + n − 1, and attitude sample i + n
        k = self._next
        force, a_tm, att = self._force[k:k + n], self._a_tm[k:k + n], self._att[k:k + n]
        p = self._motion.step(a_tm - (applied[None, :] + force) / self.parameters.mass)
        self._next = k + n
        self.index += n
        self.saturated_steps += n * int(hit)
        if n:
            self._p = p[-1].copy()
        return SpacecraftChunk(p, att.copy())

    def step(self, thrust: np.ndarray) -> None:
        """Step one sample: command ``thrust`` (3,) [N] (clipped to ±``thrust_max``) with
        disturbance sample i; then :attr:`p` is p(t_{i+1}) and :attr:`attitude` sample i + 1.

        Raises
        ------
        ValueError
            ``thrust`` not 3 finite numbers.
        """
        self.step_chunk(thrust, 1)
