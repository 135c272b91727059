"""Local Sphinx extension of the mgrs-fmu documentation.

- ``mgrs-cli``: a directive that renders the ``mgrs`` command line from the parser itself
  (:func:`mgrs_fmu.cli.parser.build_parser`): one section per command and subcommand with
  its usage, description and arguments, so the page cannot drift from the code.
- ``plain`` math renderer: the few ``:math:`` roles in the docstrings are shown as their TeX
  source in a styled span. MathJax would load from a CDN and the documentation builds and
  reads offline; imgmath needs LaTeX.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx.application import Sphinx


def _invocation(action: argparse.Action) -> str:
    """How an argument is written on the command line: ``-o DIR, --output DIR`` or ``SCENARIO``."""
    if not action.option_strings:
        return str(action.metavar or action.dest)
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    if action.metavar is not None:
        metavar = str(action.metavar)
    elif action.choices is not None:
        metavar = "{" + ",".join(str(c) for c in action.choices) + "}"
    else:
        metavar = action.dest.upper()
    return ", ".join(f"{option} {metavar}" for option in action.option_strings)


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The argument's help text with argparse's ``%(default)s``-style fields filled in."""
    if not action.help:
        return ""
    fields: dict[str, Any] = dict(vars(action), prog=parser.prog)
    for name, value in list(fields.items()):
        if hasattr(value, "__name__"):
            fields[name] = value.__name__
    if fields.get("choices") is not None:
        fields["choices"] = ", ".join(str(c) for c in fields["choices"])
    return action.help % fields


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, one-line help, parser) of each subcommand of ``parser``, in the parser's order."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help or "" for choice in action._choices_actions}
            for name, sub in action.choices.items():
                found.append((name, helps.get(name, ""), sub))
    return found


def command_names(parser: argparse.ArgumentParser) -> list[str]:
    """Every command of ``parser`` as typed, ``"mgrs simulate"``, ``"mgrs fmu build"``, …"""
    names = []
    for _, _, sub in _subcommands(parser):
        names.append(sub.prog)
        names.extend(command_names(sub))
    return names


class CommandLine(Directive):
    """``.. mgrs-cli::`` — every ``mgrs`` command, generated from the parser."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from mgrs_fmu.cli.parser import build_parser

        parser = build_parser()
        parser.prog = "mgrs"
        return [self._section(name, summary, sub) for name, summary, sub in _subcommands(parser)]

    def _section(self, name: str, summary: str, parser: argparse.ArgumentParser) -> nodes.section:
        ident = nodes.make_id(parser.prog)
        section = nodes.section(ids=[ident], names=[nodes.fully_normalize_name(parser.prog)])
        self.state.document.note_implicit_target(section)
        section += nodes.title("", "", nodes.literal(parser.prog, parser.prog))
        if summary:
            section += nodes.paragraph(text=summary[0].upper() + summary[1:] + ".")
        usage = parser.format_usage().strip()
        usage = usage[len("usage: "):] if usage.startswith("usage: ") else usage
        section += nodes.literal_block(usage, usage, language="text")
        if parser.description:
            section += nodes.paragraph(text=parser.description)
        items = nodes.definition_list()
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            if action.help == argparse.SUPPRESS:
                continue
            item = nodes.definition_list_item()
            item += nodes.term("", "", nodes.literal(text=_invocation(action)))
            text = _help(parser, action)
            if action.choices is not None and action.metavar is not None and "choices" not in text:
                text = (text + "; " if text else "") + "one of " + ", ".join(str(c) for c in action.choices)
            if action.required and action.option_strings:
                text = (text + " " if text else "") + "(required)"
            if not action.option_strings and not text:
                text = "positional"
            item += nodes.definition("", nodes.paragraph(text=text or "—"))
            items += item
        if len(items):
            section += items
        for sub_name, sub_summary, sub in _subcommands(parser):
            section += self._section(sub_name, sub_summary, sub)
        return section


def _visit_math(self: Any, node: nodes.Element) -> None:
    self.body.append(self.starttag(node, "span", "", CLASS="math notranslate"))
    self.body.append(self.encode(node.astext()))
    self.body.append("</span>")
    raise nodes.SkipNode


def _visit_displaymath(self: Any, node: nodes.Element) -> None:
    self.body.append(self.starttag(node, "pre", "", CLASS="math notranslate"))
    self.body.append(self.encode(node.astext()))
    self.body.append("</pre>\n")
    raise nodes.SkipNode


_LITERAL = re.compile(r"(``.+?``|`[^`]*`)")


def escape_bars(lines: list[str]) -> list[str]:
    """``lines`` of reST with each ``|`` of running text escaped.

    The docstrings write absolute values and norms as ``|x|``, which reST reads as a
    substitution reference. Inline literals and roles (backquoted), literal blocks (the
    lines after a ``::`` indented deeper than it) and doctest lines are left as they are.
    """
    out = []
    block_base: int | None = None
    for line in lines:
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if block_base is not None:
            if not stripped or indent > block_base:
                out.append(line)
                continue
            block_base = None
        if stripped.startswith(">>>") or "|" not in line:
            out.append(line)
        else:
            parts = _LITERAL.split(line)
            out.append("".join(part if i % 2 else part.replace("|", "\\|") for i, part in enumerate(parts)))
        if stripped.endswith("::"):
            block_base = indent
    return out


def _process_docstring(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = escape_bars(lines)


def _notes_without_glob(app: Sphinx, docname: str, source: list[str]) -> None:
    """``notes/index``: while ``notes/`` holds no note, its glob toctree (which Sphinx would
    warn about, with no way to silence it) gives way to a line saying so."""
    if docname != "notes/index":
        return
    notes = [p for p in (Path(app.srcdir) / "notes").glob("*.md") if p.name != "index.md"]
    if not notes:
        source[0] = re.sub(r"```\{toctree\}.*?```", "No notes yet.", source[0], flags=re.S)


def _reread_notes_index(app: Sphinx, env: Any, added: set[str], changed: set[str], removed: set[str]) -> list[str]:
    """``notes/index`` is read again on every build: what it lists depends on the other files of
    ``notes/``, not on its own text."""
    return ["notes/index"]


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("source-read", _notes_without_glob)
    app.connect("env-get-outdated", _reread_notes_index)
    app.add_directive("mgrs-cli", CommandLine)
    # after numpydoc (priority 500) has turned the docstring into reST
    app.connect("autodoc-process-docstring", _process_docstring, priority=600)
    app.add_html_math_renderer("plain", (_visit_math, None), (_visit_displaymath, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
