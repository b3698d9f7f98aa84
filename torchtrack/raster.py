"""A small batched z-buffer triangle rasteriser in torch (no Python loop over triangles or pixels).

``rasterize`` draws one mesh with barycentrics (the renderer); ``zbuffer`` draws a pool of
meshes at once and keeps, per pixel, the nearest depth and the label (part) of the surface there
(visibility, eq. 5). Pixel centres are at integer coordinates, as in ``torchtrack.camera``.
Depth and attributes are interpolated perspective-correctly (linear in 1/z).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Raster:
    """Per-pixel result of ``rasterize``.

    Attributes:
        face: (H, W) long, index of the visible triangle, −1 where nothing is drawn.
        depth: (H, W) camera depth of the visible surface, +inf where nothing is drawn.
        bary: (H, W, 3) perspective-correct barycentric weights of ``face``'s vertices.
    """

    face: torch.Tensor
    depth: torch.Tensor
    bary: torch.Tensor

    @property
    def mask(self) -> torch.Tensor:
        return self.face >= 0

    def interpolate(self, faces: torch.Tensor, attr: torch.Tensor) -> torch.Tensor:
        """Interpolate per-vertex attributes attr: (V, C) → (H, W, C) (zero off the mesh)."""
        f = self.face.clamp_min(0)
        a = attr[faces[f]]                                   # (H, W, 3, C)
        out = (a * self.bary.unsqueeze(-1)).sum(-2)
        return out * self.mask.unsqueeze(-1)


def _bboxes(tri, tz, width, height, near):
    """Clipped integer pixel boxes of triangles tri: (T, 3, 2); returns x0, y0, w, count (T,)."""
    keep = (tz > near).all(1) & torch.isfinite(tri).all(2).all(1)
    lo = tri.amin(1).ceil()
    hi = tri.amax(1).floor()
    keep &= (hi[:, 0] >= 0) & (lo[:, 0] <= width - 1) & (hi[:, 1] >= 0) & (lo[:, 1] <= height - 1)
    lo = torch.where(keep.unsqueeze(-1), lo, torch.zeros_like(lo))
    hi = torch.where(keep.unsqueeze(-1), hi, torch.full_like(hi, -1))
    x0 = lo[:, 0].clamp(0, width - 1).int()
    y0 = lo[:, 1].clamp(0, height - 1).int()
    x1 = hi[:, 0].clamp(-1, width - 1).int()
    y1 = hi[:, 1].clamp(-1, height - 1).int()
    w = (x1 - x0 + 1).clamp_min(0)
    h = (y1 - y0 + 1).clamp_min(0)
    return x0, y0, w, w * h


def _chunks(count, max_fragments):
    """Index ranges of triangles with fragments, each range about max_fragments candidates."""
    ids = torch.nonzero(count > 0).squeeze(1)
    if ids.numel() == 0:
        return ids, []
    csum = torch.cumsum(count[ids], 0)
    group = torch.div(csum - 1, max_fragments, rounding_mode="floor")   # nondecreasing chunk ids
    edges = torch.searchsorted(group, torch.arange(int(group[-1]) + 2, device=count.device)).tolist()
    return ids, [(s, e) for s, e in zip(edges[:-1], edges[1:]) if e > s]


def _plane_coefficients(tri: torch.Tensor, tz: torch.Tensor) -> torch.Tensor:
    """Screen-space affine coefficients per triangle, (T, 9): λ0, λ1 (barycentrics of
    vertices 0 and 1) and 1/z, each ``a·x + b·y + c`` at pixel (x, y). Degenerate triangles get
    coefficients that put every pixel outside."""
    ax, ay, bx, by, cx, cy = (tri[:, i, j] for i in range(3) for j in range(2))
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    ok = area.abs() > 1e-12
    inv = torch.where(ok, 1.0 / torch.where(ok, area, torch.ones_like(area)), torch.zeros_like(area))
    l0 = torch.stack([-(cy - by), cx - bx, (cy - by) * bx - (cx - bx) * by], -1) * inv.unsqueeze(-1)
    l1 = torch.stack([-(ay - cy), ax - cx, (ay - cy) * cx - (ax - cx) * cy], -1) * inv.unsqueeze(-1)
    l2 = torch.stack([-(by - ay), bx - ax, (by - ay) * ax - (bx - ax) * ay], -1) * inv.unsqueeze(-1)
    iz = l0 / tz[:, :1] + l1 / tz[:, 1:2] + l2 / tz[:, 2:]
    l0 = torch.where(ok.unsqueeze(-1), l0, torch.tensor([0.0, 0.0, -1.0], dtype=tri.dtype, device=tri.device))
    return torch.cat([l0, l1, iz], 1)


def _fragments(ids, coef, x0, y0, w, count):
    """Pixels covered by triangles ``ids``: (fid, px, py, λ0, λ1, 1/z) for the covered ones."""
    n = count[ids]
    fid = torch.repeat_interleave(ids, n)
    off = torch.cumsum(n, 0) - n
    k = (torch.arange(int(n.sum()), device=ids.device) - torch.repeat_interleave(off, n)).int()
    ww = w[fid]
    dy = torch.div(k, ww, rounding_mode="floor")
    px = x0[fid] + (k - dy * ww)
    py = y0[fid] + dy
    c = coef[fid]                                              # (M, 9)
    qx, qy = px.to(c.dtype), py.to(c.dtype)
    l0 = c[:, 0] * qx + c[:, 1] * qy + c[:, 2]
    l1 = c[:, 3] * qx + c[:, 4] * qy + c[:, 5]
    iz = c[:, 6] * qx + c[:, 7] * qy + c[:, 8]
    keep = torch.nonzero((l0 >= 0) & (l1 >= 0) & (l0 + l1 <= 1)).squeeze(1)
    return tuple(a.index_select(0, keep) for a in (fid, px, py, l0, l1, iz))


def rasterize(uv: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, width: int, height: int,
              near: float = 1e-3, max_fragments: int = 8_000_000) -> Raster:
    """Z-buffer rasterisation of one triangle mesh.

    Args:
        uv: (V, 2) projected vertices (pixels). depth: (V,) camera depths.
        faces: (F, 3) long vertex indices; cull back faces beforehand if wanted.
        width, height: image size. near: triangles with a vertex nearer than this are dropped.
        max_fragments: triangles are processed in chunks of about this many candidate pixels.

    Returns:
        ``Raster`` with the visible face, depth and barycentrics per pixel.
    """
    dev, dt = uv.device, uv.dtype
    tri, tz = uv[faces], depth[faces]
    x0, y0, w, count = _bboxes(tri, tz, width, height, near)
    coef = _plane_coefficients(tri, tz)
    zbuf = torch.full((height * width,), float("inf"), dtype=dt, device=dev)
    fbuf = torch.full((height * width,), -1, dtype=torch.long, device=dev)
    bbuf = torch.zeros(height * width, 3, dtype=dt, device=dev)
    ids, chunks = _chunks(count, max_fragments)
    for s, e in chunks:
        fid, px, py, l0, l1, iz = _fragments(ids[s:e], coef, x0, y0, w, count)
        zi = 1.0 / iz
        lam = torch.stack([l0, l1, 1 - l0 - l1], -1)
        bary = lam / tz[fid] * zi.unsqueeze(-1)                # perspective-correct
        pix = (py * width + px).long()
        cand = torch.full_like(zbuf, float("inf")).scatter_reduce_(0, pix, zi, "amin")
        better = cand < zbuf
        win = (zi <= cand[pix]) & better[pix]
        order = torch.arange(win.numel(), device=dev)
        best = torch.full_like(fbuf, -1).scatter_reduce_(0, pix[win], order[win], "amax")
        upd = best >= 0
        zbuf[upd] = cand[upd]
        sel = best[upd]
        fbuf[upd] = fid[sel]
        bbuf[upd] = bary[sel]
    return Raster(fbuf.view(height, width), zbuf.view(height, width), bbuf.view(height, width, 3))


DEPTH_QUANTUM = 1e-4   # metres: depth resolution of ``zbuffer``'s keys
_LABELS = 64


EMPTY_KEY = torch.iinfo(torch.int32).max


def zbuffer_keys(uv: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, face_label: torch.Tensor,
                 width: int, height: int, face_mask: torch.Tensor | None = None, near: float = 1e-3,
                 max_fragments: int = 8_000_000) -> torch.Tensor:
    """Per-pixel key ``round(depth / DEPTH_QUANTUM) · 64 + label`` of the nearest surface, for a
    pool of meshes sharing faces; ``EMPTY_KEY`` where nothing is drawn. (B, H, W) int32 (depths
    up to 3.3 km).

    Args:
        uv: (B, V, 2) projected vertices (pixels). depth: (B, V).
        faces: (F, 3) vertex indices shared by all meshes. face_label: (F,) labels in [0, 64).
        face_mask: (B, F) bool, faces to draw (e.g. front-facing), default all.
    """
    B, V = depth.shape
    F_ = faces.shape[0]
    dev = uv.device
    if face_mask is None:
        face_mask = torch.ones(B, F_, dtype=torch.bool, device=dev)
    tb, tf = torch.nonzero(face_mask, as_tuple=True)                      # only the faces drawn
    vi = faces.to(dev)[tf]                                                # (T, 3)
    tri = uv[tb.unsqueeze(1), vi]                                         # (T, 3, 2)
    tz = depth[tb.unsqueeze(1), vi]
    lab = face_label.to(dev)[tf]
    x0, y0, w, count = _bboxes(tri, tz, width, height, near)
    coef = _plane_coefficients(tri, tz)
    key = torch.full((B * height * width,), EMPTY_KEY, dtype=torch.int32, device=dev)
    tb = tb.int()
    lab = lab.int()
    zmax = (EMPTY_KEY // _LABELS - 1)
    ids, chunks = _chunks(count, max_fragments)
    for s, e in chunks:
        fid, px, py, _, _, iz = _fragments(ids[s:e], coef, x0, y0, w, count)
        pix = (tb[fid] * height + py) * width + px
        zq = (1.0 / (iz * DEPTH_QUANTUM)).round_().clamp_(0, zmax).int()
        key.scatter_reduce_(0, pix.long(), zq * _LABELS + lab[fid], "amin")
    return key.view(B, height, width)


def decode_keys(key: torch.Tensor, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Keys of ``zbuffer_keys`` → depth (+inf where empty) and label (−1 where empty)."""
    hit = key != EMPTY_KEY
    z = torch.div(key, _LABELS, rounding_mode="floor").to(dtype) * DEPTH_QUANTUM
    return torch.where(hit, z, torch.full_like(z, float("inf"))), torch.where(hit, key % _LABELS, -1).long()


def zbuffer(uv: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, face_label: torch.Tensor,
            width: int, height: int, face_mask: torch.Tensor | None = None, near: float = 1e-3,
            max_fragments: int = 8_000_000) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest depth (B, H, W) (+inf where empty, quantised to ``DEPTH_QUANTUM``) and its surface
    label (B, H, W) long (−1 where empty), for a pool of meshes; arguments as ``zbuffer_keys``."""
    key = zbuffer_keys(uv, depth, faces, face_label, width, height, face_mask, near, max_fragments)
    return decode_keys(key, uv.dtype)
