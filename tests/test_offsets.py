"""Joint offsets calibrated from the clicks (``torchtrack.track.offsets``): known geometry."""
import torch
from helpers import random_pose

from torchtrack import Camera
from torchtrack.track.offsets import fit_joint_offsets, offset_carriers, offset_frames, offset_joints


def _uv(cam, j):
    return cam.project(j)[0]


def test_carriers_are_the_parts_that_carry_each_joint(human64, arm64):
    names = human64.joint_names
    c = offset_carriers(human64)
    carrier = {n: names[i] for n, i in zip(names, c)}
    assert carrier["l_elbow"] == "l_shoulder" and carrier["r_wrist"] == "r_elbow" and carrier["l_knee"] == "l_hip"
    assert carrier["r_ankle"] == "r_knee" and carrier["l_hip"] == "pelvis" and carrier["r_shoulder"] == "thorax"
    assert carrier["head"] == "head" and carrier["pelvis"] == "pelvis"
    assert offset_carriers(arm64)[0] == -1                      # an arm's shoulder: the root's frame
    assert int(offset_frames(arm64)[0]) == arm64.chain.frame_to_idx["root_roll_link"]


def test_offsets_reproduce_the_clicks_and_move_with_their_parts(human64):
    """Clicks of a body whose joints sit at known offsets from the model's (offsets fixed in the
    carrier parts, perpendicular to the viewing ray at the click pose, so that a click determines
    them): the fit reproduces the clicks and, on another pose, the offset body's joints."""
    g = torch.Generator().manual_seed(3)
    m, cam = human64, Camera.default(640, 480, dtype=torch.float64)
    L = m.layout
    x = random_pose(m, g)
    x[L.index("root_tz")] = 4.0
    # true offsets: each joint's clicked 4-8 px off the model's, at the nearest point of the click's
    # viewing ray (the offset a click determines: none along the ray), in the carrier parts' frames
    R = m.frames(x[None])[offset_frames(m), 0, :3, :3]                        # (J, 3, 3)
    P = m.joints(x[None])[0]
    a = torch.rand(P.shape[0], generator=g, dtype=torch.float64) * 6.3
    shift = torch.stack([a.cos(), a.sin()], -1) * (4 + 4 * torch.rand(P.shape[0], 1, generator=g, dtype=torch.float64))
    c = _uv(cam, P) + shift
    ray = cam.unproject(c, torch.ones(P.shape[0], dtype=torch.float64)) - cam.center
    ray = ray / ray.norm(dim=-1, keepdim=True)
    d = cam.center + ray * ((P - cam.center) * ray).sum(-1, keepdim=True) - P
    o_true = (R.transpose(1, 2) @ d.unsqueeze(-1)).squeeze(-1)
    true_joints = offset_joints(m, x[None], o_true)[0]
    assert torch.allclose(true_joints, P + d, atol=1e-12)
    clicks = {n: uv.tolist() for n, uv in zip(m.joint_names, _uv(cam, true_joints))}
    o, rep = fit_joint_offsets(m, cam, x, clicks, floor=0.0, max_offset=1.0)
    assert max(rep["after_px"]) < 1e-6 and min(rep["residual_px"]) > 2.0
    assert torch.allclose(o, o_true, atol=1e-6)
    # another pose: every joint angle changed; the fitted offsets follow their parts
    x2 = random_pose(m, g)
    x2[L.index("root_tz")] = 4.0
    assert torch.allclose(offset_joints(m, x2[None], o), offset_joints(m, x2[None], o_true), atol=1e-6)
    moved = (offset_joints(m, x2[None], o) - m.joints(x2[None]))[0]
    assert torch.allclose(moved.norm(dim=-1), d.norm(dim=-1), atol=1e-9)     # rigid: lengths kept
    assert offset_joints(m, x2[None], None).equal(m.joints(x2[None]))


def test_offsets_floor_cap_and_unclicked_joints(human64):
    m, cam = human64, Camera.default(640, 480, dtype=torch.float64)
    x = m.layout.vector({"root_tz": 4.0}, dtype=torch.float64)
    uv = _uv(cam, m.joints(x[None])[0])
    names = m.joint_names
    clicks = {"l_wrist": (uv[names.index("l_wrist")] + torch.tensor([3.0, 4.0], dtype=torch.float64)).tolist(),
              "head": (uv[names.index("head")] + torch.tensor([0.3, 0.4], dtype=torch.float64)).tolist(),
              "r_knee": (uv[names.index("r_knee")] + torch.tensor([300.0, 0.0], dtype=torch.float64)).tolist()}
    o, rep = fit_joint_offsets(m, cam, x, clicks, floor=1.0, max_offset=0.1)
    after = dict(zip(rep["joints"], rep["after_px"]))
    assert abs(after["l_wrist"] - 1.0) < 1e-4                    # 5 px shrunk by the 1 px floor
    assert abs(after["head"] - 0.5) < 1e-6 and o[names.index("head")].abs().max() == 0   # under the floor: none
    length = dict(zip(rep["joints"], rep["length_m"]))
    assert abs(length["r_knee"] - 0.1) < 1e-9                    # capped
    assert o[[i for i, n in enumerate(names) if n not in clicks]].abs().max() == 0
    o, rep = fit_joint_offsets(m, cam, x, {}, floor=1.0)
    assert o.abs().max() == 0 and rep["joints"] == []
