"""The multiple-hypothesis tracker of Figure 4, batched over the hypothesis pool (§4.2).

Per frame, for the pool of k hypotheses (all tensors (k, ...), no Python loop over hypotheses):

1. ``RobustContinuousOptimize``: every hypothesis is optimised by the bounded robust optimiser
   on this frame's full cost (edges, flow from the previous frame, eq. 5 terms, prior).
2. ``GeneralizedEigenDecomposition``: each Hessian H_i (of the total cost, over the tracked
   columns) against the metric W: ``H v = λ W v`` by ``torch.linalg.eigh`` of W^-½ H W^-½.
3. For the ``ns`` most uncertain directions (smallest λ_j), σ_j = 1/√λ_j (capped at
   ``max_sigma`` metric units), samples h_i + p σ_j v_j for p = ±1..±pf, projected into the
   bounds, plus h_i itself.
4. ``EvaluateCost``: all samples scored at once with the edge-only cost.
5. ``Prune``: the k best, greedily, skipping any sample within ``min_separation`` (metric units)
   of one already kept, so the pool does not fill with near-duplicates.

Beyond the paper (``sample_metric="joints"``, ``min_joint_separation``; a body's defaults in
``torchtrack.track.run``): W is the motion of the body's 3D joints (``joint_metric``), so that
the sampled directions are those that move the joints most per unit of cost (a limb's depth
flip) rather than those that move no joint (a hand's flex), and pruning also skips samples whose
joints lie within ``min_joint_separation`` of a kept hypothesis'.

Beyond the paper (``silhouette``; a body's default in ``torchtrack.track.run``): where the frame
has a foreground map, step 4's scores add a weight times each sample's silhouette mismatch
(``Objective.silhouette_of``: the foreground it leaves uncovered plus the background it covers),
which sees a lost limb that the edges alone miss.

The frame's estimate is the best optimised hypothesis: of least cost (the paper), or, with
``estimate_by="score"`` (beyond the paper; a body's default in ``torchtrack.track.run``), of least
step-4 score. Beyond the paper (which has no motion
model), the pool is moved by a constant-velocity prediction before it is optimised
(``velocity``; 0 turns it off): each hypothesis by the motion of the one it was drawn from
(``carry``). Paper defaults: arm k = 3 from the
smallest direction (ns = 1, pf = 1); body k = 7 from the last 3 directions with 2 hypotheses
each (ns = 3, pf = 1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..cost import CostConfig, Objective
from ..model.kinematics import wrap_periodic
from ..optim import BodyProblem, OptimOptions, minimize
from .jumps import kinematic_jumps


@dataclass
class MHTConfig:
    """Settings of the multiple-hypothesis tracker (Fig. 4)."""

    hypotheses: int = 7          # k
    directions: int = 3          # ns
    factor: int = 1              # pf
    iterations: int = 6          # optimiser iterations per hypothesis per frame
    max_sigma: float = 3.0       # cap on σ_j (metric units: 3 ≈ 0.3 rad, 15 cm of root)
    min_separation: float = 0.5  # metric distance below which two samples are duplicates
    sample: bool = True          # False: the single-hypothesis tracker (optimiser only)
    velocity: float = 1.0        # constant-velocity prediction of each lineage (< 1 damps it; 0: none, as the paper)
    dynamics: float = 0.0        # σ (metric units) of a Gaussian prior around each hypothesis' predicted
                                 # pose while it is optimised (0: none, as the paper)
    memory: float = 0.0          # λ: the estimate is the hypothesis of least λ-discounted cost along
                                 # its lineage (0: of least cost on this frame, as the paper)
    jumps: int = 0               # the best this many optimised hypotheses also get their limbs'
                                 # depth flips as samples (``torchtrack.track.jumps``; 0: none, as the paper)
    sample_metric: str = "layout"  # W of the eigenproblem: ``layout`` (the parameter metric, as the
                                 # paper) or ``joints`` (the motion of the 3D joints, ``joint_metric``)
    max_joint_sigma: float = 0.1  # with ``joints``: cap on σ_j (metres of RMS joint motion)
    min_joint_separation: float = 0.0  # pruning also skips samples whose 3D joints lie within this
                                 # (metres, RMS over the joints) of a kept one's (0: off, the paper)
    sample_flow_from: str = "parent"  # the pose whose image points a kept sample's flow term moves to
                                 # the next frame: ``parent`` (the optimum it was drawn from) or
                                 # ``own`` (the sample's own pose); a kinematic jump's is always its own
    flow_proposal: int = 0       # > 0: the pool's last (worst) row is replaced, before the optimiser, by
                                 # its first row fitted to the observed flow alone for this many
                                 # iterations (a data-driven proposal; 0: none, as the paper)
    flow_support: float = 0.0    # γ > 0: the flow term of the next frame weighs each part by its edge
                                 # support on this frame (``Objective.part_support``) to the power γ,
                                 # so a part that has lost its limb is not held there by the flow (0: off)
    trial_scales: tuple = (1.0,)  # the optimiser's trial steps per iteration (``OptimOptions.trial_scales``)
    trial_pick: str = "least"    # which accepted trial each hypothesis takes (``OptimOptions.trial_pick``)
    ftol: float = 1e-12          # the optimiser stops a hypothesis whose accepted step lowers its cost by
                                 # less than ftol (1 + |f|) (``OptimOptions.ftol``); the frame's optimisation
                                 # ends when every hypothesis has stopped
    root_dynamics: float = 0.0   # σ (metric units) of the dynamical prior on the root's translation where it
                                 # is tracked (a body; an arm with ``arm_root`` translate or free); 0: ``dynamics``'s
    silhouette: float = 0.0      # w: the samples' scores add w × the silhouette mismatch (``Objective.silhouette_of``:
                                 # foreground left uncovered plus background covered) where the frame has a
                                 # foreground map (0: the edge-only score alone, as the paper)
    chamfer_score: float = 0.0   # w: the samples' scores add w × the chamfer term (``Objective.chamfer_of``: the
                                 # foreground's outline points to the nearest contour) where the frame has a
                                 # foreground map (0: none; session 26)
    limb_search: int = 0         # n > 0: the best optimised hypothesis also gets, for every limb (an arm's shoulder
                                 # and elbow, a leg's hip and knee), n samples that redraw that limb's angles alone
                                 # (``limb_samples``), scored and pruned with the others (0: none, as the paper)
    limb_sigma: float = 0.5      # σ (radians) of the limb search's Gaussian half around the current angles; the
                                 # other half is uniform over the joint limits
    seed: int = 0                # of the limb search's random draws (a run is reproducible)
    estimate_by: str = "cost"    # the frame's estimate: the optimised hypothesis of least full ``cost`` (the paper),
                                 # or of least sample ``score`` (step 4's: edge-only cost plus the silhouette's and
                                 # the chamfer's shares, which see a limb the full cost prefers lost; a body's
                                 # default in ``torchtrack.track.run``; ``memory`` then plays no part in it)


@dataclass
class FrameResult:
    """What one frame produced: the optimised pool, its costs and σ's, and the next pool."""

    x: torch.Tensor              # (k, D) optimised hypotheses
    cost: torch.Tensor           # (k,) their full cost
    sigmas: torch.Tensor         # (k, ns) σ_j of the directions sampled
    best: int                    # index of the estimate in x
    next_pool: torch.Tensor      # (k', D)
    next_cost: torch.Tensor      # (k',) the kept samples' scores (edge-only cost, plus the silhouette's share)
    extra: dict = field(default_factory=dict)


