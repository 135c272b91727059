"""Estimators of the test-mass mass centre and spin (paper Sec. VII).

``base``: the contract every estimator keeps (:class:`Estimator`) and the one estimates type
(:class:`Estimates`); ``equations``: the paper's Eq. 22–28 as pure functions;
``batch_ls``: the paper's batch least-squares algorithm (the reference);
``kalman``: a Kalman filter of the spin phase with all harmonics;
``polhode``: the undamped-polhode stage in front of either;
``spin_acquisition``: initial spin frequency by FFT-peak interpolation (Sec. VII.B);
``fir``: the Kalman output's low-pass and streaming decimator;
``metrics``: log-spaced ASD, MC noise floor (``spectra``), Cramér–Rao bound (``crlb``),
NEES and filtered truth (``scores``);
``factory``: an estimator by name, one acquisition rule for all callers;
``choices``: the names it takes (``METHODS``, ``POLHODE_MODES``);
``dropouts``: the schedule of intervals in which estimates are lost.

Every public name of a public submodule (its ``__all__``) is also a name of the package
(``estimators.make_estimator``, ``from estimators import METHODS``). The package imports
nothing itself: a name is looked up on first use (PEP 562) and imported from the submodule
whose ``__all__`` lists it, so ``import estimators.equations`` or ``from estimators import
METHODS`` loads that module alone. The submodules are those the package's directory holds;
their ``__all__`` lists are read from their source without importing them. ``metrics``
gathers the names of ``spectra``, ``crlb`` and ``scores``, which are their home.
"""

from __future__ import annotations

from models.lazy_package import lazy_exports

# ``metrics`` gathers the names of ``spectra``, ``crlb`` and ``scores``, which are their home.
__getattr__, __dir__ = lazy_exports(__name__, __path__, globals(), gatherers=("metrics",))
