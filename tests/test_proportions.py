"""Known proportions: fitted to 3D joints (``ik.fit_proportions``), set on a model
(``BodyModel.set_proportions``), held by the initialisation and the tracker (``track --proportions``)."""
import json
import numpy as np
import pytest
import torch

from helpers import random_pose
from torchtrack import BodyModel
from torchtrack.errors import InputError
from torchtrack.ik import fit_joints_3d, fit_proportions


def _observable(model):
    """The x_i that move one of the 15 joints (a hand's and a foot's length move none)."""
    L = model.layout
    x = L.vector(batch=1, dtype=model.dtype)
    j0 = model.joints(x)
    out = []
    for i, n in enumerate(L.names):
        if L.mask("x_i")[i]:
            y = x.clone()
            y[0, i] += 0.01
            if float((model.joints(y) - j0).abs().max()) > 1e-6:
                out.append(n)
    return out


def test_fit_proportions_recovers_a_random_body(human64):
    m = human64
    L = m.layout
    g = torch.Generator().manual_seed(5)
    x = random_pose(m, g, batch=4)
    for i, j in L.mirror_pairs.tolist():                   # one body (left and right alike), four poses
        x[:, j] = x[:, i]
    x[:, L.mask("x_i")] = x[:1, L.mask("x_i")]
    J = m.joints(x)
    p = fit_proportions(m, J)
    obs = _observable(m)
    assert "l_upper_arm_length" in obs and "l_hand_length" not in obs
    head = ("neck_length", "head_height")                  # in line: only their sum moves the head joint
    for n in obs:
        if n not in head:
            assert abs(p[n] - float(x[0, L.index(n)])) < 1e-3, n
    assert abs(sum(p[n] for n in head) - sum(float(x[0, L.index(n)]) for n in head)) < 1e-3
    for n in set(p) - set(obs):                            # nothing says what they are: the defaults
        assert p[n] == pytest.approx(float(L.default[L.index(n)]))
    m2 = BodyModel("human", dtype=torch.float64)
    m2.set_proportions(p)
    r = fit_joints_3d(m2, J, free=("x_a",))                # the pose alone now reaches every joint
    assert float((m2.joints(r.x) - J).norm(dim=-1).max()) < 1e-3


@pytest.mark.parametrize("values,field", [
    ({"l_upper_arm": 0.3}, "proportions.l_upper_arm"),
    ({"l_upper_arm_length": float("nan")}, "proportions.l_upper_arm_length"),
    ({"l_upper_arm_length": "0.3"}, "proportions.l_upper_arm_length"),
    ({"l_upper_arm_length": 5.0}, "proportions.l_upper_arm_length"),
    ({"root_tz": 4.0}, "proportions.root_tz"),
])
def test_set_proportions_rejects_bad_values(values, field):
    m = BodyModel("human")
    before = m.layout.default.clone()
    with pytest.raises(InputError, match=field.replace(".", r"\.")) as e:
        m.set_proportions(values, "p.json")
    assert "p.json" in str(e.value)
    assert torch.equal(m.layout.default, before)           # nothing half-set


def test_set_proportions_takes_a_bound_through_float32():
    """A fit in float32 that stops at a bound gives the bound rounded to float32: accepted."""
    m = BodyModel("human")
    L = m.layout
    for i, n in enumerate(L.names):
        if L.mask("x_i")[i]:
            for b in (L.lower[i], L.upper[i]):
                v = float(torch.tensor(float(b), dtype=torch.float32))
                m.set_proportions({n: v})
                assert float(L.lower[i]) <= float(L.default[i]) <= float(L.upper[i])


def _proportioned_sequence(out, size=(640, 480)):
    """A two-frame sequence of a body with shorter arms, narrower shoulders and longer thighs than
    the defaults; returns the folder and those proportions."""
    from torchtrack.camera import Camera
    from torchtrack.data.synth import Renderer
    r = Renderer("human", Camera.default(*size), seed=2)
    L = r.model.layout
    x = L.vector({"root_tz": 4.0, "root_yaw": 0.2, "l_shoulder_abd": 0.5, "r_shoulder_abd": 0.4,
                  "l_elbow_flex": 0.3, "r_knee_flex": 0.2})
    truth = {}
    for side in "lr":
        for n, f in (("upper_arm_length", 0.8), ("forearm_length", 0.9), ("thigh_length", 1.05),
                     ("clavicle_width", 0.8)):
            x[L.index(f"{side}_{n}")] *= f
            truth[f"{side}_{n}"] = float(x[L.index(f"{side}_{n}")])
    r.write_sequence(out, torch.stack([x, x]))
    return out, truth


