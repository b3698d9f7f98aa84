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
