"""Particle filters on the same batched cost: CONDENSATION and the annealed particle filter
(Deutscher et al.), and covariance scaled sampling (Sminchisescu & Triggs' follow-up), all
honouring the joint limits.

The filters themselves (``condensation_step``, ``annealed_step``) are generic: a particle set
(N, D), a cost ``f(x) -> (N,)`` read as a negative log-likelihood, box bounds and a diffusion
standard deviation per parameter; ``tests/test_particles.py`` checks them against the Kalman
filter on a linear-Gaussian model. ``ParticleTracker`` and ``CovarianceScaledTracker`` put them
on the body model's cost (``torchtrack.cost.Objective``), tracking the same columns as the
multiple-hypothesis tracker.

* **CONDENSATION** (Isard & Blake; SIR): resample by the previous weights (systematic), diffuse
  with Gaussian noise, weight by ``exp(-f / T)``; the estimate is the weighted mean.
* **Annealed PF** (Deutscher, Blake & Reid 2000; the HumanEva baseline of Balan et al. 2005 and
  Sigal et al. 2010): M layers per frame, from layer M to 1; each diffuses, weights by
  ``exp(-β_m f)`` with β_m set by bisection so that the survival rate
  ``α_m = 1 / (N Σ w̃²)`` (w̃ normalised) equals ``α`` (≈ 0.5), and resamples. The diffusion
  shrinks per layer: σ_m = σ_0 · α^(k/2) at the k-th layer (covariance × α per layer, Deutscher's
  P_m = α P_{m+1}). The estimate is the weighted mean of the last layer.
* **Covariance scaled sampling** (``CovarianceScaledTracker``): every hypothesis of the pool is
  optimised (the bounded robust optimiser), its covariance H⁻¹ (in the metric W) is inflated by
  ``scale²`` with each σ capped, samples drawn from it are each optimised locally, and the
  optima plus the optimised samples are pruned to k (de-duplicated as in Fig. 4).

Bounds: diffused particles are reflected once at a bound and then clamped, so no particle ever
leaves the box and the density does not pile up on it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..cost import CostConfig, Objective
from ..optim import BodyProblem, OptimOptions, minimize
from .hypotheses import FrameResult, prune, uncertain_directions


# ----------------------------------------------------------------------------- generic filters
def _finite(logw: torch.Tensor) -> torch.Tensor:
    """Log-weights with NaN and ±inf (a non-finite cost) turned into −inf (weight zero)."""
    return torch.where(torch.isfinite(logw), logw, torch.full_like(logw, -math.inf))


def _normalised(logw: torch.Tensor) -> torch.Tensor:
    """w̃ from log-weights (N,); uniform when every weight is zero."""
    w = torch.softmax(_finite(logw), 0)
    return torch.where(torch.isfinite(w).all(), w, torch.full_like(w, 1.0 / w.numel()))


def _randn(shape, like: torch.Tensor, generator=None, uniform: bool = False) -> torch.Tensor:
    """Random numbers like ``like`` (dtype, device), drawn on the generator's device."""
    dev = like.device if generator is None else generator.device
    f = torch.rand if uniform else torch.randn
    return f(shape, generator=generator, dtype=like.dtype, device=dev).to(like.device)


