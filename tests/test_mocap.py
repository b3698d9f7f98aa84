"""BVH and ASF/AMC readers, skeleton families, units and axes, retargeting, `torchtrack synth`."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from torchtrack.errors import InputError
from torchtrack.mocap.bvh import axis_rotation, read_asf_amc, read_bvh
from torchtrack.mocap.retarget import fitted_joints, retarget, skeleton_family, skeleton_targets, to_world

BVH_SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 0 10 0
    CHANNELS 3 Yrotation Zrotation Xrotation
    JOINT Hand
    {
      OFFSET 5 0 0
      CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 0 2
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
1 2 3 0 0 0 0 0 0 5 0 0 0 0 0
0 0 0 90 0 0 0 0 0 5 0 0 0 0 0
0 0 0 0 0 0 179 90 0 5 0 0 0 0 0
"""


def test_bvh_by_hand(tmp_path):
    p = tmp_path / "small.bvh"
    p.write_text(BVH_SMALL.replace("\n", "\r\n"))           # CRLF as some files have
    m = read_bvh(p)
    assert m.names == ["Hips", "Arm", "Hand", "Hand_end"] and m.parents == [-1, 0, 1, 2]
    assert len(m) == 3 and abs(m.fps - 30) < 1e-3
    P = m.positions
    np.testing.assert_allclose(P[0], [[1, 2, 3], [1, 12, 3], [6, 12, 3], [6, 12, 5]], atol=1e-9)
    # frame 1: the root turns 90° about Z: y → −x, x → y
    np.testing.assert_allclose(P[1], [[0, 0, 0], [-10, 0, 0], [-10, 5, 0], [-10, 5, 2]], atol=1e-9)
    # frame 2: Arm = Ry(179) Rz(90) (channel order Y Z X); the hand offset (5, 0, 0) goes to Ry(179) (0, 5, 0)
    R = axis_rotation("Y", np.array(179.0)) @ axis_rotation("Z", np.array(90.0))
    np.testing.assert_allclose(P[2, 2], np.array([0, 10, 0]) + R @ [5, 0, 0], atol=1e-9)
    np.testing.assert_allclose(P[2, 3], np.array([0, 10, 0]) + R @ [5, 0, 2], atol=1e-9)


def test_bvh_euler_wrap(tmp_path):
    """Angles that wrap (179 → -181, 360 → 0) give the same positions."""
    a = BVH_SMALL.replace("179 90 0 5", "-181 90 0 5").replace("0 0 0 90 0 0 0", "0 0 0 450 0 0 0")
    pa, pb = tmp_path / "a.bvh", tmp_path / "b.bvh"
    pa.write_text(BVH_SMALL)
    pb.write_text(a)
    np.testing.assert_allclose(read_bvh(pa).positions, read_bvh(pb).positions, atol=1e-9)


@pytest.mark.parametrize("text,field", [("", None), ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Foo\n}\n", "CHANNELS"),
                                        (BVH_SMALL.replace("5 0 0 0 0 0\n0 0 0 90", "5 0 0 0 0\n0 0 0 90"), "MOTION"),
                                        (BVH_SMALL.replace("1 2 3 0", "1 nan 3 0"), "MOTION")])
def test_bvh_bad_files(tmp_path, text, field):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        read_bvh(p)
    assert str(p) in str(e.value)
    if field:
        assert field in str(e.value)
    with pytest.raises(InputError, match="no such file"):
        read_bvh(tmp_path / "missing.bvh")


def test_bvh_matches_asf_amc(shared_data):
    """CMU 01_01: the BVH conversion and CMU's original ASF/AMC give the same joints. The
    converter dropped the thorax bone (its upper body hangs from the upper back's end) and merged
    the fingers; legs and lower spine agree in world coordinates, the upper body relative to the
    thorax's end."""
    d = shared_data / "mocap" / "cmu"
    b = read_bvh(d / "motionbuilder_friendly" / "01_01.bvh")
    a = read_asf_amc(d / "asf_amc" / "01.asf", d / "asf_amc" / "01_01.amc")
    assert len(b) == len(a) + 1                                 # the converter's T-pose frame first
    A, B = a.positions, b.positions[1:]
    world = {"root": "Hips", "lhipjoint": "LeftUpLeg", "lfemur": "LeftLeg", "ltibia": "LeftFoot", "lfoot": "LeftToeBase",
             "ltoes": "LeftToeBase_end", "rfemur": "RightLeg", "rtibia": "RightFoot", "lowerback": "Spine",
             "upperback": "Spine1"}
    for an, bn in world.items():
        assert np.abs(A[:, a.index(an)] - B[:, b.index(bn)]).max() < 1e-3, an
    upper = {"lclavicle": "LeftArm", "lhumerus": "LeftForeArm", "lradius": "LeftHand", "rhumerus": "RightForeArm",
             "rradius": "RightHand", "lowerneck": "Neck1", "upperneck": "Head", "head": "Head_end"}
    for an, bn in upper.items():
        ra = A[:, a.index(an)] - A[:, a.index("thorax")]
        rb = B[:, b.index(bn)] - B[:, b.index("Spine1")]
        assert np.abs(ra - rb).max() < 1e-3, an
    # and the comparison is not vacuous: the motion moves
    assert np.ptp(A[:, a.index("lradius")], axis=0).max() > 5


