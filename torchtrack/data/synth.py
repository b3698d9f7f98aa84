"""Renderer of the model: shaded, textured superquadrics with a z-buffer, over a background,
with sensor noise; writes sequence folders with exact ground truth.

The renderer meshes the body more finely than the tracker (``resolution_scale``), draws
every part with a solid (3D) texture in its own frame, so texture moves with the limb and has no
seams, shades it with a Lambertian light plus ambient term, composites over a background
photograph (or a procedural clutter image when none is given), blurs by a fraction of a pixel
(optics) and adds Gaussian sensor noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..camera import Camera
from ..errors import read_image
from ..model import BodyModel
from ..raster import rasterize
from .sequence import GroundTruth, Init, write_sequence

# Albedo (RGB, 0..1) by part name: skin, shirt, trousers, shoes.
_SKIN, _SHIRT, _TROUSERS, _SHOES = (0.85, 0.65, 0.52), (0.20, 0.35, 0.70), (0.35, 0.30, 0.25), (0.15, 0.12, 0.10)


def part_colour(name: str) -> tuple[float, float, float]:
    n = name.split("_", 1)[-1] if name[:2] in ("l_", "r_") else name
    return {"head": _SKIN, "hand": _SKIN, "forearm": _SKIN, "torso": _SHIRT, "upper_arm": _SHIRT,
            "pelvis": _TROUSERS, "thigh": _TROUSERS, "shin": _TROUSERS, "foot": _SHOES}.get(n, (0.6, 0.6, 0.6))


def load_background(path, width: int, height: int) -> np.ndarray:
    """Read an image and scale + centre-crop it to cover width × height; BGR uint8."""
    img = read_image(path, "background image")
    h, w = img.shape[:2]
    s = max(width / w, height / h)
    img = cv2.resize(img, (max(width, round(w * s)), max(height, round(h * s))), interpolation=cv2.INTER_AREA)
    y0, x0 = (img.shape[0] - height) // 2, (img.shape[1] - width) // 2
    return np.ascontiguousarray(img[y0:y0 + height, x0:x0 + width])


def procedural_background(width: int, height: int, seed: int = 0) -> np.ndarray:
    """Cluttered synthetic background (shapes, lines, texture) for machines without photographs."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.uint8)
    img[:] = rng.integers(60, 190, 3)
    for _ in range(60):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        kind = rng.integers(0, 3)
        p = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        if kind == 0:
            q = (int(rng.integers(0, width)), int(rng.integers(0, height)))
            cv2.rectangle(img, p, q, c, -1)
        elif kind == 1:
            cv2.circle(img, p, int(rng.integers(5, max(6, width // 8))), c, -1)
        else:
            q = (int(rng.integers(0, width)), int(rng.integers(0, height)))
            cv2.line(img, p, q, c, int(rng.integers(1, 5)))
    noise = rng.normal(0, 12, (height // 4 + 1, width // 4 + 1, 3))
    noise = cv2.resize(noise, (width, height), interpolation=cv2.INTER_LINEAR)[:height, :width]
    return np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)


@dataclass
class Rendered:
    """One rendered frame: image (H, W, 3) BGR uint8, part index per pixel (−1: background),
    depth (H, W) (inf: background)."""

    image: np.ndarray
    part: np.ndarray
    depth: np.ndarray


class Renderer:
    """Render poses of a body model through a camera.

    Args:
        model: model name or path (``BodyModel`` argument) or a ``BodyModel``; the renderer
            builds its own finer mesh of it.
        camera: ``Camera``.
        background: BGR uint8 image (H, W, 3), a path, or None for ``procedural_background``.
        noise: sensor noise standard deviation (grey levels, 0..255).
        blur: Gaussian blur sigma (pixels) applied before the noise.
        light: direction the light travels, camera coordinates.
        seed: noise and procedural background seed.
        resolution_scale: mesh refinement over the model's node resolution.
    """

    def __init__(self, model="human", camera: Camera | None = None, background=None, noise: float = 2.0,
                 blur: float = 0.6, light=(0.4, 0.6, 1.0), ambient: float = 0.35, seed: int = 0,
                 resolution_scale: float = 2.0):
        name = model.urdf_path if isinstance(model, BodyModel) else model
        self.model = BodyModel(name, dtype=torch.float32, resolution_scale=resolution_scale)
        self.camera = (camera or Camera.default()).to(dtype=torch.float32)
        W, H = self.camera.width, self.camera.height
        if background is None:
            background = procedural_background(W, H, seed)
        elif not isinstance(background, np.ndarray):
            background = load_background(background, W, H)
        if background.shape[:2] != (H, W):
            background = cv2.resize(background, (W, H), interpolation=cv2.INTER_AREA)
        self.background = background
        self.noise, self.blur, self.ambient = float(noise), float(blur), float(ambient)
        ld = torch.tensor(light, dtype=torch.float32)
        self.light_world = -(self.camera.R.T @ (ld / ld.norm()))   # towards the light, world
        self.rng = np.random.default_rng(seed)
        self.albedo = torch.tensor([part_colour(p) for p in self.model.part_names], dtype=torch.float32)
        self.freq = torch.tensor([[17.0, 23.0, 11.0], [29.0, 13.0, 19.0]])

    def render(self, x: torch.Tensor) -> Rendered:
        """Render one pose x: (D,) (or (1, D)) of the model's layout."""
        x = torch.as_tensor(x, dtype=torch.float32).reshape(1, -1)
        v, n, faces, vpart, local = self.model.mesh(x)
        v, n, local = v[0], n[0], local[0]
        cam = self.camera
        uv, z = cam.project(v)
        # back-face culling in 3D: keep faces whose normal points towards the camera
        tri = v[faces]
        fn = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        front = (fn * (cam.center - tri.mean(1))).sum(-1) > 0
        f = faces[front]
        r = rasterize(uv, z, f, cam.width, cam.height)
        mask = r.mask
        attr = torch.cat([n, local, self.albedo[vpart]], dim=1)      # (V, 9)
        a = r.interpolate(f, attr)
        nn = a[..., :3] / a[..., :3].norm(dim=-1, keepdim=True).clamp_min(1e-9)
        lam = (nn @ self.light_world).clamp_min(0)
        loc = a[..., 3:6]
        tex = 0.82 + 0.10 * torch.sin(loc @ self.freq[0] * 2 * math.pi * 0.5) \
            + 0.08 * torch.sign(torch.sin(loc @ self.freq[1] * 2 * math.pi * 0.25))
        shade = (self.ambient + (1 - self.ambient) * lam) * tex
        rgb = (a[..., 6:9] * shade.unsqueeze(-1)).clamp(0, 1)
        fg = (rgb.flip(-1) * 255).numpy()                               # BGR
        img = self.background.astype(np.float32)
        m = mask.numpy()
        img[m] = fg[m]
        if self.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur)
        if self.noise > 0:
            img = img + self.rng.normal(0, self.noise, img.shape).astype(np.float32)
        part = np.where(m, vpart[f[r.face.clamp_min(0)][..., 0]].numpy(), -1)
        return Rendered(np.clip(img, 0, 255).round().astype(np.uint8), part, r.depth.numpy())

    def ground_truth(self, poses: torch.Tensor, joint_names=None) -> GroundTruth:
        """Exact joints of poses (T, D): camera coordinates (m) and pixels."""
        m = self.model
        j = m.joints(torch.as_tensor(poses, dtype=torch.float32).reshape(-1, m.dim))
        names = list(joint_names or m.joint_names)
        idx = [m.joint_names.index(n) for n in names]
        j = j[:, idx]
        jc = self.camera.to_camera(j)
        uv, _ = self.camera.project(j)
        return GroundTruth(self.camera.fps, names, jc.double().numpy(), uv.double().numpy())

    def write_sequence(self, out, poses: torch.Tensor, init_noise_px: float = 0.0, progress=None,
                       extra: dict | None = None, on_frame=None, labels=None) -> Path:
        """Render poses (T, D) into the sequence folder ``out`` with gt.json, init.json (clicks on
        frame 0 = the true 2D joints inside the image, plus Gaussian noise of ``init_noise_px``)
        and poses.json (the rendered parameter vectors). ``on_frame(image)`` sees each frame."""
        poses = torch.as_tensor(poses, dtype=torch.float32).reshape(-1, self.model.dim)
        gt = self.ground_truth(poses)
        c = gt.joints2d[0] + self.rng.normal(0, init_noise_px, gt.joints2d[0].shape) * (init_noise_px > 0)
        W, H = self.camera.width, self.camera.height
        clicks = in_image_clicks(gt.joints, c, W, H)
        def frames():
            for p in poses:
                img = self.render(p).image
                if on_frame:
                    on_frame(img)
                yield img

        ex = {"poses.json": {"model": self.model.name, "names": self.model.layout.names,
                             "labels": labels, "poses": poses.double().numpy().round(6).tolist()}}
        ex.update(extra or {})
        return write_sequence(out, frames(), self.camera, gt, Init(0, clicks), ex, progress)


def in_image_clicks(names, uv, width: int, height: int) -> dict:
    """init.json's clicks: name → [u, v] (rounded to 0.01 px) for the points uv (J, 2) that lie
    inside a width × height image."""
    return {n: [round(float(u), 2), round(float(v), 2)] for n, (u, v) in zip(names, uv)
            if -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5}


def demo_poses(layout) -> tuple[list[str], torch.Tensor]:
    """A few named poses of a model (``human`` or an arm) for the demo and the README: rest,
    a stride, raised arms, a turn with an arm across the body towards the camera, a side view."""
    D = math.pi / 180
    names = set(layout.names)
    human = "l_hip_flex" in names
    side = "r" if "r_shoulder_flex" in names else "l"

    def pose(**deg):
        v = {"root_tz": 4.5, "root_ty": -0.1} if human else {"root_tz": 2.4, "root_ty": 0.0, "root_tx": 0.1}
        v.update({k: (val if k.startswith("root_t") else val * D) for k, val in deg.items() if k in names})
        return layout.vector(v, dtype=torch.float32)

    s = side
    if human:
        spec = {
            "rest": pose(l_shoulder_abd=10, r_shoulder_abd=10, l_elbow_flex=10, r_elbow_flex=10),
            "stride": pose(l_hip_flex=28, r_hip_flex=-14, r_knee_flex=35, l_knee_flex=8, l_ankle_flex=5,
                           l_shoulder_flex=-22, r_shoulder_flex=28, l_elbow_flex=15, r_elbow_flex=35,
                           root_yaw=-25, spine_rot=6),
            "arms_up": pose(l_shoulder_abd=150, r_shoulder_abd=150, l_elbow_flex=25, r_elbow_flex=25,
                            l_hip_abd=12, r_hip_abd=12),
            "reach_across": pose(root_yaw=35, r_shoulder_flex=80, r_shoulder_abd=-35, r_elbow_flex=40,
                                 l_hip_flex=75, l_knee_flex=95, neck_rot=-20, spine_flex=10,
                                 l_shoulder_abd=20, l_elbow_flex=60),
            "side_bend": pose(root_yaw=90, spine_flex=35, l_shoulder_flex=60, r_shoulder_flex=40,
                              l_elbow_flex=80, r_elbow_flex=50, r_hip_flex=20, r_knee_flex=20, neck_flex=15),
        }
    else:
        spec = {
            "rest": pose(**{f"{s}_shoulder_abd": 10, f"{s}_elbow_flex": 15}),
            "raise": pose(**{f"{s}_shoulder_flex": 70, f"{s}_elbow_flex": 40, f"{s}_wrist_flex": 20}),
            "towards_camera": pose(root_yaw=180, **{f"{s}_shoulder_flex": 60, f"{s}_shoulder_abd": -30,
                                                    f"{s}_elbow_flex": 100, f"{s}_forearm_rot": 40}),
            "abduct": pose(**{f"{s}_shoulder_abd": 95, f"{s}_shoulder_rot": 45, f"{s}_elbow_flex": 70,
                              f"{s}_wrist_dev": 20}),
        }
    return list(spec), torch.stack(list(spec.values()))
