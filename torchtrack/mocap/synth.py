"""``torchtrack synth``: a BVH clip → a rendered sequence folder with ground truth.

Read the clip, map its skeleton onto our 15 joints, convert units and axes, retarget the body
model onto it frame by frame (``retarget``), add shape mismatch (wider limbs, ±4 % bones), and
render through a camera at a given distance and azimuth over a background, with sensor noise.
The sequence folder gets ``gt.json`` (the rendered body's 15 joints), ``init.json`` (the true 2D
joints of the first frame with ±2 px uniform noise: the "clicks"), ``poses.json`` and
``retarget.json`` (what the retargeting did and its error per joint, in cm).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from ..camera import Camera
from ..errors import InputError
from ..model import JOINTS15, BodyModel
from ..progress import Progress
from .bvh import read_bvh
from .retarget import retarget, skeleton_targets, to_world


def place_camera(joints: np.ndarray, distance: float | str = "auto", azimuth_deg: float = 0.0,
                 elevation: float = 0.3, width: int = 640, height: int = 480, fov_deg: float = 50.0,
                 fps: float = 30.0, margin: float = 0.07) -> Camera:
    """A camera looking at the clip's mean joint from ``azimuth_deg`` about the vertical (0: in front
    of the actor's first-frame facing, 90: at the actor's left), ``elevation`` metres above the
    target. ``distance="auto"``: the nearest (from 3 m, in 0.25 m steps, up to 20 m) at which every
    joint of every frame projects inside the image with ``margin`` (a fraction of the width) to
    spare, so the body's surface stays in view too."""
    J = torch.as_tensor(joints, dtype=torch.float64).reshape(-1, 3)
    centre = J.mean(0)
    a = math.radians(azimuth_deg)
    # the actor faces −z: the camera in front sits on the −z side
    back = torch.tensor([-math.sin(a), 0.0, -math.cos(a)], dtype=torch.float64)

    def cam(d):
        eye = centre + d * back + torch.tensor([0.0, -elevation, 0.0], dtype=torch.float64)
        return Camera.look_at(eye.tolist(), centre.tolist(), width, height, fov_deg, fps)

    if distance != "auto":
        return cam(float(distance))
    m = margin * width
    for d in np.arange(3.0, 20.01, 0.25):
        c = cam(float(d))
        uv, z = c.project(J)
        if bool((z > 1.0).all()) and bool(((uv[:, 0] > m) & (uv[:, 0] < width - 1 - m) &
                                           (uv[:, 1] > m) & (uv[:, 1] < height - 1 - m)).all()):
            return c
    return cam(20.0)