def _all_bvh(shared):
    return sorted((shared / "mocap").rglob("*.bvh"))


def test_every_bvh_file_reads_and_maps(shared_data):
    files = _all_bvh(shared_data)
    assert len(files) >= 20
    for f in files:
        m = read_bvh(f)
        assert len(m) == m.meta["frames_header"], f
        assert np.isfinite(m.positions).all(), f
        P, fam = skeleton_targets(m)
        w = to_world(P, fam)
        J = w.joints
        # upright, metres: the skull base 1–1.9 m above the lower ankle at the clip's tallest, above the pelvis
        height = np.percentile(J[:, [11, 14], 1].max(1) - J[:, 2, 1], 90)
        assert 1.0 < height < 1.9, (f, w.unit, height)
        assert np.median(J[:, 2, 1] - J[:, 0, 1]) < -0.3, f     # y down: the head has the smaller y
        # facing −z at the first frame: the left hip has larger x than the right
        assert J[0, 9, 0] > J[0, 12, 0], f


def test_retarget_recovers_the_models_own_motion(human64):
    """Targets made by the model itself (random proportions, a smooth motion): retargeting
    reproduces them to well under a centimetre."""
    from tests.helpers import random_pose
    m = human64
    L = m.layout
    g = torch.Generator().manual_seed(3)
    a, b = random_pose(m, g), random_pose(m, g)
    xi = L.mask("x_i")
    for i, j in L.mirror_pairs.tolist():                        # left and right proportions alike
        if xi[i]:
            a[..., j] = a[..., i]
    b[..., xi] = a[..., xi]
    s = torch.linspace(0, 1, 6, dtype=torch.float64)[:, None]
    x = L.clamp(a.reshape(1, -1) * (1 - s) + b.reshape(1, -1) * s)
    tgt = fitted_joints(m, x).numpy()
    r = retarget(m, tgt)
    assert r.error.mean() < 0.005 and r.error.max() < 0.03
    assert torch.all(r.poses <= L.upper.to(r.poses) + 1e-9) and torch.all(r.poses >= L.lower.to(r.poses) - 1e-9)


@pytest.mark.parametrize("clip", ["cmu/daz_friendly/07_03.bvh", "bandai_namco/dataset-2_wave-right-hand_normal_001.bvh",
                                  "fair_animated_drawings/jumping.bvh", "cmu/motionbuilder_friendly/01_01.bvh"])
def test_retarget_real_clips_under_2cm(shared_data, human64, clip):
    m = read_bvh(shared_data / "mocap" / clip)
    P, fam = skeleton_targets(m)
    w = to_world(P, fam)
    r = retarget(human64, w.joints[4::8][:8])
    assert r.error.mean() < 0.02, (clip, r.error.mean(0))


def test_skeleton_family_unknown(tmp_path):
    p = tmp_path / "small.bvh"
    p.write_text(BVH_SMALL)
    with pytest.raises(InputError, match="unknown skeleton"):
        skeleton_family(read_bvh(p))


def test_synth_cli(shared_data, tmp_path):
    out = tmp_path / "walk"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "synth", "--bvh",
                        str(shared_data / "mocap/cmu/daz_friendly/07_03.bvh"), "--out", str(out), "--frames", "3",
                        "--azimuth", "60", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["frames"] == 3 and info["step"] == 4 and info["start"] == 4 and info["unit"] == "cm"
    gt = json.loads((out / "gt.json").read_text())
    assert len(gt["joints"]) == 15 and np.array(gt["joints2d"]).shape == (3, 15, 2)
    cam = json.loads((out / "camera.json").read_text())
    uv = np.array(gt["joints2d"])
    assert (uv[..., 0] > 0).all() and (uv[..., 0] < cam["width"]).all() and (uv[..., 1] > 0).all()
    assert len(list((out / "frames").glob("*.png"))) == 3
    rep = json.loads((out / "retarget.json").read_text())
    assert rep["retarget_error_cm"]["mean"] < 2.0 and rep["file_frames"] == [4, 8, 12]
    clicks = json.loads((out / "init.json").read_text())["joints2d"]
    d = np.array([clicks[n] for n in gt["joints"]]) - uv[0]
    assert np.abs(d).max() <= 2.0 + 1e-6


def test_synth_cli_bad_input(tmp_path):
    for args, what in ((["--bvh", str(tmp_path / "none.bvh")], "no such file"),
                       (["--bvh", str(tmp_path / "x.bvh"), "--distance", "-2"], "--distance")):
        (tmp_path / "x.bvh").write_text(BVH_SMALL)
        r = subprocess.run([sys.executable, "-m", "torchtrack", "synth", *args, "--out", str(tmp_path / "o"), "--quiet"],
                           capture_output=True, text=True)
        assert r.returncode == 2 and what in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "o").exists()