def systematic_resample(logw: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Indices (n,) drawn by systematic resampling from log-weights (N,)."""
    c = torch.cumsum(_normalised(logw), 0)
    c[-1] = 1.0
    u = (_randn((), logw, generator, uniform=True) + torch.arange(n, dtype=logw.dtype, device=logw.device)) / n
    return torch.searchsorted(c, u).clamp_max(logw.numel() - 1)


def reflect_clamp(x: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Reflect x (N, D) once at the bounds, then clamp into [lower, upper]."""
    x = torch.where(x > upper, 2 * upper - x, x)
    x = torch.where(x < lower, 2 * lower - x, x)
    return torch.maximum(torch.minimum(x, upper), lower)


def diffuse(x: torch.Tensor, sigma: torch.Tensor, lower, upper, generator=None) -> torch.Tensor:
    """x + N(0, diag σ²) (σ: (D,) or (N, D)), kept within the bounds."""
    return reflect_clamp(x + _randn(x.shape, x, generator) * sigma, lower, upper)


def weighted_mean(x: torch.Tensor, logw: torch.Tensor) -> torch.Tensor:
    """(D,) Σ w̃ x over particles x (N, D)."""
    return (_normalised(logw)[:, None] * x).sum(0)


def survival_rate(logw: torch.Tensor) -> torch.Tensor:
    """α = 1 / (N Σ w̃²): the effective sample size over N."""
    w = _normalised(logw)
    return 1.0 / (logw.numel() * (w * w).sum(-1))


def anneal_beta(f: torch.Tensor, alpha: float, passes: int = 3, points: int = 33) -> float:
    """β such that weights exp(−β f) have survival rate ``alpha``. The survival rate falls as β
    grows: a grid of log β over [−30, 30] is evaluated at once and narrowed around the crossing
    ``passes`` times (three host reads in all, not one per bisection step)."""
    fin = torch.isfinite(f)
    if not bool(fin.any()):
        return 1.0
    f = torch.where(fin, f, f[fin].max())
    f = f - f.min()
    if float(f.max()) <= 0:
        return 1.0
    lo, hi = -30.0, 30.0                                    # log β
    for _ in range(passes):
        grid = torch.linspace(lo, hi, points, dtype=f.dtype, device=f.device)
        w = torch.softmax(-grid.exp()[:, None] * f[None], 1)                    # (points, N)
        alive = 1.0 / (f.numel() * (w * w).sum(1)) > alpha                      # True, then False
        i = int(alive.sum()) - 1                                                # last grid point above α
        step = (hi - lo) / (points - 1)
        lo, hi = (lo + i * step, lo + (i + 1) * step) if i >= 0 else (lo - step, lo)
    return math.exp(0.5 * (lo + hi))


@dataclass
class PFState:
    """Particles (N, D) and their log-weights (N,) after a frame."""

    x: torch.Tensor
    logw: torch.Tensor


def condensation_step(state: PFState, cost, sigma, lower, upper, temperature: float = 1.0,
                      generator=None) -> tuple[PFState, torch.Tensor, torch.Tensor]:
    """One CONDENSATION frame: resample, diffuse, weight by exp(−f/T).

    Returns the new state, the estimate (D,) (weighted mean) and the particles' costs (N,)."""
    n = state.x.shape[0]
    idx = systematic_resample(state.logw, n, generator)
    x = diffuse(state.x[idx], sigma, lower, upper, generator)
    f = cost(x)
    logw = _finite(-f / temperature)
    return PFState(x, logw), weighted_mean(x, logw), f


def annealed_step(state: PFState, cost, sigma, lower, upper, layers: int = 5, alpha: float = 0.5,
                  generator=None) -> tuple[PFState, torch.Tensor, torch.Tensor, list[float]]:
    """One annealed-PF frame (layers M..1; see the module doc).

    Returns the state after the last layer, the estimate (D,), the last layer's costs (N,) and the β's."""
    n = state.x.shape[0]
    x, logw = state.x, state.logw
    betas = []
    f = None
    for k in range(layers):
        idx = systematic_resample(logw, n, generator)
        s = sigma * (alpha ** (0.5 * k))
        x = diffuse(x[idx], s, lower, upper, generator)
        f = cost(x)
        beta = anneal_beta(f, alpha)
        betas.append(beta)
        logw = _finite(-beta * f)                       # softmax is shift-invariant: no need to subtract min f
    return PFState(x, logw), weighted_mean(x, logw), f, betas


# ------------------------------------------------------------------------------ on the body
@dataclass
class PFConfig:
    """Settings of the particle filters on the body.

    particles: N (per layer for the annealed filter); layers: M; survival: α;
    diffusion: σ_0 in metric units (1 ≈ 0.1 rad or 5 cm); temperature: CONDENSATION's T in
    exp(−f/T), f the total cost (the objective × nodes, a negative log-likelihood);
    hypotheses: how many of the best particles each frame reports; start: ``best`` (every
    particle a copy of the initial pool's best hypothesis) or ``pool`` (its members in turn)."""

    particles: int = 200
    layers: int = 5
    survival: float = 0.5
    diffusion: float = 0.5
    temperature: float = 1.0
    hypotheses: int = 7
    start: str = "best"


class ParticleTracker:
    """CONDENSATION (``method="condensation"``) or the annealed PF (``"apf"``) on the body cost.

    Args:
        model, camera: body model and camera; config: ``PFConfig``; cost: ``CostConfig``;
        free: (D,) bool, the columns filtered (others held at the initial pose's values);
        generator: torch.Generator for reproducible runs.
    """

    def __init__(self, model, camera, method: str = "condensation", config: PFConfig | None = None,
                 cost: CostConfig | None = None, free: torch.Tensor | None = None, generator=None):
        if method not in ("condensation", "apf"):
            raise ValueError(method)
        self.model, self.camera, self.method = model, camera.to(dtype=model.dtype, device=model.device), method
        self.cfg = config or PFConfig()
        self.cost_cfg = cost or CostConfig()
        L = model.layout
        kw = dict(dtype=model.dtype, device=model.device)
        self.free = (L.mask("x_a") if free is None else free).to(torch.bool).to(model.device)
        self.lower, self.upper = L.lower.to(**kw), L.upper.to(**kw)
        scale = L.metric(**kw).rsqrt()
        self.sigma = torch.where(self.free, self.cfg.diffusion * scale, torch.zeros_like(scale))
        self.gen = generator
        self.state: PFState | None = None

    def start(self, pool: torch.Tensor) -> None:
        """Particles from the initial pool (k, D), weights equal: all copies of its best
        hypothesis (``PFConfig.start = "best"``, as the HumanEva baseline starts from one pose), or
        its members in turn (``"pool"``: the depth-flipped alternatives too)."""
        n = self.cfg.particles
        k = 1 if self.cfg.start == "best" else pool.shape[0]
        idx = torch.arange(n, device=pool.device) % k
        x = pool[idx].clone()
        self.state = PFState(x, torch.zeros(n, dtype=x.dtype, device=x.device))

    def step(self, features, x_prev: torch.Tensor | None = None) -> FrameResult:
        """One frame. ``x_prev``: (1, D) the previous estimate, whose nodes the flow term moves."""
        m, cfg = self.model, self.cfg
        obj = Objective(m, self.camera, features, self.cost_cfg, x_prev=x_prev)
        N = m.n_nodes

        def f(x):
            return obj(x) * N                                   # total cost: −log likelihood
        if self.method == "condensation":
            self.state, est, c = condensation_step(self.state, f, self.sigma, self.lower, self.upper,
                                                   cfg.temperature, self.gen)
            extra = {}
        else:
            self.state, est, c, betas = annealed_step(self.state, f, self.sigma, self.lower, self.upper,
                                                      cfg.layers, cfg.survival, self.gen)
            extra = {"betas": betas}
        est = m.layout.clamp(est)
        ce = obj(est[None]).reshape(1)
        order = torch.argsort(torch.where(torch.isfinite(c), c, torch.full_like(c, math.inf)))[:cfg.hypotheses - 1]
        x = torch.cat([est[None], self.state.x[order]])
        cost = torch.cat([ce, c[order] / N])
        extra["evaluations"] = obj.evaluations
        return FrameResult(x, cost, x.new_zeros(x.shape[0], 0), 0, x, cost, extra)


@dataclass
class CSSConfig:
    """Covariance scaled sampling: k hypotheses, ``samples`` per hypothesis drawn from the
    covariance inflated by ``scale²`` (σ capped at ``max_sigma`` metric units), each optimised for
    ``sample_iterations``; ``iterations`` for the pool itself."""

    hypotheses: int = 7
    samples: int = 3
    scale: float = 4.0
    max_sigma: float = 3.0
    iterations: int = 6
    sample_iterations: int = 3
    min_separation: float = 0.5


class CovarianceScaledTracker:
    """Covariance scaled sampling on the body (see the module doc). Same arguments as
    ``MultipleHypothesisTracker`` with a ``CSSConfig``."""

    def __init__(self, model, camera, config: CSSConfig | None = None, cost: CostConfig | None = None,
                 free: torch.Tensor | None = None, generator=None):
        self.model, self.camera = model, camera.to(dtype=model.dtype, device=model.device)
        self.cfg = config or CSSConfig()
        self.cost_cfg = cost or CostConfig()
        L = model.layout
        kw = dict(dtype=model.dtype, device=model.device)
        self.free = (L.mask("x_a") if free is None else free).to(torch.bool)
        self.lower, self.upper = L.lower.to(**kw), L.upper.to(**kw)
        self.metric = L.metric(**kw)
        self.wf = self.metric[self.free.to(model.device)]
        self.gen = generator

    def step(self, pool: torch.Tensor, features, prev_pool: torch.Tensor | None = None,
             pool_score: torch.Tensor | None = None) -> FrameResult:
        """One frame, as ``MultipleHypothesisTracker.step`` (``pool_score`` is not used)."""
        cfg, m = self.cfg, self.model
        obj = Objective(m, self.camera, features, self.cost_cfg, x_prev=prev_pool)
        prob = BodyProblem(obj)
        res = minimize(prob, pool, self.lower, self.upper, self.metric, self.free, OptimOptions(max_iter=cfg.iterations))
        x, cost = res.x, res.cost
        k, F = x.shape[0], int(self.free.sum())
        # covariance (H in the metric): eigen-directions and σ_j = 1/√λ_j, inflated and capped
        lam, V = uncertain_directions(res.H * m.n_nodes, self.wf, F)              # (k, F), (k, F, F)
        sig = (cfg.scale * lam.clamp_min(1e-12).rsqrt()).clamp(max=cfg.max_sigma)
        z = _randn((k, cfg.samples, F), x, self.gen)
        steps = torch.einsum("ksj,kj,kjf->ksf", z, sig, V)                          # Σ^½ z in parameters
        samples = x.unsqueeze(1).expand(-1, cfg.samples, -1).clone()
        fr = self.free.to(x.device)
        samples[..., fr] = samples[..., fr] + steps
        samples = torch.maximum(torch.minimum(samples.reshape(-1, x.shape[1]), self.upper), self.lower)
        parents = x.repeat_interleave(cfg.samples, 0)
        obj_s = Objective(m, self.camera, features, self.cost_cfg,
                          x_prev=None if prev_pool is None else _nearest(parents, prev_pool))
        rs = minimize(BodyProblem(obj_s), samples, self.lower, self.upper, self.metric, self.free,
                      OptimOptions(max_iter=cfg.sample_iterations))
        allx = torch.cat([x, rs.x])
        allc = torch.cat([cost, rs.cost])
        keep = prune(allx, allc, cfg.hypotheses, self.metric, cfg.min_separation, self.model.layout.periodic)
        best = int(torch.argmin(cost))
        out = FrameResult(x, cost, sig[:, :3], best, allx[keep], allc[keep],
                          {"samples": samples.shape[0], "evaluations": obj.evaluations + obj_s.evaluations})
        if float(allc[keep[0]]) < float(cost[best]):                 # a sample's optimum beat the pool's
            out.x = torch.cat([x, allx[keep[:1]]])
            out.cost = torch.cat([cost, allc[keep[:1]]])
            out.sigmas = torch.cat([out.sigmas, out.sigmas[:1] * 0])
            out.best = x.shape[0]
        return out


def _nearest(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """For each row of x, the nearest row of ref."""
    d = ((x.unsqueeze(1) - ref.unsqueeze(0)) ** 2).sum(-1)
    return ref[d.argmin(1)]
