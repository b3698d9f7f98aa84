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

from ..camera import in_rect
from ..fused import fused
from ..raster import _LABEL_BITS, _LABELS, DEPTH_QUANTUM, EMPTY_KEY, decode_keys, zbuffer_keys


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
        zkeys: (B, h, w) the pool's z-buffer keys at ``scale`` of the image resolution.
        facing: (B, N) n · (p − c), negative on front-facing nodes.
    """

    buried: torch.Tensor
    back: torch.Tensor
    contour: torch.Tensor
    interior: torch.Tensor
    occluded: torch.Tensor
    outside: torch.Tensor
    zkeys: torch.Tensor | None = None
    scale: float = 0.25
    facing: torch.Tensor | None = None

    def depth_label_at(self, uv: torch.Tensor, batch: torch.Tensor):
        """Depth (+inf: no body) and part label (−1: no body) of the pool's z-buffer at pixels
        uv (K, 2) of hypotheses batch (K,)."""
        return decode_keys(keys_at(self.zkeys, uv, batch, self.scale), uv.dtype)

    def label_at(self, uv: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        """Part label of the pool's z-buffer (−1: no body) at pixels uv (K, 2) of hypotheses batch (K,)."""
        k = keys_at(self.zkeys, uv, batch, self.scale)
        return torch.where(k != EMPTY_KEY, k & (_LABELS - 1), -1).long()


def facing_values(nodes: torch.Tensor, normals: torch.Tensor, camera_center: torch.Tensor) -> torch.Tensor:
    """(B, N) n · (p − c) of nodes (B, N, 3) with normals (B, N, 3) seen from the camera centre (3,):
    negative on front-facing nodes."""
    return ((nodes - camera_center.to(nodes)) * normals).sum(-1)


def back_facing(nodes: torch.Tensor, normals: torch.Tensor, camera_center: torch.Tensor) -> torch.Tensor:
    """(B, N) bool: nodes (B, N, 3) whose normals (B, N, 3) face away from the camera centre (3,)."""
    return facing_values(nodes, normals, camera_center) >= 0


