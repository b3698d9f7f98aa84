"""Pose-tracking metrics against ``gt.json``.

* **MPJPE** (mm): mean 3D joint error after subtracting the root joint (``pelvis``; for an arm
  model its shoulder) from both the estimate and the ground truth, per frame.
* **PA-MPJPE** (mm): mean 3D joint error after a similarity (Procrustes: rotation, translation,
  scale) alignment of each frame's joints to the ground truth.
* **2D error** (px): mean image distance of the joints; and the share of frames whose mean 2D
  error is under 10 px.

Joints are matched by name; frames by the result's ``frames`` indices into gt.json.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError


def procrustes_align(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Align X (J, 3) to Y (J, 3) by the similarity minimising ||s R X + t − Y|| (Umeyama)."""
    mx, my = X.mean(0), Y.mean(0)
    A, Bm = X - mx, Y - my
    U, S, Vt = np.linalg.svd(A.T @ Bm)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = (S * np.diag(D)).sum() / max((A * A).sum(), 1e-12)
    return s * A @ R + my


def evaluate(result: dict, gt, result_path=None) -> dict:
    """Metrics of a ``result.json`` dict against a ``GroundTruth``."""
    names = [n for n in result["joints"] if n in gt.joints]
    if not names:
        raise InputError(f"no joint names in common with the ground truth ({', '.join(gt.joints)})", result_path,
                         "joints")
    ri = [result["joints"].index(n) for n in names]
    gi = [gt.joints.index(n) for n in names]
    frames = result.get("frames") or list(range(len(result["joints3d"])))
    if max(frames) >= len(gt.joints3d):
        raise InputError(f"frame {max(frames)} is beyond the ground truth's {len(gt.joints3d)} frames", result_path,
                         "frames")
    P3 = np.asarray(result["joints3d"], np.float64)[:, ri]
    P2 = np.asarray(result["joints2d"], np.float64)[:, ri]
    G3 = gt.joints3d[frames][:, gi]
    G2 = gt.joints2d[frames][:, gi]
    root = names.index("pelvis") if "pelvis" in names else next((i for i, n in enumerate(names) if n.endswith("shoulder")), 0)
    e3 = np.linalg.norm((P3 - P3[:, root:root + 1]) - (G3 - G3[:, root:root + 1]), axis=-1) * 1000   # (T, J) mm
    pa = np.stack([np.linalg.norm(procrustes_align(p, g) - g, axis=-1) for p, g in zip(P3, G3)]) * 1000
    e2 = np.linalg.norm(P2 - G2, axis=-1)
    per_frame_2d = e2.mean(1)
    return {"frames": len(frames), "joints": names,
            "mpjpe_mm": round(float(e3.mean()), 2), "pa_mpjpe_mm": round(float(pa.mean()), 2),
            "error_2d_px": round(float(e2.mean()), 3),
            "frames_under_10px": round(float((per_frame_2d < 10).mean()), 4),
            "frames_under_5px": round(float((per_frame_2d < 5).mean()), 4),
            "per_joint": {n: {"mpjpe_mm": round(float(e3[:, i].mean()), 2), "pa_mpjpe_mm": round(float(pa[:, i].mean()), 2),
                              "error_2d_px": round(float(e2[:, i].mean()), 3)} for i, n in enumerate(names)},
            "per_frame": {"mpjpe_mm": e3.mean(1).round(2).tolist(), "error_2d_px": per_frame_2d.round(3).tolist()}}
