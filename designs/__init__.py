"""Design methods built on torchfem. Each returns a :class:`Result` written as a result
directory (``docs/results.md``)."""

from . import appearance, compliance, frequency, mass, material
from .result import FORMAT_VERSION, Result, write_result

__all__ = [
    "FORMAT_VERSION",
    "Result",
    "appearance",
    "compliance",
    "frequency",
    "mass",
    "material",
    "write_result",
]
