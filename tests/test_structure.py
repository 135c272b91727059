"""The house rules of the source tree, checked on its text: public seams between packages,
small modules and functions, one name for one thing, no import cycles, a lazy ``models``
package, ``solve`` rather than ``inv`` in the estimators, no deprecation shims, module notes
without commit hashes or dates.

The tests read the files with :mod:`ast` and import no project code (but for the one that
measures what ``import models.validation`` loads, in a subprocess). Each failure lists every
offender as ``file:line what``. A kept exception goes into an allow-list below with its
reason; an allow-list entry that no longer matches anything fails too.
"""

from __future__ import annotations

import ast
import functools
import re
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "estimators", "mgrs_fmu", "scenarios")
"""The project's packages (``scenarios`` holds scripts, its modules named ``scenarios.NAME``)."""
TREE = (*PACKAGES, "tests")

MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60

PRIVATE_ALLOWED: dict[tuple[str, str], str] = {
    ("mgrs_fmu/fmi/host/master.py", "_type_"): "ctypes' public API (an array's element type), spelt with underscores",
    ("estimators/spectra.py", "_cache"):
        "Numba's dispatcher has enable_caching() but no public call to turn its disk cache off",
    ("mgrs_fmu/fmi/host/libcosim.py", "_internal"):
        "libcosimpy has no public call for libcosim's last error message; its own modules import it from there",
    ("mgrs_fmu/fmi/host/libcosim.py", "_CosimExecution__connect_int_variables"):
        "libcosimpy's connect_integer_variables calls a wrapper it never defines (0.0.6, 0.0.7): "
        "_connect_integer calls the one it stores",
    ("mgrs_fmu/fmi/host/libcosim.py", "_CosimExecution__ptr"): "the execution's C pointer that wrapper takes",
}
"""(file, name) that looks private but is read across a package seam on purpose, and why."""

MODULE_EXCEPTIONS: dict[str, str] = {}
"""file -> why it keeps more than MAX_MODULE_LINES lines."""

FUNCTION_EXCEPTIONS: dict[tuple[str, str], str] = {}
"""(file, qualified function name) -> why it keeps more than MAX_FUNCTION_LINES lines."""


