"""Choosing μ by Morozov's discrepancy principle: the largest μ whose fit leaves a data misfit of
at most τ times the noise level.

A larger μ ties more neighbours together (fewer regions, L0) or smooths more (L2), and the fitted
data misfit grows with it. Data with noise of level η cannot be fitted better than η without
fitting the noise, so the principle takes the most regularized solution that still explains the
data to within τ η (τ slightly above 1 for the chance in the noise's realized norm; Engl, Hanke
and Neubauer 1996, §4.3). The search brackets that μ by factors of ``factor`` from a start value,
then bisects the bracket in log μ ``refinements`` times, every trial warm-started from the
nearest trial's solution so that each costs a few ADMM iterations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Trial", "discrepancy_search"]


@dataclass(frozen=True)
class Trial:
    """One fit of the search.

    Attributes
    ----------
    mu : the regularization weight (the problem's ``mu``, per component and pair).
    misfit : the fitted data misfit (RMS relative level, :meth:`Fidelity.misfit`).
    state : what the trial returned for the next warm start and for the result.
    """

    mu: float
    misfit: float
    state: Any


def discrepancy_search(
    fit: Callable[[float, Any], tuple[float, Any]],
    mu0: float,
    level: float,
    *,
    factor: float = 10.0,
    refinements: int = 2,
    max_steps: int = 6,
) -> tuple[Trial, list[Trial], str]:
    """The largest μ on a log grid whose fit has misfit ≤ ``level``.

    Parameters
    ----------
    fit : ``fit(mu, warm) -> (misfit, state)``, ``warm`` the state of the nearest trial so far
        (None for the first).
    mu0 : the first μ tried (> 0).
    level : the misfit allowed, τ η.
    factor : the bracketing step in μ.
    refinements : bisections of the bracket in log μ (each halves log(hi / lo)).
    max_steps : bracketing steps at most, in either direction.

    Returns
    -------
    (chosen trial, all trials in the order run, outcome) with outcome ``"bracketed"``, or
    ``"at_largest"`` (even the largest μ tried fits to the level: the data are explained by
    that much regularization) or ``"not_reached"`` (no μ tried reached the level: model error
    or a wrong noise level; the smallest μ is returned).

    Examples
    --------
    >>> chosen, trials, how = discrepancy_search(lambda mu, w: (mu ** 0.5, None), 1e-2, 0.05)
    >>> how, round(chosen.mu, 5), len(trials)
    ('bracketed', 0.00178, 4)
    """
    if not mu0 > 0:
        raise ValueError(f"mu0 = {mu0!r}: the discrepancy search starts from a positive μ")
    trials: list[Trial] = []

    def run(mu: float) -> Trial:
        warm = None
        if trials:
            warm = min(trials, key=lambda t: abs(math.log(t.mu / mu))).state
        misfit, state = fit(mu, warm)
        trials.append(Trial(mu, float(misfit), state))
        return trials[-1]

    first = run(mu0)
    lo = hi = None
    if first.misfit <= level:
        lo = first
        for _ in range(max_steps):
            t = run(lo.mu * factor)
            if t.misfit > level:
                hi = t
                break
            lo = t
        if hi is None:
            return lo, trials, "at_largest"
    else:
        hi = first
        for _ in range(max_steps):
            t = run(hi.mu / factor)
            if t.misfit <= level:
                lo = t
                break
            hi = t
        if lo is None:
            return min(trials, key=lambda t: t.mu), trials, "not_reached"
    for _ in range(refinements):
        t = run(math.sqrt(lo.mu * hi.mu))
        if t.misfit <= level:
            lo = t
        else:
            hi = t
    return lo, trials, "bracketed"
