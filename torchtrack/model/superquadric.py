"""Superquadric ellipsoids with Barr's tapering and bending, meshed over the domain Ω (§2).

A part's volume is a superquadric in its own canonical frame, long axis ``z``:

    x = a1 · C(η)^ε1 · C(ω)^ε2,   y = a2 · C(η)^ε1 · S(ω)^ε2,   z = a3 · S(η)^ε1

with signed powers ``C(t)^e = sign(cos t)·|cos t|^e`` (Barr 1981), ``η ∈ [−π/2, π/2]``,
``ω ∈ [−π, π)``. Two deformations D follow, in this order (Barr 1984, the paper's [1]):

* **tapering** along z:  ``x ← (1 + t_x z / a3) x``,  ``y ← (1 + t_y z / a3) y``;
* **bending** of the z axis with curvature ``k`` (1/m) in the plane at angle ``α`` about z
  (Solina & Bajcsy 1990), written in a form that is smooth at ``k = 0``.

The 9 shape parameters of a part, in this order, are ``SHAPE_PARAMS``: (a1, a2, a3, ε1, ε2,
t_x, t_y, k, α); they form the part's block of ``x_d``. All functions broadcast over any
leading batch dimensions and are differentiable in the parameters.
"""
from __future__ import annotations

import math

import torch

SHAPE_PARAMS = ("a1", "a2", "a3", "eps1", "eps2", "taper_x", "taper_y", "bend_k", "bend_alpha")
N_SHAPE = len(SHAPE_PARAMS)


