"""The keys of a stress limit in the compliance and appearance problems: their field types, their
defaults, and the checks a problem makes (see :mod:`designs.stress.constraint` for the constraint).

Kept apart from the constraint so a problem module imports them without the stress design."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from torchfem.errors import TorchFEMError

from .config import PositiveFloat

__all__ = ["STRESS_DEFAULTS", "check_stress_limit", "drop_idle_stress_keys"]

# the field types the problems declare (the stress design's ranges)
SigmaAllow = PositiveFloat | None
StressMethod = Literal["pnorm", "ks"]
StressRelaxation = Literal["qp", "epsilon", "stiffness"]
PnormP = Annotated[float, Field(ge=1, le=64)]
KsRho = Annotated[float, Field(gt=0, le=1000)]
RelaxationQ = Annotated[float, Field(gt=0, le=1)]
RelaxationEps = Annotated[float, Field(gt=0, lt=1)]
NormalizationAlpha = Annotated[float, Field(gt=0, le=1)]

#: the keys a problem takes, with their defaults (sigma_allow None: no stress limit)
STRESS_DEFAULTS = {
    "sigma_allow": None,
    "stress_method": "pnorm",
    "pnorm_p": 8.0,
    "ks_rho": 50.0,
    "stress_relaxation": "qp",
    "relaxation_q": 0.5,
    "relaxation_eps": 0.2,
    "normalization_alpha": 0.5,
}


def drop_idle_stress_keys(data: dict) -> dict:
    """``data`` (a problem's ``to_dict()``) without the stress keys that are at their defaults
    while ``sigma_allow`` is unset: a problem without a stress limit records (result.json,
    checkpoint identity) exactly what it did before the keys existed."""
    if data.get("sigma_allow") is not None:
        return data
    return {k: v for k, v in data.items() if k not in STRESS_DEFAULTS or v != STRESS_DEFAULTS[k]}


def check_stress_limit(sigma_allow, *, optimizer: str, filter: str) -> None:
    """Refuse a stress limit the loop cannot honour: OC takes one (volume) constraint, and the
    sensitivity filter's modified gradient is no gradient of a stress constraint."""
    if sigma_allow is None:
        return
    if optimizer == "oc":
        raise TorchFEMError(
            "sigma_allow adds a stress constraint, which OC cannot take (one volume constraint "
            "only): use optimizer 'mma' or 'gcmma'"
        )
    if filter == "sensitivity":
        raise TorchFEMError(
            "sigma_allow needs true gradients of the stress constraint, which the sensitivity "
            "filter does not give: use filter 'density' or 'none'"
        )
