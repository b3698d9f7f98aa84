"""Frame descriptors (§3.2): everything the cost reads from the pixels, computed once per frame.

* grey image smoothed with a Gaussian (kornia's ``gaussian_blur2d``), Sobel gradient (kornia's,
  computed separably: ``sobel``), its magnitude and orientation; on a CPU the same maps from
  OpenCV (``_smooth_gradient``, tested equal);
* dense optical flow between the previous and this frame, forward and backward (OpenCV DIS);
* an outlier map from forward-backward inconsistency;
* a motion-boundary map from flow discontinuities and the outlier map, smoothed (Fig. 2).

All maps are (H, W) tensors on ``FeatureConfig.device``; ``sample`` reads any of them at
sub-pixel image points, batched.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import kornia
import numpy as np
import torch
import torch.nn.functional as F

DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
               "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


@dataclass
class FeatureConfig:
    """Options of the frame descriptors.

    Attributes:
        sigma: Gaussian smoothing of the grey image before Sobel (pixels).
        flow_preset: DIS preset, ``ultrafast``, ``fast`` or ``medium``.
        flow_refinement: DIS variational refinement iterations (None: the preset's; 0 turns off
            the smoothing that rounds off a thin fast limb's motion).
        fb_threshold: forward-backward inconsistency (pixels) at which a flow vector is an
            outlier with weight 1 − e⁻¹ ≈ 0.63 (the outlier map is 1 − exp(−(err/threshold)²)).
        fb_relative: α of a threshold that grows with the motion, as in Sundaram, Brox & Keutzer's
            consistency check (ECCV 2010, |w + ŵ|² < α (|w|² + |ŵ|²) + β): the outlier map is
            1 − exp(−err² / (threshold² + α (|w|² + |ŵ|²))), w and ŵ the forward and backward
            flow vectors compared (0: a fixed threshold).
        mb_flow_scale: flow gradient (pixels of flow per pixel) at which the flow-discontinuity
            part of the motion-boundary map reaches 0.63.
        mb_sigma: Gaussian smoothing of the motion-boundary map (pixels).
        edge_quantile: the edge strength of this quantile of the frame's pixels is the edge
            scale; candidate strengths are measured in units of it.
        foreground_edges: with a background image (``compute_features(..., background=)``), the
            motion-boundary map is raised to the foreground map's boundary band (the boundary of
            foreground > ½, ``foreground_boundary``), so that an edge on
            the outline of whatever differs from the empty scene weighs as a motion boundary, moving
            or not. False (the default): the motion-boundary map alone.
        colour_edges: for a colour frame, the edge gradient (gx, gy) is the colour image's
            (Di Zenzo's structure tensor of the three smoothed channels: magnitude √(λ₊/3), so
            that a grey frame gives the grey gradient, along the principal eigenvector, signed
            as the dominant channel's gradient); an edge between two colours of equal brightness
            (dark trousers over a red saucer) has no grey gradient at all. False (the default):
            the grey image's Sobel gradient, the paper's. The flow always runs on the grey image.
        device, dtype: of the maps.
    """

    sigma: float = 1.5
    flow_preset: str = "ultrafast"
    flow_refinement: int | None = None
    fb_threshold: float = 1.0
    fb_relative: float = 0.0
    mb_flow_scale: float = 0.3
    mb_sigma: float = 3.0
    edge_quantile: float = 0.98
    colour_edges: bool = False
    foreground_edges: bool = False
    device: str | torch.device = "cpu"
    dtype: torch.dtype = torch.float32


def _kernel(sigma: float) -> int:
    """Odd Gaussian kernel size covering ±2.5σ."""
    return 2 * int(np.ceil(2.5 * sigma)) + 1


def sobel(img: torch.Tensor) -> torch.Tensor:
    """Normalised Sobel derivatives (gx, gy) of ``img`` (..., H, W) → (..., 2, H, W), replicate
    border: ``kornia.filters.spatial_gradient(img, mode="sobel", normalized=True)`` computed
    separably, a [−1, 0, 1] difference times a [1, 2, 1] smoothing over 8, which gives the same maps
    (to float rounding, tested) in a third of the time of kornia's 3×3 convolution on a CPU
    (1.2 against 3.8 ms at 640×480, session 17)."""
    p = F.pad(img.reshape(-1, 1, *img.shape[-2:]), (1, 1, 1, 1), mode="replicate")[:, 0]   # (N, H+2, W+2)
    dx = p[..., :, 2:] - p[..., :, :-2]                                   # (N, H+2, W)
    sx = p[..., :, 2:] + p[..., :, :-2] + 2 * p[..., :, 1:-1]
    gx = (dx[..., :-2, :] + dx[..., 2:, :] + 2 * dx[..., 1:-1, :]) * 0.125
    gy = (sx[..., 2:, :] - sx[..., :-2, :]) * 0.125
    return torch.stack([gx, gy], 1).reshape(*img.shape[:-2], 2, *img.shape[-2:])


def to_grey(image: np.ndarray) -> np.ndarray:
    """BGR or grey uint8 image → grey uint8 (H, W)."""
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


@dataclass
class FrameFeatures:
    """Descriptors of one frame (all (H, W) tensors unless said).

    Attributes:
        smooth: Gaussian-smoothed grey image in [0, 1].
        gx, gy: Sobel derivatives of ``smooth`` (per pixel, kornia-normalised).
        magnitude, orientation: gradient magnitude and angle (radians).
        edge_scale: () tensor, the ``edge_quantile`` of the magnitude.
        flow_fw: (H, W, 2) or None, flow from the previous frame to this one, at previous-frame
            pixels: prev(p) ≈ this(p + flow_fw(p)).
        flow_bw: (H, W, 2) or None, flow from this frame to the previous one, at this frame's pixels.
        outlier: forward-backward inconsistency in [0, 1] at this frame's pixels (zeros without flow).
        motion_boundary: smoothed motion-boundary map in [0, 1] (ones without flow: no motion
            information, so no edge is down-weighted).
        foreground, foreground_prev: (H, W) or None, the foreground probability in [0, 1] of
            this frame and of the previous one against a background image of the empty scene
            (``foreground_map``; None without a background, or without a previous frame).
        still: (H, W) bool or None, where the background holds a body that stood still
            (``with_still``): there the foreground maps cannot tell body from scene.
    """

    smooth: torch.Tensor
    gx: torch.Tensor
    gy: torch.Tensor
    magnitude: torch.Tensor
    edge_scale: torch.Tensor
    outlier: torch.Tensor
    motion_boundary: torch.Tensor
    flow_fw: torch.Tensor | None = None
    flow_bw: torch.Tensor | None = None
    config: FeatureConfig = field(default_factory=FeatureConfig)
    foreground: torch.Tensor | None = None
    foreground_prev: torch.Tensor | None = None
    still: torch.Tensor | None = None
    _stacks: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.smooth.shape[1], self.smooth.shape[0]

    @property
    def orientation(self) -> torch.Tensor:
        """(H, W) gradient angle (radians), computed when asked for (the cost does not use it)."""
        return torch.atan2(self.gy, self.gx)

    @property
    def has_flow(self) -> bool:
        return self.flow_fw is not None

    # the stacks the cost samples (edge maps; forward and backward flow): made once per frame
    # (``prepare``), read by every Objective
    EDGE_STACK, FLOW_FW, FLOW_BW = ("gx", "gy", "motion_boundary"), ("flow_fw",), ("flow_bw",)
    FOREGROUND_PREV = ("foreground_prev",)
    COST_STACKS = (EDGE_STACK, FLOW_FW, FLOW_BW, FOREGROUND_PREV)

    def stack(self, names) -> torch.Tensor:
        """(1, C, H, W) of the named maps (``flow_fw`` counts as two channels), kept: the maps
        do not change (treat the result as read-only)."""
        key = tuple(names)
        if key not in self._stacks:
            chans = []
            for n in key:
                m = getattr(self, n)
                chans.extend([m[..., 0], m[..., 1]] if m.ndim == 3 else [m])
            self._stacks[key] = torch.stack(chans).unsqueeze(0)
        return self._stacks[key]

    def prepare(self) -> "FrameFeatures":
        """Make the stacks the cost reads now (``track`` does it in its background thread)."""
        for names in self.COST_STACKS:
            if all(getattr(self, n) is not None for n in names):
                self.stack(names)
        return self

    def with_still(self, still: torch.Tensor | None) -> "FrameFeatures":
        """These features with ``still`` (H, W) bool kept and ``foreground_prev`` set to 1 there:
        pixels where the foreground map cannot tell the background from a body that stood still
        while the background was taken (``still_body``), so that the flow term keeps its nodes
        there (and the silhouette mismatch, ``Objective.silhouette_of``, leaves them out). The
        maps are shared, not copied; a copy is returned (None, or no foreground: self)."""
        if still is None or self.foreground is None:
            return self
        if self.foreground_prev is None:
            return replace(self, still=still.to(self.foreground.device))
        fgp = torch.where(still.to(self.foreground_prev.device), torch.ones_like(self.foreground_prev),
                          self.foreground_prev)
        stacks = {k: v for k, v in self._stacks.items() if k != self.FOREGROUND_PREV}
        out = replace(self, foreground_prev=fgp, still=still.to(self.foreground_prev.device), _stacks=stacks)
        if self.FOREGROUND_PREV in self._stacks:
            out.stack(self.FOREGROUND_PREV)
        return out

    def flow_consistency(self, uv_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Where previous-frame points uv_prev (..., 2) move, and how reliably.

        Returns:
            moved (..., 2) = uv_prev + flow_fw(uv_prev), and confidence (...) in [0, 1]:
            ``exp(−e² / s²)`` with e the forward-backward inconsistency
            |flow_fw(p) + flow_bw(p + flow_fw(p))| and s² = fb_threshold² + fb_relative
            (|flow_fw|² + |flow_bw|²), zero for points outside the image.
        """
        fw = self.sample(self.stack(self.FLOW_FW), uv_prev)
        moved = uv_prev + fw
        bw = self.sample(self.stack(self.FLOW_BW), moved)
        cfg = self.config
        e = (fw + bw).norm(dim=-1)
        if cfg.fb_relative > 0:                  # the threshold grows with the motion
            e = e / (cfg.fb_threshold ** 2 + cfg.fb_relative * ((fw * fw).sum(-1) + (bw * bw).sum(-1))).sqrt()
        else:
            e = e / cfg.fb_threshold
        W, H = self.size
        inside = (uv_prev[..., 0] >= 0) & (uv_prev[..., 0] <= W - 1) & (uv_prev[..., 1] >= 0) & (uv_prev[..., 1] <= H - 1)
        return moved, torch.exp(-e * e) * inside

    def sample(self, maps: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
        """Bilinear samples of maps (1, C, H, W) at pixels uv (..., 2) → (..., C); zero outside."""
        W, H = self.size
        shape = uv.shape[:-1]
        g = uv.reshape(1, -1, 1, 2).to(maps.dtype)
        g = torch.stack([g[..., 0] * (2.0 / (W - 1)) - 1.0, g[..., 1] * (2.0 / (H - 1)) - 1.0], -1)
        out = F.grid_sample(maps, g, mode="bilinear", padding_mode="zeros", align_corners=True)
        return out[0, :, :, 0].transpose(0, 1).reshape(*shape, maps.shape[1])


_CENTRAL = np.array([[-0.5, 0.0, 0.5]], dtype=np.float32)


def _sum2(a: np.ndarray) -> np.ndarray:
    """(H, W) sum of the two channels of a (H, W, 2) float32 array (a strided numpy add: cheaper
    here than cv2.transform, cv2.split or cv2.reduce)."""
    return a[..., 0] + a[..., 1]


def _flow_discontinuity(flow: np.ndarray, flow_scale: float) -> np.ndarray:
    """1 − exp(−(|∇flow| / flow_scale)²), (H, W), with |∇flow|² = |∇u|² + |∇v|² of a flow field
    (H, W, 2) float32 by central differences (borders replicated)."""
    dx = cv2.filter2D(flow, -1, _CENTRAL, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.filter2D(flow, -1, _CENTRAL.T, borderType=cv2.BORDER_REPLICATE)
    k = -1.0 / (flow_scale * flow_scale)
    e = _sum2(cv2.add(cv2.multiply(dx, dx, scale=k), cv2.multiply(dy, dy, scale=k)))   # −(|∇flow| / s)²
    return cv2.subtract(1.0, cv2.exp(e))


def _motion_boundary(flow: np.ndarray, outlier: np.ndarray, flow_scale: float, sigma: float) -> np.ndarray:
    """The motion-boundary map (H, W) in [0, 1] (§3.2): flow discontinuities
    1 − exp(−(|∇flow| / flow_scale)²) and flow outliers, the larger of the two, smoothed by a
    Gaussian of ``sigma`` at half resolution (the map is smooth by construction) and doubled
    (a boundary band a few pixels wide reaches 1 after smoothing)."""
    H, W = outlier.shape
    raw = cv2.max(_flow_discontinuity(flow, flow_scale), outlier)
    half = cv2.resize(raw, ((W + 1) // 2, (H + 1) // 2), interpolation=cv2.INTER_AREA)
    hs = sigma / 2
    km = _kernel(hs)
    half = cv2.GaussianBlur(half, (km, km), hs, borderType=cv2.BORDER_REFLECT_101)
    up = cv2.resize(half, (2 * half.shape[1], 2 * half.shape[0]), interpolation=cv2.INTER_LINEAR)[:H, :W]
    return cv2.min(cv2.multiply(up, 2.0), 1.0)


@lru_cache(maxsize=8)
def _dis(preset: str, refinement: int | None = None):
    dis = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
    if refinement is not None:
        dis.setVariationalRefinementIterations(int(refinement))
    return dis


@lru_cache(maxsize=4)
def _pixel_grid(H: int, W: int) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    return np.stack([gx, gy], -1)


def _inconsistency(a: np.ndarray, b: np.ndarray, threshold: float, relative: float = 0.0) -> np.ndarray:
    """Soft outlier map 1 − exp(−|d|² / s²) of flow a against flow b, d = a(p) + b(p + a(p)),
    s² = threshold² + relative (|a(p)|² + |b(p + a(p))|²) (OpenCV operations throughout: each
    numpy temporary costs more than the arithmetic here)."""
    m = cv2.add(_pixel_grid(*a.shape[:2]), a)
    bm = cv2.remap(b, m, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    d = cv2.add(a, bm)
    if relative > 0:
        s2 = cv2.add(_sum2(cv2.add(cv2.multiply(a, a, scale=relative), cv2.multiply(bm, bm, scale=relative))),
                     threshold * threshold)
        return cv2.subtract(1.0, cv2.exp(cv2.divide(_sum2(cv2.multiply(d, d, scale=-1.0)), s2)))
    e2 = _sum2(cv2.multiply(d, d, scale=-1.0 / (threshold * threshold)))         # −(|d| / thr)²
    return cv2.subtract(1.0, cv2.exp(e2))


def flow_maps(image: np.ndarray, prev: np.ndarray | None = None, config: FeatureConfig | None = None) -> dict:
    """The OpenCV half of ``compute_features`` (no torch): the grey image and, with ``prev``, the
    forward and backward DIS flow (H, W, 2), the outlier map and the motion-boundary map (H, W),
    as numpy arrays."""
    cfg = config or FeatureConfig()
    grey = to_grey(image)
    H, W = grey.shape
    out = {"grey": grey}
    if prev is not None:
        pg = to_grey(prev)
        if pg.shape != grey.shape:
            raise ValueError(f"previous frame is {pg.shape[1]}x{pg.shape[0]}, this one {W}x{H}")
        if cfg.flow_preset not in DIS_PRESETS:
            raise ValueError(f"unknown DIS preset '{cfg.flow_preset}' (known: {', '.join(DIS_PRESETS)})")
        dis = _dis(cfg.flow_preset, cfg.flow_refinement)
        fw = dis.calc(pg, grey, None)                                             # at prev pixels
        bw = dis.calc(grey, pg, None)                                             # at this frame's pixels
        out_cur = _inconsistency(bw, fw, cfg.fb_threshold, cfg.fb_relative)
        # (Computing the outlier and discontinuity maps themselves at half resolution is 4 ms
        # faster but doubles the drift of tracking from the true pose: scripts/track_from_truth.py.)
        out.update(flow_fw=fw, flow_bw=bw, outlier=out_cur,
                   motion_boundary=_motion_boundary(bw, out_cur, cfg.mb_flow_scale, cfg.mb_sigma))
    return out


def _colour_gradient(image: np.ndarray, cfg: FeatureConfig, kw: dict, k: int):
    """(gx, gy) (H, W) of a BGR uint8 image: Di Zenzo's colour gradient of the Gaussian-smoothed
    channels (``FeatureConfig.colour_edges``). S = Σ_c ∇I_c ∇I_cᵀ; its largest eigenvalue λ₊ and
    eigenvector e give the gradient √(λ₊/3) e (for equal channels: the grey gradient), e signed
    like the gradient of the channel with the largest magnitude, so that interpolating the map
    across an edge's profile does not cancel."""
    c = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).to(**kw)[None] * (1 / 255)
    c = kornia.filters.gaussian_blur2d(c, (k, k), (cfg.sigma, cfg.sigma))
    g = sobel(c)[0]                                                              # (3, 2, H, W)
    gx, gy = g[:, 0], g[:, 1]
    sxx, syy, sxy = (gx * gx).sum(0), (gy * gy).sum(0), (gx * gy).sum(0)
    half = 0.5 * (sxx - syy)
    root = torch.sqrt(half * half + sxy * sxy)
    lam = 0.5 * (sxx + syy) + root                                               # λ₊ ≥ 0
    theta = 0.5 * torch.atan2(2 * sxy, sxx - syy)                                # e = (cos θ, sin θ)
    ex, ey = torch.cos(theta), torch.sin(theta)
    m2 = gx * gx + gy * gy                                                       # (3, H, W)
    first = (m2[0] >= m2[1]) & (m2[0] >= m2[2])
    second = m2[1] >= m2[2]
    rx = torch.where(first, gx[0], torch.where(second, gx[1], gx[2]))            # the dominant channel's
    ry = torch.where(first, gy[0], torch.where(second, gy[1], gy[2]))
    sgn = torch.where(ex * rx + ey * ry < 0, -1.0, 1.0).to(ex)
    m = torch.sqrt(lam * (1 / 3)) * sgn
    return m * ex, m * ey


def _smooth_gradient(grey: np.ndarray, cfg: FeatureConfig, kw: dict, k: int, gradient: bool = True):
    """(smooth, gx, gy, magnitude) (H, W) tensors of a grey uint8 image: the Gaussian-smoothed image
    in [0, 1] and its normalised Sobel derivatives (with ``gradient`` False, the smoothed image and
    three Nones). On a CPU device with float32 maps they are OpenCV's (``GaussianBlur`` with
    reflect-101 borders, kornia's ``reflect``; ``Sobel`` / 8 with replicated borders, kornia's
    normalised Sobel): the same maps as kornia's ``gaussian_blur2d`` and ``sobel`` to float
    rounding (tested), 1.4 against 3.7 ms at 640×480 on 2 cores (session 18). Elsewhere kornia's
    blur and ``sobel`` on the device."""
    if torch.device(kw["device"]).type == "cpu" and kw["dtype"] == torch.float32:
        g = cv2.multiply(grey, 1 / 255, dtype=cv2.CV_32F)
        s = cv2.GaussianBlur(g, (k, k), cfg.sigma, sigmaY=cfg.sigma, borderType=cv2.BORDER_REFLECT_101)
        if not gradient:
            return torch.from_numpy(s), None, None, None
        gx = cv2.Sobel(s, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
        gy = cv2.Sobel(s, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
        return tuple(torch.from_numpy(a) for a in (s, gx, gy, cv2.magnitude(gx, gy)))
    g = torch.from_numpy(grey.astype(np.float32) * np.float32(1 / 255)).to(**kw)[None, None]
    smooth = kornia.filters.gaussian_blur2d(g, (k, k), (cfg.sigma, cfg.sigma))
    if not gradient:
        return smooth[0, 0], None, None, None
    grad = sobel(smooth)[0, 0]                                                  # (2, H, W)
    gx, gy = grad[0], grad[1]
    return smooth[0, 0], gx, gy, torch.sqrt(gx * gx + gy * gy)


def median_background(frames, max_frames: int = 48) -> np.ndarray:
    """The per-pixel temporal median of ``frames`` (a sequence of equal-size uint8 images (H, W[, 3]),
    at most ``max_frames`` of them taken evenly): a static camera's empty scene, wherever the
    person has moved off a pixel for more than half of the frames. (Where the person stays put,
    the median holds the person too, and the foreground map there is 0: no information, not wrong
    information, for ``foreground_map``'s uses.)"""
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to take a background from")
    if len(frames) > max_frames:
        frames = [frames[int(i)] for i in np.linspace(0, len(frames) - 1, max_frames).round()]
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise ValueError(f"frames of different sizes: {sorted(shapes)}")
    return np.median(np.stack(frames), axis=0).round().astype(np.uint8)


def foreground_map(image: np.ndarray, background: np.ndarray, sigma: float = 1.5,
                   floor: float = 10.0) -> np.ndarray:
    """(H, W) float32 foreground probability of ``image`` against ``background`` (uint8 images of one
    size, BGR or grey): ``1 − exp(−(d / τ)²)`` with d the largest channel difference of the two
    images smoothed by a Gaussian of ``sigma``, and τ = max(``floor``, 4 · 1.4826 · median(d)) grey
    levels, the frame's own noise level (the median pixel is background) times four, so that the
    threshold follows the camera's noise and compression rather than a number fitted to one
    renderer."""
    if image.shape != background.shape:
        h, w = background.shape[:2]
        raise ValueError(f"background is {w}x{h}, the frame {image.shape[1]}x{image.shape[0]}")
    k = _kernel(sigma)
    d = cv2.absdiff(cv2.GaussianBlur(image, (k, k), sigma), cv2.GaussianBlur(background, (k, k), sigma))
    if d.ndim == 3:                                  # uint8 throughout: OpenCV's saturating kernels
        c = cv2.split(d)
        d = cv2.max(cv2.max(c[0], c[1]), c[2]) if len(c) == 3 else d.max(axis=2)
    tau = max(float(floor), 4.0 * 1.4826 * float(np.median(d[::4, ::4])))
    d = d.astype(np.float32)
    return cv2.subtract(1.0, cv2.exp(cv2.multiply(d, d, scale=-1.0 / (tau * tau))))


def foreground_boundary(foreground: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W) float32 in [0, 1]: the boundary band of ``foreground`` > ½ (its 5×5 morphological
    gradient, about 4 px wide), smoothed by a Gaussian of ``sigma`` and doubled, as
    ``_motion_boundary`` treats the flow's discontinuities, so that the band's middle reaches 1 for
    the default σ of 3 px (``FeatureConfig.foreground_edges``)."""
    mask = (foreground > 0.5).astype(np.uint8)
    band = cv2.morphologyEx(mask, cv2.MORPH_GRADIENT, np.ones((5, 5), np.uint8)).astype(np.float32)
    k = _kernel(sigma)
    return cv2.min(cv2.multiply(cv2.GaussianBlur(band, (k, k), sigma), 2.0), 1.0)


def outline_points(foreground: np.ndarray, still: np.ndarray | None = None, spacing: float = 4.0,
                   min_area: float = 50.0) -> np.ndarray:
    """(Q, 2) float32 pixels (x, y) along the outer outlines of ``foreground`` > ½, about
    ``spacing`` px apart: the external contours (OpenCV) of blobs of at least ``min_area`` px,
    without the points within 3 px of ``still`` (H, W) bool pixels, where the map cannot tell the
    body from the scene (``FrameFeatures.still``)."""
    mask = (foreground > 0.5).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = []
    step = max(1, int(round(spacing)))
    for c in contours:
        if cv2.contourArea(c) >= min_area:
            pts.append(c[::step, 0, :])
    if not pts:
        return np.zeros((0, 2), np.float32)
    p = np.concatenate(pts).astype(np.float32)
    if still is not None and still.any():
        near = cv2.dilate(still.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        p = p[~near[p[:, 1].astype(int), p[:, 0].astype(int)]]
    return p


def background_distance(foreground: np.ndarray, still: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) float32: the distance (px) from each pixel to the nearest foreground pixel, and its
    x and y derivatives (central differences), for ``CostConfig.spill_weight``.

    The foreground is ``foreground`` > ½ with each outer outline filled (a hole the map leaves inside
    the person, where the body's colour matches the scene's, is not background), and the ``still``
    (H, W) bool pixels, where the map cannot tell a body that stood still from the scene
    (``FrameFeatures.still``): there the distance is 0, no information rather than a push. The
    distance is 0 on the foreground and grows by 1 px per pixel off it (OpenCV's exact Euclidean
    distance transform); no foreground at all gives zeros (nothing to pull towards)."""
    mask = (foreground > 0.5).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if contours:
        cv2.drawContours(mask, contours, -1, 1, thickness=cv2.FILLED)
    if still is not None:
        mask[still] = 1
    if not mask.any():
        return np.zeros(mask.shape + (3,), np.float32)
    d = cv2.distanceTransform(1 - mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float32)
    dx = cv2.filter2D(d, -1, _CENTRAL, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.filter2D(d, -1, _CENTRAL.T, borderType=cv2.BORDER_REPLICATE)
    return np.dstack([d, dx, dy])


def compute_features(image: np.ndarray, prev: np.ndarray | None = None,
                     config: FeatureConfig | None = None, background: np.ndarray | None = None,
                     prev_foreground: torch.Tensor | None = None) -> FrameFeatures:
    """Descriptors of ``image`` (BGR or grey uint8 (H, W[, 3])), with flow from ``prev`` if given,
    and with ``background`` (the empty scene, an image of the frame's size and channels) the
    foreground maps of this frame and of ``prev`` (``foreground_map``; ``prev_foreground``: the
    latter if already made, e.g. the previous frame's ``foreground``)."""
    cfg = config or FeatureConfig()
    maps = flow_maps(image, prev, cfg)
    grey = maps["grey"]
    H, W = grey.shape
    kw = dict(device=cfg.device, dtype=cfg.dtype)
    k = _kernel(cfg.sigma)
    colour = cfg.colour_edges and image.ndim == 3 and image.shape[2] == 3
    smooth, gx, gy, mag = _smooth_gradient(grey, cfg, kw, k, gradient=not colour)
    if colour:
        gx, gy = _colour_gradient(image, cfg, kw, k)
        mag = torch.sqrt(gx * gx + gy * gy)
    sub = mag[::4, ::4].reshape(-1)
    edge_scale = torch.kthvalue(sub, max(1, int(cfg.edge_quantile * sub.numel()))).values.clamp_min(1e-4)
    if "flow_fw" in maps:
        to_t = lambda a: torch.from_numpy(a).to(**kw)  # noqa: E731
        ffw, fbw, outlier, mb = (to_t(maps[n]) for n in ("flow_fw", "flow_bw", "outlier", "motion_boundary"))
    else:                                                  # no flow: no outliers, every edge a boundary
        ffw = fbw = None
        outlier, mb = torch.zeros(H, W, **kw), torch.ones(H, W, **kw)
    fg = fgp = None
    if background is not None:
        fg_np = foreground_map(image, background)
        fg = torch.from_numpy(fg_np).to(**kw)
        if prev is not None:
            fgp = prev_foreground if prev_foreground is not None else \
                torch.from_numpy(foreground_map(prev, background)).to(**kw)
        if cfg.foreground_edges:
            mb = torch.maximum(mb, torch.from_numpy(foreground_boundary(fg_np, cfg.mb_sigma)).to(mb))
    return FrameFeatures(smooth, gx, gy, mag, edge_scale, outlier, mb, ffw, fbw, cfg, foreground=fg,
                         foreground_prev=fgp)
