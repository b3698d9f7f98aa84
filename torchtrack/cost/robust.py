"""Robust radial error distributions ρ(s, σ), with ρ' and ρ'' in one call (§3.1, eqs. 2–3).

Every ρ here is an increasing function of the squared (weighted) error ``s = Δrᵀ W Δr`` with
``ρ(0) = 0`` and ``ρ'(0) = ν / σ²``: a central peak of width σ and a background of outliers of
level ν. Derivatives are with respect to s; ``derivatives=False`` returns ρ alone (``d1`` and
``d2`` None), for costs that need no derivatives.

* ``lorentzian``  ρ = ν log(1 + s/σ²)                                  (eq. 2)
* ``leclerc``     ρ = ν (1 − exp(−s/σ²))                               (eq. 3)
* ``gaussian``    ρ = ν s/σ²  (the non-robust least-squares reference)
"""
from __future__ import annotations

from typing import NamedTuple

import torch


class Rho(NamedTuple):
    """ρ(s) and its first and second derivatives with respect to s, each shaped like s (None
    when not asked for)."""

    rho: torch.Tensor
    d1: torch.Tensor | None
    d2: torch.Tensor | None


def lorentzian(s: torch.Tensor, sigma: float | torch.Tensor = 1.0, nu: float | torch.Tensor = 1.0,
               derivatives: bool = True) -> Rho:
    """Lorentzian, eq. 2: ρ = ν log(1 + s/σ²)."""
    a = 1.0 / (sigma * sigma)
    u = 1.0 + s * a
    if not derivatives:
        return Rho(nu * torch.log(u), None, None)
    # (torch.reciprocal(t) * c is what c / t computes, without Python's reflected-operator wrapper)
    return Rho(nu * torch.log(u), torch.reciprocal(u) * (nu * a), torch.reciprocal(u * u) * (-nu * a * a))


def leclerc(s: torch.Tensor, sigma: float | torch.Tensor = 1.0, nu: float | torch.Tensor = 1.0,
            derivatives: bool = True) -> Rho:
    """Leclerc, eq. 3: ρ = ν (1 − exp(−s/σ²))."""
    a = 1.0 / (sigma * sigma)
    e = torch.exp(-s * a)
    if not derivatives:
        return Rho(nu * torch.rsub(e, 1.0), None, None)
    return Rho(nu * torch.rsub(e, 1.0), nu * a * e, -nu * a * a * e)


def gaussian(s: torch.Tensor, sigma: float | torch.Tensor = 1.0, nu: float | torch.Tensor = 1.0,
             derivatives: bool = True) -> Rho:
    """Quadratic: ρ = ν s/σ² (ρ'' = 0)."""
    a = nu / (sigma * sigma)
    if not derivatives:
        return Rho(a * s, None, None)
    return Rho(a * s, torch.full_like(s, 1.0) * a, torch.zeros_like(s))


ROBUST = {"lorentzian": lorentzian, "leclerc": leclerc, "gaussian": gaussian}


def robust(name: str):
    """The ρ function called ``name`` (``lorentzian``, ``leclerc`` or ``gaussian``)."""
    try:
        return ROBUST[name]
    except KeyError:
        raise ValueError(f"unknown error distribution '{name}' (known: {', '.join(ROBUST)})") from None
