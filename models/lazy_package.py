"""A package whose public names are looked up on first use (PEP 562).

``models`` and ``estimators`` import nothing when they are imported: each public name of a
public submodule (one whose name does not start with ``_``; its ``__all__``) is a name of
the package, imported from that submodule the first time it is asked for. So
``import models.validation`` loads that module alone, and ``from estimators import METHODS``
loads :mod:`estimators.choices` alone. The submodules are those the package's directory
holds; their ``__all__`` lists are read from their source without importing them (from the
module imported where no source is shipped or the list is not a literal).
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Iterable
from types import ModuleType
from typing import Any

__all__ = ["lazy_exports"]


def _public_names(package: str, sub: str) -> list[str]:
    """The ``__all__`` of ``package.sub``, read from its source where it is a list literal."""
    import ast
    import importlib.util
    import re

    spec = importlib.util.find_spec(f"{package}.{sub}")
    source = spec.loader.get_source(spec.name) if spec is not None and spec.loader is not None else None
    found = re.search(r"^__all__\s*=\s*(\[[^\]]*\])", source or "", re.MULTILINE)
    if found:
        try:
            return list(ast.literal_eval(found.group(1)))
        except (ValueError, SyntaxError):
            pass
    return list(importlib.import_module(f"{package}.{sub}").__all__)


def lazy_exports(package: str, path: Iterable[str], namespace: dict[str, Any], *,
                 gatherers: tuple[str, ...] = ()) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of package ``package`` (its ``__path__``
    ``path``, its globals ``namespace``).

    ``gatherers`` are public submodules that only gather other submodules' names: they are
    the home of none of them. A name listed in the ``__all__`` of two other submodules is an
    ImportError naming both.
    """
    path = list(path)

    @functools.cache
    def submodules() -> tuple[str, ...]:
        import pkgutil

        return tuple(sorted(info.name for info in pkgutil.iter_modules(path) if not info.name.startswith("_")))

    def submodule(name: str) -> ModuleType:
        return importlib.import_module(f"{package}.{name}")

    @functools.cache
    def home() -> dict[str, str]:
        found: dict[str, str] = {}
        for sub in submodules():
            if sub in gatherers:
                continue
            for name in _public_names(package, sub):
                if found.setdefault(name, sub) != sub:
                    raise ImportError(f"{package}: {name!r} is listed in the __all__ of both "
                                      f"{package}.{found[name]} and {package}.{sub}")
        return found

    def getattr_(name: str) -> Any:
        if name == "__all__":
            return list(home())
        if name in submodules():
            return submodule(name)
        sub = home().get(name)
        if sub is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(submodule(sub), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted({*namespace, *submodules(), *home()})

    return getattr_, dir_
