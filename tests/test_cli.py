"""The command line: JSON out, one-line errors with a non-zero exit, no half-written output."""
import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "torchtrack", *args], capture_output=True, text=True)


@pytest.mark.parametrize("model,dof,joints", [("human", 32, 15), ("arm", 13, 3)])
def test_info(model, dof, joints):
    r = run("info", "--model", model)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["dof"] == dof and len(d["joints"]) == joints
    assert d["nodes"] == sum(p["nodes"] for p in d["parts"])
    p = {q["name"]: q for q in d["parameters"]}
    assert all(q["lower"] < q["upper"] for q in p.values())
    assert len(p) == d["dim"]


def test_info_by_path_and_errors(tmp_path):
    from torchtrack.model.kinematics import MODELS_DIR
    r = run("info", "--model", str(MODELS_DIR / "arm.urdf"), "--compact")
    assert r.returncode == 0 and json.loads(r.stdout)["model"] == "arm"
    r = run("info", "--model", str(tmp_path / "missing.urdf"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "missing.urdf" in r.stderr and "not found" in r.stderr


def test_render_writes_sequence_and_montage(tmp_path):
    out = tmp_path / "arm"
    r = run("render", "--model", "arm", "--out", str(out), "--width", "160", "--height", "120")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["frames"] >= 4
    for f in ("camera.json", "gt.json", "init.json", "poses.json", "montage.png", "frames/000000.png"):
        assert (out / f).is_file(), f


@pytest.mark.parametrize("poses,match", [
    ({"poses": [{"l_knee": 1.0}]}, "unknown parameter name 'l_knee'"),
    ({"poses": [{"l_knee_flex": -1.0}]}, "outside the bounds"),
    ({"poses": []}, "field 'poses'"),
    ({"poses": [{"l_knee_flex": "x"}]}, "finite number"),
])
def test_render_bad_poses(tmp_path, poses, match):
    p = tmp_path / "poses.json"
    p.write_text(json.dumps(poses))
    out = tmp_path / "out"
    r = run("render", "--poses", str(p), "--out", str(out), "--width", "80", "--height", "60")
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr
    assert str(p) in r.stderr
    assert not out.exists()


def test_render_named_poses_in_degrees(tmp_path):
    p = tmp_path / "poses.json"
    p.write_text(json.dumps({"degrees": True, "poses": [{"l_elbow_flex": 90, "root_tz": 3.0}, {}]}))
    out = tmp_path / "out"
    r = run("render", "--poses", str(p), "--out", str(out), "--width", "80", "--height", "60")
    assert r.returncode == 0, r.stderr
    saved = json.loads((out / "poses.json").read_text())
    i = saved["names"].index("l_elbow_flex")
    assert abs(saved["poses"][0][i] - 1.5707963) < 1e-5 and saved["poses"][1][i] == 0.0
    assert abs(saved["poses"][0][saved["names"].index("root_tz")] - 3.0) < 1e-9


def test_features_writes_the_figure_and_the_foreground(tmp_path, capsys):
    """``torchtrack features SEQ --frame i --out DIR``: the Fig.-2-like images and one JSON line;
    with ``--background median`` also the foreground map's picture (the map itself is tested in
    test_cost.py); a frame out of range and a missing background file are one clear error each,
    exit 2."""
    import cv2

    from torchtrack.cli import main
    seq = tmp_path / "arm"
    assert main(["render", "--model", "arm", "--out", str(seq), "--width", "160", "--height", "120"]) == 0
    plain, fg = tmp_path / "plain", tmp_path / "fg"
    capsys.readouterr()
    assert main(["features", str(seq), "--frame", "1", "--out", str(plain)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["flow"] and (plain / "figure2.png").is_file() and not (plain / "foreground.png").exists()
    assert main(["features", str(seq), "--frame", "1", "--out", str(fg), "--background", "median"]) == 0
    names = {p.split("/")[-1] for p in json.loads(capsys.readouterr().out)["images"]}
    assert names >= {"foreground.png", "motion_boundary.png"}
    assert cv2.imread(str(fg / "foreground.png")).shape[:2] == cv2.imread(str(plain / "original.png")).shape[:2]
    for argv, match in ((["--frame", "99"], "frame 99 out of range"),
                        (["--background", str(tmp_path / "none.png")], "no such background image")):
        assert main(["features", str(seq), "--out", str(tmp_path / "bad"), *argv]) == 2
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err
