"""Kinematic jumps: depth-flipped hypotheses of a limb (beyond the paper).

Monocularly, each limb bone P→C can point towards or away from the camera with the same image: C
and its depth reflection C' (the other point on C's viewing ray at the bone's length from P)
project to the same pixel. A local optimiser started on one branch never reaches the other, and
the sampling of Fig. 4 along the most uncertain directions rarely steps that far. The jumps turn
a hypothesis into its flipped variants directly, as initialisation does for the clicked pose
(§5) and as Sminchisescu & Triggs' later kinematic jump sampling (CVPR 2003) does during
tracking: the flipped joint sets are fitted by the bounded 3D inverse kinematics from the
hypothesis, then scored and pruned with the other samples. A branch that does not fit the image
is pruned; one that does is kept, so that when the motion leaves the ambiguity (a joint limit,
a change of direction, an occlusion) the pool holds the right one.
"""
from __future__ import annotations

import torch

from ..ik import fit_joints_3d

LIMBS = [("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")]


def _bones(model, names):
    """The limb bones (parent joint, child joint, [joints below the child]) whose two joints are
    in ``names`` and in the model, as index lists into ``model.joint_names``."""
    jn = model.joint_names
    out = []
    for side in "lr":
        for chain in LIMBS:
            for a, b in zip(chain[:-1], chain[1:]):
                pa, pb = f"{side}_{a}", f"{side}_{b}"
                if pa in names and pb in names and pa in jn and pb in jn:
                    below = [jn.index(f"{side}_{q}") for q in chain[chain.index(b) + 1:] if f"{side}_{q}" in jn]
                    out.append((jn.index(pa), jn.index(pb), below))
    return out


def depth_flip_targets(model, camera, x: torch.Tensor, names) -> tuple[torch.Tensor, torch.Tensor]:
    """3D joint sets of hypotheses x (B, D) with one bone's child reflected in depth, for every
    limb bone whose joints are in ``names``: for a bone P→C of length l, the other point C' on C's
    viewing ray at distance l from P; the chain below C moves rigidly with it. Returns targets
    (B, F, J, 3) and valid (B, F): the reflection exists and moves C by 2 cm or more."""
    j = model.joints(x)                                             # (B, J, 3) world
    bones = _bones(model, names)
    B, J = j.shape[:2]
    if not bones:
        return j.new_zeros(B, 0, J, 3), torch.zeros(B, 0, dtype=torch.bool, device=j.device)
    c = camera.to(dtype=model.dtype, device=model.device).center.to(j)
    ia = torch.tensor([b[0] for b in bones], device=j.device)
    ib = torch.tensor([b[1] for b in bones], device=j.device)
    P, C = j[:, ia], j[:, ib]                                       # (B, F, 3)
    s_c = (C - c).norm(dim=-1)
    d = (C - c) / s_c.unsqueeze(-1)
    # |c + s d − P| = l: s² − 2 s d·(P − c) + |P − c|² − l² = 0; C is one root
    bq = (d * (P - c)).sum(-1)
    disc = bq * bq - ((P - c) ** 2).sum(-1) + ((C - P) ** 2).sum(-1)
    sq = disc.clamp_min(0).sqrt()
    r0, r1 = bq - sq, bq + sq
    s_other = torch.where((r0 - s_c).abs() >= (r1 - s_c).abs(), r0, r1)
    C2 = c + s_other.unsqueeze(-1) * d
    valid = (disc > 0) & ((C2 - C).norm(dim=-1) >= 0.02)
    carry = torch.zeros(len(bones), J, dtype=j.dtype, device=j.device)   # the joints below each child
    for f, (_, _, below) in enumerate(bones):
        carry[f, below] = 1.0
    jj = j.unsqueeze(1) + carry[None, :, :, None] * (C2 - C).unsqueeze(2)
    child = torch.nn.functional.one_hot(ib, J).bool()[None, :, :, None]  # (1, F, J, 1)
    return torch.where(child, C2.unsqueeze(2), jj), valid


def depth_flips(model, camera, x: torch.Tensor, names) -> torch.Tensor:
    """The valid ``depth_flip_targets`` of one hypothesis x (1, D) or (D,): (F, J, 3)."""
    t, valid = depth_flip_targets(model, camera, torch.atleast_2d(x)[:1], names)
    return t[0][valid[0]]


def kinematic_jumps(model, camera, x: torch.Tensor, free: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth-flipped variants of hypotheses x (n, D): every limb bone of every hypothesis whose
    reflection moves its child by 2 cm or more, fitted by 3D IK over the ``free`` columns from the
    hypothesis. Returns candidates (F, D) and the row of x each came from (F,)."""
    t, valid = depth_flip_targets(model, camera, x, model.joint_names)
    b, f = torch.nonzero(valid, as_tuple=True)
    if not len(b):
        return x.new_zeros(0, x.shape[1]), b
    return fit_joints_3d(model, t[b, f], x0=x[b], free=free, mirror=False).x, b
