"""Griffe extension (mkdocstrings' ``extensions`` option): the project's field lists render with
their descriptions in the Description column.

The docstrings write each parameter or attribute as ``name : what it is, its shape and units``
(one line, continued by indented lines). Numpydoc reads the text after the colon as the *type*,
so the API tables showed every description in the Type column and an empty Description. In the
``Parameters``, ``Other Parameters`` and ``Attributes`` sections this extension moves that text
to the description (``name`` alone on its line, the text indented under it), for the API pages
only; the types then come from the signature's annotations. Sphinx roles (``:class:`~a.B```,
``:func:`f```), which Markdown shows as raw text, become code spans (``B``, ``f``).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_DASHES = re.compile(r"^[ \t]*-{3,}[ \t]*$")
_ENTRY = re.compile(r"^(?P<indent>[ \t]*)(?P<names>[\w*][\w*, ]*?) : (?P<text>.+)$")
_SECTIONS = {"parameters", "other parameters", "attributes"}
_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj):`(~?)([^`]+)`")


def _role(match: re.Match) -> str:
    target = match[2]
    return f"`{target.rsplit('.', 1)[-1] if match[1] else target}`"


def rewrite(text: str) -> str:
    """``text`` (a cleaned numpydoc docstring) with ``name : text`` entries of its field
    sections as ``name`` over the indented ``text``."""
    lines = text.split("\n")
    out: list[str] = []
    section = None
    indent = None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and line.strip() and _DASHES.match(lines[i + 1]):
            section = line.strip().lower()
            indent = len(line) - len(line.lstrip())
            out.append(line)
            continue
        match = _ENTRY.match(line) if section in _SECTIONS else None
        if match and len(match["indent"]) == indent:
            out += [match["indent"] + match["names"], match["indent"] + "    " + match["text"]]
            continue
        out.append(line)
    return _ROLE.sub(_role, "\n".join(out))


class NumpyFields(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        docstring = obj.docstring
        if docstring is not None:
            docstring.value = rewrite(docstring.value)
