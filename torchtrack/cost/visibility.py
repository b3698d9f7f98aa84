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
              faces: torch.Tensor, width: int, height: int, scale: float = 0.25, tol: float = 0.02) -> torch.Tensor:
    """(B, N) bool: front-facing nodes hidden by a different part.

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
    return front & (l_at >= 0) & (l_at != node_part.unsqueeze(0)) & (z_at < depth - tol)

def visibility(nodes, normals, uv, depth, model, camera, scale: float = 0.25, tol: float = 0.02,
               buried: torch.Tensor | None = None) -> Visibility:
    """All masks of eq. 5 for a pool: nodes, normals (B, N, 3); uv (B, N, 2); depth (B, N).

    ``buried`` (B, N): nodes inside an adjacent part's volume (``BodyModel.inside_neighbours``);
    they are not on the outer surface and join no other mask.
    """
    buried = torch.zeros_like(depth, dtype=torch.bool) if buried is None else buried
    back = back_facing(nodes, normals, camera.center)
    front = ~back
    inside = camera.in_image(uv) & (depth > 1e-3)
    occ = occlusion(uv, depth, front, model.node_part, model.occluder_faces, camera.width, camera.height, scale, tol)
    surf = ~buried
    visible = front & inside & ~occ & surf
    rim = occluding_contour(front, model.node_neighbours)
    return Visibility(buried, back & surf, rim & visible, visible & ~rim, occ & inside & surf, front & ~inside & surf)
