"""The models package: its names resolved lazily from the submodules' ``__all__``, no import cycles."""

import ast
import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import models
from models.lazy_package import _public_names

ROOT = Path(__file__).resolve().parents[1]
SUBMODULES = sorted(info.name for info in pkgutil.iter_modules(models.__path__))


def _top_level_names(path: Path) -> set[str]:
    """Names a module binds at its top level by definition or assignment (not by import)."""
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def test_the_models_package_exports_every_public_name_of_its_modules():
    """Each name in a submodule's ``__all__`` is the same object as ``models.<name>``, listed in
    ``models.__all__`` and in ``dir(models)``; every submodule has an ``__all__`` (found by walking
    the package, so a new module cannot be forgotten)."""
    assert "validation" in SUBMODULES and len(SUBMODULES) >= 20
    listed = dir(models)
    assert set(SUBMODULES) <= set(listed)
    for name in SUBMODULES:
        module = importlib.import_module(f"models.{name}")
        assert module.__all__, name
        for public in module.__all__:
            assert public in models.__all__ and public in listed, (name, public)
            assert getattr(models, public) is getattr(module, public), (name, public)


def test_each_public_name_is_defined_by_the_module_that_lists_it():
    """No re-exports: a name in a submodule's ``__all__`` is defined there (so the package's map
    name → submodule has one answer), and the list read from the source without importing is the
    module's own."""
    for name in SUBMODULES:
        module = importlib.import_module(f"models.{name}")
        defined = _top_level_names(ROOT / "models" / f"{name}.py")
        assert set(module.__all__) <= defined, (name, sorted(set(module.__all__) - defined))
        assert _public_names("models", name) == list(module.__all__), name
    assert not set(models.__all__) & set(SUBMODULES)


def test_importing_one_light_module_loads_neither_the_others_nor_scipy():
    """``import models.validation`` runs no other submodule: the package imports nothing but its
    lazy lookup (:mod:`models.lazy_package`)."""
    code = ("import sys, models.validation; "
            "print(sorted(m for m in sys.modules if m.startswith(('models', 'scipy', 'finufft'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "['models', 'models.lazy_package', 'models.validation']"


def test_the_models_package_has_no_import_cycles():
    """The graph of imports between the submodules (at the top and inside functions) has no cycle."""
    graph = {}
    for name in SUBMODULES:
        deps = set()
        for node in ast.walk(ast.parse((ROOT / "models" / f"{name}.py").read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("models."):
                deps.add(node.module.split(".")[1])
            elif isinstance(node, ast.Import):
                deps |= {a.name.split(".")[1] for a in node.names if a.name.startswith("models.")}
        graph[name] = deps - {name}
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        assert name not in path, " -> ".join((*path[path.index(name):], name))
        if name not in done:
            for dep in sorted(graph[name]):
                visit(dep, (*path, name))
            done.add(name)

    for name in SUBMODULES:
        visit(name, ())
