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

LIMBS = [("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")]


def depth_flips(model, camera, x: torch.Tensor, names) -> torch.Tensor:
    """3D joint sets of x (1, D) with one clicked bone's child reflected in depth: for a bone P→C
    of length l, the other point on C's viewing ray at distance l from P. Returns (F, J, 3)."""
    j = model.joints(x)[0]                                          # (J_all, 3) world
    cam = camera.to(dtype=model.dtype, device=model.device)
    c = cam.center.to(j)
    out = []
    for side in "lr":
        for chain in LIMBS:
            for a, b in zip(chain[:-1], chain[1:]):
                pa, pb = f"{side}_{a}", f"{side}_{b}"
                if pa not in names or pb not in names or pa not in model.joint_names or pb not in model.joint_names:
                    continue
                ia, ib = model.joint_names.index(pa), model.joint_names.index(pb)
                P, C = j[ia], j[ib]
                d = (C - c) / (C - c).norm()
                # |c + s d − P| = l: s² − 2 s d·(P − c) + |P − c|² − l² = 0; C is one root
                l2 = ((C - P) ** 2).sum()
                bq = d @ (P - c)
                disc = bq * bq - ((P - c) ** 2).sum() + l2
                if disc <= 0:
                    continue
                s_c = (C - c).norm()
                roots = torch.stack([bq - disc.sqrt(), bq + disc.sqrt()])
                s_other = roots[torch.argmax((roots - s_c).abs())]
                C2 = c + s_other * d
                if (C2 - C).norm() < 0.02:
                    continue
                jj = j.clone()
                jj[ib] = C2
                # the rest of the chain moves rigidly with the flipped child
                below = chain[chain.index(b) + 1:]
                for q in below:
                    n = f"{side}_{q}"
                    if n in model.joint_names:
                        iq = model.joint_names.index(n)
                        jj[iq] = j[iq] + (C2 - C)
                out.append(jj)
    return torch.stack(out) if out else j.new_zeros(0, *j.shape)


def kinematic_jumps(model, camera, x: torch.Tensor, free: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth-flipped variants of hypotheses x (n, D): every limb bone of every hypothesis whose
    reflection moves its child by 2 cm or more, fitted by 3D IK over the ``free`` columns from the
    hypothesis. Returns candidates (F, D) and the row of x each came from (F,)."""
    from ..ik import fit_joints_3d
    targets, starts, parent = [], [], []
    for i in range(x.shape[0]):
        f = depth_flips(model, camera, x[i:i + 1], model.joint_names)
        if len(f):
            targets.append(f)
            starts.append(x[i:i + 1].expand(len(f), -1))
            parent.append(torch.full((len(f),), i, dtype=torch.long, device=x.device))
    if not targets:
        return x.new_zeros(0, x.shape[1]), torch.zeros(0, dtype=torch.long, device=x.device)
    r = fit_joints_3d(model, torch.cat(targets), x0=torch.cat(starts), free=free, mirror=False)
    return r.x, torch.cat(parent)