def _spow(c: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    """Signed power ``sign(c)·|c|^e``. Ω grids never sample c = 0 exactly (see ``omega_grid``)."""
    return torch.sign(c) * c.abs().clamp_min(1e-12).pow(e)


def omega_grid(n_eta: int, n_omega: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Node coordinates (η, ω) on Ω, cell-centred so no node lies on a pole or an axis.

    ``n_eta`` must be even and ``n_omega`` a multiple of 4: then no node has η = 0 or
    ω ∈ {0, ±π/2, π}, where the signed powers are not differentiable, and the grid is symmetric
    under ω → π − ω and ω → −ω (so mirrored parts have mirrored nodes).

    Returns:
        (n_eta * n_omega, 2) tensor, row-major over (η, ω).
    """
    if n_eta % 2 or n_omega % 4 or n_eta < 2:
        raise ValueError(f"resolution must be n_eta even, n_omega a multiple of 4; got {n_eta} x {n_omega}")
    eta = -math.pi / 2 + (torch.arange(n_eta, dtype=dtype, device=device) + 0.5) * math.pi / n_eta
    om = -math.pi + (torch.arange(n_omega, dtype=dtype, device=device) + 0.5) * 2 * math.pi / n_omega
    e, o = torch.meshgrid(eta, om, indexing="ij")
    return torch.stack([e.reshape(-1), o.reshape(-1)], dim=-1)


def grid_faces(n_eta: int, n_omega: int) -> torch.Tensor:
    """Triangles of the (η, ω) grid of ``omega_grid`` plus two pole fans.

    Vertex indices ``0 .. n_eta*n_omega-1`` are the grid nodes; ``n_eta*n_omega`` is the
    south pole (η = −π/2) and ``n_eta*n_omega + 1`` the north pole. Returns (F, 3) long,
    counter-clockwise seen from outside (outward normals).
    """
    idx = torch.arange(n_eta * n_omega).reshape(n_eta, n_omega)
    nxt = torch.roll(idx, -1, dims=1)
    a, b = idx[:-1], nxt[:-1]          # row i
    c, d = idx[1:], nxt[1:]            # row i + 1 (larger η, towards +z)
    tri = torch.cat([torch.stack([a, b, d], -1).reshape(-1, 3),
                     torch.stack([a, d, c], -1).reshape(-1, 3)])
    south, north = n_eta * n_omega, n_eta * n_omega + 1
    s = torch.stack([torch.full_like(idx[0], south), nxt[0], idx[0]], -1)
    n = torch.stack([torch.full_like(idx[-1], north), idx[-1], nxt[-1]], -1)
    return torch.cat([tri, s, n]).long()


def superquadric_points(params: torch.Tensor, eta_omega: torch.Tensor) -> torch.Tensor:
    """Undeformed superquadric points.

    Args:
        params: (..., 9) shape parameters (only a1, a2, a3, ε1, ε2 are read).
        eta_omega: (..., 2) coordinates on Ω, broadcastable against ``params[..., 0]``.

    Returns:
        (..., 3) points in the part's canonical frame.
    """
    a1, a2, a3, e1, e2 = (params[..., i] for i in range(5))
    eta, om = eta_omega[..., 0], eta_omega[..., 1]
    ce = _spow(torch.cos(eta), e1)
    return torch.stack([a1 * ce * _spow(torch.cos(om), e2),
                        a2 * ce * _spow(torch.sin(om), e2),
                        a3 * _spow(torch.sin(eta), e1)], dim=-1)


def superquadric_normals(params: torch.Tensor, eta_omega: torch.Tensor) -> torch.Tensor:
    """Outward (unnormalised) normals of the undeformed superquadric (Barr 1981):
    ``n = (C(η)^{2−ε1} C(ω)^{2−ε2} / a1, C(η)^{2−ε1} S(ω)^{2−ε2} / a2, S(η)^{2−ε1} / a3)``."""
    a1, a2, a3, e1, e2 = (params[..., i] for i in range(5))
    eta, om = eta_omega[..., 0], eta_omega[..., 1]
    ce = _spow(torch.cos(eta), 2 - e1)
    return torch.stack([ce * _spow(torch.cos(om), 2 - e2) / a1,
                        ce * _spow(torch.sin(om), 2 - e2) / a2,
                        _spow(torch.sin(eta), 2 - e1) / a3], dim=-1)


def _sinc(u: torch.Tensor) -> torch.Tensor:
    """sin(u)/u, smooth at 0."""
    return torch.sinc(u / math.pi)


def deform(params: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Barr tapering then bending of canonical points.

    Args:
        params: (..., 9) shape parameters.
        p: (..., 3) points from ``superquadric_points``.

    Returns:
        (..., 3) deformed points.
    """
    a3, tx, ty, k, alpha = params[..., 2], params[..., 5], params[..., 6], params[..., 7], params[..., 8]
    x, y, z = p.unbind(-1)
    x = (1 + tx * z / a3) * x
    y = (1 + ty * z / a3) * y
    # Bending (Solina & Bajcsy): d is the coordinate along the bending direction; γ = k z.
    ca, sa = torch.cos(alpha), torch.sin(alpha)
    d = x * ca + y * sa
    u = k * z
    one_minus_cos_over_k = 0.5 * k * z * z * _sinc(0.5 * u) ** 2  # (1 − cos γ)/k
    shift = one_minus_cos_over_k - d * (1 - torch.cos(u))          # R − r
    z_new = z * _sinc(u) - d * torch.sin(u)                         # sin γ (1/k − d)
    return torch.stack([x + ca * shift, y + sa * shift, z_new], dim=-1)


def deform_jacobian(params: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Analytic Jacobian ∂deform(p)/∂p, (..., 3, 3), of tapering followed by bending."""
    a3, tx, ty, k, alpha = params[..., 2], params[..., 5], params[..., 6], params[..., 7], params[..., 8]
    x, y, z = p.unbind(-1)
    fx, fy = 1 + tx * z / a3, 1 + ty * z / a3
    x1, y1 = fx * x, fy * y
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    Jt = torch.stack([torch.stack([fx, zero, tx * x / a3], -1),
                      torch.stack([zero, fy, ty * y / a3], -1),
                      torch.stack([zero, zero, one], -1)], -2)
    ca, sa = torch.cos(alpha), torch.sin(alpha)
    d = x1 * ca + y1 * sa
    u = k * z
    omc, su, cu = 1 - torch.cos(u), torch.sin(u), torch.cos(u)
    g = 1 - d * k
    ca, sa = ca.expand_as(x), sa.expand_as(x)
    Jb = torch.stack([torch.stack([1 - ca * ca * omc, -ca * sa * omc, ca * su * g], -1),
                      torch.stack([-sa * ca * omc, 1 - sa * sa * omc, sa * su * g], -1),
                      torch.stack([-ca * su, -sa * su, cu * g], -1)], -2)
    return Jb @ Jt


def _cofactor_apply(jac: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """cof(J)·n = det(J) J^{-T} n without an inverse; jac: (..., 3, 3) with jac[..., :, j] = ∂f/∂p_j."""
    c0, c1, c2 = jac[..., :, 0], jac[..., :, 1], jac[..., :, 2]
    cof = torch.stack([torch.cross(c1, c2, dim=-1), torch.cross(c2, c0, dim=-1),
                       torch.cross(c0, c1, dim=-1)], dim=-1)  # columns of cof(J)
    return (cof * n.unsqueeze(-2)).sum(-1)


def surface(params: torch.Tensor, eta_omega: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Deformed superquadric nodes and their outward unit normals.

    Normals are exact: the undeformed analytic normal mapped through the cofactor of the
    deformation's Jacobian (``deform_jacobian``).

    Args:
        params: (..., 9) shape parameters per node (broadcast a part's row over its nodes).
        eta_omega: (..., 2) node coordinates on Ω.

    Returns:
        points (..., 3) and unit normals (..., 3) in the part's canonical frame.
    """
    p = superquadric_points(params, eta_omega)
    n = superquadric_normals(params, eta_omega)
    nd = _cofactor_apply(deform_jacobian(params, p), n)
    return deform(params, p), nd / nd.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def shape_jacobian(params: torch.Tensor, eta_omega: torch.Tensor) -> torch.Tensor:
    """∂(deformed node)/∂(9 shape parameters), by forward-mode autodiff.

    Args:
        params: (..., 9); eta_omega: (..., 2).

    Returns:
        (..., 3, 9).
    """
    f = lambda th: deform(th, superquadric_points(th, eta_omega))  # noqa: E731
    params = params.contiguous()
    cols = []
    for j in range(N_SHAPE):
        e = params.new_zeros(params.shape)
        e[..., j] = 1
        _, dq = torch.func.jvp(f, (params,), (e,))
        cols.append(dq)
    return torch.stack(cols, dim=-1)
