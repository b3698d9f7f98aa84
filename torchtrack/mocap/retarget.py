"""Motion capture onto the body model: skeleton families, units and axes, and retargeting by the
bounded IK of the optimiser.

1. ``skeleton_targets``: the mocap joints that play our 15 joints' parts, for each skeleton family
   in ``../shared/data/mocap`` (CMU Daz / MotionBuilder / 3ds Max, Bandai Namco, FAIR), found by
   their names. The pelvis is the midpoint of the hip joints (the model's pelvis is the hip
   centre). The model's ``head`` joint is the top of the skull, which most files lack (Bandai's
   Head End Site has zero length, Daz has eyes instead), so the *head* target is the skull base
   (the mocap Head joint) and is fitted by the model's ``head_base`` frame.
2. ``to_world``: the up axis (from the ankles-to-head direction) and the unit (the candidate among
   m, cm, mm, inch and CMU units that gives a plausible ankle-to-skull-base distance, else a
   rescale to 1.45 m) are found from the data; the result is in metres in the tracker's world
   (y down), the actor's pelvis over the origin at the first frame, facing −z.
3. ``retarget``: proportions x_i from a cold fit (staged multistart IK, x_a and x_i free) of a
   few frames spread over the clip, their median held; then frame by frame, warm-started from the
   previous frame's pose (x_a free), with a cold refit wherever the warm fit is worse than 3 cm
   mean or than twice the previous frame's error (a warm start stuck behind a joint limit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import InputError
from ..ik import _fit, _jacobian_3d, _staged, _targets, spread_frames
from ..model import JOINTS15, BodyModel
from ..optim import OptimOptions
from .bvh import Motion

# our joint → mocap joint name candidates (first found wins); "pelvis" is the hip midpoint
FAMILIES = {
    "cmu_daz": {"thorax": "neck", "head": "head", "l_shoulder": "lShldr", "l_elbow": "lForeArm",
                "l_wrist": "lHand", "r_shoulder": "rShldr", "r_elbow": "rForeArm", "r_wrist": "rHand",
                "l_hip": "lThigh", "l_knee": "lShin", "l_ankle": "lFoot", "r_hip": "rThigh", "r_knee": "rShin",
                "r_ankle": "rFoot"},
    "cmu_motionbuilder": {"thorax": "Neck", "head": "Head", "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm",
                          "l_wrist": "LeftHand", "r_shoulder": "RightArm", "r_elbow": "RightForeArm",
                          "r_wrist": "RightHand", "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot",
                          "r_hip": "RightUpLeg", "r_knee": "RightLeg", "r_ankle": "RightFoot", "_require": "Neck1"},
    "cmu_3dsmax": {"thorax": "lowerneck", "head": "Head", "l_shoulder": "LeftShoulder", "l_elbow": "LeftElbow",
                   "l_wrist": "LeftWrist", "r_shoulder": "RightShoulder", "r_elbow": "RightElbow",
                   "r_wrist": "RightWrist", "l_hip": "LeftHip", "l_knee": "LeftKnee", "l_ankle": "LeftAnkle",
                   "r_hip": "RightHip", "r_knee": "RightKnee", "r_ankle": "RightAnkle"},
    "bandai_namco": {"thorax": "Neck", "head": "Head", "l_shoulder": "UpperArm_L", "l_elbow": "LowerArm_L",
                     "l_wrist": "Hand_L", "r_shoulder": "UpperArm_R", "r_elbow": "LowerArm_R", "r_wrist": "Hand_R",
                     "l_hip": "UpperLeg_L", "l_knee": "LowerLeg_L", "l_ankle": "Foot_L", "r_hip": "UpperLeg_R",
                     "r_knee": "LowerLeg_R", "r_ankle": "Foot_R"},
    "fair": {"thorax": "Neck", "head": "Head", "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm",
             "l_wrist": "LeftHand", "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
             "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot", "r_hip": "RightUpLeg",
             "r_knee": "RightLeg", "r_ankle": "RightFoot", "_require": "Spine3"},
}
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
SKULL_BASE_HEIGHT = 1.45      # ankle to skull base (m) of an adult of about 1.72 m


def skeleton_family(motion: Motion) -> str:
    """The family whose joint names the clip has (``InputError`` if none)."""
    names = set(motion.names)
    for fam, mp in FAMILIES.items():
        if all(v in names for v in mp.values()):
            return fam
    raise InputError("unknown skeleton: no known family's joints (CMU Daz, MotionBuilder or 3ds Max, "
                     "Bandai Namco, FAIR) are all present; joints are " + ", ".join(motion.names[:12]) + " ...",
                     motion.path, "HIERARCHY")


def skeleton_targets(motion: Motion) -> tuple[np.ndarray, str]:
    """(T, 15, 3) positions for ``JOINTS15`` (file units and axes) and the family's name."""
    fam = skeleton_family(motion)
    mp = FAMILIES[fam]
    P = motion.positions
    out = np.zeros((P.shape[0], len(JOINTS15), 3))
    for k, j in enumerate(JOINTS15):
        if j == "pelvis":
            out[:, k] = 0.5 * (P[:, motion.index(mp["l_hip"])] + P[:, motion.index(mp["r_hip"])])
        else:
            out[:, k] = P[:, motion.index(mp[j])]
    return out, fam


