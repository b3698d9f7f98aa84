"""Multiple-assignment data association along contour normals (§3.2).

For every visible occluding-contour node of every hypothesis, a line search samples the image
along the projected contour normal within ±``window`` pixels and keeps **every** edge candidate:
each local maximum of the edge strength along the line (the Sobel gradient projected on the
line's direction, in units of the frame's edge scale) above ``threshold``, located to sub-sample
precision by a parabola through the peak. Each candidate is weighted by its strength and by the
motion-boundary map at its position, ``w = min(strength, 1) · (β + (1 − β) · mb)``, and by a
flat-top taper that takes it smoothly to zero at the window's ends (so candidates do not enter
or leave the cost abruptly as the hypothesis moves).

The nodes are flattened over the pool: K = number of (hypothesis, node) pairs on the contour.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..fused import fused
from ..image import FrameFeatures


@dataclass
class EdgeAssociation:
    """Edge candidates of K contour nodes, as a flat list of C candidates.

    Attributes:
        batch, node: (K,) long, hypothesis and node index of each contour node.
        uv: (K, 2) the node's image point at association time.
        direction: (K, 2) unit image direction of the contour normal (outwards).
        owner: (C,) long, the contour node (row of ``batch``) each candidate belongs to.
        offset: (C,) signed sub-pixel position of the candidate along the line (pixels).
        weight: (C,) candidate weight w · taper.
        strength: (K, S) the sampled edge strength along every line (for pictures and tests).
    """

    batch: torch.Tensor
    node: torch.Tensor
    uv: torch.Tensor
    direction: torch.Tensor
    owner: torch.Tensor
    offset: torch.Tensor
    weight: torch.Tensor
    strength: torch.Tensor

    @property
    def targets(self) -> torch.Tensor:
        """(C, 2) image positions of the candidates."""
        return self.uv[self.owner] + self.offset.unsqueeze(-1) * self.direction[self.owner]

    def per_node(self, values: torch.Tensor) -> torch.Tensor:
        """Sum (C,) candidate values per contour node → (K,)."""
        return values.new_zeros(self.batch.shape[0]).index_add_(0, self.owner, values)


def taper(offset: torch.Tensor, window: float, flat: float = 0.6) -> torch.Tensor:
    """1 for |offset| ≤ flat·window, a cosine fall to 0 at |offset| = window."""
    a = (offset.abs() / window - flat) / (1 - flat)
    return torch.where(a <= 0, torch.ones_like(a), 0.5 * (1 + torch.cos(math.pi * a.clamp(0, 1))))


def associate_edges(features: FrameFeatures, uv: torch.Tensor, direction: torch.Tensor, batch: torch.Tensor,
                    node: torch.Tensor, window: float = 10.0, samples: int = 21, threshold: float = 0.15,
                    mb_floor: float = 0.5, maps: torch.Tensor | None = None) -> EdgeAssociation:
    """Line search along contour normals.

    Args:
        features: the frame's descriptors.
        uv: (K, 2) contour node pixels; direction: (K, 2) unit image normals.
        batch, node: (K,) indices kept in the result.
        window: half-length of the search line (pixels); samples: points on the line.
        threshold: minimum edge strength of a candidate, in units of ``features.edge_scale``.
        mb_floor: β, the weight of an edge where the motion-boundary map is 0.
        maps: ``features.stack(["gx", "gy", "motion_boundary"])`` if already made.
    """
    t = torch.linspace(-window, window, samples, device=uv.device, dtype=uv.dtype)    # (S,)
    step = float(2 * window / (samples - 1))
    if maps is None:
        maps = features.stack(["gx", "gy", "motion_boundary"])
    maps = maps.to(uv.dtype)
    W, H = features.size
    to_grid = uv.new_tensor([2.0 / (W - 1), 2.0 / (H - 1)])
    strength, cand = _line_strength(uv, direction, t, maps, to_grid, float(features.edge_scale), float(threshold))
    flat = torch.nonzero(cand.view(-1)).squeeze(1)                                   # k · (S − 2) + s − 1
    k, offset, w = _candidates(strength, flat, uv, direction, t, maps, to_grid, step, float(window),
                               float(mb_floor))
    return EdgeAssociation(batch, node, uv, direction, k, offset, w, strength)


def _line_strength(uv, direction, t, maps, to_grid, edge_scale: float, threshold: float):
    """Edge strength along the lines uv + t · direction, (K, S), and its interior local maxima
    above ``threshold`` (K, S − 2). The lines are built directly in grid_sample's normalised
    coordinates; maps: (1, ≥2, H, W) with gx, gy first. (grid_sample runs eagerly: inductor's
    decomposition of it is slower than the native kernel.)"""
    g = _line_grid(uv, direction, t, to_grid)
    v = F.grid_sample(maps[:, :2], g, mode="bilinear", padding_mode="zeros", align_corners=True)[0]   # (2, K, S)
    return _line_peaks(v, direction, edge_scale, threshold)


@fused
def _line_grid(uv, direction, t, to_grid):
    """(1, K, S, 2) the points uv + t · direction in grid_sample's normalised coordinates."""
    g = torch.addcmul((uv * to_grid - 1).unsqueeze(1), t.view(1, -1, 1), (direction * to_grid).unsqueeze(1))
    return g.unsqueeze(0)


