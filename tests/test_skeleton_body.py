"""The foreign body (``synth --body skeleton``): closed outward surfaces, known silhouette
geometry, and the sequence it writes."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from torchtrack import Camera
from torchtrack.model import JOINTS15
from torchtrack.mocap.skeleton_body import HEAD_TOP, Build, SkeletonBody, _Surface, _vertex_normals, \
    skeleton_ground_truth

STAND = {"pelvis": (0, -0.95, 0), "thorax": (0, -1.45, 0), "head": (0, -1.55, 0),
         "l_shoulder": (0.18, -1.42, 0), "l_elbow": (0.20, -1.15, 0), "l_wrist": (0.21, -0.90, 0),
         "r_shoulder": (-0.18, -1.42, 0), "r_elbow": (-0.20, -1.15, 0), "r_wrist": (-0.21, -0.90, 0),
         "l_hip": (0.10, -0.95, 0), "l_knee": (0.10, -0.50, 0), "l_ankle": (0.10, -0.08, 0),
         "r_hip": (-0.10, -0.95, 0), "r_knee": (-0.10, -0.50, 0), "r_ankle": (-0.10, -0.08, 0)}


def _standing(T=1):
    return np.tile(np.array([STAND[n] for n in JOINTS15], float), (T, 1, 1))


def _closed_outward(v, f):
    """Every edge in exactly two faces, once each way (a closed, consistently oriented surface),
    and a positive enclosed volume (faces wound outward)."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    fwd = {tuple(x) for x in e.tolist()}
    assert len(fwd) == len(e)                                 # no directed edge twice
    assert all((b, a) in fwd for a, b in fwd)                 # each edge met the other way round
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    return vol


def test_capsule_is_closed_outward_and_has_its_volume():
    S = _Surface(M=48)
    p0, p1, r = np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.1, 0.5]), 0.05
    S.capsule(p0, p1, r, r, np.array([0, 0, 1.0]), (1, 1, 1), 0, K=24, L=12)
    v, f, _, _ = S.arrays()
    vol = _closed_outward(v, f)
    L = np.linalg.norm(p1 - p0)
    exact = math.pi * r * r * L + 4 / 3 * math.pi * r ** 3
    assert vol == pytest.approx(exact, rel=0.02)              # a polygonal capsule, slightly smaller
    # vertex normals point away from the axis segment
    d = (p1 - p0) / L
    t = np.clip((v - p0) @ d, 0, L)
    out = v - (p0 + t[:, None] * d)
    n = _vertex_normals(v, f)
    assert (np.einsum("ij,ij->i", n, out) > 0).all()


def test_whole_body_mesh_closed_and_outward():
    body = SkeletonBody(_standing(), Camera.look_at([0, -1, -4], [0, -1, 0]), Build())
    v, f, col, tex = body.mesh(0)
    assert _closed_outward(v, f) > 0.03                       # tens of litres
    assert col.shape == v.shape and tex.shape == v.shape


def test_silhouette_matches_known_geometry():
    cam = Camera.look_at([0, -1, -4], [0, -1, 0], 640, 480, 50.0)
    build = Build(girth=1.0, loose=1.0)
    body = SkeletonBody(_standing(), cam, build, background=np.full((480, 640, 3), 128, np.uint8),
                        noise=0, blur=0)
    img, cov = body.render_frame(0)
    import torch
    G = torch.tensor(skeleton_ground_truth(_standing())[0])
    uv, z = cam.project(G)
    uv = uv.numpy()
    for n in ("pelvis", "thorax", "l_elbow", "r_knee", "l_ankle", "head"):
        u, vv = np.round(uv[JOINTS15.index(n)]).astype(int)
        if n == "head":                                       # the top of the head: on the edge
            assert cov[vv + 2, u] > 0.5 and cov[vv - 3, u] == 0
        else:
            assert cov[vv, u] == 1.0, n
    assert (img[cov == 0] == 128).all() and (cov > 0).sum() > 3000
    # the thigh's width halfway down it: 2 × radius (0.066 m at mid-thigh) through the camera
    k, h = uv[JOINTS15.index("l_knee")], uv[JOINTS15.index("l_hip")]
    row = int(round(0.5 * (k[1] + h[1])))                     # below the torso's bottom
    f_px = float(cam.K[0, 0])
    zmid = float(z[JOINTS15.index("l_knee")])
    r_mid = 0.5 * (0.078 + 0.054)
    run = cov[row, int(k[0]) - 16:int(k[0]) + 17].sum()      # the other thigh is 34 px away
    assert run == pytest.approx(2 * r_mid * f_px / zmid, abs=2.0)


def test_ground_truth_head_is_top_of_head():
    G = skeleton_ground_truth(_standing())
    assert np.allclose(G[0, JOINTS15.index("head")], [0, -1.55 - HEAD_TOP, 0])
    assert np.allclose(np.delete(G, JOINTS15.index("head"), 1), np.delete(_standing(), JOINTS15.index("head"), 1))


def test_synth_skeleton_cli(shared_data, tmp_path):
    from torchtrack.mocap.bvh import read_bvh
    from torchtrack.mocap.retarget import skeleton_targets, to_world
    bvh = shared_data / "mocap/bandai_namco/dataset-1_punch_normal_001.bvh"
    out = tmp_path / "punch"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "synth", "--bvh", str(bvh), "--out", str(out),
                        "--frames", "3", "--azimuth", "30", "--body", "skeleton", "--seed", "4", "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["body"] == "skeleton" and info["frames"] == 3
    assert not (out / "poses.json").exists() and (out / "body.json").is_file()
    gt = json.loads((out / "gt.json").read_text())
    # the ground truth is the skeleton's own joints (its bone lengths, not the model's)
    m = read_bvh(bvh)
    tg, fam = skeleton_targets(m)
    W = to_world(tg, fam).joints[:3]
    J3 = np.array(gt["joints3d"])
    for a, b in (("l_shoulder", "l_elbow"), ("r_knee", "r_ankle"), ("l_hip", "r_hip")):
        ia, ib = JOINTS15.index(a), JOINTS15.index(b)
        assert np.allclose(np.linalg.norm(J3[:, ia] - J3[:, ib], axis=-1),
                           np.linalg.norm(W[:, ia] - W[:, ib], axis=-1), atol=1e-5)
    uv = np.array(gt["joints2d"])
    clicks = json.loads((out / "init.json").read_text())["joints2d"]
    assert np.abs(np.array([clicks[n] for n in gt["joints"]]) - uv[0]).max() <= 2.0 + 1e-6
    assert len(list((out / "frames").glob("*.png"))) == 3