def synth_from_bvh(bvh, out, distance: float | str = "auto", azimuth: float = 0.0, elevation: float = 0.3,
                   step: int | None = None, start: int | None = None, frames: int | None = None,
                   background=None, noise: float = 2.5, mismatch: float = 1.0, click_noise: float = 2.0,
                   seed: int = 0, width: int = 640, height: int = 480, fov: float = 50.0, units: str = "auto",
                   progress: bool = True, body: str = "model") -> dict:
    """Render the BVH clip ``bvh`` into the sequence folder ``out``; returns a summary dict.

    Args:
        step: frame step (default: the file's rate over 30 fps, e.g. 120 → 30 fps with step 4).
        start: first file frame (default 4 for CMU clips, whose first frames are a converter's
            T-pose and blend, else 0). frames: at most this many output frames.
        mismatch: scale of the rendered body's deviation from the tracker's default shape (0: none).
        click_noise: uniform noise (± px) on the init.json clicks.
        body: ``"model"`` (the tracker's body model retargeted onto the clip, with ``mismatch``) or
            ``"skeleton"`` (``SkeletonBody``: capsules on the clip's own joints, a build and clothing
            drawn from ``seed``; its ground truth is the skeleton's joints; no retargeting, so no
            poses.json).
    """
    from ..data.experiments import mismatch as apply_mismatch
    from ..data.synth import Renderer
    motion = read_bvh(bvh)
    targets, family = skeleton_targets(motion)
    if start is None:
        start = 4 if family.startswith("cmu") and len(motion) > 8 else 0
    if step is None:
        step = max(1, int(round(motion.fps / 30.0))) if motion.fps > 0 else 1
    for name, v in (("--step", step), ("--start", start)):
        if v < (1 if name == "--step" else 0):
            raise InputError(f"must be {'≥ 1' if name == '--step' else '≥ 0'}, got {v}", None, name)
    if frames is not None and frames < 1:
        raise InputError(f"must be ≥ 1, got {frames}", None, "--frames")
    idx = np.arange(start, len(motion), step)
    if frames:
        idx = idx[:frames]
    if len(idx) == 0:
        raise InputError(f"start {start} is beyond the clip's {len(motion)} frames", None, "--start")
    if body not in ("model", "skeleton"):
        raise InputError(f"unknown body '{body}' (model, skeleton)", None, "--body")
    world = to_world(targets, family, units)
    W = world.joints[idx]
    W = W - np.array([W[0, 0, 0], 0.0, W[0, 0, 2]])        # the first output frame's pelvis over the origin
    fps = motion.fps / step if motion.fps > 0 else 30.0
    if body == "skeleton":
        return _synth_skeleton(W, out, bvh, family, world, idx, start, step, fps, distance, azimuth, elevation,
                               background, noise, click_noise, seed, width, height, fov, progress)
    model = BodyModel("human", dtype=torch.float64)
    with Progress(len(idx), "retarget", enabled=progress) as bar:
        rt = retarget(model, W, progress=bar)
    poses = rt.poses
    poses = apply_mismatch(model.layout, poses, seed, mismatch) if mismatch else poses
    gtj = model.joints(poses)                                # the rendered body's joints
    cam = place_camera(gtj.numpy(), distance, azimuth, elevation, width, height, fov, fps)
    bg = _background(background, width, height)
    r = Renderer("human", cam, background=bg, noise=noise, seed=seed)
    err = rt.error * 100
    report = {"source": str(bvh), "family": family, "up": world.up, "unit": world.unit, "scale_m": world.scale,
              "file_fps": round(motion.fps, 4), "fps": round(fps, 4), "start": int(start), "step": int(step),
              "file_frames": [int(i) for i in idx], "mismatch": mismatch, "seed": seed,
              "camera": {"distance": distance, "azimuth_deg": azimuth, "elevation_m": elevation},
              "retarget_error_cm": {"mean": round(float(err.mean()), 3), "max": round(float(err.max()), 3),
                                    "per_joint": {n: round(float(e), 3) for n, e in
                                                  zip(model.joint_names, err.mean(0))},
                                    "note": "model point to mocap joint; head = skull base"},
              "cold_refits": rt.cold}
    with Progress(len(idx), "render", enabled=progress) as bar:
        path = r.write_sequence(out, poses, progress=bar.update, extra={"retarget.json": report})
    _noisy_clicks(Path(path) / "init.json", click_noise, seed)
    return {"sequence": str(path), "frames": len(idx), **{k: report[k] for k in
            ("family", "unit", "up", "fps", "step", "start")}, "retarget_error_cm": report["retarget_error_cm"]["mean"],
            "camera_distance_m": round(float((cam.center - torch.as_tensor(gtj.reshape(-1, 3).mean(0),
                                                                             dtype=cam.center.dtype)).norm()), 3)}


def _background(background, width: int, height: int) -> np.ndarray:
    """The frames' background: ``background`` (a BGR array, or a path), else ../shared/data's coffee
    photograph when it is there, else procedural clutter."""
    from ..data.experiments import SHARED_BACKGROUND
    from ..data.synth import load_background, procedural_background
    if background is None:
        return load_background(SHARED_BACKGROUND, width, height) if SHARED_BACKGROUND.is_file() else \
            procedural_background(width, height, seed=11)
    if isinstance(background, np.ndarray):
        return background
    return load_background(background, width, height)