@fused
def _line_peaks(v, direction, edge_scale: float, threshold: float):
    """Strength |∇I · d| / edge_scale (K, S) from gradient samples v (2, K, S), and its interior
    local maxima above ``threshold`` (K, S − 2)."""
    strength = torch.addcmul(v[0] * direction[:, :1], v[1], direction[:, 1:]).abs() / edge_scale
    mid = strength[:, 1:-1]
    cand = (mid > strength[:, :-2]) & (mid >= strength[:, 2:]) & (mid > threshold)
    return strength, cand


@fused
def _candidates(strength, flat, uv, direction, t, maps, to_grid, step: float, window: float, mb_floor: float):
    """The candidates ``flat`` (C,) (indices k · (S − 2) + s − 1 of the local maxima): owner k,
    sub-sample offset along the line (a parabola through the peak) and weight
    w = min(strength, 1) · (β + (1 − β) mb) · taper, with mb the motion-boundary map (maps
    channel 2) at the peak's sample."""
    S = strength.shape[1]
    k = torch.div(flat, S - 2, rounding_mode="floor")
    s = flat - k * (S - 2) + 1
    st = strength.reshape(-1)
    row = k * S + s
    m0, m_l, m_r = st.index_select(0, row), st.index_select(0, row - 1), st.index_select(0, row + 1)
    den = m_l - 2 * m0 + m_r
    delta = torch.where(den < -1e-9, 0.5 * (m_l - m_r) / den.clamp(max=-1e-9), torch.zeros_like(den)).clamp(-0.5, 0.5)
    ts = t.index_select(0, s)
    offset = ts + delta * step
    peak = uv.index_select(0, k) + ts.unsqueeze(-1) * direction.index_select(0, k)
    g = (peak * to_grid - 1).view(1, -1, 1, 2)
    mb = F.grid_sample(maps[:, 2:3], g, mode="bilinear", padding_mode="zeros", align_corners=True)[0, 0, :, 0]
    w = m0.clamp(max=1.0) * (mb_floor + (1 - mb_floor) * mb) * taper(offset, window)
    return k, offset, w


@dataclass
class SilhouetteMatch:
    """The foreground's outline along K contour normals (beyond the paper; session 26).

    Attributes:
        offset: (K,) signed sub-pixel distance along the normal (outwards) from the contour point
            to the outermost place where the foreground probability falls through ½ on the line
            (0 where there is none).
        weight: (K,) 1 where the line crosses the outline well inside the window, a cosine taper
            to 0 at its ends, and 0 where it does not cross it, touches pixels where the map
            cannot tell the body from the scene, or the caller excluded the point.
    """

    offset: torch.Tensor
    weight: torch.Tensor


def match_silhouette(maps: torch.Tensor, uv: torch.Tensor, direction: torch.Tensor, size: tuple,
                     window: float = 24.0, samples: int = 25, keep: torch.Tensor | None = None) -> SilhouetteMatch:
    """Line search for the foreground's outline along contour normals.

    Along uv + t · direction, t in [−window, window] (``samples`` points), the foreground
    probability f is sampled; the outline is the crossing from f ≥ ½ to f < ½ after the last
    sample with f ≥ ½ (the body's outer boundary along the line: no foreground beyond it within
    the window), located by linear interpolation between the two samples, and kept only where
    the line is foreground from the contour point out to it (an outline beyond the contour; for
    one inside it, background from the outline out is implied): a gap of background between the
    contour and the crossing means the crossing is another part's far side. A line whose every
    sample is foreground, or background, has no crossing.

    Args:
        maps: (1, 2, H, W): the foreground probability and where it is known (1, or 0 where the
            background holds a body that stood still); a line touching an unknown pixel is left out.
        uv: (K, 2) contour pixels; direction: (K, 2) unit outward normals; size: (W, H).
        keep: (K,) bool, points to consider (default all).
    """
    W, H = size
    t = torch.linspace(-window, window, samples, device=uv.device, dtype=uv.dtype)
    to_grid = uv.new_tensor([2.0 / (W - 1), 2.0 / (H - 1)])
    g = _line_grid(uv, direction, t, to_grid)
    v = F.grid_sample(maps.to(uv.dtype), g, mode="bilinear", padding_mode="zeros", align_corners=True)[0]   # (2, K, S)
    return SilhouetteMatch(*_silhouette_crossing(v[0], v[1], t, float(window), keep))


