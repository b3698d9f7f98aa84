"""Visibility of model nodes per hypothesis (eq. 5): back-facing, occluding contour, occluded.

* **back-facing**: the outward normal points away from the camera, ``n · (p − c) ≥ 0``;
* **occluding contour**: a front-facing node with a back-facing neighbour on its part's grid
  over Ω (the rim where the surface turns away from the viewing ray);
* **buried**: a node inside the volume of a kinematically adjacent part (an end cap sunk in the
  next limb at a joint) is not on the body's outer surface and costs nothing;
* **occluded**: a front-facing node hidden by *another* part: a z-buffer of the whole pool's
  front-facing triangles (``torchtrack.raster.zbuffer``, at ``scale`` of the image resolution)
  holds a different part nearer than the node by more than ``tol`` at the node's pixel. The
  occluders are drawn from ``BodyModel.occluder_faces``, a surface over every other ring and
  column of the node grid.

Everything is batched over the pool: masks are (B, N).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..raster import decode_keys, zbuffer_keys


@dataclass
class Visibility:
    """Node masks, each (B, N) bool.

    Attributes:
        buried: nodes inside a kinematically adjacent part (not on the body's outer surface);
            they belong to no other mask.
        back: back-facing nodes.
        contour: occluding-contour nodes that are neither occluded nor outside the image.
        interior: visible front-facing nodes that are not on the contour.
        occluded: front-facing nodes hidden by another part.
        outside: front-facing nodes that project outside the image (or behind the camera).
    """

    buried: torch.Tensor
    back: torch.Tensor
    contour: torch.Tensor
    interior: torch.Tensor
    occluded: torch.Tensor
    outside: torch.Tensor
    zkeys: torch.Tensor | None = None
    scale: float = 0.25

    def depth_label_at(self, uv: torch.Tensor, batch: torch.Tensor):
        """Depth (+inf: no body) and part label (−1: no body) of the pool's z-buffer at pixels
        uv (K, 2) of hypotheses batch (K,)."""
        B, h, w = self.zkeys.shape
        low = (uv + 0.5) * self.scale - 0.5
        px = low[:, 0].round().clamp(0, w - 1).long()
        py = low[:, 1].round().clamp(0, h - 1).long()
        return decode_keys(self.zkeys.view(-1)[(batch * h + py) * w + px], uv.dtype)

    def label_at(self, uv: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        """Part label of the pool's z-buffer (−1: no body) at pixels uv (K, 2) of hypotheses batch (K,)."""
        return self.depth_label_at(uv, batch)[1]


def back_facing(nodes: torch.Tensor, normals: torch.Tensor, camera_center: torch.Tensor) -> torch.Tensor:
    """(B, N) bool: nodes (B, N, 3) whose normals (B, N, 3) face away from the camera centre (3,)."""
    return ((nodes - camera_center.to(nodes)) * normals).sum(-1) >= 0


def occluding_contour(front: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """(B, N) bool: front-facing nodes with a back-facing grid neighbour.

    Args:
        front: (B, N) front-facing mask. neighbours: (N, 4) grid neighbours of each node.
    """
    return front & (~front[:, neighbours]).any(-1)


def occlusion(uv: torch.Tensor, depth: torch.Tensor, front: torch.Tensor, node_part: torch.Tensor,
              faces: torch.Tensor, width: int, height: int, scale: float = 0.25, tol: float = 0.02,
              return_keys: bool = False):
    """(B, N) bool: front-facing nodes hidden by a different part (and the z-buffer keys, (B, h, w),
    with ``return_keys``).

    Args:
        uv: (B, N, 2) node pixels; depth: (B, N) camera depths; front: (B, N).
        node_part: (N,) part of each node; faces: (F, 3) triangles over (a subset of) the nodes,
            e.g. ``BodyModel.occluder_faces``.
        width, height: image size; scale: resolution of the z-buffer relative to the image.
        tol: depth margin (m) by which the other part must be nearer.
    """
    w, h = max(1, math.ceil(width * scale)), max(1, math.ceil(height * scale))
    low = (uv + 0.5) * scale - 0.5
    fmask = front[:, faces].any(-1)                                   # (B, F): faces touching the front
    key = zbuffer_keys(low, depth, faces, node_part[faces[:, 0]], w, h, fmask)
    px = low[..., 0].round().clamp(0, w - 1).int()
    py = low[..., 1].round().clamp(0, h - 1).int()
    b = torch.arange(uv.shape[0], device=uv.device, dtype=torch.int32).unsqueeze(1)
    z_at, l_at = decode_keys(key.view(-1)[((b * h + py) * w + px).long()], depth.dtype)
    occ = front & (l_at >= 0) & (l_at != node_part.unsqueeze(0)) & (z_at < depth - tol)
    return (occ, key) if return_keys else occ

@dataclass
class RimPoints:
    """Occluding-contour points between grid nodes, K of them over the pool.

    Where a grid edge (ω or η neighbours) joins a front-facing and a back-facing node, the rim
    crosses it at ``p = (1 − t) p_a + t p_b`` with t from linear interpolation of the signed
    ``n · (p − c)``: a point on the silhouette to first order, moving smoothly with the pose.

    Attributes:
        batch, node_a, node_b: (K,) hypothesis and the grid edge's nodes; t: (K,).
        points, normals: (K, 3) world; uv: (K, 2); depth: (K,); part: (K,).
    """

    batch: torch.Tensor
    node_a: torch.Tensor
    node_b: torch.Tensor
    t: torch.Tensor
    points: torch.Tensor
    normals: torch.Tensor
    uv: torch.Tensor
    depth: torch.Tensor
    part: torch.Tensor

    def select(self, keep: torch.Tensor) -> "RimPoints":
        return RimPoints(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))


def rim_points(nodes: torch.Tensor, normals: torch.Tensor, uv: torch.Tensor, depth: torch.Tensor, camera, model,
               visibility_: "Visibility", tol: float = 0.02) -> RimPoints:
    """Visible rim points of a pool (see ``RimPoints``): not buried, in the image, and not behind
    another part in the pool's z-buffer. nodes, normals: (B, N, 3); uv: (B, N, 2); depth: (B, N).
    The rim point's image position and depth interpolate its nodes' with the same t, so its
    Jacobian is exactly (1 − t) J_a + t J_b."""
    c = camera.center.to(nodes)
    s = ((nodes - c) * normals).sum(-1)                                   # (B, N), < 0: front
    N = nodes.shape[1]
    a = torch.arange(N, device=nodes.device).repeat(2)
    bnb = model.node_neighbours[:, [1, 3]].T.reshape(-1)                   # ω + 1 and η + 1 edges
    ok = a != bnb
    a, bnb = a[ok], bnb[ok]
    front = s < 0
    cross = front[:, a] != front[:, bnb]
    bi, ei = torch.nonzero(cross, as_tuple=True)
    ia, ib = a[ei], bnb[ei]
    sa, sb = s[bi, ia], s[bi, ib]
    t = (sa / (sa - sb)).clamp(0, 1)
    p = nodes[bi, ia] + t.unsqueeze(-1) * (nodes[bi, ib] - nodes[bi, ia])
    n = normals[bi, ia] + t.unsqueeze(-1) * (normals[bi, ib] - normals[bi, ia])
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    tt = t.unsqueeze(-1)
    uv = uv[bi, ia] + tt * (uv[bi, ib] - uv[bi, ia])
    depth = depth[bi, ia] + t * (depth[bi, ib] - depth[bi, ia])
    part = model.node_part[ia]
    buried = visibility_.buried[bi, ia] | visibility_.buried[bi, ib]
    lab_z = visibility_.depth_label_at(uv, bi)
    occ = (lab_z[1] >= 0) & (lab_z[1] != part) & (lab_z[0] < depth - tol)
    keep = ~buried & ~occ & camera.in_image(uv) & (depth > 1e-3)
    return RimPoints(bi, ia, ib, t, p, n, uv, depth, part).select(keep)


def node_visibility(nodes, normals, uv, depth, model, camera, scale: float = 0.25, tol: float = 0.02,
               buried: torch.Tensor | None = None) -> Visibility:
    """All masks of eq. 5 for a pool: nodes, normals (B, N, 3); uv (B, N, 2); depth (B, N).

    ``buried`` (B, N): nodes inside an adjacent part's volume (``BodyModel.inside_neighbours``);
    they are not on the outer surface and join no other mask.
    """
    buried = torch.zeros_like(depth, dtype=torch.bool) if buried is None else buried
    back = back_facing(nodes, normals, camera.center)
    front = ~back
    inside = camera.in_image(uv) & (depth > 1e-3)
    occ, keys = occlusion(uv, depth, front, model.node_part, model.occluder_faces, camera.width, camera.height,
                          scale, tol, return_keys=True)
    surf = ~buried
    visible = front & inside & ~occ & surf
    rim = occluding_contour(front, model.node_neighbours)
    return Visibility(buried, back & surf, rim & visible, visible & ~rim, occ & inside & surf, front & ~inside & surf,
                      keys, scale)
