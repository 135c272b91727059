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

import functools
import importlib
from types import ModuleType
from typing import Any


@functools.cache
def _submodules() -> tuple[str, ...]:
    """The submodules' names, as the package's directory lists them."""
    import pkgutil

    return tuple(sorted(info.name for info in pkgutil.iter_modules(__path__)))


def _submodule(name: str) -> ModuleType:
    return importlib.import_module(f"{__name__}.{name}")


def _public_names(sub: str) -> list[str]:
    """The ``__all__`` of submodule ``sub``: the list literal read from its source, or, where
    no source is shipped or the list is not a literal, from the module imported."""
    import ast
    import importlib.util
    import re

    spec = importlib.util.find_spec(f"{__name__}.{sub}")
    source = spec.loader.get_source(spec.name) if spec is not None and spec.loader is not None else None
    found = re.search(r"^__all__\s*=\s*(\[[^\]]*\])", source or "", re.MULTILINE)
    if found:
        try:
            return list(ast.literal_eval(found.group(1)))
        except (ValueError, SyntaxError):
            pass
    return list(_submodule(sub).__all__)


@functools.cache
def _home() -> dict[str, str]:
    """Public name → the submodule whose ``__all__`` lists it (each name listed once)."""
    home: dict[str, str] = {}
    for sub in _submodules():
        for name in _public_names(sub):
            if home.setdefault(name, sub) != sub:
                raise ImportError(f"{__name__}: {name!r} is listed in the __all__ of both "
                                  f"{__name__}.{home[name]} and {__name__}.{sub}")
    return home


def __getattr__(name: str) -> Any:
    if name == "__all__":
        return list(_home())
    if name in _submodules():
        return _submodule(name)
    sub = _home().get(name)
    if sub is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_submodule(sub), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_submodules(), *_home()})
