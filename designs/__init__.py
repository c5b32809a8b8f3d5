"""Design methods built on torchfem. Each returns a result that :func:`save` writes as a result
directory (``docs/results.md``); ``run(..., out=DIR)`` does it at the end of the run.

The methods are imported on first use (``designs.compliance`` imports no other method), so a
script or a CLI call pays only for the method it runs.
"""

from importlib import import_module

METHODS = (
    "appearance",
    "compliance",
    "frequency",
    "mass",
    "material",
    "strength",
    "stress",
    "twoscale",
)
_RESULT = ("FORMAT_VERSION", "Result", "save")

__all__ = [*_RESULT, *METHODS]


def __getattr__(name):
    if name in METHODS:
        return import_module(f".{name}", __name__)
    if name in _RESULT:
        return getattr(import_module(".result", __name__), name)
    raise AttributeError(f"module 'designs' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