@fused
def _silhouette_crossing(f, known, t, window: float, keep: torch.Tensor | None):
    """``SilhouetteMatch`` fields from the foreground f and its known map (K, S) along lines at
    offsets t (S,)."""
    K, S = f.shape
    fg = f >= 0.5
    idx = torch.arange(S, device=f.device)
    last = torch.where(fg, idx, torch.full_like(idx, -1)).amax(1)                   # (K,) last foreground sample
    # the crossing is also the nearest to the contour point: foreground all the way out to it (an
    # outline beyond the contour), or background all the way in to it (one inside): no gap of
    # background between the contour and another part's far side, no hole counted as the outline
    mid = (S - 1) // 2                                                              # t = 0
    lo, hi = torch.minimum(last.clamp_min(0), torch.full_like(last, mid)), last
    between = (idx.unsqueeze(0) >= lo.unsqueeze(1)) & (idx.unsqueeze(0) <= hi.unsqueeze(1))
    solid = (fg | ~between).all(1)
    ok = (last >= 0) & (last < S - 1) & solid & (known.amin(1) > 0.5)
    if keep is not None:
        ok = ok & keep
    j = last.clamp(0, S - 2)
    f0 = f.gather(1, j.unsqueeze(1)).squeeze(1)
    f1 = f.gather(1, (j + 1).unsqueeze(1)).squeeze(1)
    step = float(2 * window / (S - 1))
    frac = ((f0 - 0.5) / (f0 - f1).clamp_min(1e-6)).clamp(0, 1)
    offset = torch.where(ok, t.index_select(0, j) + frac * step, torch.zeros_like(f0))
    weight = torch.where(ok, taper(offset, window), torch.zeros_like(f0))
    return offset, weight


def nearest_rim(points: torch.Tensor, uv: torch.Tensor, direction: torch.Tensor, batch: torch.Tensor, B: int,
                radius: float, chunk: int = 1 << 24):
    """Match every point of the foreground's outline to each hypothesis's nearest rim point
    (beyond the paper; session 26): the image's side of a chamfer distance.

    Args:
        points: (Q, 2) outline pixels (``image.outline_points``), shared by the pool.
        uv, direction: (K, 2) rim points and their unit outward normals; batch: (K,) their
            hypotheses, nondecreasing (as ``rim_points`` makes them). B: the pool's size.
        radius: pairs farther apart are left out; the weight falls to 0 there (``taper``).
        chunk: the most distances held at once.

    Returns k (M,) the rim point, e (M,) the point's signed distance along that rim point's normal
    ``dᵀ(q − uv_k)`` and w (M,) the weight, for the M (hypothesis, outline point) pairs within
    ``radius``.
    """
    K, Q = uv.shape[0], points.shape[0]
    empty = (batch.new_zeros(0), uv.new_zeros(0), uv.new_zeros(0))
    if K == 0 or Q == 0:
        return empty
    counts = torch.bincount(batch, minlength=B)
    starts = torch.cumsum(counts, 0) - counts
    kmax = int(counts.max())
    pos = torch.arange(K, device=uv.device) - starts.index_select(0, batch)
    # padded per hypothesis; the padding far away (an image is much smaller than 1e6 px)
    pad = uv.new_full((B * kmax, 2), 1e6).index_copy_(0, batch * kmax + pos, uv).view(B, kmax, 2)
    rows = max(1, chunk // max(1, Q * kmax))
    dist, ki = [], []
    for b0 in range(0, B, rows):
        p = pad[b0:b0 + rows]
        v, i = torch.cdist(points.unsqueeze(0).expand(p.shape[0], Q, 2), p).min(-1)          # (b, Q)
        dist.append(v)
        ki.append(i)
    dist = torch.cat(dist)                                                                # (B, Q)
    bb, qq = torch.nonzero(dist < radius, as_tuple=True)
    if bb.numel() == 0:
        return empty
    flat = bb * Q + qq
    k = starts.index_select(0, bb) + torch.cat(ki).view(-1).index_select(0, flat)
    e = (direction.index_select(0, k) * (points.index_select(0, qq) - uv.index_select(0, k))).sum(-1)
    return k, e, taper(dist.view(-1).index_select(0, flat), radius)
