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

import functools
import importlib
import re
from pathlib import Path
from types import ModuleType
from typing import Any

_NAMESPACES = ("metrics",)  # public submodules that gather other submodules' names
_ALL = re.compile(r"^__all__\s*=\s*(\[[^\]]*\])", re.MULTILINE)


@functools.cache
def _listing() -> dict[str, tuple[str, ...]]:
    """Each public submodule (by the files of the package's directory) → its ``__all__``, the
    list literal read from its source (from the module imported where it is not one)."""
    import ast

    listing: dict[str, tuple[str, ...]] = {}
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        if path.stem.startswith("_"):
            continue
        found = _ALL.search(path.read_text(encoding="utf-8"))
        try:
            names = ast.literal_eval(found.group(1)) if found else None
        except (ValueError, SyntaxError):
            names = None
        listing[path.stem] = tuple(names if names is not None else _submodule(path.stem).__all__)
    return listing


def _submodule(name: str) -> ModuleType:
    return importlib.import_module(f"{__name__}.{name}")


@functools.cache
def _home() -> dict[str, str]:
    """Public name → the submodule whose ``__all__`` lists it (each name listed once, the
    gathering namespaces aside)."""
    home: dict[str, str] = {}
    for sub, names in _listing().items():
        for name in () if sub in _NAMESPACES else names:
            if home.setdefault(name, sub) != sub:
                raise ImportError(f"{__name__}: {name!r} is listed in the __all__ of both "
                                  f"{__name__}.{home[name]} and {__name__}.{sub}")
    return home


def __getattr__(name: str) -> Any:
    if name == "__all__":
        return list(_home())
    if name in _listing():
        return _submodule(name)
    sub = _home().get(name)
    if sub is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_submodule(sub), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_listing(), *_home()})
