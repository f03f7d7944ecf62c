"""Sphinx directives that generate mirrorenv's reference pages from the code itself.

``.. mirrorenv-plugins:: KIND`` documents every plugin file under ``plugins/KIND/`` in the
layout of Mitsuba's plugin docs: a section per plugin with its title, a parameter table
(parameter, type, default, exposed, differentiable, description) read from the
docstring's ``.. pluginparameters::`` list, then the docstring's text. The docstrings are
read with :mod:`ast`, so nothing is imported and no variant is needed.

``.. mirrorenv-cli::`` documents every sub-command of :func:`mirrorenv.cli.build_parser`:
its description, usage and each option with its help text (defaults expanded), as
argparse prints them.

Mitsuba's docstring markup is supported: the substitutions ``|float|``, ``|spectrum|``,
``|exposed|``, ... (types and flags, replaced by their words), the ``:monosp:`` role and
the ``tabs``/``code-tab`` directives (shown as captioned code blocks).
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import re
from dataclasses import dataclass, field
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives
from docutils.statemachine import StringList

#: Mitsuba's docstring substitutions and the words they stand for.
SUBSTITUTIONS = {
    "float": "float", "int": "integer", "bool": "boolean", "string": "string",
    "spectrum": "spectrum", "texture": "texture", "tensor": "tensor",
    "transform": "transform", "volume": "volume", "point": "point", "vector": "vector",
    "true": "``true``", "false": "``false``",
    "exposed": "exposed", "differentiable": "differentiable",
    "discontinuous": "discontinuous",
}
_SUB = re.compile(r"\|(" + "|".join(SUBSTITUTIONS) + r")\|")
_TITLE_RULE = re.compile(r"^([-=~^\"'`#*+<>:.])\1{2,}\s*$")


def plugin_folder() -> Path:
    """The folder of the installed ``mirrorenv.plugins`` package (the repository's
    ``plugins/`` in an editable install), found without importing it."""
    spec = importlib.util.find_spec("mirrorenv.plugins")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("mirrorenv.plugins is not installed")
    return Path(list(spec.submodule_search_locations)[0])


# ----------------------------------------------------------------------------------
# Reading a plugin docstring
# ----------------------------------------------------------------------------------

@dataclass
class Parameter:
    """One row of a ``.. pluginparameters::`` list."""
    name: str
    type: str
    description: list[str]          # reST lines
    flags: str = ""

    @property
    def default(self) -> str:
        """The default stated in the description, or ``""`` when there is none
        (a parameter that must be given, or one exclusive with another)."""
        return find_default(" ".join(self.description))

    @property
    def exposed(self) -> bool:
        return "exposed" in self.flags

    @property
    def differentiable(self) -> bool:
        return "differentiable" in self.flags

    @property
    def discontinuous(self) -> bool:
        return "discontinuous" in self.flags


@dataclass
class Plugin:
    name: str                       # the registered name (the file's stem)
    kind: str                       # emitters, integrators, bsdfs
    title: str                      # reST inline text
    parameters: list[Parameter] = field(default_factory=list)
    body: list[str] = field(default_factory=list)   # the docstring without title and table
    path: Path | None = None


def find_default(text: str) -> str:
    """The default value a parameter's description states, in the docstrings' forms:
    ``(Default: 0.5)``, ``(default 1)``, ``(default: identity; ...)`` and
    ````opengl`` (default)``. Several (a row documenting two parameters) are joined
    with ``"; "``. Only the value is kept: the text after its first comma or semicolon
    is commentary."""
    text = " ".join(text.split())
    named = re.findall(r"``([^`]+)``\s*\((?:the\s+)?default\b", text, re.I)
    if named:
        return "; ".join(f"``{v}``" for v in named)
    found = []
    for m in re.finditer(r"\(\s*default:?\s+([^)]*)\)", text, re.I):
        value = re.split(r"[,;]\s", m.group(1), maxsplit=1)[0].strip().rstrip(".")
        if value:
            found.append(value)
    return "; ".join(found)


def _dedent(lines: list[str]) -> list[str]:
    indents = [len(s) - len(s.lstrip()) for s in lines if s.strip()]
    cut = min(indents, default=0)
    return [s[cut:] for s in lines]


def parse_parameters(lines: list[str]) -> list[Parameter]:
    """The rows of a ``pluginparameters`` list: `` * - name`` then `` - type``,
    `` - description`` (several lines) and an optional `` - flags``."""
    rows: list[list[list[str]]] = []
    for line in _dedent(lines):
        s = line.strip()
        indent = len(line) - len(line.lstrip())
        if not s:
            if rows and rows[-1]:
                rows[-1][-1].append("")
            continue
        if s.startswith("* - "):
            rows.append([[s[4:]]])
        elif s.startswith("- ") and indent <= 2 and rows:
            rows[-1].append([s[2:]])
        elif rows:
            rows[-1][-1].append(s)
        else:
            raise ValueError(f"pluginparameters: unexpected line {line!r}")
    params = []
    for cells in rows:
        if len(cells) < 3:
            raise ValueError(f"pluginparameters: row {cells[0][0]!r} needs name, type and description")
        cells = [[c for c in cell] for cell in cells]
        while cells[2] and not cells[2][-1]:
            cells[2].pop()
        params.append(Parameter(name=" ".join(cells[0]).strip(), type=" ".join(cells[1]).strip(),
                                description=cells[2],
                                flags=" ".join(cells[3]).strip() if len(cells) > 3 else ""))
    return params


def read_plugin(path: Path) -> Plugin:
    """A plugin file's docstring, split into title, parameters and body."""
    doc = ast.get_docstring(ast.parse(path.read_text()), clean=True)
    if not doc:
        raise ValueError(f"{path}: the plugin has no docstring")
    doc = _SUB.sub(lambda m: SUBSTITUTIONS[m.group(1)], doc)
    lines = doc.splitlines()
    i = 0
    while i < len(lines) and (not lines[i].strip() or re.match(r"\.\. _[\w-]+:\s*$", lines[i])):
        i += 1
    title = lines[i].strip()
    i += 1
    if i < len(lines) and _TITLE_RULE.match(lines[i]):
        i += 1
    body, params, j = [], [], i
    while j < len(lines):
        if lines[j].strip() == ".. pluginparameters::":
            k = j + 1
            while k < len(lines) and (not lines[k].strip() or lines[k].startswith(" ")):
                k += 1
            params += parse_parameters(lines[j + 1:k])
            j = k
            continue
        body.append(lines[j])
        j += 1
    return Plugin(name=path.stem, kind=path.parent.name, title=title, parameters=params,
                  body=body, path=path)


