"""A small batched z-buffer triangle rasteriser in torch (no Python loop over triangles or pixels).

Used by the renderer (``torchtrack.data.synth``) and available to visibility tests. Pixel
centres are at integer coordinates, as in ``torchtrack.camera``. Depth and attributes are
interpolated perspective-correctly (linear in 1/z).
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
    tri = uv[faces]                                            # (F, 3, 2)
    tz = depth[faces]                                          # (F, 3)
    keep = (tz > near).all(1) & torch.isfinite(tri).all(2).all(1)
    lo = tri.amin(1).ceil()
    hi = tri.amax(1).floor()
    x0 = lo[:, 0].clamp(0, width - 1).long()
    y0 = lo[:, 1].clamp(0, height - 1).long()
    x1 = hi[:, 0].clamp(-1, width - 1).long()
    y1 = hi[:, 1].clamp(-1, height - 1).long()
    w = (x1 - x0 + 1).clamp_min(0)
    h = (y1 - y0 + 1).clamp_min(0)
    keep &= (hi[:, 0] >= 0) & (lo[:, 0] <= width - 1) & (hi[:, 1] >= 0) & (lo[:, 1] <= height - 1)
    count = torch.where(keep, w * h, torch.zeros_like(w))
    zbuf = torch.full((height * width,), float("inf"), dtype=dt, device=dev)
    fbuf = torch.full((height * width,), -1, dtype=torch.long, device=dev)
    bbuf = torch.zeros(height * width, 3, dtype=dt, device=dev)
    ids = torch.nonzero(count > 0).squeeze(1)
    if ids.numel() == 0:
        return Raster(fbuf.view(height, width), zbuf.view(height, width), bbuf.view(height, width, 3))
    csum = torch.cumsum(count[ids], 0)
    group = torch.div(csum - 1, max_fragments, rounding_mode="floor")   # nondecreasing chunk ids
    edges = torch.searchsorted(group, torch.arange(int(group[-1]) + 2, device=dev)).tolist()
    for s, e in zip(edges[:-1], edges[1:]):
        if e > s:
            _raster_chunk(ids[s:e], tri, tz, x0, y0, w, count, width, zbuf, fbuf, bbuf)
    return Raster(fbuf.view(height, width), zbuf.view(height, width), bbuf.view(height, width, 3))


def _raster_chunk(ids, tri, tz, x0, y0, w, count, width, zbuf, fbuf, bbuf):
    n = count[ids]
    fid = torch.repeat_interleave(ids, n)                      # (M,) triangle of each fragment
    off = torch.cumsum(n, 0) - n
    k = torch.arange(int(n.sum()), device=ids.device) - torch.repeat_interleave(off, n)
    ww = w[fid]
    px = x0[fid] + k % ww
    py = y0[fid] + k // ww
    t = tri[fid]                                               # (M, 3, 2)
    p = torch.stack([px, py], -1).to(t.dtype)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]

    def edge(p0, p1, q):
        return (p1[:, 0] - p0[:, 0]) * (q[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (q[:, 0] - p0[:, 0])

    area = edge(a, b, c)
    l0, l1, l2 = edge(b, c, p), edge(c, a, p), edge(a, b, p)
    s = torch.sign(area)
    inside = (area.abs() > 1e-12) & (l0 * s >= 0) & (l1 * s >= 0) & (l2 * s >= 0)
    lam = torch.stack([l0, l1, l2], -1) / torch.where(area == 0, torch.ones_like(area), area).unsqueeze(-1)
    z = tz[fid]
    iz = lam / z
    zi = 1.0 / iz.sum(-1)
    bary = iz * zi.unsqueeze(-1)
    lam, zi, bary, fid = None, zi[inside], bary[inside], fid[inside]
    pix = (py * width + px)[inside]
    cand = torch.full_like(zbuf, float("inf")).scatter_reduce_(0, pix, zi, "amin")
    better = cand < zbuf
    win = (zi <= cand[pix]) & better[pix]
    order = torch.arange(win.numel(), device=win.device)
    best = torch.full_like(fbuf, -1).scatter_reduce_(0, pix[win], order[win], "amax")
    upd = best >= 0
    zbuf[upd] = cand[upd]
    sel = best[upd]
    fbuf[upd] = fid[sel]
    bbuf[upd] = bary[sel]