def _add_click_noise(clicks: dict, click_noise: float, seed: int) -> dict:
    """The clicks (name → [u, v]) with uniform ±click_noise px added to each coordinate."""
    g = np.random.default_rng(seed + 1)
    return {k: [round(v[0] + float(g.uniform(-click_noise, click_noise)), 2),
                round(v[1] + float(g.uniform(-click_noise, click_noise)), 2)] for k, v in clicks.items()}


def _noisy_clicks(ini_p: Path, click_noise: float, seed: int) -> None:
    """Add uniform ±click_noise px to the clicks of ``init.json`` (rewritten atomically)."""
    ini = json.loads(ini_p.read_text())
    ini["joints2d"] = _add_click_noise(ini["joints2d"], click_noise, seed)
    tmp = ini_p.with_name("init.json.part")
    tmp.write_text(json.dumps(ini, indent=1) + "\n")
    tmp.replace(ini_p)


def _synth_skeleton(W, out, bvh, family, world, idx, start, step, fps, distance, azimuth, elevation,
                    background, noise, click_noise, seed, width, height, fov, progress) -> dict:
    """``synth_from_bvh`` with ``body="skeleton"``: render the clip's own skeleton (``SkeletonBody``)."""
    from ..data.sequence import GroundTruth, Init, write_sequence
    from ..data.synth import in_image_clicks
    from .skeleton_body import Build, SkeletonBody, skeleton_ground_truth
    build = Build.draw(seed)
    G = skeleton_ground_truth(W)
    cam = place_camera(G, distance, azimuth, elevation, width, height, fov, fps).to(dtype=torch.float64)
    bg = _background(background, width, height)
    body = SkeletonBody(W, cam, build, background=bg, noise=noise, seed=seed)
    Gt = torch.as_tensor(G)
    uv, _ = cam.project(Gt.reshape(-1, 3))
    gt = GroundTruth(fps, list(JOINTS15), cam.to_camera(Gt.reshape(-1, 3)).reshape(G.shape).numpy(),
                     uv.reshape(len(G), -1, 2).numpy())
    clicks = _add_click_noise(in_image_clicks(JOINTS15, gt.joints2d[0], width, height), click_noise, seed)
    report = {"source": str(bvh), "family": family, "up": world.up, "unit": world.unit, "scale_m": world.scale,
              "body": "skeleton", "build": build.to_dict(), "fps": round(fps, 4), "start": int(start),
              "step": int(step), "file_frames": [int(i) for i in idx], "seed": seed,
              "camera": {"distance": distance, "azimuth_deg": azimuth, "elevation_m": elevation},
              "bones_m": {f"{a}-{b}": round(float(np.linalg.norm(W[:, JOINTS15.index(a)] - W[:, JOINTS15.index(b)],
                                                                 axis=-1).mean()), 4)
                          for a, b in (("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("l_hip", "l_knee"),
                                       ("l_knee", "l_ankle"), ("l_shoulder", "r_shoulder"), ("l_hip", "r_hip"),
                                       ("pelvis", "thorax"))}}

    def frames():
        for t in range(len(W)):
            yield body.render(t)

    with Progress(len(W), "render", enabled=progress) as bar:
        path = write_sequence(out, frames(), cam.to(dtype=torch.float32), gt, Init(0, clicks),
                              {"body.json": report}, progress=bar.update)
    centre = torch.as_tensor(G.reshape(-1, 3).mean(0))
    return {"sequence": str(path), "frames": len(W), "family": family, "unit": world.unit, "up": world.up,
            "fps": round(fps, 4), "step": step, "start": start, "body": "skeleton", "build": build.to_dict(),
            "camera_distance_m": round(float((cam.center - centre).norm()), 3)}
