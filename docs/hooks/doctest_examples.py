"""Griffe extension (mkdocstrings' ``extensions`` option): doctest examples render as code.

Griffe's numpydoc parser knows the section ``Examples`` (it splits it into text and ``pycon``
code blocks), but it takes a singular ``Example`` for a plain admonition, and a ``>>>`` block
outside any section for plain text: Markdown then reads the ``>>>`` lines as nested block
quotes, ``| | | g = Grid(...)`` on one line. This extension reads ``Example`` as ``Examples`` and
fences the other doctest blocks as ``pycon`` code, in the API pages only (the docstrings and their
doctests are untouched).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_DASHES = re.compile(r"^[ \t]*-{3,}[ \t]*$")


def _is_header(lines: list[str], i: int) -> bool:
    return bool(lines[i].strip()) and i + 1 < len(lines) and bool(_DASHES.match(lines[i + 1]))


def rewrite(text: str) -> str:
    """``text`` (a cleaned numpydoc docstring) with its doctests as Griffe renders code."""
    lines = text.split("\n")
    out: list[str] = []
    in_examples = in_fence = False
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            in_fence = not in_fence
        elif not in_fence and _is_header(lines, i):
            if stripped == "Example":
                line = line.replace("Example", "Examples")
            in_examples = line.strip().lower() == "examples"
        elif not in_fence and not in_examples and stripped.startswith(">>>"):
            indent = line[: len(line) - len(line.lstrip())]
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(lines[i])
                i += 1
            out += [f"{indent}```pycon", *block, f"{indent}```"]
            continue
        out.append(line)
        i += 1
    return "\n".join(out)


class DoctestExamples(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        docstring = obj.docstring
        if docstring is not None and ">>>" in docstring.value:
            docstring.value = rewrite(docstring.value)