def mask_columns(mask: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(Q, B) ``mask[:, idx]`` transposed, for a bool mask (B, N) and indices idx (Q,): gathered
    along dim 0 of the transposed mask, since on a CPU an index_select of a bool tensor along
    dim 1 (and the advanced index ``[:, idx]``) takes 1.5× (B = 7) to 5× (B = 1000) as long
    (session 25)."""
    return mask.t().contiguous().index_select(0, idx)


def occluding_contour(front: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """(B, N) bool: front-facing nodes with a back-facing grid neighbour.

    Args:
        front: (B, N) front-facing mask. neighbours: (N, 4) grid neighbours of each node.
    """
    N = front.shape[1]
    g = mask_columns(front, neighbours.t().reshape(-1))                 # (4N, B): the four neighbours
    return (front & ~(g[:N] & g[N:2 * N] & g[2 * N:3 * N] & g[3 * N:]).t()).contiguous()


def zbuffer_size(width: int, height: int, scale: float) -> tuple[int, int]:
    """(w, h) of the occlusion z-buffer at ``scale`` of a width × height image."""
    return max(1, math.ceil(width * scale)), max(1, math.ceil(height * scale))


def _zbuffer_pixel(uv: torch.Tensor, scale: float, h: int, w: int) -> torch.Tensor:
    """(...) long: row-major index of the z-buffer pixel (h × w, at ``scale``) nearest to image
    points uv (..., 2), clamped to the buffer."""
    low = (uv + 0.5) * scale - 0.5
    px = low[..., 0].round().clamp_(0, w - 1)
    py = low[..., 1].round().clamp_(0, h - 1)
    if h * w >= 2 ** 24 or uv.dtype not in (torch.float32, torch.float64):
        return py.long() * w + px.long()
    # the row-major index formed in place in floating point (exact: integers below 2^24) and
    # converted once: fewer large temporaries than long arithmetic (about 0.7 of the time)
    return py.mul_(w).add_(px).long()


def keys_at(zkeys: torch.Tensor, uv: torch.Tensor, batch: torch.Tensor, scale: float) -> torch.Tensor:
    """(K,) z-buffer keys of hypotheses ``batch`` (K,) at image points uv (K, 2); zkeys: (B, h, w)."""
    _, h, w = zkeys.shape
    return zkeys.reshape(-1).index_select(0, batch * (h * w) + _zbuffer_pixel(uv, scale, h, w))


def _behind_other(keys: torch.Tensor, part: torch.Tensor, depth: torch.Tensor, tol: float) -> torch.Tensor:
    """bool: points of ``part`` at ``depth`` behind a different part's surface (z-buffer ``keys``)
    by more than ``tol``. All arguments broadcast."""
    # decode_keys' depth and label, compared without forming them: an empty key's depth is +inf
    # and its label −1 there, so it is behind nothing
    hit = keys != EMPTY_KEY
    return hit & ((keys & (_LABELS - 1)) != part) & ((keys >> _LABEL_BITS).to(depth.dtype) * DEPTH_QUANTUM < depth - tol)


@fused
def _faces_touching(front: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(B, F) bool: faces (F, 3) with a vertex in the (B, N) mask ``front``."""
    F = faces.shape[0]
    f = mask_columns(front, faces.t().reshape(-1))                      # (3F, B), vertex-major
    return (f[:F] | f[F:2 * F] | f[2 * F:]).t().contiguous()


@fused
def _occluded(front, uv, keys, node_part, depth, scale: float, tol: float):
    """(B, N) bool: front-facing nodes behind a different part in the pool's z-buffer keys (B, h, w)."""
    _, h, w = keys.shape
    at = torch.gather(keys.reshape(keys.shape[0], -1), 1, _zbuffer_pixel(uv, scale, h, w))
    return front & _behind_other(at, node_part.unsqueeze(0), depth, tol)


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
    w, h = zbuffer_size(width, height, scale)
    low = (uv + 0.5) * scale - 0.5
    key = zbuffer_keys(low, depth, faces, node_part[faces[:, 0]], w, h, _faces_touching(front, faces))
    occ = _occluded(front, uv, key, node_part, depth, float(scale), float(tol))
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


@fused
def _rim_crossings(flat, a, bnb, s, uv, depth, buried, zkeys, node_part, scale: float, tol: float,
                   width: float, height: float):
    """The rim crossings ``flat`` (indices b · E + e of grid edges e = (a[e], bnb[e]) whose nodes
    face opposite ways): hypothesis, nodes, flattened node rows, t, image point, depth, part, and
    whether the point is visible (neither end buried, in the image, in front of the camera, not
    behind another part in the z-buffer ``zkeys`` (B, h, w) at ``scale``)."""
    B, N = s.shape
    E = a.shape[0]
    bi = torch.div(flat, E, rounding_mode="floor")
    ei = flat - bi * E
    ia, ib = a.index_select(0, ei), bnb.index_select(0, ei)
    fa, fb = bi * N + ia, bi * N + ib                                  # rows of the flattened pool
    s1 = s.reshape(-1)
    sa, sb = s1.index_select(0, fa), s1.index_select(0, fb)
    t = (sa / (sa - sb)).clamp(0, 1)
    uv2 = uv.reshape(-1, 2)
    ua = uv2.index_select(0, fa)
    uvr = torch.addcmul(ua, t.unsqueeze(-1), uv2.index_select(0, fb) - ua)
    d1 = depth.reshape(-1)
    da = d1.index_select(0, fa)
    dep = torch.addcmul(da, t, d1.index_select(0, fb) - da)
    part = node_part.index_select(0, ia)
    bur = buried.reshape(-1)
    hid = bur.index_select(0, fa) | bur.index_select(0, fb)
    hid = hid | _behind_other(keys_at(zkeys, uvr, bi, scale), part, dep, tol)
    return bi, ia, ib, fa, fb, t, uvr, dep, part, ~hid & in_rect(uvr, width, height) & (dep > 1e-3)


def rim_points(nodes: torch.Tensor, normals: torch.Tensor, uv: torch.Tensor, depth: torch.Tensor, camera, model,
               visibility_: "Visibility", tol: float = 0.02) -> RimPoints:
    """Visible rim points of a pool (see ``RimPoints``): not buried, in the image, and not behind
    another part in the pool's z-buffer. nodes, normals: (B, N, 3); uv: (B, N, 2); depth: (B, N).
    The rim point's image position and depth interpolate its nodes' with the same t, so its
    Jacobian is exactly (1 − t) J_a + t J_b."""
    s = visibility_.facing                                            # (B, N), < 0: front
    a, bnb = model.rim_edges
    front = s < 0
    E = a.shape[0]
    ends = mask_columns(front, torch.cat([a, bnb]))                      # (2E, B)
    cross = (ends[:E] != ends[E:]).t().contiguous()
    flat = torch.nonzero(cross.view(-1)).squeeze(1)                    # b · E + edge
    bi, ia, ib, fa, fb, t, uvr, dep, part, ok = _rim_crossings(
        flat, a, bnb, s, uv, depth, visibility_.buried, visibility_.zkeys, model.node_part, float(visibility_.scale),
        float(tol), float(camera.width), float(camera.height))
    keep = torch.nonzero(ok).squeeze(1)
    return RimPoints(*_rim_select(keep, bi, ia, ib, fa, fb, t, uvr, dep, part, nodes, normals))


@fused
def _rim_select(keep, bi, ia, ib, fa, fb, t, uvr, dep, part, nodes, normals):
    """The fields of ``RimPoints`` for the crossings ``keep``, with the rim's 3D point and unit
    normal interpolated between the grid edge's nodes."""
    fa, fb, tk = fa.index_select(0, keep), fb.index_select(0, keep), t.index_select(0, keep).unsqueeze(-1)
    n3, m3 = nodes.reshape(-1, 3), normals.reshape(-1, 3)
    pa, na = n3.index_select(0, fa), m3.index_select(0, fa)
    p = torch.addcmul(pa, tk, n3.index_select(0, fb) - pa)
    n = torch.addcmul(na, tk, m3.index_select(0, fb) - na)
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return (bi.index_select(0, keep), ia.index_select(0, keep), ib.index_select(0, keep), tk.squeeze(-1), p, n,
            uvr.index_select(0, keep), dep.index_select(0, keep), part.index_select(0, keep))


def node_visibility(nodes, normals, uv, depth, model, camera, scale: float = 0.25, tol: float = 0.02,
               buried: torch.Tensor | None = None) -> Visibility:
    """All masks of eq. 5 for a pool: nodes, normals (B, N, 3); uv (B, N, 2); depth (B, N).

    ``buried`` (B, N): nodes inside an adjacent part's volume (``BodyModel.inside_neighbours``);
    they are not on the outer surface and join no other mask.
    """
    buried = torch.zeros_like(depth, dtype=torch.bool) if buried is None else buried
    facing = facing_values(nodes, normals, camera.center)
    front = facing < 0
    occ, keys = occlusion(uv, depth, front, model.node_part, model.occluder_faces, camera.width, camera.height,
                          scale, tol, return_keys=True)
    masks = _node_masks(front, occ, uv, depth, buried, model.node_neighbours, float(camera.width),
                        float(camera.height))
    return Visibility(*masks, keys, scale, facing)


@fused
def _node_masks(front, occ, uv, depth, buried, neighbours, width: float, height: float):
    """The masks of ``Visibility`` (buried, back, contour, interior, occluded, outside) from the
    front-facing and occluded masks (B, N) and the grid neighbours (N, 4)."""
    inside = in_rect(uv, width, height) & (depth > 1e-3)
    surf = ~buried
    visible = front & inside & ~occ & surf
    rim = occluding_contour(front, neighbours)
    return buried, ~front & surf, rim & visible, visible & ~rim, occ & inside & surf, front & ~inside & surf
