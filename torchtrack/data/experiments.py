"""The two experiments of §6 as reproducible runs: an arm sequence and a full-body sequence,
rendered over a cluttered real photograph with model mismatch, tracked, evaluated.

* **arm** (7 DOF, k = 3): the arm swings forward towards the camera and back (out of the image
  plane), bends and turns the forearm; the second half reverses the first (as in the paper).
* **body** (30 DOF, k = 7): the body turns by 50° while stepping, the right arm reaches forward
  across the torso (self-occlusion), the left arm rises sideways.

Mismatch: the rendered body is not the tracker's default: limb cross-sections 10–25 % wider
(loose clothing on torso, upper arms and thighs), bone lengths ±4 %, mirrored, around the body's
size the tracker's initialisation expects (``torchtrack.track.initialize.BODY_SIZE`` = 0.9 of the
model's default proportions since session 14; the arm's is its defaults). The clicks on frame 0
are the true 2D joints with ±2 px uniform noise.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from ..camera import Camera
from .synth import Renderer, load_background, procedural_background

D = math.pi / 180
SHARED_BACKGROUND = Path(__file__).resolve().parents[3] / "shared" / "data" / "backgrounds" / "skimage_coffee.png"


def _smooth(t):
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(t, 0, 1))


def body_motion(layout, T: int) -> torch.Tensor:
    s = _smooth(np.linspace(0, 1, T))
    w = np.sin(np.linspace(0, 2 * np.pi, T))
    rows = []
    for k in range(T):
        v = {"root_tz": 4.2 - 0.4 * s[k], "root_ty": -0.05, "root_yaw": (10 + 50 * s[k]) * D,
             "spine_rot": 8 * s[k] * D, "spine_flex": 8 * s[k] * D,
             "r_shoulder_flex": 85 * s[k] * D, "r_shoulder_abd": (10 - 40 * s[k]) * D, "r_elbow_flex": (20 + 60 * s[k]) * D,
             "l_shoulder_abd": (15 + 60 * s[k]) * D, "l_elbow_flex": (15 + 30 * s[k]) * D,
             "l_hip_flex": 20 * w[k] * D, "r_hip_flex": -20 * w[k] * D,
             "l_knee_flex": (10 + 25 * max(0, -w[k])) * D, "r_knee_flex": (10 + 25 * max(0, w[k])) * D,
             "neck_rot": -15 * s[k] * D}
        rows.append(layout.vector(v))
    return layout.clamp(torch.stack(rows))


def arm_motion(layout, T: int, side: str = "r") -> torch.Tensor:
    half = (T + 1) // 2
    s = _smooth(np.concatenate([np.linspace(0, 1, half), np.linspace(1, 0, T - half)]))
    rows = []
    for k in range(T):
        v = {"root_tz": 2.4, "root_tx": 0.1, "root_ty": -0.05, "root_yaw": 15 * D,
             f"{side}_shoulder_flex": 95 * s[k] * D, f"{side}_shoulder_abd": (10 + 25 * s[k]) * D,
             f"{side}_shoulder_rot": 30 * s[k] * D, f"{side}_elbow_flex": (15 + 70 * s[k]) * D,
             f"{side}_forearm_rot": 40 * s[k] * D, f"{side}_wrist_flex": 20 * s[k] * D}
        rows.append(layout.vector(v))
    return layout.clamp(torch.stack(rows))


def mismatch(layout, poses: torch.Tensor, seed: int = 0, amount: float = 1.0) -> torch.Tensor:
    """The rendered body's shape and proportions, different from the tracker's defaults: limb
    cross-sections 10–25 % wider (loose clothing on torso, upper arms, thighs), bone lengths ±4 %,
    left and right alike; ``amount`` scales every deviation (0: none)."""
    g = np.random.default_rng(seed)
    x = poses.clone()
    names = layout.names
    for i, n in enumerate(names):
        if n.startswith("r_") and layout.mirror_pairs.numel() and i in layout.mirror_pairs[:, 1].tolist():
            continue                                                   # set with its left twin below
        f = 1.0
        if n.endswith((".a1", ".a2")):
            loose = any(p in n for p in ("torso", "upper_arm", "thigh", "pelvis"))
            f = 1.1 + (0.15 if loose else 0.0) * g.uniform(0.5, 1.0)
        elif layout.groups[i] == "x_i" and float(layout.default[i]) != 0:
            f = 1.0 + g.uniform(-0.04, 0.04)
        f = 1.0 + amount * (f - 1.0)
        if f != 1.0:
            x[:, i] *= f
            twin = "r_" + n[2:] if n.startswith("l_") else None
            if twin and twin in layout._index:
                x[:, layout.index(twin)] *= f
    return layout.clamp(x)


def make_sequence(which: str, out, frames: int | None = None, background=None, seed: int = 0, progress=None) -> Path:
    """Render the ``arm`` or ``body`` experiment's sequence folder (with gt.json and init.json)."""
    cam = Camera.default(640, 480, fov_deg=50)
    cam.fps = 25.0
    if background is None:
        bg = load_background(SHARED_BACKGROUND, 640, 480) if SHARED_BACKGROUND.is_file() else \
            procedural_background(640, 480, seed=11)
    else:
        bg = background
    model = "human" if which == "body" else "arm"
    r = Renderer(model, cam, background=bg, noise=2.5, seed=seed)
    L = r.model.layout
    T = frames or (40 if which == "body" else 60)
    poses = body_motion(L, T) if which == "body" else arm_motion(L, T)
    if which == "body":                  # a body of the size the tracker's prior expects (BODY_SIZE
        from ..track.initialize import BODY_SIZE    # of the defaults); the mismatch is around it
        xi = L.mask("x_i")
        poses[:, xi] = poses[:, xi] * BODY_SIZE
    poses = mismatch(L, poses, seed)
    path = r.write_sequence(out, poses, progress=progress)
    # clicks with ±2 px uniform noise
    ini = json.loads((Path(out) / "init.json").read_text())
    g = np.random.default_rng(seed + 1)
    ini["joints2d"] = {k: [round(v[0] + float(g.uniform(-2, 2)), 2), round(v[1] + float(g.uniform(-2, 2)), 2)]
                       for k, v in ini["joints2d"].items()}
    (Path(out) / "init.json").write_text(json.dumps(ini, indent=1) + "\n")
    return path