def test_known_proportions_are_held_and_recorded(tmp_path, capsys):
    """The initialisation holds the given proportions (stages 1 and 3 fit the pose and the limbs'
    widths only), the tracker keeps them, result.json's settings record them; a bad file is one
    clear error (exit 2, the file and the field named, nothing written)."""
    from torchtrack.cli import main
    seq, truth = _proportioned_sequence(tmp_path / "seq")
    pfile = tmp_path / "p.json"
    pfile.write_text(json.dumps({"proportions": truth}))
    out = tmp_path / "r.json"
    assert main(["track", str(seq), "--out", str(out), "--quiet", "--iterations", "2", "--proportions", str(pfile)]) == 0
    d = json.loads(out.read_text())
    assert d["settings"]["proportions"] == truth
    names = d["parameters"]["names"]
    for frame in d["parameters"]["values"]:
        for n, v in truth.items():
            assert frame[names.index(n)] == pytest.approx(v, abs=1e-6), n
    gt = json.loads((seq / "gt.json").read_text())
    err = np.linalg.norm(np.array(d["joints2d"]) - np.array(gt["joints2d"]), axis=-1).mean()
    assert err < 3.0
    capsys.readouterr()
    for text, match in (("{", "not valid JSON"), ('{"l_upper_arm_length": NaN}', "proportions.l_upper_arm_length"),
                        ('{"l_elbow": 0.3}', "proportions.l_elbow"), ("[0.3]", "must hold an object"), (None, "not found")):
        bad = tmp_path / "bad.json"
        bad.unlink(missing_ok=True)
        if text is not None:
            bad.write_text(text)
        out = tmp_path / "bad_result.json"
        assert main(["track", str(seq), "--out", str(out), "--quiet", "--proportions", str(bad)]) == 2
        err = capsys.readouterr().err
        assert match in err and "bad.json" in err and "Traceback" not in err, err
        assert not out.exists()


def test_arm_holds_known_proportions_with_body_clicks(tmp_path):
    """An arm initialised with the body's other joints clicked (whose torso candidate carries the
    body fit's bone lengths) still holds the given proportions."""
    from torchtrack.data.sequence import Init, Sequence, load_init
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import InitConfig, initialize_from_clicks
    seq_path, _ = _proportioned_sequence(tmp_path / "seq")
    seq = Sequence(seq_path)
    arm, body = BodyModel("arm"), BodyModel("human")
    given = {"r_upper_arm_length": 0.27, "r_forearm_length": 0.24}
    arm.set_proportions(given)
    ini = load_init(seq_path / "init.json", body.joint_names, seq.camera)
    own = {k: v for k, v in ini.joints2d.items() if k in arm.joint_names}
    others = {k: v for k, v in ini.joints2d.items() if k not in arm.joint_names}
    pool, _ = initialize_from_clicks(arm, seq.camera, compute_features(seq.frame(0)), Init(0, own), k=3,
                                     body_clicks=others, config=InitConfig(hold_proportions=True))
    L = arm.layout
    xi = L.mask("x_i")
    assert torch.equal(pool[:, xi], L.default[xi].to(pool).expand(len(pool), -1))
    for n, v in given.items():
        assert float(pool[0, L.index(n)]) == pytest.approx(v)


def test_proportions_cli_from_gt(tmp_path, capsys):
    """``torchtrack proportions --gt``: from a rendered sequence's gt.json it recovers the rendered
    body's proportions, as a ``--proportions`` file; bad input is one clear error."""
    from torchtrack.cli import _proportions, main
    seq, truth = _proportioned_sequence(tmp_path / "seq", size=(320, 240))
    out = tmp_path / "p.json"
    assert main(["proportions", "--gt", str(seq / "gt.json"), "--out", str(out)]) == 0
    p = _proportions(out)
    for n, v in truth.items():
        assert abs(p[n] - v) < 5e-3, (n, p[n], v)
    assert json.loads(out.read_text())["fit_error_mm"] < 2.0
    capsys.readouterr()
    bad = tmp_path / "gt_bad.json"
    bad.write_text(json.dumps({"joints": ["a", "b"], "joints3d": [[[0, 0, 1], [0, 1, 1]]],
                               "joints2d": [[[0, 0], [1, 1]]]}))
    for argv, match in ((["--out", str(out)], "give one of --gt and --bvh"),
                        (["--gt", str(bad), "--out", str(tmp_path / "q.json")], "at least 3 of the human model's joints"),
                        (["--gt", str(tmp_path / "none.json"), "--out", str(tmp_path / "q.json")], "not found")):
        assert main(["proportions", *argv]) == 2
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err, err
    assert not (tmp_path / "q.json").exists()


def test_proportions_cli_from_bvh(tmp_path, shared_data):
    """``torchtrack proportions --bvh``: a clip's own bone lengths (the median over its frames)."""
    from torchtrack.cli import _proportions, main
    from torchtrack.mocap.bvh import read_bvh
    from torchtrack.mocap.retarget import skeleton_targets, to_world
    from torchtrack.model import JOINTS15
    out = tmp_path / "p.json"
    bvh = shared_data / "mocap" / "bandai_namco" / "dataset-1_kick_normal_001.bvh"
    assert main(["proportions", "--bvh", str(bvh), "--out", str(out)]) == 0
    W = to_world(*skeleton_targets(read_bvh(bvh))).joints
    for a, b, n in (("l_shoulder", "l_elbow", "l_upper_arm_length"), ("l_elbow", "l_wrist", "l_forearm_length"),
                    ("l_hip", "l_knee", "l_thigh_length"), ("l_knee", "l_ankle", "l_shin_length")):
        bone = np.median(np.linalg.norm(W[:, JOINTS15.index(b)] - W[:, JOINTS15.index(a)], axis=-1))
        assert abs(_proportions(out)[n] - bone) < 5e-3, (n, bone)
