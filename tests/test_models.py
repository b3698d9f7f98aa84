"""The URDF models: structure, limits, mirroring and anatomical meaning of the joint axes."""
import filecmp
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchtrack import JOINTS15, BodyModel, InputError
from torchtrack.model.kinematics import MODELS_DIR, resolve_model

ROOT = Path(__file__).resolve().parents[1]
D = math.pi / 180


def test_committed_models_match_generator(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_models.py"), "--out", str(tmp_path)],
                   check=True, capture_output=True)
    for f in sorted(tmp_path.iterdir()):
        assert filecmp.cmp(f, MODELS_DIR / f.name, shallow=False), f"models/{f.name} is stale: rerun make_models.py"


def test_human_structure(human64):
    m = human64
    L = m.layout
    parts = set(m.part_names)
    for p in ("pelvis", "torso", "head"):
        assert p in parts
    for s in "lr":
        for p in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot"):
            assert f"{s}_{p}" in parts
    assert len(parts) >= 14
    xa = [n for n, g in zip(L.names, L.groups) if g == "x_a"]
    assert 28 <= len(xa) <= 34
    assert xa[:6] == ["root_tx", "root_ty", "root_tz", "root_yaw", "root_pitch", "root_roll"]
    kinds = {j.name: j.joint_type for j in m.chain.get_joints()}
    assert [kinds[n] for n in xa[:6]] == ["prismatic"] * 3 + ["revolute"] * 3
    assert m.joint_names == list(JOINTS15)
    assert int(L.mask("x_d").sum()) == 9 * len(parts)
    assert int(L.mask("x_i").sum()) >= 8


def test_arm_structure(arm64):
    L = arm64.layout
    assert int(L.mask("joint").sum()) == 7
    assert arm64.joint_names == ["r_shoulder", "r_elbow", "r_wrist"]
    left = BodyModel("arm_left")
    assert left.joint_names == ["l_shoulder", "l_elbow", "l_wrist"]


def test_limits_are_radians_and_anatomical(human64):
    L = human64.layout
    for i, n in enumerate(L.names):
        lo, hi = float(L.lower[i]), float(L.upper[i])
        assert lo < hi, n
        assert L.lower[i] <= L.default[i] <= L.upper[i], n
        assert L.prior_lower[i] <= L.default[i] <= L.prior_upper[i], n
        if L.kinds[i] == "joint":
            assert -math.pi - 1e-9 <= lo and hi <= math.pi + 1e-9, n
    assert abs(float(L.upper[L.index("l_elbow_flex")]) - 150 * D) < 1e-9
    assert abs(float(L.upper[L.index("r_knee_flex")]) - 135 * D) < 1e-9
    assert float(L.lower[L.index("l_knee_flex")]) == 0.0
    assert "Norkin" in (MODELS_DIR / "human.urdf").read_text()


def test_mirror_pairs_share_bounds(human64):
    L = human64.layout
    assert len(L.mirror_pairs) > 20
    for i, j in L.mirror_pairs.tolist():
        assert L.names[i].startswith("l_") and L.names[j] == "r_" + L.names[i][2:]
        assert L.lower[i] == L.lower[j] and L.upper[i] == L.upper[j]
        assert L.default[i] == L.default[j]


def test_equal_left_right_values_give_mirror_image_pose(human64):
    m = human64
    L = m.layout
    g = torch.Generator().manual_seed(3)
    x = L.default.clone()
    for i, j in L.mirror_pairs.tolist():
        v = float(L.prior_lower[i] + (L.prior_upper[i] - L.prior_lower[i]) * torch.rand(1, generator=g, dtype=torch.float64))
        x[i] = x[j] = v
    x[L.index("spine_flex")] = 0.3
    x[L.index("neck_flex")] = -0.2
    s = m(x[None])
    J = s.joints[0]
    names = m.joint_names
    root = J[names.index("pelvis")]
    for n in names:
        if n.startswith("l_"):
            a, b = J[names.index(n)] - root, J[names.index("r_" + n[2:])] - root
            assert torch.allclose(a * torch.tensor([-1.0, 1, 1], dtype=a.dtype), b, atol=1e-9), n
    nodes = s.nodes[0] - root
    mirrored = nodes * torch.tensor([-1.0, 1, 1], dtype=nodes.dtype)
    d = torch.cdist(mirrored, nodes).min(1).values
    assert d.max() < 1e-6                             # the whole surface is mirror-symmetric


def _joint(m, x, name):
    return m.joints(x[None])[0, m.joint_names.index(name)]


@pytest.mark.parametrize("side", "lr")
def test_joint_axes_have_their_anatomical_meaning(human64, side):
    """At zero root angles the body faces −z (the camera), its left is +x, and up is −y."""
    m = human64
    L = m.layout
    x0 = L.default.clone()
    outward = 1.0 if side == "l" else -1.0

    def moved(param, deg, joint):
        x = x0.clone()
        x[L.index(f"{side}_{param}")] = deg * D
        return _joint(m, x, f"{side}_{joint}") - _joint(m, x0, f"{side}_{joint}")

    assert moved("shoulder_flex", 60, "wrist")[2] < -0.2          # arm forward (towards the camera)
    assert moved("shoulder_abd", 60, "wrist")[0] * outward > 0.2    # arm out to the side
    assert moved("hip_flex", 60, "ankle")[2] < -0.3                # thigh forward
    assert moved("hip_abd", 30, "ankle")[0] * outward > 0.2       # leg out to the side
    x = x0.clone()
    x[L.index(f"{side}_shoulder_abd")] = 90 * D
    x[L.index(f"{side}_elbow_flex")] = 90 * D
    x1 = x.clone()
    x1[L.index(f"{side}_shoulder_rot")] = 45 * D                  # external rotation: forearm swings up
    assert (_joint(m, x1, f"{side}_wrist") - _joint(m, x, f"{side}_wrist"))[1] < -0.1
    xk = x0.clone()
    xk[L.index(f"{side}_knee_flex")] = 90 * D
    knee, ankle = _joint(m, xk, f"{side}_knee"), _joint(m, xk, f"{side}_ankle")
    assert ankle[2] - knee[2] > 0.35                               # shin swings backwards
    xe = x0.clone()
    xe[L.index(f"{side}_elbow_flex")] = 90 * D
    assert (_joint(m, xe, f"{side}_wrist") - _joint(m, xe, f"{side}_elbow"))[2] < -0.2


def test_spine_flexion_bends_forward(human64):
    m = human64
    x = m.layout.default.clone()
    x[m.layout.index("spine_flex")] = 45 * D
    d = _joint(m, x, "thorax") - _joint(m, m.layout.default.clone(), "thorax")
    assert d[2] < -0.2


def test_resolve_model_errors(tmp_path):
    with pytest.raises(InputError, match="unknown model"):
        resolve_model("nobody")
    with pytest.raises(InputError, match="not found"):
        resolve_model(tmp_path / "x.urdf")
    (tmp_path / "y.urdf").write_text("<robot/>")
    with pytest.raises(InputError, match="shape file"):
        resolve_model(tmp_path / "y.urdf")
    (tmp_path / "y.shape.json").write_text("{oops")
    with pytest.raises(InputError, match="not valid JSON"):
        BodyModel(tmp_path / "y.urdf")