@dataclass
class WorldMotion:
    """Mocap joints in the tracker's world: ``joints`` (T, 15, 3) metres, y down, the actor over
    the origin at frame 0 facing −z. ``up``: the file's up axis; ``unit``, ``scale``: what one file
    unit became (m)."""

    joints: np.ndarray
    up: str
    unit: str
    scale: float
    family: str


def _i(name):
    return JOINTS15.index(name)


def to_world(targets: np.ndarray, family: str = "", units: str = "auto") -> WorldMotion:
    """File units and axes → metres in the tracker's world (see the module doc)."""
    P = np.asarray(targets, dtype=np.float64)
    ank = 0.5 * (P[:, _i("l_ankle")] + P[:, _i("r_ankle")])
    v = np.median(P[:, _i("head")] - ank, axis=0)
    ax = int(np.argmax(np.abs(v)))
    sign = float(np.sign(v[ax]))
    up = ("+" if sign > 0 else "-") + "XYZ"[ax]
    # a proper rotation taking the file's up axis to world −y
    e = np.eye(3)
    u = sign * e[ax]
    a = e[(ax + 1) % 3]
    b = np.cross(u, a)                          # (a, u, b) right-handed
    R = np.stack([a, -u, -b])                   # rows: images in world of x ← a, y ← −u, z ← −b
    if np.linalg.det(R) < 0:
        R[2] *= -1
    W = P @ R.T
    # unit
    d = np.percentile(np.linalg.norm(P[:, _i("head")] - ank, axis=-1), 90)       # standing, not crouched
    if units == "auto":
        best, unit = None, "rescaled"
        for name, s in UNITS.items():
            h = d * s
            if 1.1 <= h <= 1.85 and (best is None or abs(h - SKULL_BASE_HEIGHT) < abs(best - SKULL_BASE_HEIGHT)):
                best, unit = h, name
        scale = UNITS[unit] if unit in UNITS else SKULL_BASE_HEIGHT / max(d, 1e-9)
    elif units in UNITS:
        unit, scale = units, UNITS[units]
    else:
        raise InputError(f"unknown unit '{units}' (auto, {', '.join(UNITS)})", None, "--units")
    W = W * scale
    # pelvis over the origin at frame 0, feet on y = 0 (the lowest ankle over the clip), facing −z
    left = W[0, _i("l_hip")] - W[0, _i("r_hip")] + W[0, _i("l_shoulder")] - W[0, _i("r_shoulder")]
    fwd = np.cross(left, np.array([0.0, -1.0, 0.0]))           # body x (left) × y (up) = z (forward)
    yaw = math.atan2(fwd[0], fwd[2])                            # heading of forward in the xz plane
    c, s = math.cos(math.pi - yaw), math.sin(math.pi - yaw)      # rotate forward onto −z
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    W = W @ Ry.T
    p0 = W[0, _i("pelvis")].copy()
    W[..., 0] -= p0[0]
    W[..., 2] -= p0[2]
    W[..., 1] -= W[:, [_i("l_ankle"), _i("r_ankle")], 1].max()
    return WorldMotion(W, up, unit, float(scale), family)


# ------------------------------------------------------------------------------- retargeting
def _frames_for(model: BodyModel) -> list[int]:
    """Chain frame indices fitted to the 15 targets (``head`` → the ``head_base`` frame)."""
    f2i = model.chain.frame_to_idx
    spec = model.spec["joints"]
    out = []
    for j in JOINTS15:
        link = "head_base" if j == "head" and "head_base" in f2i else spec[j]
        out.append(f2i[link])
    return out