def plugins(kind: str) -> list[Plugin]:
    folder = plugin_folder() / kind
    return [read_plugin(p) for p in sorted(folder.glob("*.py")) if not p.name.startswith("_")]


# ----------------------------------------------------------------------------------
# Directives
# ----------------------------------------------------------------------------------

def _parse(directive: Directive, lines: list[str], source: str) -> list[nodes.Node]:
    holder = nodes.container()
    directive.state.nested_parse(StringList(lines, source=source), 0, holder)
    return holder.children


def _cell(content) -> nodes.entry:
    entry = nodes.entry()
    if isinstance(content, str):
        entry += nodes.paragraph(text=content)
    else:
        entry.extend(content)
    return entry


def _table(widths: list[int], header: list[str], rows: list[list]) -> nodes.table:
    table = nodes.table(classes=["plugin-parameters"])
    group = nodes.tgroup(cols=len(widths))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    row = nodes.row()
    for h in header:
        row += _cell(h)
    head += row
    group += head
    bodynode = nodes.tbody()
    for cells in rows:
        row = nodes.row()
        for c in cells:
            row += _cell(c)
        bodynode += row
    group += bodynode
    return table


class PluginsDirective(Directive):
    """``.. mirrorenv-plugins:: emitters`` (or ``integrators``, ``bsdfs``)."""
    required_arguments = 1

    def run(self):
        kind = self.arguments[0]
        env = self.state.document.settings.env
        out = []
        for plugin in plugins(kind):
            env.note_dependency(str(plugin.path))
            src = str(plugin.path)
            section = nodes.section(ids=[f"plugin-{plugin.name}"], names=[f"plugin-{plugin.name}"])
            self.state.document.note_explicit_target(section)
            title_nodes, msgs = self.state.inline_text(plugin.title, self.lineno)
            section += nodes.title(plugin.title, "", *title_nodes)
            section += msgs
            rows = []
            for p in plugin.parameters:
                name = [nodes.paragraph("", "", *[nodes.literal(text=n.strip())
                                                  for n in p.name.split(",")])]
                default = _parse(self, [p.default], src) if p.default else "—"
                diff = "yes" + (" (discontinuous)" if p.discontinuous else "") if p.differentiable else "no"
                rows.append([name, _parse(self, [p.type], src), default,
                             "yes" if p.exposed else "no", diff,
                             _parse(self, p.description, src)])
            if rows:
                section += _table([12, 12, 10, 7, 10, 49],
                                  ["Parameter", "Type", "Default", "Exposed", "Differentiable",
                                   "Description"], rows)
            section.extend(_parse(self, plugin.body, src))
            out.append(section)
        return out


