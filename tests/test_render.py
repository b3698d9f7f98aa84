"""Rasteriser and renderer against known geometry: depth order, a sphere's silhouette, an arm
across the torso."""
import math

import numpy as np
import pytest
import torch

from torchtrack import Camera
from torchtrack.data.synth import Renderer, demo_poses, load_background, procedural_background
from torchtrack.model.superquadric import grid_faces, omega_grid, surface
from torchtrack.raster import rasterize


def test_nearer_triangle_wins_whatever_the_order():
    uv = torch.tensor([[10.0, 10], [50, 10], [10, 50], [5.0, 5], [60, 5], [5, 60]])
    depth = torch.tensor([2.0, 2, 2, 3, 3, 3])
    for faces in (torch.tensor([[0, 1, 2], [3, 4, 5]]), torch.tensor([[3, 4, 5], [0, 1, 2]])):
        r = rasterize(uv, depth, faces, 64, 64)
        near_id = int((faces == 0).any(1).nonzero()[0])
        assert int(r.face[20, 20]) == near_id and abs(float(r.depth[20, 20]) - 2.0) < 1e-6
        assert int(r.face[55, 6]) == 1 - near_id            # only the far triangle covers (x=6, y=55)
        assert int(r.face[63, 63]) == -1 and math.isinf(float(r.depth[63, 63]))


def test_depth_is_perspective_correct():
    # a plane z = 2 + x (camera coords) seen through a pinhole: rasterised depth must match it
    cam = Camera.default(200, 200)
    P = torch.tensor([[-1.0, -1, 1], [1, -1, 3], [1, 1, 3], [-1, 1, 1]])
    uv, z = cam.project(P)
    r = rasterize(uv, z, torch.tensor([[0, 1, 2], [0, 2, 3]]), 200, 200)
    ys, xs = torch.nonzero(r.mask, as_tuple=True)
    K = cam.K
    # back-project pixel rays and intersect with the plane z = 2 + X
    a = (xs.float() - K[0, 2]) / K[0, 0]
    zt = 2 / (1 - a)
    assert torch.allclose(r.depth[ys, xs], zt, rtol=1e-4)


def test_sphere_silhouette_is_the_predicted_disc():
    radius, dist = 0.5, 4.0
    ne, no = 40, 64
    eo = torch.cat([omega_grid(ne, no), torch.tensor([[-math.pi / 2, 0.0], [math.pi / 2, 0.0]])])
    p = torch.tensor([radius, radius, radius, 1, 1, 0, 0, 0, 0.0])
    v, _ = surface(p, eo)
    v = v + torch.tensor([0.0, 0.0, dist])
    cam = Camera.default(400, 400, fov_deg=40)
    uv, z = cam.project(v)
    r = rasterize(uv, z, grid_faces(ne, no), 400, 400)
    f = float(cam.K[0, 0])
    R = f * radius / math.sqrt(dist**2 - radius**2)          # exact silhouette radius of a sphere
    area = float(r.mask.sum())
    assert abs(area - math.pi * R**2) / (math.pi * R**2) < 0.02
    ys, xs = torch.nonzero(r.mask, as_tuple=True)
    assert abs(float(xs.float().mean()) - float(cam.K[0, 2])) < 0.5
    assert abs(float(ys.float().mean()) - float(cam.K[1, 2])) < 0.5
    assert abs(float(r.depth[200, 200]) - (dist - radius)) < 2e-3  # nearest point of the sphere


@pytest.fixture(scope="module")
def small_renderer():
    return Renderer("human", Camera.default(320, 240), noise=0.0, blur=0.0, resolution_scale=1.5)


def test_arm_across_the_torso_hides_the_torso(small_renderer):
    r = small_renderer
    L = r.model.layout
    D = math.pi / 180
    x = L.vector({"r_shoulder_flex": 60 * D, "r_shoulder_abd": -40 * D, "r_elbow_flex": 30 * D, "root_tz": 3.5})
    out = r.render(x)
    j = dict(zip(r.model.joint_names, r.model.joints(x[None])[0]))
    seg = j["r_elbow"] + torch.linspace(0, 1, 21)[:, None] * (j["r_wrist"] - j["r_elbow"])
    p = seg[seg[:, 0].abs().argmin()]                          # forearm point over the body midline
    (u, v), = r.camera.project(p[None])[0].round().long().tolist()
    names = r.model.part_names
    assert out.part[v, u] == names.index("r_forearm")
    rest = r.render(L.vector({"root_tz": 3.5}))               # without the arm in front: torso
    assert rest.part[v, u] == names.index("torso")
    assert out.depth[v, u] < rest.depth[v, u] - 0.1