def _make(model: BodyModel, frames: list[int], tgt: torch.Tensor):
    fidx = torch.tensor(frames, dtype=torch.long, device=model.device)

    def make(wts, reps=1):
        return _jacobian_3d(model, None, tgt.repeat(reps, 1, 1), wts, fidx)
    return make


def fitted_joints(model: BodyModel, x: torch.Tensor) -> torch.Tensor:
    """(B, 15, 3) the model points fitted to the retargeting targets (head → skull base)."""
    T = model.frames(x)
    fidx = torch.tensor(_frames_for(model), dtype=torch.long, device=model.device)
    return T[fidx, :, :3, 3].transpose(0, 1)


@dataclass
class Retargeted:
    """``poses`` (T, D) of the model; ``error`` (T, 15) metres, model point to mocap joint;
    ``cold`` frames that needed a cold refit."""

    poses: torch.Tensor
    error: np.ndarray
    cold: list[int]


UPRIGHT = None     # the pelvis's pitch and roll: the IK's weak default (σ 5 rad); a stronger one (0.5) cost
                   # 0.2-0.3 cm of accuracy (the actors do tilt the pelvis)
POSE_PRIOR = 1.0   # rad: a weak pull of the joint angles towards the rest pose in the per-frame fits, which
                   # settles what the 15 joints leave free (the pelvis's pitch against the spine's and the
                   # hips' flexion, the axial rotation of a straight limb)


def _cold(model, frames, target, x0, free, pose_prior=None):
    B, valid, tgt, wv = _targets(model, target, len(JOINTS15), 3, None)
    make = _make(model, frames, tgt)
    opt = OptimOptions(max_iter=60, gtol=1e-10)
    return _staged(model, list(range(len(JOINTS15))), make, wv, x0, free, True, "gaussian", 0.02, 1.0, opt,
                   pose_prior, UPRIGHT)


def _start(model, target):
    L = model.layout
    x0 = L.vector(batch=target.shape[0], dtype=model.dtype, device=model.device)
    for k, n in enumerate(("root_tx", "root_ty", "root_tz")):
        x0[:, L.index(n)] = target[:, 0, k]
    # face the targets' heading (the staged fit turns the trunk, but starts closer this way)
    left = target[:, _i("l_hip")] - target[:, _i("r_hip")]
    x0[:, L.index("root_yaw")] = torch.atan2(-left[:, 2], left[:, 0])
    return x0


def retarget(model: BodyModel, world: np.ndarray, n_shape_frames: int = 8, progress=None) -> Retargeted:
    """Fit ``model`` to mocap joints ``world`` (T, 15, 3) metres (tracker world), frame by frame.

    Returns ``Retargeted`` (see the module doc for the stages)."""
    L = model.layout
    tgt_all = torch.as_tensor(world, dtype=model.dtype, device=model.device)
    Tn = tgt_all.shape[0]
    frames = _frames_for(model)
    # 1. proportions
    pick = spread_frames(Tn, n_shape_frames)
    ts = tgt_all[pick]
    r0 = _cold(model, frames, ts, _start(model, ts), L.mask("x_a", "x_i"))
    xi = L.mask("x_i")
    shape = r0.x[:, xi].median(0).values
    # 2. frame by frame, warm
    poses, errors, cold = [], [], []
    warm_opt = OptimOptions(max_iter=40, gtol=1e-10)
    free = L.mask("x_a")
    prev, prev_err = None, None
    for t in range(Tn):
        target = tgt_all[t:t + 1]
        B, valid, tgt, wv = _targets(model, target, len(JOINTS15), 3, None)
        make = _make(model, frames, tgt)
        cand, err = [], []                                   # candidate poses and their per-joint errors

        def add(c):
            cand.append(c)
            err.append((fitted_joints(model, c) - target).norm(dim=-1)[0].double().cpu().numpy())
        if prev is not None:
            add(_fit(model, make(wv), prev, free, True, "gaussian", 0.02, 1.0, warm_opt, POSE_PRIOR, UPRIGHT).x)
        if not cand or err[0].mean() > 0.03 or (prev_err is not None and err[0].mean() > 2 * prev_err + 0.005):
            x0 = _start(model, target)
            x0[:, xi] = shape
            add(_cold(model, frames, target, x0, free, POSE_PRIOR).x)
            cold.append(t)
        k = int(np.argmin([e.mean() for e in err]))
        prev, prev_err = cand[k], float(err[k].mean())
        poses.append(prev[0])
        errors.append(err[k])
        if progress is not None:
            progress.update()
    return Retargeted(torch.stack(poses), np.stack(errors), cold)
