"""The sequence folder format: round trips, ground truth consistency, and clear errors."""
import json

import cv2
import numpy as np
import pytest

from torchtrack import JOINTS15, Camera, InputError
from torchtrack.data.sequence import GroundTruth, Init, Sequence, load_gt, load_init, write_sequence
from torchtrack.data.synth import Renderer, demo_poses


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "demo"
    r = Renderer("human", Camera.default(160, 120, fov_deg=60), noise=1.0, resolution_scale=1.0)
    _, poses = demo_poses(r.model.layout)
    r.write_sequence(out, poses[:3])
    return out


def test_written_sequence_reads_back(seq):
    s = Sequence(seq)
    assert len(s) == 3
    frames = list(s.frames())
    assert len(frames) == 3 and frames[0].shape == (120, 160, 3) and frames[0].dtype == np.uint8
    gt = s.gt()
    assert gt.joints == list(JOINTS15) and gt.joints3d.shape == (3, 15, 3) and gt.joints2d.shape == (3, 15, 2)
    K = s.camera.K.double().numpy()
    X = gt.joints3d                                          # camera coordinates
    u = K[0, 0] * X[..., 0] / X[..., 2] + K[0, 2]
    v = K[1, 1] * X[..., 1] / X[..., 2] + K[1, 2]
    assert np.allclose(gt.joints2d[..., 0], u, atol=1e-3) and np.allclose(gt.joints2d[..., 1], v, atol=1e-3)
    init = s.init(JOINTS15)
    assert init.frame == 0 and set(init.joints2d) <= set(JOINTS15)
    for n, uv in init.joints2d.items():
        assert np.allclose(uv, gt.joints2d[0, gt.joints.index(n)], atol=0.01)
    poses = json.loads((seq / "poses.json").read_text())
    assert len(poses["poses"]) == 3 and poses["model"] == "human"


def test_video_sequence(tmp_path, seq):
    out = tmp_path / "vid"
    out.mkdir()
    (out / "camera.json").write_text((seq / "camera.json").read_text())
    w = cv2.VideoWriter(str(out / "video.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for img in Sequence(seq).frames():
        w.write(img)
    w.release()
    s = Sequence(out)
    frames = list(s.frames())
    assert len(s) == 3 and len(frames) == 3 and frames[1].shape == (120, 160, 3)
    assert np.abs(frames[1].astype(float) - Sequence(seq).frame(1).astype(float)).mean() < 8


def test_unpadded_frame_names_come_in_frame_order(tmp_path, seq):
    """frames/frame_1.png ... frame_12.png (no zero padding, as many renderers write them) are read
    in numeric order, not as text sorts them (frame_1, frame_10, frame_11, frame_12, frame_2, ...)."""
    out = tmp_path / "unpadded"
    (out / "frames").mkdir(parents=True)
    (out / "camera.json").write_text((seq / "camera.json").read_text())
    for i in range(1, 13):
        img = np.zeros((120, 160, 3), np.uint8)
        img[:, :, 1] = 10 * i                                       # the frame's number in its pixels
        cv2.imwrite(str(out / "frames" / f"frame_{i}.png"), img)
    s = Sequence(out)
    assert [int(f[0, 0, 1]) // 10 for f in s.frames()] == list(range(1, 13))


def test_frame_size_must_match_camera(tmp_path, seq):
    bad = tmp_path / "bad"
    import shutil
    shutil.copytree(seq, bad)
    cam = json.loads((bad / "camera.json").read_text())
    cam["width"] = 200
    (bad / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(InputError, match=r"frame 0 is 160x120 but the camera says 200x120"):
        next(Sequence(bad).frames())


def test_missing_frames_and_empty_video(tmp_path, seq):
    d = tmp_path / "empty"
    d.mkdir()
    (d / "camera.json").write_text((seq / "camera.json").read_text())
    with pytest.raises(InputError, match="no frames"):
        Sequence(d)
    (d / "video.avi").write_bytes(b"")
    with pytest.raises(InputError, match="empty or unreadable video"):
        Sequence(d)
    with pytest.raises(InputError, match="sequence folder not found"):
        Sequence(tmp_path / "nowhere")
    with pytest.raises(InputError, match="camera file not found"):
        Sequence(tmp_path)


@pytest.mark.parametrize("content,match", [
    ({"frame": 0, "joints2d": {"elbow": [3, 4]}}, "unknown joint name 'elbow'"),
    ({"frame": 0, "joints2d": {"pelvis": [500, 40]}}, "outside the 160x120 image"),
    ({"frame": 0, "joints2d": {"pelvis": [float("nan"), 4]}}, "finite numbers"),
    ({"frame": -1, "joints2d": {"pelvis": [3, 4]}}, "field 'frame'"),
    ({"frame": 0, "joints2d": {}}, "field 'joints2d'"),
    ({"frame": 0, "joints2d": {"pelvis": [3]}}, "field 'joints2d.pelvis'"),
])
def test_bad_init_json(tmp_path, content, match):
    p = tmp_path / "init.json"
    p.write_text(json.dumps(content))
    cam = Camera.default(160, 120)
    with pytest.raises(InputError, match=match) as e:
        load_init(p, JOINTS15, cam)
    assert str(p) in str(e.value)


def test_bad_gt_json(tmp_path):
    p = tmp_path / "gt.json"
    p.write_text(json.dumps({"fps": 30, "joints": ["a", "b"], "joints3d": [[[0, 0, 1]]], "joints2d": [[[0, 0]]]}))
    with pytest.raises(InputError, match="field 'joints3d': expected shape T x 2 x 3"):
        load_gt(p)
    p.write_text("not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_gt(p)
    gt = GroundTruth(25.0, ["a"], np.zeros((2, 1, 3)), np.zeros((2, 1, 2)))
    p.write_text(json.dumps(gt.to_dict()))
    g2 = load_gt(p)
    assert g2.fps == 25.0 and g2.joints3d.shape == (2, 1, 3)


def test_write_is_atomic(tmp_path):
    out = tmp_path / "seq"

    def frames():
        yield np.zeros((10, 10, 3), np.uint8)
        raise RuntimeError("renderer failed")

    with pytest.raises(RuntimeError):
        write_sequence(out, frames(), Camera.default(10, 10), init=Init(0, {"pelvis": [1.0, 2.0]}))
    assert not out.exists() and list(tmp_path.iterdir()) == []