# ----------------------------------------------------------------------------- the tree
def _python_files(*tops: str) -> list[Path]:
    return sorted(path for top in tops for path in (ROOT / top).rglob("*.py")
                  if not any(part == "__pycache__" or part.startswith(".") for part in path.relative_to(ROOT).parts))


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _resolve(path: Path, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from ... import`` in the file ``path``."""
    if not node.level:
        return node.module or ""
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package.pop()
    base = package[: len(package) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def _report(offenders: list[str], rule: str) -> str:
    return f"{len(offenders)} offender(s) of: {rule}\n  " + "\n  ".join(offenders)


def _stale(allowed: dict, found: set, what: str) -> list[str]:
    return [f"{key}: allow-listed as {what}, but no longer is one" for key in allowed if key not in found]


# ----------------------------------------------------------------------------- a. public seams
def _defined_privates(package: str) -> set[str]:
    """Private names the package defines itself: its modules, functions, classes, names bound
    at any level, attributes set on self/cls (or by setattr), arguments, import aliases."""
    names = {path.stem for path in _python_files(package)} | {
        path.parent.name for path in _python_files(package) if path.name == "__init__.py"}
    for path in _python_files(package):
        for node in ast.walk(_tree(path)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                  and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                names.add(node.attr)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
            elif isinstance(node, ast.alias) and node.asname:
                names.add(node.asname)
            elif (isinstance(node, ast.Call) and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                  and isinstance(node.args[1].value, str)
                  and (isinstance(node.func, ast.Name) and node.func.id == "setattr"
                       or isinstance(node.func, ast.Attribute) and node.func.attr == "__setattr__")):
                names.add(node.args[1].value)
    return {name for name in names if _is_private(name)}


def _own_object(node: ast.expr) -> bool:
    """``self``, ``cls`` or ``super()``: the object whose class is being written."""
    return (isinstance(node, ast.Name) and node.id in ("self", "cls")
            or isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "super")


def _seam_crossings(package: str) -> Iterator[tuple[Path, int, str, str]]:
    """(file, line, private name, what) for each private name of another package read in
    ``package``."""
    own = _defined_privates(package)
    for path in _python_files(package):
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.ImportFrom) and not node.level:
                target = _resolve(path, node)
                if target.split(".")[0] == package:
                    continue
                private = [part for part in target.split(".") if _is_private(part)]
                if private:
                    yield path, node.lineno, private[0], f"from {target} import ..."
                for alias in node.names:
                    if _is_private(alias.name):
                        yield path, node.lineno, alias.name, f"from {target} import {alias.name}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split(".")
                    private = [part for part in parts if _is_private(part)]
                    if parts[0] != package and private:
                        yield path, node.lineno, private[0], f"import {alias.name}"
            elif (isinstance(node, ast.Attribute) and _is_private(node.attr) and node.attr not in own
                  and not _own_object(node.value)):
                yield path, node.lineno, node.attr, f"{ast.unparse(node.value)}.{node.attr}"


def test_no_package_reads_another_packages_private_names():
    """No module of models, estimators, mgrs_fmu or scenarios reads a private name (``_x``, not
    a dunder) of another package or of a third-party one: ``from other._mod import ...``,
    ``from other.mod import _x``, ``import other._mod``, or ``x._name`` where ``x`` is not
    self, cls or super() and ``_name`` is not a private the package defines itself."""
    offenders, found = [], set()
    for package in PACKAGES:
        for path, line, name, what in _seam_crossings(package):
            if (_rel(path), name) in PRIVATE_ALLOWED:
                found.add((_rel(path), name))
                continue
            offenders.append(f"{_rel(path)}:{line} {what}")
    offenders += _stale(PRIVATE_ALLOWED, found, "a private read across a seam")
    assert not offenders, _report(offenders, "public seams between packages")


# ----------------------------------------------------------------------------- b. small rooms
def test_no_module_over_600_lines():
    offenders, found = [], set()
    for path in _python_files(*TREE):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES:
            if _rel(path) in MODULE_EXCEPTIONS:
                found.add(_rel(path))
            else:
                offenders.append(f"{_rel(path)}:{n} lines")
    offenders += _stale(MODULE_EXCEPTIONS, found, f"a module over {MAX_MODULE_LINES} lines")
    assert not offenders, _report(offenders, f"no module over {MAX_MODULE_LINES} lines (packages and tests)")


def _functions(tree: ast.Module) -> Iterator[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """(qualified name, node) of every function, method and nested function."""
    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, ast.AST]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield prefix + child.name, child
                yield from walk(child, f"{prefix}{child.name}.<locals>.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def test_no_function_over_60_lines():
    """A function's length is from its ``def`` line to its last line (decorators not counted),
    nested functions and methods each on their own."""
    offenders, found = [], set()
    for path in _python_files(*PACKAGES):
        for name, node in _functions(_tree(path)):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                if (_rel(path), name) in FUNCTION_EXCEPTIONS:
                    found.add((_rel(path), name))
                else:
                    offenders.append(f"{_rel(path)}:{node.lineno} {name} ({n} lines)")
    offenders += _stale(FUNCTION_EXCEPTIONS, found, f"a function over {MAX_FUNCTION_LINES} lines")
    assert not offenders, _report(offenders, f"no function over {MAX_FUNCTION_LINES} lines (packages)")


# ----------------------------------------------------------------------------- c. one name
def test_no_two_modules_of_one_name():
    """Modules and packages of models, estimators, mgrs_fmu, scenarios and tests have names
    of their own (``__init__.py`` and ``conftest.py`` apart)."""
    places = defaultdict(list)
    for path in _python_files(*TREE):
        if path.name == "__init__.py":
            places[path.parent.name].append(_rel(path.parent) + "/")
        elif path.name != "conftest.py":
            places[path.stem].append(_rel(path))
    offenders = [f"{name}: {', '.join(sorted(where))}" for name, where in sorted(places.items()) if len(where) > 1]
    assert not offenders, _report(offenders, "no two modules of one name")


def test_no_module_named_like_a_sibling_folder():
    offenders = [f"{_rel(path)}: beside {_rel(path.with_suffix(''))}/" for path in _python_files(*TREE)
                 if path.with_suffix("").is_dir()]
    assert not offenders, _report(offenders, "no module named like the folder beside it")


# ----------------------------------------------------------------------------- d. no cycles
def _runtime_imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """The imports a module runs when it is imported: not inside a function, not under
    ``if TYPE_CHECKING:``."""
    def walk(nodes: list[ast.AST]) -> Iterator[ast.Import | ast.ImportFrom]:
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                yield from walk(node.orelse)
                continue
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                yield node
            yield from walk(list(ast.iter_child_nodes(node)))

    yield from walk(tree.body)


def _import_graph() -> dict[str, dict[str, int]]:
    """module -> {module it imports at import time: line}, among the project's modules. An
    import names the module it loads (``from pkg import mod`` the module ``pkg.mod`` when
    there is one, else ``pkg``); the parent packages Python loads first are not edges."""
    modules = {_module_name(path): path for path in _python_files(*PACKAGES)}
    graph: dict[str, dict[str, int]] = {name: {} for name in modules}
    for name, path in modules.items():
        for node in _runtime_imports(_tree(path)):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                base = _resolve(path, node)
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            for target in targets:
                if target in modules and target != name:
                    graph[name].setdefault(target, node.lineno)
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(components)


def test_no_import_cycles():
    """No cycle among the project's modules in the imports they run when imported (imports
    inside functions, which run later, and ``if TYPE_CHECKING:`` imports do not count)."""
    graph = _import_graph()
    offenders = []
    for component in _cycles(graph):
        members = set(component)
        edges = [f"{a} -> {b} ({_module_file(a)}:{line})" for a in component
                 for b, line in sorted(graph[a].items()) if b in members]
        offenders.append("cycle of " + ", ".join(component) + ":\n      " + "\n      ".join(edges))
    assert not offenders, _report(offenders, "no import cycles (module-level imports)")


def _module_file(name: str) -> str:
    path = ROOT.joinpath(*name.split("."))
    return _rel(path / "__init__.py") if path.is_dir() else _rel(path.with_suffix(".py"))


# ----------------------------------------------------------------------------- e. lazy models
_LOADED = """
import json, sys
import models.validation
print(json.dumps(sorted(name for name in sys.modules if name.split(".")[0] in ("finufft", "scipy"))))
"""


def test_models_validation_imports_neither_finufft_nor_scipy():
    """``import models.validation`` (the input checks every package uses) loads the
    ``models`` package lazily: neither finufft nor scipy."""
    import json

    done = subprocess.run([sys.executable, "-c", _LOADED], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = json.loads(done.stdout)
    assert not loaded, f"import models.validation loads {loaded}"


# ----------------------------------------------------------------------------- f. solve, not inv
def test_no_matrix_inverse_in_the_estimators():
    """STYLE: ``lstsq``/``solve``/QR, not ``inv``: no ``np.linalg.inv``, ``numpy.linalg.inv``,
    ``scipy.linalg.inv`` or ``inv`` imported from them in estimators/."""
    offenders = []
    for path in _python_files("estimators"):
        for node in ast.walk(_tree(path)):
            if (isinstance(node, ast.Attribute) and node.attr == "inv" and isinstance(node.value, ast.Attribute)
                    and node.value.attr == "linalg"):
                offenders.append(f"{_rel(path)}:{node.lineno} {ast.unparse(node)}")
            elif (isinstance(node, ast.ImportFrom) and node.module in ("numpy.linalg", "scipy.linalg")
                  and any(alias.name == "inv" for alias in node.names)):
                offenders.append(f"{_rel(path)}:{node.lineno} from {node.module} import inv")
    assert not offenders, _report(offenders, "solve, not inv (estimators)")


# ----------------------------------------------------------------------------- g. no shims
def test_no_deprecation_warnings():
    """No deprecated spelling is kept: no ``warnings.warn(...)`` (or ``warn(...)``) in the
    packages whose message says "deprecated" or whose category is a DeprecationWarning."""
    offenders = []
    for path in _python_files(*PACKAGES):
        for node in ast.walk(_tree(path)):
            if not (isinstance(node, ast.Call) and ast.unparse(node.func) in ("warnings.warn", "warn")):
                continue
            text = " ".join(n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str))
            names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            if "deprecat" in text.lower() or names & {"DeprecationWarning", "PendingDeprecationWarning"}:
                offenders.append(f"{_rel(path)}:{node.lineno} {ast.unparse(node)[:100]}")
    assert not offenders, _report(offenders, "no deprecation shims")


# ----------------------------------------------------------------------------- h. notes
_HASH = re.compile(r"(?<![\w.-])(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}(?![\w-])", re.IGNORECASE)
_MONTH = (r"(?:Jan(?:uary)?|Feb(?:ruary)?|Mar(?:ch)?|Apr(?:il)?|May|June?|July?|Aug(?:ust)?|"
          r"Sep(?:t(?:ember)?)?|Oct(?:ober)?|Nov(?:ember)?|Dec(?:ember)?)\.?")
_DATE = re.compile(
    r"\b(?:19|20)\d\d-(?:0[1-9]|1[0-2])(?:-(?:[0-2]\d|3[01]))?\b"  # 2024-03, 2024-03-01
    r"|\b(?:19|20)\d\d/(?:0[1-9]|1[0-2])/(?:[0-2]\d|3[01])\b"  # 2024/03/01
    r"|\b(?:[0-2]?\d|3[01])[./](?:0?[1-9]|1[0-2])[./](?:19|20)\d\d\b"  # 1.3.2024, 01/03/2024
    rf"|\b(?:[0-2]?\d|3[01])\s+{_MONTH}\s+(?:19|20)\d\d\b"  # 1 March 2024
    rf"|\b{_MONTH}\s+(?:(?:[0-2]?\d|3[01]),?\s+)?(?:19|20)\d\d\b"  # March 2024, March 1, 2024
)


def _prose(docstring: str) -> Iterator[tuple[int, str]]:
    """(line offset, text) of a docstring without its code: ``inline literals``, doctest
    lines, and literal blocks (the indented lines after a line ending in ``::`` or after a
    ``.. code-block::`` directive)."""
    code_indent = None
    for offset, line in enumerate(docstring.splitlines()):
        indent = len(line) - len(line.lstrip())
        if code_indent is not None:
            if not line.strip() or indent > code_indent:
                continue
            code_indent = None
        stripped = line.strip()
        if stripped.startswith((">>>", "... ")) or stripped == "...":
            continue
        if stripped.endswith("::") or re.match(r"\.\.\s+(code-block|code|sourcecode)::", stripped):
            code_indent = indent
        yield offset, re.sub(r"``.*?``", "", line)


def test_module_notes_carry_no_commit_hashes_or_dates():
    """A module's docstring says what the module does and why, not when or in which commit:
    no word of 7-40 hex digits with a digit and a letter in it, and no date (2024-03-01,
    2024-03, 1 March 2024, March 2024, ...), outside code examples. Years alone (a citation's)
    are fine."""
    offenders = []
    for path in _python_files(*TREE):
        tree = _tree(path)
        doc = ast.get_docstring(tree, clean=False)
        if not doc:
            continue
        first = tree.body[0].lineno
        for offset, text in _prose(doc):
            for match in [*_HASH.finditer(text), *_DATE.finditer(text)]:
                offenders.append(f"{_rel(path)}:{first + offset} {match.group(0)!r}")
    assert not offenders, _report(offenders, "module notes without commit hashes or dates")