def uncertain_directions(H: torch.Tensor, metric: torch.Tensor, ns: int):
    """Generalised eigen-decomposition ``H v = λ W v`` (Fig. 4).

    Args:
        H: (B, F, F) symmetric PSD Hessians. metric: W, either (F,) its diagonal or (B, F, F)
            symmetric positive definite matrices (``joint_metric``). ns: directions wanted.

    Returns:
        λ (B, ns) ascending (most uncertain first) and v (B, ns, F), W-orthonormal directions.
    """
    ns = min(ns, H.shape[-1])
    if metric.dim() == 3:                        # W = C Cᵀ: eigh of C⁻¹ H C⁻ᵀ, v = C⁻ᵀ u
        C = torch.linalg.cholesky(0.5 * (metric + metric.transpose(1, 2)))
        Y = torch.linalg.solve_triangular(C, H, upper=False)                       # C⁻¹ H
        A = torch.linalg.solve_triangular(C, Y.transpose(1, 2), upper=False)       # C⁻¹ H C⁻ᵀ
        lam, U = torch.linalg.eigh(0.5 * (A + A.transpose(1, 2)))
        V = torch.linalg.solve_triangular(C.transpose(1, 2), U[:, :, :ns], upper=True)
        return lam[:, :ns], V.transpose(1, 2)
    s = metric.rsqrt()
    Hn = H * s[None, :, None] * s[None, None, :]
    Hn = 0.5 * (Hn + Hn.transpose(1, 2))
    lam, U = torch.linalg.eigh(Hn)                                   # ascending
    return lam[:, :ns], (U[:, :, :ns] * s[None, :, None]).transpose(1, 2)


