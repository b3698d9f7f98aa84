"""Pictures: descriptor images (like the paper's Fig. 2), line plots (Figs. 5–6), overlays.

Drawn with OpenCV only, so no plotting library is needed.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import torch


def to_uint8(m: torch.Tensor | np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Scale a map (H, W) to 0..255 (by its 1st and 99th percentiles unless lo/hi are given)."""
    a = m.detach().float().cpu().numpy() if isinstance(m, torch.Tensor) else np.asarray(m, np.float32)
    lo = float(np.percentile(a, 1)) if lo is None else lo
    hi = float(np.percentile(a, 99)) if hi is None else hi
    return np.clip((a - lo) / max(hi - lo, 1e-12) * 255, 0, 255).astype(np.uint8)


def heat(m, lo=None, hi=None) -> np.ndarray:
    """A map (H, W) as a BGR colour image (inferno colour map)."""
    return cv2.applyColorMap(to_uint8(m, lo, hi), cv2.COLORMAP_INFERNO)


def flow_to_color(flow, max_mag: float | None = None) -> np.ndarray:
    """Flow (H, W, 2) as BGR: hue = direction, value = magnitude."""
    f = flow.detach().float().cpu().numpy() if isinstance(flow, torch.Tensor) else np.asarray(flow, np.float32)
    mag, ang = cv2.cartToPolar(np.ascontiguousarray(f[..., 0]), np.ascontiguousarray(f[..., 1]))
    mx = max_mag or max(float(np.percentile(mag, 99)), 1e-6)
    hsv = np.zeros(f.shape[:2] + (3,), np.uint8)
    hsv[..., 0] = (ang * 90 / math.pi).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag / mx * 255, 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def label(img: np.ndarray, text: str) -> np.ndarray:
    """Write text in the top-left corner (white on a dark band)."""
    img = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    cv2.rectangle(img, (0, 0), (min(img.shape[1], 9 * len(text) + 10), 22), (0, 0, 0), -1)
    cv2.putText(img, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def grid(images, cols: int = 3) -> np.ndarray:
    """Tile equal-size BGR images into a grid (blank cells black)."""
    h, w = images[0].shape[:2]
    rows = math.ceil(len(images) / cols)
    cols = min(cols, len(images))
    out = np.zeros((rows * h, cols * w, 3), np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        out[r * h:(r + 1) * h, c * w:(c + 1) * w] = im if im.ndim == 3 else cv2.cvtColor(im, cv2.COLOR_GRAY2BGR)
    return out


COLORS = [(200, 80, 30), (40, 140, 240), (60, 170, 60), (30, 30, 200), (160, 60, 160), (20, 160, 160)]


def line_plot(x, ys: dict, title: str = "", xlabel: str = "", ylabel: str = "", size=(640, 400),
              vlines=(), markers: bool = False) -> np.ndarray:
    """A line plot as a BGR image: ``ys`` maps a legend label to y values over ``x`` (or over
    ``x[label]`` when ``x`` is a dict: one x per series); ``markers`` draws each point."""
    W, H = size
    img = np.full((H, W, 3), 255, np.uint8)
    L, R, T, B = 70, 20, 35, 50
    xd = {k: np.asarray(x[k], np.float64) for k in ys} if isinstance(x, dict) else None
    x = np.concatenate(list(xd.values())) if xd else np.asarray(x, np.float64)
    allv = np.concatenate([np.asarray(v, np.float64) for v in ys.values()])
    allv = allv[np.isfinite(allv)]
    y0, y1 = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
    if y1 - y0 < 1e-12:
        y0, y1 = y0 - 0.5, y1 + 0.5
    pad = 0.05 * (y1 - y0)
    y0, y1 = y0 - pad, y1 + pad
    x0, x1 = float(x.min()), float(x.max()) if x.max() > x.min() else float(x.min()) + 1

    def P(xx, yy):
        return (int(L + (xx - x0) / (x1 - x0) * (W - L - R)), int(H - B - (yy - y0) / (y1 - y0) * (H - T - B)))

    cv2.rectangle(img, (L, T), (W - R, H - B), (0, 0, 0), 1)
    for i in range(6):
        yy = y0 + (y1 - y0) * i / 5
        p = P(x0, yy)
        cv2.line(img, (L - 4, p[1]), (L, p[1]), (0, 0, 0), 1)
        cv2.putText(img, f"{yy:.4g}", (2, p[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        xx = x0 + (x1 - x0) * i / 5
        q = P(xx, y0)
        cv2.line(img, (q[0], H - B), (q[0], H - B + 4), (0, 0, 0), 1)
        cv2.putText(img, f"{xx:.3g}", (q[0] - 12, H - B + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1,
                    cv2.LINE_AA)
    for v in vlines:
        a, b = P(v, y0), P(v, y1)
        cv2.line(img, a, b, (150, 150, 150), 1, cv2.LINE_AA)
    for i, (name, v) in enumerate(ys.items()):
        v = np.asarray(v, np.float64)
        pts = np.array([P(a, b) for a, b in zip(xd[name] if xd else x, v) if np.isfinite(b)], np.int32)
        c = COLORS[i % len(COLORS)]
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, c, 2, cv2.LINE_AA)
        if markers:
            for p in pts:
                cv2.circle(img, (int(p[0]), int(p[1])), 4, c, -1, cv2.LINE_AA)
        cv2.putText(img, name, (L + 10, T + 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
    cv2.putText(img, title, (L, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (W // 2 - 4 * len(xlabel), H - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, ylabel, (2, T - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def feature_images(features, frame: np.ndarray) -> dict:
    """The Fig.-2-like pictures of one frame's descriptors, name → BGR image."""
    out = {"original": label(frame if frame.ndim == 3 else cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), "original"),
           "smoothed": label(to_uint8(features.smooth, 0, 1), "smoothed"),
           "edges": label(cv2.cvtColor(255 - to_uint8(features.magnitude, 0, float(features.edge_scale)),
                                       cv2.COLOR_GRAY2BGR), "Sobel edges")}
    if features.has_flow:
        out["flow"] = label(flow_to_color(features.flow_bw), "flow (hue: direction)")
        out["flow_x"] = label(to_uint8(features.flow_bw[..., 0]), "flow, horizontal")
        out["outlier"] = label(heat(features.outlier, 0, 1), "flow outliers")
    out["motion_boundary"] = label(heat(features.motion_boundary, 0, 1), "motion boundaries")
    if features.foreground is not None:
        out["foreground"] = label(heat(features.foreground, 0, 1), "foreground (against the empty scene)")
    return out


BONES = [("pelvis", "thorax"), ("thorax", "head"), ("thorax", "l_shoulder"), ("l_shoulder", "l_elbow"),
         ("l_elbow", "l_wrist"), ("thorax", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
         ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"), ("pelvis", "r_hip"), ("r_hip", "r_knee"),
         ("r_knee", "r_ankle")]


def draw_overlay(image: np.ndarray, model, camera, x: torch.Tensor, text: str | None = None,
                 alpha: float = 0.45, offsets: torch.Tensor | None = None) -> np.ndarray:
    """The model at x (D,) drawn over a BGR frame: translucent parts (z-buffered) and the skeleton,
    its joints moved by ``offsets`` (J, 3) (``track.offsets.offset_joints``; None: the model's own)."""
    from .raster import rasterize
    x = x.reshape(1, -1).to(model.dtype)
    v, n, faces, vpart, _ = model.mesh(x)
    cam = camera.to(dtype=model.dtype)
    uv, z = cam.project(v[0])
    tri = v[0][faces]
    fn = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    f = faces[(fn * (cam.center - tri.mean(1))).sum(-1) > 0]
    r = rasterize(uv.float(), z.float(), f, cam.width, cam.height)
    out = image.copy().astype(np.float32)
    mask = r.mask.numpy()
    part = vpart[f[r.face.clamp_min(0)][..., 0]].numpy()
    palette = np.array([COLORS[i % len(COLORS)] for i in range(model.n_parts)], np.float32)
    col = palette[part]
    shade = (r.interpolate(f, n[0].float())[..., 2].abs().numpy() * 0.5 + 0.5)[..., None]
    out[mask] = (1 - alpha) * out[mask] + alpha * (col[mask] * shade[mask])
    out = np.clip(out, 0, 255).astype(np.uint8)
    from .track.offsets import offset_joints
    j = offset_joints(model, x, offsets)[0]
    ju, _ = cam.project(j)
    pts = {nme: tuple(int(round(c)) for c in p) for nme, p in zip(model.joint_names, ju.tolist())}
    for a, b in BONES:
        if a in pts and b in pts:
            cv2.line(out, pts[a], pts[b], (255, 255, 255), 2, cv2.LINE_AA)
    if model.name.startswith("arm"):                                  # shoulder → elbow → wrist
        names = list(pts)
        for a, b in zip(names[:-1], names[1:]):
            cv2.line(out, pts[a], pts[b], (255, 255, 255), 2, cv2.LINE_AA)
    for p in pts.values():
        cv2.circle(out, p, 3, (0, 255, 255), -1, cv2.LINE_AA)
    return label(out, text) if text else out
