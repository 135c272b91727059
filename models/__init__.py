"""Physical models of the MGRS plant (paper Sec. II–VI).

Submodules: ``harmonics`` (spherical harmonics, Wigner d), ``testmass`` (shape A_lm),
``rigidbody`` (polhode motion of a symmetric body, Eq. 1–4), ``rotations`` (Euler angles,
matrices, quaternions), ``euler`` (the Euler equations integrated numerically),
``layouts`` (sensor layouts), ``sensors`` (S, S†, modes), ``noise`` (sensor noise,
drag-free residual, attitude jitter), ``noise_spectra`` (their model spectra),
``antialias`` (filter), ``readout`` (Eq. 10–14 and 20–21), ``synthesis`` (the lines' fast
synthesis), ``damped_polhode`` (Eq. 11–12 along a decaying θ_p), ``plant`` (the streaming
plant), ``systematics`` (Sec. V.B), ``budget`` (error budget), ``spacecraft``,
``controller`` and ``dragfree`` (the drag-free loop), ``scenario`` (scenarios: the
parameter sets), ``scenario_toml`` (scenario files), ``phase`` (long-run phase
arithmetic), ``validation`` (the input checks).

Every public name of a submodule (its ``__all__``) is also a name of the package
(``models.Plant``, ``from models import pseudo_inverse``). The package imports nothing
itself: a name is looked up on first use (PEP 562) and imported from the one submodule
whose ``__all__`` lists it, so ``import models.validation`` loads that module alone, not
scipy or finufft. The submodules are those the package's directory holds; their ``__all__``
lists are read from their source without importing them.
"""

from __future__ import annotations

from .lazy_package import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, __path__, globals())