def joint_metric(model, x: torch.Tensor, free: torch.Tensor, layout_metric: torch.Tensor,
                 floor: float = 1e-6) -> torch.Tensor:
    """(B, F, F) a metric on the free columns from the motion of the body's 3D joints (beyond the
    paper): ``W = JᵀJ / J_n + floor · diag(layout_metric)``, J (B, 3 J_n, F) the Jacobian of the
    model's J_n joint positions (metres) at x (B, D). A step δ then has ``δᵀWδ`` ≈ the mean squared
    displacement of the joints, so that the eigenproblem's most uncertain directions are those that
    move the joints most per unit of cost (a limb's depth flip), not those that move no joint at
    all (a forearm's roll about its own axis, a hand's flex), which the layout's flat metric
    ranks alike. The floor (in units of the layout metric) keeps W positive definite."""
    from ..ik import _joint_jacobian
    _, J = _joint_jacobian(model, x, list(range(len(model.joint_names))))    # (B, J_n, 3, D)
    fidx = torch.nonzero(free.to(x.device)).squeeze(1)
    Jf = J.index_select(-1, fidx).reshape(x.shape[0], -1, fidx.numel())
    W = Jf.transpose(1, 2) @ Jf / J.shape[1]
    return W + torch.diag_embed(floor * layout_metric.to(W)).expand_as(W)


def dynamics_precision(metric: torch.Tensor, free: torch.Tensor, sigma: float, n_nodes: int,
                       root: torch.Tensor | None = None, root_sigma: float = 0.0):
    """(D,) precision of the dynamical prior (σ in metric units on the free columns, zero
    elsewhere; ``root_sigma`` instead on the free columns of the (D,) mask ``root``, when > 0),
    scaled like the objective (a per-node average), or None when σ is 0 (and root_sigma too)."""
    if not sigma and not (root_sigma and root is not None):
        return None
    fr = free.to(metric.device)
    if not (root_sigma and root is not None):
        return torch.where(fr, metric / (sigma ** 2 * n_nodes), torch.zeros_like(metric))
    s2 = torch.where(root.to(metric.device), torch.full_like(metric, float(root_sigma) ** 2),
                     torch.full_like(metric, float(sigma) ** 2))
    keep = fr & (s2 > 0)
    return torch.where(keep, metric / (s2.clamp_min(1e-30) * n_nodes), torch.zeros_like(metric))


def prune(x: torch.Tensor, cost: torch.Tensor, k: int, metric: torch.Tensor, min_separation: float,
          periodic: torch.Tensor | None = None, points: torch.Tensor | None = None,
          min_point_separation: float = 0.0):
    """The k lowest-cost rows of x (S, D), skipping rows closer than ``min_separation`` in the
    metric to a row already kept. ``periodic`` (D,) bool: angles compared modulo 2π (the root's
    heading: x and x + 2π are one pose). ``points`` (S, P, 3), e.g. each row's 3D joints: a row
    whose points lie within ``min_point_separation`` (RMS over the P points) of a kept row's is a
    duplicate too. Returns the kept indices (≤ k), in cost order."""
    order = torch.argsort(torch.where(torch.isfinite(cost), cost, torch.full_like(cost, float("inf"))))
    xs = x[order]
    d2 = (wrap_periodic(xs.unsqueeze(1) - xs.unsqueeze(0), periodic) ** 2 * metric).sum(-1)   # (S, S)
    close = d2 < min_separation ** 2
    if points is not None and min_point_separation > 0:
        ps = points[order]
        p2 = ((ps.unsqueeze(1) - ps.unsqueeze(0)) ** 2).sum(-1).mean(-1)                      # (S, S)
        close = close | (p2 < min_point_separation ** 2)
    keep = torch.zeros(len(order), dtype=torch.bool, device=x.device)
    blocked = torch.zeros_like(keep)
    # a greedy pass over at most S candidates (S = k (1 + 2 ns pf), a few dozen): the loop is over
    # pruning decisions, not over hypotheses' computations
    for i in range(len(order)):
        if int(keep.sum()) >= k:
            break
        if not bool(blocked[i]):
            keep[i] = True
            blocked |= close[i]
    return order[keep]


