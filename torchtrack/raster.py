"""A small batched z-buffer triangle rasteriser in torch (no Python loop over triangles or pixels).

``rasterize`` draws one mesh with barycentrics (the renderer); ``zbuffer`` draws a pool of
meshes at once and keeps, per pixel, the nearest depth and the label (part) of the surface there
(visibility, eq. 5). Pixel centres are at integer coordinates, as in ``torchtrack.camera``.
Depth and attributes are interpolated perspective-correctly (linear in 1/z).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .fused import enabled as fused_enabled
from .fused import fused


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


def _bboxes(P: torch.Tensor, width: int, height: int, near: float):
    """Clipped integer pixel boxes of triangles P: (3, 3, T) (coordinate u, v, z × vertex ×
    triangle; every row contiguous, so that each operation runs over T contiguous values);
    returns x0, y0, w, h, count (T,) int (h = 0 where w = 0)."""
    (u0, u1, u2), (v0, v1, v2), (z0, z1, z2) = (c.unbind(0) for c in P.unbind(0))
    keep = (torch.minimum(torch.minimum(z0, z1), z2) > near) & torch.isfinite(u0 + u1 + u2 + v0 + v1 + v2)
    lox = torch.minimum(torch.minimum(u0, u1), u2).ceil()
    loy = torch.minimum(torch.minimum(v0, v1), v2).ceil()
    hix = torch.maximum(torch.maximum(u0, u1), u2).floor()
    hiy = torch.maximum(torch.maximum(v0, v1), v2).floor()
    keep &= (hix >= 0) & (lox <= width - 1) & (hiy >= 0) & (loy <= height - 1)
    x0 = torch.where(keep, lox, 0).clamp(0, width - 1).int()
    y0 = torch.where(keep, loy, 0).clamp(0, height - 1).int()
    x1 = torch.where(keep, hix, -1).clamp(-1, width - 1).int()
    y1 = torch.where(keep, hiy, -1).clamp(-1, height - 1).int()
    w = (x1 - x0 + 1).clamp_min(0)
    h = torch.where(w > 0, (y1 - y0 + 1).clamp_min(0), 0)
    return x0, y0, w, h, w * h


def _chunks(count, max_fragments):
    """Index ranges of triangles with fragments, each range about max_fragments candidates."""
    ids = torch.nonzero(count > 0).squeeze(1)
    if ids.numel() == 0:
        return ids, []
    csum = torch.cumsum(count[ids], 0)
    group = torch.div(csum - 1, max_fragments, rounding_mode="floor")   # nondecreasing chunk ids
    edges = torch.searchsorted(group, torch.arange(int(group[-1]) + 2, device=count.device)).tolist()
    return ids, [(s, e) for s, e in zip(edges[:-1], edges[1:]) if e > s]


def _plane_coefficients(P: torch.Tensor) -> torch.Tensor:
    """Screen-space affine coefficients per triangle, (9, T): λ0, λ1 (barycentrics of vertices 0
    and 1) and 1/z, each ``a·x + b·y + c`` at pixel (x, y), for triangles P: (3, 3, T) (see
    ``_bboxes``). Degenerate triangles get coefficients that put every pixel outside.

    λ_i is the edge function of the edge opposite vertex i, from v_{i+1} to v_{i+2}, over the
    doubled signed area."""
    u, v, z = P.unbind(0)                                                   # (3, T) each: vertex × triangle
    e1u, e1v, e2u, e2v = u[1] - u[0], v[1] - v[0], u[2] - u[0], v[2] - v[0]
    area = e1u * e2v - e1v * e2u                                            # doubled signed area
    ok = area.abs() > 1e-12
    inv = torch.where(ok, torch.reciprocal(torch.where(ok, area, 1.0)), 0.0)
    rows, iz = [], None
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3                                     # the edge v_a → v_b
        du, dv = u[b] - u[a], v[b] - v[a]
        L = ((-dv) * inv, du * inv, (dv * u[a] - du * v[a]) * inv)          # λ_i's a, b, c
        if i == 0:
            rows += [torch.where(ok, L[0], 0.0), torch.where(ok, L[1], 0.0), torch.where(ok, L[2], -1.0)]
        elif i == 1:
            rows += list(L)
        t = [c / z[i] for c in L]
        iz = t if iz is None else [p + q for p, q in zip(iz, t)]
    return torch.stack(rows + iz)


def _fragments(ids, coef, x0, y0, w, count):
    """Pixels covered by triangles ``ids``: (fid, px, py, λ0, λ1, 1/z) for the covered ones."""
    n = count.index_select(0, ids)
    fid = torch.repeat_interleave(ids, n)
    off = torch.cumsum(n, 0) - n
    k = (torch.arange(int(n.sum()), device=ids.device) - torch.repeat_interleave(off, n)).int()
    ww = w.index_select(0, fid)
    dy = torch.div(k, ww, rounding_mode="floor")
    px = x0.index_select(0, fid) + (k - dy * ww)
    py = y0.index_select(0, fid) + dy
    c = coef.index_select(1, fid)                             # (9, M)
    qx, qy = px.to(c.dtype), py.to(c.dtype)
    l0 = c[0] * qx + c[1] * qy + c[2]
    l1 = c[3] * qx + c[4] * qy + c[5]
    iz = c[6] * qx + c[7] * qy + c[8]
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
    tz = depth[faces]
    x0, y0, w, _, count, coef = _triangle_setup(_vertex_rows(uv, depth, faces.t().reshape(-1)), width, height, near)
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
_LABEL_BITS = 6    # _LABELS = 2 ** _LABEL_BITS


EMPTY_KEY = torch.iinfo(torch.int32).max


_TILE_CACHE: dict = {}


def _tile_offsets(s: int, width: int, device, dtype) -> tuple[torch.Tensor, ...]:
    """dx, dy (s²,) long of an s × s tile, the same as ``dtype``, and their pixel-index offsets
    dy · width + dx (cached)."""
    k = (s, width, str(device), dtype)
    if k not in _TILE_CACHE:
        d = torch.arange(s, device=device)
        dy, dx = torch.meshgrid(d, d, indexing="ij")
        dx, dy = dx.reshape(-1), dy.reshape(-1)
        _TILE_CACHE[k] = (dx, dy, dx.to(dtype), dy.to(dtype), dy * width + dx)
    return _TILE_CACHE[k]


def _vertex_rows(uv: torch.Tensor, depth: torch.Tensor, vi: torch.Tensor) -> torch.Tensor:
    """(3, 3, T): u, v and depth of the vertices vi (3T,) (vertex 0 of every triangle, then
    vertex 1, then 2) of the points uv (..., 2), depth (...) flattened."""
    P = torch.stack([uv[..., 0].reshape(-1), uv[..., 1].reshape(-1), depth.reshape(-1)])      # (3, V)
    return P.index_select(1, vi).view(3, 3, -1)


@fused
def _triangle_setup(P: torch.Tensor, width: int, height: int, near: float):
    """Pixel boxes and plane coefficients of triangles P: (3, 3, T) (see ``_bboxes``): x0, y0, w,
    h, count (T,) int and coef (9, T) (see ``_plane_coefficients``)."""
    return (*_bboxes(P, width, height, near), _plane_coefficients(P))


def _depth_key(iz: torch.Tensor, lab: torch.Tensor) -> torch.Tensor:
    """z-buffer keys from inverse depths iz and int32 labels (same shapes)."""
    zq = torch.reciprocal(iz * DEPTH_QUANTUM).round().clamp(0, EMPTY_KEY // _LABELS - 1).int()
    return zq * _LABELS + lab


@fused
def _tile_keys(coef, x0, y0, w, h, lab, base, sel, dx, dy, fx, fy, off):
    """Keys and flat pixel indices (s², S) of the triangles ``sel`` (S,) over an s × s tile at
    their boxes' first pixels; pixels outside a triangle get ``EMPTY_KEY`` at pixel 0. The
    triangles run along the last, contiguous dimension. coef: (9, T); dx, dy, fx, fy, off: (s²,)."""
    c = coef.index_select(1, sel)                                                       # (9, S)
    qx, qy = x0.index_select(0, sel).to(c.dtype), y0.index_select(0, sel).to(c.dtype)
    fx, fy = fx.unsqueeze(1), fy.unsqueeze(1)
    # the three planes at the box's first pixel, then stepped across the tile
    p0 = c[0::3] * qx + c[1::3] * qy + c[2::3]                                           # (3, S)
    l0 = p0[:1] + c[:1] * fx + c[1:2] * fy
    l1 = p0[1:2] + c[3:4] * fx + c[4:5] * fy
    iz = p0[2:] + c[6:7] * fx + c[7:8] * fy                                              # (s², S)
    inside = (l0 >= 0) & (l1 >= 0) & (l0 + l1 <= 1)
    inside = inside & (dx.unsqueeze(1) < w.index_select(0, sel)) & (dy.unsqueeze(1) < h.index_select(0, sel))
    k = torch.where(inside, _depth_key(iz, lab.index_select(0, sel)), EMPTY_KEY)
    pix = torch.where(inside, base.index_select(0, sel) + off.unsqueeze(1), 0)
    return k, pix


TILES = (2, 3, 4, 5, 6, 8)   # triangles whose pixel box fits an s × s tile (the smallest that does) are
                             # drawn by broadcasting over it: one size per side, few pixels tested in vain
TILE_MIN_TRIANGLES = 40_000


def zbuffer_keys(uv: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, face_label: torch.Tensor,
                 width: int, height: int, face_mask: torch.Tensor | None = None, near: float = 1e-3,
                 max_fragments: int = 8_000_000) -> torch.Tensor:
    """Per-pixel key ``round(depth / DEPTH_QUANTUM) · 64 + label`` of the nearest surface, for a
    pool of meshes sharing faces; ``EMPTY_KEY`` where nothing is drawn. (B, H, W) int32 (depths
    up to 3.3 km).

    In a large pool, triangles whose pixel box fits an s × s tile, s in ``TILES`` (nearly all at
    the quarter resolution visibility uses) are drawn by testing the tile's pixels in one
    broadcast, with no per-fragment bookkeeping; the others, and all of a small pool's, by
    enumerating their boxes, as ``rasterize`` does.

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
    flat = torch.nonzero(face_mask.view(-1)).squeeze(1)                  # b · F + f, only the faces drawn
    tb = torch.div(flat, F_, rounding_mode="floor")
    tf = flat - tb * F_
    vi = (faces.to(dev).t().index_select(1, tf) + tb * V).view(-1)     # (3T,) rows of the pool's vertices, vertex-major
    x0, y0, w, h, count, coef = _triangle_setup(_vertex_rows(uv, depth, vi), width, height, near)
    key = torch.full((B * height * width,), EMPTY_KEY, dtype=torch.int32, device=dev)
    # the triangle's key without depth, and its box's first pixel in the flat key buffer
    lab = face_label.to(dev).index_select(0, tf).int()
    base = (tb * height + y0) * width + x0
    side = torch.maximum(w, h)
    done = count == 0
    # tiles pay off on many triangles (eagerly, from about 40 000: their fixed cost is a few
    # operations per tile size; compiled, always)
    tiles = TILES if (fused_enabled() or flat.numel() > TILE_MIN_TRIANGLES) else ()
    for s in tiles:
        sel = torch.nonzero(~done & (side <= s)).squeeze(1)
        done |= side <= s
        if sel.numel() == 0:
            continue
        dx, dy, fx, fy, off = _tile_offsets(s, width, dev, coef.dtype)
        k, pix = _tile_keys(coef, x0, y0, w, h, lab, base, sel, dx, dy, fx, fy, off)
        key.scatter_reduce_(0, pix.view(-1), k.view(-1), "amin")
    rest = ~done
    if bool(rest.any()):
        cnt = torch.where(rest, count, torch.zeros_like(count))
        ids, chunks = _chunks(cnt, max_fragments)
        for s0, e0 in chunks:
            fid, px, py, _, _, iz = _fragments(ids[s0:e0], coef, x0, y0, w, cnt)
            pix = (tb.index_select(0, fid) * height + py) * width + px
            key.scatter_reduce_(0, pix.long(), _depth_key(iz, lab.index_select(0, fid)), "amin")
    return key.view(B, height, width)


def decode_keys(key: torch.Tensor, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Keys of ``zbuffer_keys`` → depth (+inf where empty) and label (−1 where empty)."""
    hit = key != EMPTY_KEY
    z = (key >> _LABEL_BITS).to(dtype) * DEPTH_QUANTUM                 # keys are non-negative
    return torch.where(hit, z, float("inf")), torch.where(hit, key & (_LABELS - 1), -1).long()


def zbuffer(uv: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, face_label: torch.Tensor,
            width: int, height: int, face_mask: torch.Tensor | None = None, near: float = 1e-3,
            max_fragments: int = 8_000_000) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest depth (B, H, W) (+inf where empty, quantised to ``DEPTH_QUANTUM``) and its surface
    label (B, H, W) long (−1 where empty), for a pool of meshes; arguments as ``zbuffer_keys``."""
    key = zbuffer_keys(uv, depth, faces, face_label, width, height, face_mask, near, max_fragments)
    return decode_keys(key, uv.dtype)