def test_render_frame_contents(small_renderer):
    r = small_renderer
    labels, poses = demo_poses(r.model.layout)
    assert len(labels) == len(poses) >= 4
    out = r.render(poses[0])
    assert out.image.shape == (240, 320, 3) and out.image.dtype == np.uint8
    fg = out.part >= 0
    assert 0.02 < fg.mean() < 0.5
    gt = r.ground_truth(poses[:1])
    for n in ("pelvis", "thorax", "l_knee", "r_elbow"):
        u, v = np.round(gt.joints2d[0, gt.joints.index(n)]).astype(int)
        assert fg[v, u], n                                     # inner joints project inside the body
    assert set(np.unique(out.part[fg])) == set(range(r.model.n_parts))  # every part visible from the front


def test_noise_and_background():
    bg = procedural_background(64, 48, seed=3)
    assert bg.shape == (48, 64, 3) and bg.std() > 20
    assert np.array_equal(bg, procedural_background(64, 48, seed=3))
    r = Renderer("arm", Camera.default(64, 48), background=bg, noise=5.0, blur=0.0, seed=1)
    out = r.render(r.model.layout.vector({"root_tz": 50.0}))  # arm far away: almost all background
    diff = out.image.astype(float) - bg.astype(float)
    assert 3.5 < diff[out.part < 0].std() < 6.5


def test_real_background(shared_data):
    bg = load_background(shared_data / "backgrounds" / "skimage_coffee.png", 640, 480)
    assert bg.shape == (480, 640, 3)


@pytest.mark.parametrize("scale", [0.25, 1.0])
@pytest.mark.parametrize("tiles", [True, False])
def test_pool_zbuffer_matches_rasterising_each_mesh(scale, tiles, monkeypatch):
    """The pool z-buffer (tiles for small triangles, box enumeration for large ones) against
    ``rasterize`` of every mesh on its own: same covered pixels, same nearest depth and part."""
    from helpers import random_pose

    import torchtrack.raster
    from torchtrack import BodyModel
    monkeypatch.setattr(torchtrack.raster, "TILE_MIN_TRIANGLES", 0 if tiles else 10**9)
    from torchtrack.raster import DEPTH_QUANTUM, decode_keys, zbuffer_keys
    m = BodyModel("human")
    cam = Camera.default(640, 480)
    g = torch.Generator().manual_seed(5)
    x = random_pose(m, g, batch=5)
    x[:, m.layout.index("root_tz")] = torch.tensor([2.5, 3.0, 4.0, 6.0, 9.0])
    x[:, m.layout.index("root_tx")] = torch.tensor([1.2, -1.3, 0.0, 0.0, 0.0])   # across the image's sides
    st = m(x)
    uv, depth = cam.project(st.nodes)
    low = (uv + 0.5) * scale - 0.5
    W, H = math.ceil(640 * scale), math.ceil(480 * scale)
    faces = m.occluder_faces
    label = m.node_part[faces[:, 0]]
    front = ((st.nodes - cam.center) * st.normals).sum(-1) < 0
    fmask = front[:, faces].any(-1)
    z, lab = decode_keys(zbuffer_keys(low, depth, faces, label, W, H, fmask))
    bad = total = 0
    for b in range(x.shape[0]):
        f = faces[fmask[b]]
        r = rasterize(low[b], depth[b], f, W, H)
        ref_lab = torch.where(r.mask, label[fmask[b]][r.face.clamp_min(0)], -1)
        same = (r.mask == (lab[b] >= 0)) & (~r.mask | ((z[b] - r.depth).abs() <= DEPTH_QUANTUM) & (ref_lab == lab[b]))
        bad += int((~same).sum())
        total += int(r.mask.sum())
    assert total > 1000
    assert bad <= 0.002 * total          # pixels on a triangle's edge, within float rounding