def run_experiment(which: str, out, frames: int | None = None, methods=("mht", "single"), background=None,
                   seed: int = 0, progress: bool = True) -> dict:
    """Render, track with each method, evaluate; writes OUT/seq, OUT/<method>.json, OUT/<method>_eval.json,
    OUT/overlay_<method>.mp4, and returns the summary."""
    from ..data.sequence import load_gt
    from ..eval.metrics import evaluate
    from ..track.run import track_sequence, write_result
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bg = load_background(background, 640, 480) if background else None
    seq = make_sequence(which, out / "seq", frames, bg, seed)
    gt = load_gt(seq / "gt.json")
    summary = {"experiment": which, "sequence": str(seq), "methods": {}}
    for m in methods:
        res = track_sequence(seq, model="arm" if which == "arm" else "human", method=m, seed=seed,
                             overlay=out / f"overlay_{m}.mp4", progress=progress)
        write_result(res, out / f"{m}.json")
        ev = evaluate(res, gt)
        per_frame = ev.pop("per_frame")
        (out / f"{m}_eval.json").write_text(json.dumps({**ev, "per_frame": per_frame}) + "\n")
        t = res["time_per_frame"]
        summary["methods"][m] = {k: ev[k] for k in ("mpjpe_mm", "pa_mpjpe_mm", "error_2d_px", "frames_under_5px",
                                                    "frames_under_10px")}
        summary["methods"][m]["frames_per_second"] = round(len(t) / max(sum(t), 1e-9), 3)
        summary["methods"][m]["init_reprojection_px"] = round(res["init"]["reprojection_px"], 3)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
