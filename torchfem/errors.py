"""Exceptions raised by torchfem.

Every error a user can cause derives from :class:`TorchFEMError`, itself a ``ValueError``, so
callers can catch one type and the CLI can print a one-line reason instead of a traceback.
"""


class TorchFEMError(ValueError):
    """A problem with the user's input: bad mesh, bad parameters, impossible setup."""


class UnderConstrainedError(TorchFEMError):
    """The stiffness matrix is singular because rigid-body modes are not suppressed."""


class ConvergenceError(TorchFEMError):
    """An iterative solver stopped before reaching its tolerance."""
