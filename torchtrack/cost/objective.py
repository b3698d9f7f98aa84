"""The robust objective of eqs. 6–7, batched over a pool of hypotheses.

For a pool x: (B, D), with N model nodes per hypothesis:

    f(x) = (1/N) [ Σ_contour p_i + λ_f Σ_interior q_j + N_bf ν_bf + N_occ k ν + N_out ρ_out/2 ] + f_p(x)

* **edge term** (eq. 7, first sum): every visible occluding-contour point i (``rim_points``: the
  rim where it crosses the node grid between a front- and a back-facing node) keeps all its edge
  candidates a (``associate_edges``), each at signed distance e_ia along the contour normal from
  the node's prediction (W_ia = n nᵀ: only the normal component is observed) and with weight
  w_ia ∈ [0, 1] (edge strength × motion-boundary map). A candidate costs
  q_ia = ρ(e_ia²) + β (1 − w_ia) ρ_out, the outlier option costs ρ_out = ρ(window²) (an edge at
  the end of the search line), and the node costs the expectation under a soft assignment,
  ``p_i = ½ Σ_a π_ia q_ia`` with π = softmax(−q/T) over its candidates and the outlier.
  This is eq. 5's ½ρ(Δr W Δrᵀ) over all the node's assignments, with the assignments' weights
  made responsibilities (as in EM or PDA): two edges a few pixels apart make two minima, not one
  between them, clutter neither adds nor removes cost by its count, a weak edge costs more than
  a strong one at the same distance, and a node without candidates costs ρ_out / 2. Where the
  hypothesis's own body lies just outside the contour (one leg in front of the other, an arm
  against the torso: often the same clothing, so no edge), the outlier option costs k ρ_out, like
  an occluded node. The optimiser holds the π fixed within an iteration, like the association.
* **flow term** (eq. 7, second sum): every visible interior node j, at its image point r_j(x_prev)
  in the previous frame, moved along the observed flow: r̄_j = r_j(x_prev) + flow(r_j(x_prev)),
  ``q_j = ½ λ_f κ_j ρ_f(|r̄_j − r_j(x)|²)`` with κ_j the flow's forward-backward consistency there.
* **back-facing** nodes cost ν_bf, **occluded** ones k·ν_node (k < 1), and front-facing nodes
  outside the image ν_node, where ν_node = ρ_out / 2 is the cost of an unmatched node (eq. 5's
  outlier level ν); ν_bf = 0.05 ν_node by default (see ``CostConfig.nu_bf``).
* **prior** f_p: a soft box keeping x_i and x_d inside their prior intervals,
  ``½ w_p Σ ((x − hi)₊² + (lo − x)₊²) / scale²``, plus an optional Gaussian ``½ (x − μ)ᵀ P (x − μ)``.

``edge_only=True`` drops the flow term, for scoring sampled hypotheses (§4.2); ``flow_only=True``
keeps only the flow term and the prior (the motion the flow observed, for the tracker's flow
proposal, ``MHTConfig.flow_proposal``). With
``linearize=True`` the result also holds the residual blocks, their coefficients and Jacobians,
which the optimiser turns into g and H (eqs. 8–10).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..camera import Camera
from ..image import FrameFeatures
from ..model import BodyModel
from ..model.body import RigidRows
from ..model.kinematics import TILT
from .association import EdgeAssociation, associate_edges, match_silhouette, nearest_rim
from .robust import Rho, robust
from .visibility import RimPoints, Visibility, node_visibility, rim_points


@dataclass
class CostConfig:
    """Parameters of the objective (defaults in brackets are for 640×480 frames).

    Attributes:
        robust: ``lorentzian`` (eq. 2), ``leclerc`` (eq. 3) or ``gaussian``, for the edge term.
        sigma_edge: σ of the edge term (pixels). nu: ν, the outlier level.
        window: half-length of the line search (pixels); samples: points on the line.
        edge_threshold: minimum candidate strength (units of the frame's edge scale).
        mb_floor: β, weight of an edge off any motion boundary (1: ignore the map).
        robust_flow, sigma_flow: ρ and σ (pixels) of the flow term; flow_weight: λ_f.
        flow_seen: the flow term keeps only nodes that were visible in the previous pose
            (front-facing, in the image, not occluded by another part, not buried): a node hidden
            there has no flow of its own at its previous image point, only the occluder's.
        nu_bf: a back-facing node costs nu_bf · ν_node, where ν_node = ρ_out / 2 is the cost of an
            unmatched node (the outlier level of eq. 5; for Leclerc ν_node ≈ ν/2). Eq. 5 has
            ν_bf = ν; the default 0.05 is about the cost of a well-matched visible node, so that the
            count of back-facing nodes, which changes with the node grid as parts turn and carries
            no image information, does not make the cost noisy.
        k_occ: k < 1, an occluded node costs k · ν_node.
        occlusion_scale, occlusion_tol: z-buffer resolution (fraction of the image) and depth
            margin (m) of the occlusion test.
        prior_weight: w_p of the soft prior box on x_i and x_d.
        pose_sigma: σ (radians) of a weak Gaussian pull of the joint angles towards the rest pose, in
            units of the total cost (0: none). Among poses the image cannot tell apart (a limb's
            depth flip), it prefers the less extreme.
        upright_sigma: σ (radians) of a weak Gaussian pull of the root's pitch and roll to upright
            (the tracking world's −y up, ``Camera.gravity_aligned``), in the same units (0: none).
        weak_edge_cost: β, a candidate of weight w costs ρ(e²) + β (1 − w) ρ_out.
        assign_temperature: T (units of ν) of the soft assignment over a node's candidates.
        backing_offset: pixels outside a contour node where the pool's z-buffer is read: if
            another body part lies there, the node's outlier option costs k ρ_out, not ρ_out.
        flow_foreground: where the frame has a foreground map of the previous frame (a
            background image was given: ``compute_features(..., background=)``), each node's flow
            confidence is multiplied by the foreground probability at its previous image point: a
            node whose previous pose put it on the background (a drifted limb, a part drawn wider
            than the body) is not held there by the background's zero flow. Without a background
            it does nothing.
        outline_weight: w_s > 0 (beyond the paper; session 26): where the frame has a foreground
            map, every visible rim point not backed by another part also costs
            ``½ w_s τ ρ_s(e_s²)``, e_s the signed distance along its normal to the foreground's
            outline (``match_silhouette``: the outermost fall of the foreground probability
            through ½ within ±``outline_window`` px), τ its taper, ρ_s the edge term's ρ with
            σ = ``outline_sigma``. It pulls a contour to the body's outline from further than the
            edge search reaches (a foreshortened shin whose foot ends short of the person's). 0:
            off (the paper).
        outline_sigma, outline_window, outline_samples: σ (px), half-length (px) and points of
            that line search.
        chamfer_weight: w_c > 0 (beyond the paper; session 26): where the frame has a foreground
            map, every point of the foreground's outer outline (``image.outline_points``, about
            ``chamfer_spacing`` px apart) costs ``½ w_c τ ρ_c(e²)`` against each hypothesis, e its
            distance along the normal of the hypothesis's nearest visible rim point, τ a taper
            to 0 at ``chamfer_radius`` px, ρ_c the edge ρ with σ = ``chamfer_sigma``: the
            image's side of a chamfer distance, so that outline the model does not explain (a
            limb the contours lost) pulls the nearest contour towards it. 0: off (the paper).
        spill_weight: w_b > 0 (beyond the paper; session 27): where the frame has a foreground
            map, every visible interior node also costs ``½ w_b ρ_b(D²)``, D its distance (px) to
            the foreground (``image.background_distance``: 0 on it, outlines filled, still pixels
            counted as foreground), ρ_b the edge ρ with σ = ``spill_sigma``. One-sided: it pushes
            the model's inside back onto the person where it spilled onto the background (a limb
            drawn over clutter), and never pulls the model to fill the person's outline, so a
            body thinner than the person (loose clothes, another body) costs nothing. 0: off.
        spill_sigma: σ (px) of that term's ρ.
    """

    robust: str = "lorentzian"
    sigma_edge: float = 2.0
    nu: float = 1.0
    window: float = 10.0
    samples: int = 21
    edge_threshold: float = 0.15
    mb_floor: float = 0.5
    robust_flow: str = "lorentzian"
    sigma_flow: float = 3.0
    flow_weight: float = 0.5
    flow_seen: bool = False
    nu_bf: float = 0.05
    k_occ: float = 0.1
    occlusion_scale: float = 0.25
    occlusion_tol: float = 0.02
    prior_weight: float = 1.0
    pose_sigma: float = 0.0
    upright_sigma: float = 0.0
    weak_edge_cost: float = 1.0
    assign_temperature: float = 0.5
    backing_offset: float = 4.0
    flow_foreground: bool = True
    outline_weight: float = 0.0
    outline_sigma: float = 3.0
    outline_window: float = 24.0
    outline_samples: int = 25
    chamfer_weight: float = 0.0
    chamfer_sigma: float = 3.0
    chamfer_radius: float = 30.0
    chamfer_spacing: float = 4.0
    spill_weight: float = 0.0
    spill_sigma: float = 3.0


@dataclass
class EdgeBlock:
    """Linearised edge term: K contour nodes and their C candidates.

    Attributes:
        assoc: the association (node indices, directions, candidates).
        residual: (C,) e_ia at the linearisation point (signed pixels along the normal), one per
            candidate; ``assoc.owner`` maps candidates to their contour node.
        coeff: (C,) c_i π_ia; the term is ½ Σ coeff ρ(e²) plus constants.
        rows: ∂e/∂x per rim point (the same for all its candidates), or None: a (K, Dc) tensor,
            or ``RigidRows`` (factored per part; kinematic columns) whose ``dense()`` is that tensor.
        rim: the K rim points (``RimPoints``) the candidates belong to.
        robust: ``Rho`` of the edge term's ρ at e², with its derivatives when linearised (else None).
        jacobian: (K, Dc), ``rows`` as a tensor (formed on first use).
        outline: with ``CostConfig.outline_weight`` and a foreground map: (e_s, c_s, Rho) per
            rim point (K,): the signed distance to the foreground's outline, its coefficient
            w_s τ, and ρ_s at e_s² (with derivatives when linearised); the term is
            ½ Σ c_s ρ_s(e_s²) and shares ``rows`` with the edge term. Else None.
        chamfer: with ``CostConfig.chamfer_weight`` and a foreground map: (k, e, c, Rho) per
            matched outline point (M,): its rim point, signed distance, coefficient w_c τ and ρ_c
            at e² (the term is ½ Σ c ρ_c(e²), on rim point k's ``rows``). Else None.
    """

    assoc: EdgeAssociation
    residual: torch.Tensor
    coeff: torch.Tensor
    rows: "torch.Tensor | RigidRows | None" = None
    rim: RimPoints | None = None
    robust: Rho | None = None
    outline: tuple | None = None
    chamfer: tuple | None = None

    @property
    def jacobian(self) -> torch.Tensor | None:
        return _dense(self)


@dataclass
class FlowBlock:
    """Linearised flow term: M interior nodes, 2D residuals r̄ − r(x).

    Attributes:
        batch, node: (M,) indices; residual: (M, 2); coeff: (M,) λ_f κ (flow consistency);
        rows: ∂(r̄ − r)/∂x = −∂r/∂x, or None: a (M, 2, Dc) tensor or ``RigidRows``.
        robust: ``Rho`` of the flow term's ρ at |r̄ − r|², with its derivatives when linearised.
        jacobian: (M, 2, Dc), ``rows`` as a tensor (formed on first use).
    """

    batch: torch.Tensor
    node: torch.Tensor
    residual: torch.Tensor
    coeff: torch.Tensor
    rows: "torch.Tensor | RigidRows | None" = None
    robust: Rho | None = None

    @property
    def jacobian(self) -> torch.Tensor | None:
        return _dense(self)


@dataclass
class SpillBlock(FlowBlock):
    """Linearised spill term (``CostConfig.spill_weight``): M interior nodes, their distance to
    the foreground; ``FlowBlock``'s fields with scalar residuals.

    Attributes:
        batch, node: (M,) indices; residual: (M,) D at the node's image point (px); coeff: (M,) w_b;
        rows: ∂D/∂x = ∇Dᵀ ∂uv/∂x per node, or None: a (M, Dc) tensor or ``RigidRows``.
        robust: ``Rho`` of ρ_b at D², with its derivatives when linearised.
        jacobian: (M, Dc), ``rows`` as a tensor (formed on first use).
    """


def _dense(block):
    """A block's Jacobian rows as a tensor, ``RigidRows`` made dense once."""
    if isinstance(block.rows, RigidRows):
        block.rows = block.rows.dense()
    return block.rows


@dataclass
class CostResult:
    """Cost of a pool. ``cost``: (B,); ``terms``: name → (B,) (already divided by N);
    ``prior_derivatives``: the prior's gradient (B, D) and Hessian diagonal (B, D) when linearised."""

    cost: torch.Tensor
    terms: dict
    visibility: Visibility
    edge: EdgeBlock
    flow: FlowBlock | None
    n_nodes: int
    rho_out: float
    cols: torch.Tensor | None = None
    state: object = field(default=None, repr=False)
    prior_derivatives: tuple | None = None
    spill: SpillBlock | None = None


class Objective:
    """The cost of hypotheses against one frame.

    Args:
        model: the body model; camera: the calibrated camera.
        features: this frame's ``FrameFeatures``.
        config: ``CostConfig``.
        x_prev: (B, D) or (1, D), the hypotheses' poses in the previous frame (for the flow term;
            None or features without flow: no flow term).
        prior_mean, prior_precision: (D,) or (B, D): optional Gaussian prior on x.
    """

    def __init__(self, model: BodyModel, camera: Camera, features: FrameFeatures, config: CostConfig | None = None,
                 x_prev: torch.Tensor | None = None, prior_mean: torch.Tensor | None = None,
                 prior_precision: torch.Tensor | None = None, flow_gate: torch.Tensor | None = None):
        self.model, self.camera, self.features = model, camera.to(dtype=model.dtype, device=model.device), features
        self.cfg = config or CostConfig()
        self.rho = robust(self.cfg.robust)
        self.rho_f = robust(self.cfg.robust_flow)
        self.maps = features.stack(features.EDGE_STACK).to(model.dtype)
        kw = dict(dtype=model.dtype, device=model.device)
        self.prior_mean = None if prior_mean is None else prior_mean.to(**kw)
        self.prior_precision = None if prior_precision is None else prior_precision.to(**kw)
        s = torch.tensor(self.cfg.window ** 2, **kw)
        self.rho_out = float(self.rho(s, self.cfg.sigma_edge, self.cfg.nu).rho)
        self._pose_prec = self._pose_mean = None
        self.prev_uv = None
        self.evaluations = 0          # hypotheses evaluated so far (a pool of B counts B), for budgets
        self._fg_low = None           # the foreground map at the z-buffer's size (``silhouette_of``)
        self._outline_maps = None     # (1, 2, H, W) foreground and where it is known (``outline_weight``)
        self._chamfer_points = None   # (Q, 2) the foreground's outline points (``chamfer_weight``)
        self._spill_maps = None       # (1, 3, H, W) distance to the foreground and its gradient (``spill_weight``)
        if x_prev is not None and features.has_flow:
            with torch.no_grad():
                xp = x_prev.to(**kw)
                sp = model(xp)
                uvp, dp = self.camera.project(sp.nodes)                                # (Bp, N, 2)
                self.prev_uv = uvp
                self.flow_target, self.flow_conf = features.flow_consistency(uvp)
                if self.cfg.flow_seen:               # only nodes the previous pose showed
                    vp = node_visibility(sp.nodes, sp.normals, uvp, dp, model, self.camera, self.cfg.occlusion_scale,
                                         self.cfg.occlusion_tol, model.inside_neighbours(xp, sp))
                    self.flow_conf = self.flow_conf * (vp.interior | vp.contour).to(self.flow_conf)
                if self.cfg.flow_foreground and features.foreground_prev is not None:
                    fgp = features.sample(features.stack(features.FOREGROUND_PREV), uvp)[..., 0]
                    self.flow_conf = self.flow_conf * fgp.to(self.flow_conf)
            if flow_gate is not None:                # (Bp, P): each previous part's weight in the flow term
                self.flow_conf = self.flow_conf * flow_gate.to(**kw).index_select(1, model.node_part)

    # ------------------------------------------------------------------ prior
    def prior(self, x: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """f_p(x): (B,)."""
        return self.prior_gradient_hessian(x, value=True, rows=rows)[0]

    def prior_gradient_hessian(self, x: torch.Tensor, value: bool = False, rows: torch.Tensor | None = None):
        """∇f_p (B, D) and the diagonal of ∇²f_p (B, D) (both terms are separable); with
        ``value`` also f_p first. ``rows`` (B,) long: the pool row whose Gaussian prior (a
        per-hypothesis ``prior_mean`` / ``prior_precision``) applies to each row of x."""
        L = self.model.layout
        f, g, h = L.prior_box(x, self.cfg.prior_weight)
        if self.cfg.pose_sigma or self.cfg.upright_sigma:
            if self._pose_prec is None:
                kw = dict(dtype=x.dtype, device=x.device)
                prec, N = torch.zeros(L.dim, **kw), self.model.n_nodes
                if self.cfg.pose_sigma:
                    prec = prec + L.mask("joint").to(**kw) / (self.cfg.pose_sigma ** 2 * N)
                if self.cfg.upright_sigma:
                    up = torch.tensor([n in TILT for n in L.names], device=x.device)
                    prec = prec + up.to(**kw) / (self.cfg.upright_sigma ** 2 * N)
                self._pose_prec = prec
                self._pose_mean = L.default.to(**kw)
            d = x - self._pose_mean
            f = f + 0.5 * (d * d * self._pose_prec).sum(-1)
            g = g + self._pose_prec * d
            h = h + self._pose_prec.expand_as(x)
        if self.prior_mean is not None:
            mu, prec = self.prior_mean, self.prior_precision
            if rows is not None:
                mu = mu.index_select(0, rows) if mu.dim() == 2 and mu.shape[0] > 1 else mu
                prec = prec.index_select(0, rows) if prec.dim() == 2 and prec.shape[0] > 1 else prec
            d = x - mu
            f = f + 0.5 * (d * d * prec).sum(-1)
            g = g + prec * d
            h = h + prec.expand_as(x)
        return (f, g, h) if value else (g, h)

    def part_support(self, x: torch.Tensor) -> torch.Tensor:
        """(B, P) how well each part of x (B, D) is seen in this frame's edges: the mean over the
        part's occluding-contour points of the probability that the point is matched to an edge
        candidate (1 − π₀ of the soft assignment), relative to the hypothesis's mean over all its
        contour points and capped at 1; 1 for a part with no contour point."""
        return self.support_of(self.evaluate(x, edge_only=True))

    def support_of(self, ev: CostResult) -> torch.Tensor:
        """``part_support`` (B, P) from an evaluation ``ev`` of B hypotheses already made (e.g.
        the edge-only scores of a pool's samples)."""
        blk, P, x = ev.edge, len(self.model.part_names), ev.cost
        B = x.shape[0]
        matched = blk.assoc.per_node(blk.coeff)                                      # (K,)
        idx = blk.rim.batch * P + blk.rim.part
        s = x.new_zeros(B * P).index_add_(0, idx, matched).view(B, P)
        c = x.new_zeros(B * P).index_add_(0, idx, torch.ones_like(matched)).view(B, P)
        mean = s.sum(1, keepdim=True) / c.sum(1, keepdim=True).clamp_min(1)
        rel = (s / c.clamp_min(1)) / mean.clamp_min(1e-6)
        return torch.where(c > 0, rel.clamp(max=1.0), torch.ones_like(rel))

    def silhouette_of(self, ev: CostResult) -> torch.Tensor | None:
        """(B,) silhouette mismatch of an evaluation ``ev`` (beyond the paper; session 24), or None
        where the frame has no foreground map (no background: ``FrameFeatures.foreground``).

        The pool's z-buffer (``Visibility.zkeys``, (B, h, w) at ``scale`` of the image) says which
        pixels each hypothesis covers, c ∈ {0, 1}; the frame's foreground probability f, averaged
        over each z-buffer pixel, which the body should cover. The mismatch is
        ``(Σ f (1 − c) + Σ (1 − f) c) / Σ f``: the foreground no part covers plus the background
        the model covers, in units of the foreground's area. It does not vary smoothly with x
        (coverage is counted in pixels), so it scores samples (``MHTConfig.silhouette``) and is
        not part of the cost the optimiser descends. A limb the edge term lost (drawn over clutter
        or along the torso) leaves the person's limb uncovered, which the edges alone do not see.
        Pixels where the background holds a body that stood still (``FrameFeatures.still``) are
        left out of both sums."""
        fg = self.features.foreground
        keys = ev.visibility.zkeys
        if fg is None or keys is None:
            return None
        from ..raster import EMPTY_KEY
        h, w = keys.shape[1:]
        cached = self._fg_low
        if cached is None or cached[0].shape != (h, w):
            pool = lambda m: torch.nn.functional.adaptive_avg_pool2d(m[None, None].to(ev.cost.dtype), (h, w))[0, 0]  # noqa: E731
            still = self.features.still
            # where the background holds a body that stood still, the map cannot tell: left out
            known = torch.ones_like(pool(fg)) if still is None else 1 - pool(still.to(fg.dtype))
            cached = (pool(fg) * known, known)
            self._fg_low = cached
        f, known = cached
        cov = (keys != EMPTY_KEY).to(f.dtype)
        area = f.sum().clamp_min(1.0)
        miss = (f * (1 - cov)).sum((1, 2))
        spill = ((known - f) * cov).sum((1, 2))
        return (miss + spill) / area

    # --------------------------------------------------------------- the cost
    def __call__(self, x: torch.Tensor, edge_only: bool = False) -> torch.Tensor:
        """(B,) cost of the pool x: (B, D)."""
        return self.evaluate(x, edge_only=edge_only).cost

    def edge_cost(self, x: torch.Tensor) -> torch.Tensor:
        """(B,) the edge-only cost for scoring sampled hypotheses (§4.2)."""
        return self.evaluate(x, edge_only=True).cost

    def evaluate(self, x: torch.Tensor, edge_only: bool = False, linearize: bool = False,
                 cols: torch.Tensor | None = None, flow_only: bool = False,
                 rows: torch.Tensor | None = None) -> CostResult:
        """Cost terms of x: (B, D); with ``linearize``, residual blocks and their Jacobians
        with respect to the columns ``cols`` (a (D,) bool mask, default all). ``flow_only``: the
        flow term and the prior alone (no edges, no node counts; ``edge`` is then an empty
        block: no association, no rows). ``rows`` (B,) long: the row of ``x_prev`` (and of a
        per-hypothesis prior) that each row of x continues, when x is not the pool itself (e.g.
        several trial steps of each hypothesis); default: row b continues row b (or row 0 of a
        single previous pose)."""
        if flow_only and (edge_only or self.prev_uv is None):
            raise ValueError("flow_only needs a previous pose and a frame with flow, and excludes edge_only")
        m, cam, cfg = self.model, self.camera, self.cfg
        x = m._check(x)
        B, N = x.shape[0], m.n_nodes
        self.evaluations += B
        st = m(x)
        uv, depth = cam.project(st.nodes)
        buried = m.inside_neighbours(x, st)
        vis = node_visibility(st.nodes, st.normals, uv, depth, m, cam, cfg.occlusion_scale, cfg.occlusion_tol, buried)
        if flow_only:
            terms, edge_blk = {}, EdgeBlock(None, None, None, None, None)
        else:
            terms, edge_blk = self._edge_terms(x, st, uv, depth, vis, linearize, cols)

        # ---- flow term
        flow_blk = spill_blk = Ji = None
        spill_maps = self.spill_maps() if not edge_only and not flow_only and cfg.spill_weight > 0 else None
        if not edge_only and (self.prev_uv is not None or spill_maps is not None):
            # the visible interior nodes, and their image Jacobian rows: the flow and spill terms' own
            bj, nj = torch.nonzero(vis.interior, as_tuple=True)
            uvi = uv.reshape(-1, 2).index_select(0, bj * N + nj)                     # (M, 2) their pixels
            Ji = m.image_jacobian_rows(x, st, cam, bj, nj, cols) if linearize else None    # (M, 2, Dc)
        if not edge_only and self.prev_uv is not None:
            if self.flow_target.shape[0] > 1 and rows is not None:
                pb = rows.index_select(0, bj)
            else:
                pb = bj if self.flow_target.shape[0] == B else torch.zeros_like(bj)
            pf = pb * N + nj                                                         # rows of the flat pools
            res = self.flow_target.reshape(-1, 2).index_select(0, pf) - uvi
            wf = cfg.flow_weight * self.flow_conf.reshape(-1).index_select(0, pf)      # (M, 2), (M,)
            Rf = self.rho_f((res * res).sum(-1), cfg.sigma_flow, cfg.nu, derivatives=linearize)
            q = 0.5 * wf * Rf.rho
            terms["flow"] = x.new_zeros(B).index_add_(0, bj, q) / N
            flow_blk = FlowBlock(bj, nj, res, wf, Ji.combine(-Ji.M) if isinstance(Ji, RigidRows) else
                                 (None if Ji is None else -Ji), Rf)
        if spill_maps is not None:               # interior nodes on the background
            smp = self.features.sample(spill_maps, uvi)                                # (M, 3)
            dist, grad = smp[:, 0], smp[:, 1:]
            Rb = self.rho(dist * dist, cfg.spill_sigma, cfg.nu, derivatives=linearize)
            wb = torch.full_like(dist, cfg.spill_weight)
            terms["spill"] = x.new_zeros(B).index_add_(0, bj, 0.5 * wb * Rb.rho) / N
            Jb = None
            if isinstance(Ji, RigidRows):
                Jb = Ji.combine((grad.unsqueeze(1) @ Ji.M).squeeze(1))                  # (M, 6) factors
            elif Ji is not None:
                Jb = (grad.unsqueeze(1) @ Ji).squeeze(1)                               # (M, Dc)
            spill_blk = SpillBlock(bj, nj, dist, wb, Jb, Rb)
        fp, gp, hp = self.prior_gradient_hessian(x, value=True, rows=rows)
        terms["prior"] = fp
        cost = sum(terms.values())
        return CostResult(cost, terms, vis, edge_blk, flow_blk, N, self.rho_out, cols, st,
                          (gp, hp) if linearize else None, spill_blk)

    def _edge_terms(self, x, st, uv, depth, vis, linearize: bool, cols):
        """The edge term, on the rim points between contour nodes, and the node-count terms
        (back-facing, occluded, outside): (terms dict, EdgeBlock)."""
        m, cam, cfg = self.model, self.camera, self.cfg
        B, N = x.shape[0], m.n_nodes
        rim = rim_points(st.nodes, st.normals, uv, depth, cam, m, vis, cfg.occlusion_tol)
        b, n = rim.batch, rim.node_a
        A = cam.project_jacobian(rim.points)                                      # (K, 2, 3)
        d = (A @ rim.normals.unsqueeze(-1)).squeeze(-1)
        d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        assoc = associate_edges(self.features, rim.uv, d, b, n, cfg.window, cfg.samples, cfg.edge_threshold,
                                cfg.mb_floor, self.maps)
        e = assoc.offset
        Re = self.rho(e * e, cfg.sigma_edge, cfg.nu, derivatives=linearize)
        r = Re.rho
        weak = cfg.weak_edge_cost * torch.rsub(assoc.weight, 1) * self.rho_out                # (C,) constant per candidate
        q = r + weak
        T = cfg.assign_temperature * cfg.nu
        # the outlier option: ρ_out, or k ρ_out where the body itself lies just outside the contour
        # (same clothing on both sides: an edge may well be missing, as for an occluded node)
        behind = vis.label_at(rim.uv + cfg.backing_offset * d, b)
        backed = (behind >= 0) & (behind != rim.part)
        q0 = torch.where(backed, cfg.k_occ * self.rho_out, torch.full((b.numel(),), self.rho_out, dtype=x.dtype, device=x.device))
        # soft assignment over the node's candidates and the outlier option
        qmin = q0.scatter_reduce(0, assoc.owner, q, "amin")
        ea = torch.exp(-(q - qmin[assoc.owner]) / T)
        e0 = torch.exp(-(q0 - qmin) / T)
        Z = assoc.per_node(ea) + e0
        pi = ea / Z[assoc.owner]                                                      # (C,)
        pi0 = e0 / Z
        coeff = pi
        const = assoc.per_node(pi * weak) + pi0 * q0                                 # (K,)
        p = 0.5 * (assoc.per_node(pi * r) + const)                                  # (K,)
        edge = x.new_zeros(B).index_add_(0, b, p)
        edge_blk = EdgeBlock(assoc, e, coeff, None, rim, Re)
        maps = self.outline_maps() if cfg.outline_weight > 0 else None
        outline = None
        if maps is not None:                     # the foreground's outline along the normals
            sm = match_silhouette(maps, rim.uv, d, self.features.size, cfg.outline_window, cfg.outline_samples,
                                  keep=~backed)
            Rs = self.rho(sm.offset * sm.offset, cfg.outline_sigma, cfg.nu, derivatives=linearize)
            cs = cfg.outline_weight * sm.weight
            outline = x.new_zeros(B).index_add_(0, b, 0.5 * cs * Rs.rho)
            edge_blk.outline = (sm.offset, cs, Rs)
        if linearize:                            # J only at the rows used (m.image_jacobian_rows)
            Jr = m.image_jacobian_rows(x, st, cam, b, rim.node_a, cols, rim.node_b, rim.t)    # (K, 2, Dc), t held fixed
            if isinstance(Jr, RigidRows):                                           # e = dᵀ(target − uv): −dᵀ M
                edge_blk.rows = Jr.combine(-(d.unsqueeze(1) @ Jr.M).squeeze(1))      # (K, 6) factors
            else:
                edge_blk.rows = -(d.unsqueeze(1) @ Jr).squeeze(1)                  # (K, Dc), per rim point

        n_bf = vis.back.sum(-1).to(x.dtype)
        n_occ = vis.occluded.sum(-1).to(x.dtype)
        n_out = vis.outside.sum(-1).to(x.dtype)
        nu_node = 0.5 * self.rho_out                                                  # an unmatched node's cost
        terms = {"edge": edge / N, "back": n_bf * cfg.nu_bf * nu_node / N,
                 "occluded": n_occ * cfg.k_occ * nu_node / N, "outside": n_out * nu_node / N}
        if outline is not None:
            terms["outline"] = outline / N
        if cfg.chamfer_weight > 0:               # the outline's points to their nearest rim points
            ch = self._chamfer(rim.uv, d, b, B, N, cfg.chamfer_weight, linearize)
            if ch is not None:
                terms["chamfer"], edge_blk.chamfer = ch
        return terms, edge_blk

    def _chamfer(self, uv, direction, batch, B: int, N: int, weight: float, derivatives: bool):
        """The chamfer term (``CostConfig.chamfer_weight``) at ``weight`` of rim points uv,
        direction (K, 2) of hypotheses batch (K,) in a pool of B: its value (B,) (divided by N)
        and the block ``EdgeBlock.chamfer`` (k, e, c, Rho); None without a foreground map."""
        pts = self.chamfer_points()
        if pts is None:
            return None
        cfg = self.cfg
        k, e, w = nearest_rim(pts, uv, direction, batch, B, cfg.chamfer_radius)
        R = self.rho(e * e, cfg.chamfer_sigma, cfg.nu, derivatives=derivatives)
        c = weight * w
        value = uv.new_zeros(B).index_add_(0, batch.index_select(0, k), 0.5 * c * R.rho) / N
        return value, (k, e, c, R)

    def chamfer_of(self, ev: CostResult) -> torch.Tensor | None:
        """(B,) the chamfer term of an evaluation ``ev`` at weight 1, ``½ Σ τ ρ_c(e²) / N`` over
        the foreground's outline points matched to each hypothesis's nearest rim point (as
        ``CostConfig.chamfer_weight`` adds it to the cost), for scoring samples (``MHTConfig.
        chamfer_score``); None without a foreground map."""
        a = ev.edge.assoc
        ch = None if a is None else self._chamfer(a.uv, a.direction, a.batch, ev.cost.shape[0], ev.n_nodes, 1.0, False)
        return None if ch is None else ch[0]

    def chamfer_points(self) -> torch.Tensor | None:
        """(Q, 2) the frame's foreground outline points (``image.outline_points``, away from
        still pixels), in the model's dtype and device (made once; the foreground map is made on
        the CPU by OpenCV); None without a foreground map."""
        fg = self.features.foreground
        if fg is None:
            return None
        if self._chamfer_points is None:
            from ..image import outline_points
            still = self.features.still
            pts = outline_points(fg.detach().cpu().numpy(), None if still is None else still.cpu().numpy(),
                                 self.cfg.chamfer_spacing)
            self._chamfer_points = torch.from_numpy(pts).to(dtype=self.model.dtype, device=self.model.device)
        return self._chamfer_points

    def spill_maps(self) -> torch.Tensor | None:
        """(1, 3, H, W) the distance (px) to the frame's foreground and its x and y derivatives
        (``image.background_distance``), in the model's dtype and device (made once, by OpenCV on
        the CPU); None without a foreground map."""
        fg = self.features.foreground
        if fg is None:
            return None
        if self._spill_maps is None:
            from ..image import background_distance
            still = self.features.still
            d = background_distance(fg.detach().cpu().numpy(), None if still is None else still.cpu().numpy())
            self._spill_maps = torch.from_numpy(d).permute(2, 0, 1).unsqueeze(0).to(
                dtype=self.model.dtype, device=self.model.device).contiguous()
        return self._spill_maps

    def outline_maps(self) -> torch.Tensor | None:
        """(1, 2, H, W) the frame's foreground probability and where it is known (0 where the
        background holds a body that stood still, ``FrameFeatures.still``), in the model's dtype
        (made once); None without a foreground map."""
        fg = self.features.foreground
        if fg is None:
            return None
        if self._outline_maps is None:
            kw = dict(dtype=self.model.dtype, device=self.model.device)
            f = fg.to(**kw)
            still = self.features.still
            known = torch.ones_like(f) if still is None else 1 - still.to(**kw)
            self._outline_maps = torch.stack([f, known]).unsqueeze(0)
        return self._outline_maps