LIMB_JOINTS = (("shoulder", "elbow"), ("hip", "knee"))


def limb_columns(layout, free: torch.Tensor) -> list[torch.Tensor]:
    """The free columns of each limb of ``layout`` (an arm: ``{l,r}_shoulder_*`` and
    ``{l,r}_elbow_*``; a leg: ``{l,r}_hip_*`` and ``{l,r}_knee_*``), as index tensors; limbs
    with no free column are left out."""
    out = []
    for side in "lr":
        for joints in LIMB_JOINTS:
            cols = [i for i, n in enumerate(layout.names) if bool(free[i])
                    and any(n.startswith(f"{side}_{j}_") for j in joints)]
            if cols:
                out.append(torch.tensor(cols, dtype=torch.long))
    return out


def limb_samples(x: torch.Tensor, limbs: list[torch.Tensor], n: int, lower: torch.Tensor, upper: torch.Tensor,
                 sigma: float, generator: torch.Generator) -> torch.Tensor:
    """(len(limbs) · n, D) copies of one pose x (D,), each with one limb's columns redrawn: the
    first ⌈n/2⌉ of each limb from a Gaussian of ``sigma`` around x (clamped to the bounds), the
    rest uniformly within the bounds ``lower``, ``upper`` (D,). Beyond the paper, and meant for a
    limb that the local search lost (drawn over the background or the torso, the image's limb left
    uncovered) far outside the σ's of Fig. 4's directions: redrawn over its whole range, a sample
    near the image's limb should score well and be kept by ``prune``. Measured (README, *Session
    28*), the samples kept are mostly limbs folded out of sight, which eq. 5 charges less than a
    visible limb a few degrees off; ``MHTConfig.limb_search`` is off by default. The draws are on
    the CPU from ``generator`` (reproducible), then moved to x's device."""
    if n <= 0 or not limbs:
        return x.new_zeros(0, x.shape[-1])
    ng = (n + 1) // 2
    rows = []
    lo, hi = lower.to(x), upper.to(x)
    for cols in limbs:
        c = cols.to(x.device)
        k = c.numel()
        g = torch.randn(ng, k, generator=generator, dtype=torch.float64).to(x)
        u = torch.rand(n - ng, k, generator=generator, dtype=torch.float64).to(x)
        l, h = lo.index_select(0, c), hi.index_select(0, c)
        vals = torch.cat([x.index_select(0, c) + sigma * g, l + u * (h - l)])
        r = x.expand(n, -1).clone()
        r[:, c] = torch.maximum(torch.minimum(vals, h), l)
        rows.append(r)
    return torch.cat(rows)


def carry(layout, result: FrameResult, start: torch.Tensor):
    """What the next frame takes from this frame's ``result`` (of a pool that started the frame at
    ``start`` (k, D), before the velocity prediction).

    Returns the next pool (k', D), headings in [−π, π); each row's previous pose (k', D), whose
    image points the flow term moves on (the optimum the row was drawn from; a kinematic jump's
    own pose); and each row's velocity (k', D): the motion over this frame of the hypothesis it
    was drawn from (its optimum minus its start, headings modulo 2π), so that every lineage is
    predicted by its own motion, not by the estimate's, which jumps when the estimate changes
    lineage."""
    parent = result.extra["parent"]
    prev = result.extra["prev"] if "prev" in result.extra else result.x[parent]
    if "source" in result.extra:                 # rows that did not come from the same row of start
        start = start[result.extra["source"]]
    velocity = layout.difference(result.x, start)[parent]
    return layout.canonical(result.next_pool), prev, velocity


def lineage_rows(costs, parents) -> list[int]:
    """The rows, frame by frame, of the lineage that ends in the last frame's least-cost
    hypothesis: costs[t] (k_t,), parents[t] (k_t,) the row of frame t − 1 each row of frame t
    descends from (parents[0] unused). An offline estimate (``track --estimate lineage``): one
    consistent history, chosen with the whole sequence seen, instead of each frame's least cost."""
    i = int(torch.as_tensor(costs[-1]).argmin())
    rows = [i]
    for t in range(len(costs) - 1, 0, -1):
        i = int(parents[t][i])
        rows.append(i)
    return rows[::-1]


