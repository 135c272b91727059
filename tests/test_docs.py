"""The documentation site builds from the README's one command, offline, with warnings as
errors, and its generated pages hold what the code has: every command of the parser, every
equation of the paper, the API of the public modules.

The build (``python -m sphinx -W --keep-going -b html docs OUT``) runs once for the module,
into a temporary directory; it imports every public module for the API pages.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mgrs_fmu.cli.parser import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("docs")
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
               "-d", str(out / "doctrees"), str(DOCS), str(out / "html")]
    run = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, f"the documentation build failed:\n{run.stderr[-6000:]}"
    assert "WARNING" not in run.stderr, run.stderr[-6000:]
    return out / "html"


def _text(path: Path) -> str:
    assert path.is_file(), f"{path.name} was not built"
    return path.read_text(encoding="utf-8")


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    """Every command as typed (``mgrs simulate``, ``mgrs fmu build``), from the parser."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found.append(f"{parser.prog} {name}")
                sub.prog = f"{parser.prog} {name}"
                found.extend(_commands(sub))
    return found


def test_the_readme_gives_the_build_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "python -m sphinx -W --keep-going -b html docs docs/_build/html" in readme


def test_the_command_line_page_has_every_command_of_the_parser(html):
    page = _text(html / "cli.html")
    parser = build_parser()
    parser.prog = "mgrs"
    commands = _commands(parser)
    assert {"mgrs simulate", "mgrs fmu build", "mgrs fmu check", "mgrs bench"} <= set(commands)
    for command in commands:
        anchor = command.replace(" ", "-")
        assert f'id="{anchor}"' in page, f"{command} is not on the command-line page"
    assert "--block-samples" in page and "--export-ssp" in page


def test_the_equation_index_names_every_equation_of_the_paper(html):
    page = _text(html / "equations.html")
    for n in range(1, 29):
        assert f"<td><p>Eq. {n}</p></td>" in page, f"Eq. {n} is not in the equation index"


def test_the_api_reference_documents_the_public_modules(html):
    plant = _text(html / "api" / "models.plant.html")
    assert 'id="models.plant.Plant"' in plant
    assert 'id="models.plant.Plant.step"' in plant
    for module in ("estimators.kalman", "estimators.batch_ls", "mgrs_fmu.io.format", "mgrs_fmu.cli.parser"):
        assert (html / "api" / f"{module}.html").is_file(), f"no API page for {module}"
    assert not list((html / "api").glob("*._*.html")), "a private module has an API page"


@pytest.mark.parametrize("page", ["equations", "plant", "estimators", "data-format", "dragfree", "cli"])
def test_the_guide_s_code_references_resolve(html, page):
    """A guide page's reference to a function or class is a link into the API reference, not
    a name the code no longer has (Sphinx renders an unresolved one as bare code)."""
    text = _text(html / f"{page}.html")
    unresolved = [name for link, name in
                  re.findall(r'(<a [^>]*>)?<code class="xref py[^"]*"><span class="pre">([^<]*)', text)
                  if not link]
    assert not unresolved, f"{page}: no such object in the API reference: {unresolved}"


def test_the_pages_load_nothing_from_the_network(html):
    for path in [*html.glob("*.html"), *html.glob("api/*.html")]:
        text = path.read_text(encoding="utf-8")
        remote = re.findall(r'<(?:script|link|img)\b[^>]*\b(?:src|href)="(https?:[^"]*)"', text)
        assert not remote, f"{path.name} loads {remote}"