class TabsDirective(Directive):
    """Mitsuba's ``.. tabs::``: its ``code-tab`` children, one after the other."""
    has_content = True

    def run(self):
        holder = nodes.container(classes=["plugin-tabs"])
        self.state.nested_parse(self.content, self.content_offset, holder)
        return [holder]


class CodeTabDirective(Directive):
    """Mitsuba's ``.. code-tab:: LANG``: a code block captioned with its language."""
    required_arguments = 1
    has_content = True

    def run(self):
        lang = self.arguments[0]
        code = "\n".join(self.content)
        block = nodes.literal_block(code, code, language=lang)
        caption = {"xml": "XML", "python": "Python"}.get(lang, lang)
        container = nodes.container(classes=["literal-block-wrapper"], literal_block=True)
        container += nodes.caption(caption, caption)
        container += block
        return [container]


def monosp_role(name, rawtext, text, lineno, inliner, options=None, content=None):
    return [nodes.literal(rawtext, text)], []


# ----------------------------------------------------------------------------------
# The command line
# ----------------------------------------------------------------------------------

def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices.items())
    return []


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar or action.dest
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    fmt = argparse.HelpFormatter("x")
    metavar = fmt._format_args(action, action.dest.upper())
    return ", ".join(f"{o} {metavar}" for o in action.option_strings)


class CliDirective(Directive):
    """``.. mirrorenv-cli::``: every sub-command of ``mirrorenv``."""

    def run(self):
        from mirrorenv.cli import build_parser
        parser = build_parser()
        out = []
        for name, sub in _subparsers(parser):
            section = nodes.section(ids=[f"cli-{name}"], names=[f"cli-{name}"])
            section += nodes.title(text=f"mirrorenv {name}")
            if sub.description:
                for para in re.split(r"\n\s*\n", sub.description):
                    section += nodes.paragraph(text=" ".join(para.split()))
            usage = sub.format_usage().strip()
            section += nodes.literal_block(usage, usage, language="text")
            items = nodes.definition_list()
            fmt = sub._get_formatter()
            for action in sub._actions:
                if action.help == argparse.SUPPRESS:
                    continue
                term = nodes.term("", "", nodes.literal(text=_flags(action)))
                text = " ".join(fmt._expand_help(action).split()) if action.help else ""
                items += nodes.definition_list_item("", term,
                                                    nodes.definition("", nodes.paragraph(text=text)))
            section += items
            if sub.epilog:
                section += nodes.paragraph(text=" ".join(sub.epilog.split()))
            out.append(section)
        return out


def setup(app):
    app.add_directive("mirrorenv-plugins", PluginsDirective)
    app.add_directive("mirrorenv-cli", CliDirective)
    app.add_directive("tabs", TabsDirective)
    app.add_directive("code-tab", CodeTabDirective)
    app.add_role("monosp", monosp_role)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
