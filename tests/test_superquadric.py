"""Superquadrics and Barr deformations against closed forms and finite differences."""
import math

import pytest
import torch

from torchtrack.model.superquadric import (deform, deform_jacobian, grid_faces, omega_grid, shape_jacobian,
                                           superquadric_points, surface)



@pytest.fixture(autouse=True)
def float64_default():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def params(a1=0.1, a2=0.07, a3=0.2, e1=1.0, e2=1.0, tx=0.0, ty=0.0, k=0.0, al=0.0):
    return torch.tensor([a1, a2, a3, e1, e2, tx, ty, k, al], dtype=torch.float64)


def test_ellipsoid_points_and_normals():
    p = params()
    eo = omega_grid(12, 16, dtype=torch.float64)
    q, n = surface(p, eo)
    a = p[:3]
    assert torch.allclose(((q / a) ** 2).sum(-1), torch.ones(len(q)), atol=1e-12)
    g = 2 * q / a**2                                  # gradient of the implicit function
    assert torch.allclose(n, g / g.norm(dim=-1, keepdim=True), atol=1e-12)


@pytest.mark.parametrize("e1,e2", [(0.3, 0.5), (0.8, 1.0), (1.5, 1.2)])
def test_inside_outside_function(e1, e2):
    p = params(e1=e1, e2=e2)
    q = superquadric_points(p, omega_grid(10, 12, dtype=torch.float64))
    a1, a2, a3 = p[:3]
    F = ((q[:, 0] / a1).abs() ** (2 / e2) + (q[:, 1] / a2).abs() ** (2 / e2)) ** (e2 / e1) + \
        (q[:, 2] / a3).abs() ** (2 / e1)
    assert torch.allclose(F, torch.ones_like(F), atol=1e-9)


def _fd_tangents(p, eo, h=1e-6):
    f = lambda e: deform(p, superquadric_points(p, e))  # noqa: E731
    de = torch.tensor([h, 0.0])
    do = torch.tensor([0.0, h])
    return (f(eo + de) - f(eo - de)) / (2 * h), (f(eo + do) - f(eo - do)) / (2 * h)


@pytest.mark.parametrize("kw", [dict(), dict(tx=-0.4, ty=0.3), dict(k=2.0, al=0.7),
                                dict(e1=0.6, e2=0.8, tx=0.2, ty=-0.3, k=-1.5, al=-2.0)])
def test_deformed_normals_are_perpendicular_and_outward(kw):
    p = params(**kw)
    eo = omega_grid(10, 16, dtype=torch.float64)
    q, n = surface(p, eo)
    t1, t2 = _fd_tangents(p, eo)
    assert (n * t1).sum(-1).abs().max() / t1.norm(dim=-1).max() < 1e-6
    assert (n * t2).sum(-1).abs().max() / t2.norm(dim=-1).max() < 1e-6
    cross = torch.linalg.cross(t2, t1)                # ∂ω × ∂η points outward (see grid_faces)
    assert ((cross * n).sum(-1) > 0).all()
    assert torch.allclose(n.norm(dim=-1), torch.ones(len(n)))


def test_deform_jacobian_matches_autograd():
    p = params(tx=0.3, ty=-0.2, k=1.7, al=0.4)
    pts = torch.randn(50, 3) * 0.1
    J = deform_jacobian(p, pts)
    Ja = torch.stack([torch.func.jacfwd(lambda v: deform(p, v))(x) for x in pts])
    assert torch.allclose(J, Ja, atol=1e-12)


def test_tapering_scales_cross_section_linearly():
    p = params(tx=0.5, ty=-0.5)
    pts = torch.tensor([[0.1, 0.07, 0.2], [0.1, 0.07, -0.2], [0.1, 0.07, 0.0]])
    q = deform(p, pts)
    assert torch.allclose(q[:, 0], torch.tensor([0.15, 0.05, 0.1]))
    assert torch.allclose(q[:, 1], torch.tensor([0.035, 0.105, 0.07]))


def test_bending_maps_the_axis_onto_a_circle_and_is_smooth_at_zero():
    k, al = 2.5, 0.6
    p = params(k=k, al=al)
    z = torch.linspace(-0.2, 0.2, 21)
    axis = torch.stack([torch.zeros_like(z), torch.zeros_like(z), z], -1)
    q = deform(p, axis)
    centre = torch.tensor([math.cos(al) / k, math.sin(al) / k, 0.0])
    assert torch.allclose((q - centre).norm(dim=-1), torch.full_like(z, 1 / k), atol=1e-12)
    assert torch.allclose((q[1:] - q[:-1]).norm(dim=-1).sum(), torch.tensor(0.4), atol=1e-4)  # arc length kept
    pts = torch.randn(20, 3) * 0.1
    assert torch.allclose(deform(params(k=1e-9, al=al), pts), deform(params(k=0.0, al=al), pts), atol=1e-9)
    assert torch.allclose(deform(params(k=0.0), pts), pts)


def test_shape_jacobian_matches_finite_differences():
    p = params(e1=0.7, e2=0.9, tx=0.2, ty=-0.1, k=1.2, al=0.5)
    eo = omega_grid(6, 8, dtype=torch.float64)
    J = shape_jacobian(p.expand(len(eo), -1), eo)
    f = lambda th: deform(th, superquadric_points(th, eo))  # noqa: E731
    h = 1e-6
    for j in range(9):
        e = torch.zeros(9)
        e[j] = h
        fd = (f(p + e) - f(p - e)) / (2 * h)
        assert torch.allclose(J[..., j], fd, atol=1e-7), j


def test_mesh_is_closed_and_outward():
    ne, no = 8, 12
    faces = grid_faces(ne, no)
    edges = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    und = torch.sort(edges, dim=1).values
    _, counts = torch.unique(und, dim=0, return_counts=True)
    assert (counts == 2).all()                       # every edge shared by exactly two triangles
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == len(edges)               # consistently oriented
    p = params(a1=0.1, a2=0.1, a3=0.1)
    eo = torch.cat([omega_grid(ne, no, dtype=torch.float64),
                    torch.tensor([[-math.pi / 2, 0.0], [math.pi / 2, 0.0]])])
    v, _ = surface(p, eo)
    tri = v[faces]
    vol = (tri[:, 0] * torch.linalg.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert 0.8 * 4 / 3 * math.pi * 1e-3 < vol < 4 / 3 * math.pi * 1e-3   # positive: outward


def test_grid_avoids_axes_and_rejects_bad_resolutions():
    eo = omega_grid(6, 12, dtype=torch.float64)
    assert (torch.cos(eo[:, 1]).abs() > 1e-3).all() and (torch.sin(eo[:, 1]).abs() > 1e-3).all()
    assert (eo[:, 0].abs() > 1e-3).all()
    with pytest.raises(ValueError):
        omega_grid(6, 10)
    with pytest.raises(ValueError):
        omega_grid(5, 12)
