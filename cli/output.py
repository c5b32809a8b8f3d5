"""Printing for the CLI: a human summary table by default, one JSON object with ``--json``."""

from __future__ import annotations

import json
import sys


def emit(result: dict, as_json: bool, title: str = "") -> None:
    """Print ``result``: as one JSON object on stdout, or as an aligned key/value table."""
    from designs.result import json_safe

    result = json_safe(result)
    if as_json:
        json.dump(result, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return
    if title:
        print(title)
    width = max((len(k) for k in result), default=0)
    for key, value in result.items():
        if isinstance(value, list) and len(value) > 8:
            value = f"[{len(value)} values] ... {value[-1]}"
        elif isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, dict):
            value = ", ".join(f"{k}={_short(v)}" for k, v in value.items())
        print(f"  {key:<{width}}  {value}")


def _short(v):
    return f"{v:.4g}" if isinstance(v, float) else v


def _one_line(message) -> str:
    """Control characters a user typed (a newline, a carriage return inside an argument) shown
    escaped, so a message stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message))


def fail(message: str, code: int = 2) -> None:
    """Exit with a one-line reason on stderr (no traceback for user mistakes)."""
    print(f"torchfem: error: {_one_line(message)}", file=sys.stderr)
    raise SystemExit(code)


def warn(message, category=None, filename=None, lineno=None, file=None, line=None) -> None:
    """A warning as one line on stderr, ``torchfem: warning: ...`` (a ``warnings.showwarning``
    for the command line, where the source line of the warning means nothing to a user)."""
    print(f"torchfem: warning: {_one_line(message)}", file=sys.stderr)