class MultipleHypothesisTracker:
    """Track a body through frames with the algorithm of Fig. 4.

    Args:
        model, camera: body model and camera.
        config: ``MHTConfig``; cost: ``CostConfig``.
        free: (D,) bool, the columns tracked (default x_a).
    """

    def __init__(self, model, camera, config: MHTConfig | None = None, cost: CostConfig | None = None,
                 free: torch.Tensor | None = None):
        self.model, self.camera = model, camera.to(dtype=model.dtype, device=model.device)
        self.cfg = config or MHTConfig()
        self.cost_cfg = cost or CostConfig()
        L = model.layout
        self.free = (L.mask("x_a") if free is None else free).to(torch.bool)
        kw = dict(dtype=model.dtype, device=model.device)
        self.lower, self.upper = L.lower.to(**kw), L.upper.to(**kw)
        self.metric = L.metric(**kw)
        self.wf = self.metric[self.free.to(model.device)]
        self.flow_gate = None        # (k, P) with ``flow_support``: the next pool's per-part flow weights
        self.root_t = L.root_translation().to(model.device)
        if self.cfg.estimate_by not in ("cost", "score"):
            raise ValueError(f"MHTConfig.estimate_by must be 'cost' or 'score', got {self.cfg.estimate_by!r}")
        self.limbs = limb_columns(L, self.free)
        self.generator = torch.Generator().manual_seed(int(self.cfg.seed))

    def step(self, pool: torch.Tensor, features, prev_pool: torch.Tensor | None = None,
             pool_score: torch.Tensor | None = None) -> FrameResult:
        """One frame: optimise ``pool`` (k, D) on ``features``, sample, score, prune.

        ``pool_score`` (k,): the pool's lineage scores (``extra["next_score"]`` of the previous
        frame), used when ``memory`` > 0."""
        cfg, m = self.cfg, self.model
        source, fevals = None, 0
        if cfg.flow_proposal and cfg.sample and pool.shape[0] >= 2 and prev_pool is not None and features.has_flow:
            # a flow proposal: the first (best-scored) row moved by the observed flow alone
            k = pool.shape[0]
            pp = prev_pool.expand(k, -1) if prev_pool.shape[0] == 1 else prev_pool
            fobj = Objective(m, self.camera, features, self.cost_cfg, x_prev=pp[:1])
            fit = minimize(BodyProblem(fobj, flow_only=True), pool[:1], self.lower, self.upper, self.metric, self.free,
                           OptimOptions(max_iter=cfg.flow_proposal))
            source = torch.arange(k, device=pool.device)
            source[-1] = 0
            pool, prev_pool, fevals = torch.cat([pool[:-1], fit.x]), pp[source], fobj.evaluations
            if pool_score is not None and pool_score.shape[0] == k:
                pool_score = pool_score[source]
        prec = dynamics_precision(self.metric, self.free, cfg.dynamics, m.n_nodes, self.root_t, cfg.root_dynamics)
        gate = self.flow_gate
        if prev_pool is None or gate is None or gate.shape[0] != prev_pool.shape[0]:
            gate = None
        elif source is not None:
            gate = gate[source]
        obj = Objective(m, self.camera, features, self.cost_cfg, x_prev=prev_pool,
                        prior_mean=None if prec is None else pool, prior_precision=prec, flow_gate=gate)
        res = minimize(BodyProblem(obj), pool, self.lower, self.upper, self.metric, self.free,
                       OptimOptions(max_iter=cfg.iterations, trial_scales=tuple(cfg.trial_scales),
                                    trial_pick=cfg.trial_pick, ftol=cfg.ftol))
        x, cost = res.x, res.cost
        self.flow_gate = None
        acc = cost if pool_score is None or not cfg.memory else cfg.memory * pool_score.to(cost) + cost
        if prec is not None:                     # σ's and sample scores from the image alone
            res.H = res.H - torch.diag_embed(prec[self.free.to(prec.device)]).unsqueeze(0)
            obj.prior_mean = obj.prior_precision = None
        best = int(torch.argmin(acc))
        ns = cfg.directions if cfg.sample else 0
        sig = x.new_zeros(x.shape[0], max(ns, 0))
        if not cfg.sample:                                               # the single-hypothesis tracker
            return FrameResult(x, cost, sig, best, x[best:best + 1].clone(), cost[[best]],
                               {"evaluations": obj.evaluations, "next_score": acc[[best]],
                                "parent": torch.tensor([best], device=x.device)})
        if ns == 0:                                                      # no sampling: the optima go on
            return FrameResult(x, cost, sig, best, x.clone(), cost.clone(),
                               {"evaluations": obj.evaluations, "next_score": acc.clone(),
                                "parent": torch.arange(x.shape[0], device=x.device)})
        n_nodes = m.n_nodes
        joints = cfg.sample_metric == "joints"
        W = joint_metric(m, x, self.free, self.wf) if joints else self.wf
        lam, V = uncertain_directions(res.H * n_nodes, W, ns)                # Hessian of the total cost
        sig = lam.clamp_min(1e-12).rsqrt().clamp(max=cfg.max_joint_sigma if joints else cfg.max_sigma)  # (k, ns)
        if joints:                               # σ in metres; and no step over max_sigma in the layout metric
            step = sig * ((V * V * self.wf).sum(-1)).sqrt()
            sig = sig * (cfg.max_sigma / step.clamp_min(1e-12)).clamp(max=1.0)
        p = torch.cat([torch.arange(-cfg.factor, 0), torch.arange(1, cfg.factor + 1)]).to(x)   # (2 pf,)
        steps = (p.view(1, 1, -1, 1) * sig.unsqueeze(-1).unsqueeze(-1) * V.unsqueeze(2))      # (k, ns, 2pf, F)
        samples = x.unsqueeze(1).unsqueeze(1).expand(-1, steps.shape[1], steps.shape[2], -1).clone()
        fr = self.free.to(x.device)
        samples[..., fr] = samples[..., fr] + steps
        samples = torch.cat([x, samples.reshape(-1, x.shape[1])])          # the optima first
        own = torch.arange(x.shape[0], device=x.device)
        parent = torch.cat([own, own.repeat_interleave(steps.shape[1] * steps.shape[2])])    # of each sample row
        n_regular = samples.shape[0]
        if cfg.jumps:                                                    # kinematic jumps (beyond the paper)
            top = torch.argsort(acc)[:cfg.jumps]
            jx, jp = kinematic_jumps(m, self.camera, x[top], self.free)
            samples, parent = torch.cat([samples, jx]), torch.cat([parent, top[jp]])
        if cfg.limb_search > 0:                  # limb search (beyond the paper): the best's limbs redrawn
            lx = limb_samples(x[best], self.limbs, cfg.limb_search, self.lower, self.upper, cfg.limb_sigma,
                              self.generator)
            samples = torch.cat([samples, lx])
            parent = torch.cat([parent, torch.full((lx.shape[0],), best, dtype=parent.dtype, device=parent.device)])
        samples = torch.maximum(torch.minimum(samples, self.upper), self.lower)
        ev = obj.evaluate(samples, edge_only=True)                    # the optima are its first rows
        scores, support = ev.cost, None
        if cfg.silhouette > 0:
            sil = obj.silhouette_of(ev)
            if sil is not None:
                scores = scores + cfg.silhouette * sil
        if cfg.chamfer_score > 0:
            ch = obj.chamfer_of(ev)
            if ch is not None:
                scores = scores + cfg.chamfer_score * ch
        if cfg.flow_support > 0:                 # each optimum's parts' edge support, from the same scoring
            support = obj.support_of(ev)[:x.shape[0]] ** cfg.flow_support
        if cfg.estimate_by == "score":           # the optima are the first rows of the scored samples
            best = int(torch.argmin(scores[:x.shape[0]]))
        pts = m.joints(samples) if cfg.min_joint_separation > 0 else None
        keep = prune(samples, scores, cfg.hypotheses, self.metric, cfg.min_separation, m.layout.periodic,
                     pts, cfg.min_joint_separation)
        # the pose whose image points the flow term moves on to the next frame: a sample's optimum,
        # but a jump's or a limb sample's own pose (its nodes lie elsewhere on the limb than its parent's)
        own = (keep >= n_regular) if cfg.sample_flow_from == "parent" else torch.ones_like(keep, dtype=torch.bool)
        prev = torch.where(own.unsqueeze(-1), samples[keep], x[parent[keep]])
        if support is not None:
            self.flow_gate = support[parent[keep]]          # the parts of each kept row's previous pose
        extra = {"samples": samples.shape[0], "evaluations": obj.evaluations + fevals,
                 "next_score": acc[parent[keep]], "prev": prev, "parent": parent[keep]}
        if source is not None:
            extra["source"] = source
        return FrameResult(x, cost, sig, best, samples[keep], scores[keep], extra)
