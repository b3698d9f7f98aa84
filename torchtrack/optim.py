"""Robust, bound-consistent continuous optimisation (§4.1, eqs. 8–11), batched over hypotheses.

``minimize(problem, x0, lower, upper, metric, free)`` runs a damped Newton trust-region method on
B problems at once: every hypothesis has its own damping λ, active set, iteration count and
status; there is no Python loop over hypotheses.

Each iteration, per hypothesis:

1. **Active set** (gradient projection, §4.1): a free variable at its lower bound with g > 0, or at
   its upper bound with g < 0, is held for the step.
2. **Step** (eq. 11): solve ``(H + λ W) δ = −g`` on the other variables (Cholesky; a failed
   factorisation raises λ), then project ``x + δ`` onto the box.
3. **Trust region**: the ratio of actual to predicted decrease, with the projected step, accepts
   the step and shrinks λ (Nielsen's rule), or rejects it and raises λ.
4. **Convergence**: projected gradient (``gtol``), step length in the metric (``xtol``), relative
   decrease (``ftol``), or ``max_iter``.

Bounds are never violated (every iterate is a projection onto the box) and no NaN leaves: NaN
or infinite starting values are replaced by the box's midpoint, a step whose cost or derivatives
are not finite is rejected, and a hypothesis whose linearisation is not finite stops with status
``nonfinite`` at its last finite iterate.

Problems provide ``cost(x) → (B,)`` and ``linearize(x, free) → (f (B,), g (B, F), H (B, F, F))``
over the F free columns; each iteration linearises at its trial point once, and an accepted
trial's derivatives serve the next step. ``LeastSquares`` builds one from residuals (robust, eqs. 8–10);
``BodyProblem`` from the image cost of ``torchtrack.cost.Objective``.

Robust Hessians (eq. 9) are kept positive semi-definite by **clamping**: the second-order factor
``ρ' + 2ρ'' s`` of each residual's Gauss-Newton term is clamped at 0 (a scalar residual), and the
rank-one ``2ρ'' (JᵀΔr)(JᵀΔr)ᵀ`` term of a vector residual is kept only where ρ'' > 0. With the prior's
positive diagonal and λW > 0, the system of eq. 11 is positive definite.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Callable

import torch

from .cost.robust import robust as robust_fn
from .model.body import RigidRows
from .versions import version

STATUS = {0: "running", 1: "gtol", 2: "xtol", 3: "ftol", 4: "max_iter", 5: "lambda_max", 6: "nonfinite"}
RUNNING, GTOL, XTOL, FTOL, MAX_ITER, LAMBDA_MAX, NONFINITE = range(7)


@dataclass
class OptimOptions:
    """Options of ``minimize``.

    Attributes:
        max_iter: iterations (each one linearisation, at the trial point).
        gtol: stop when the projected gradient's largest |g_i| · scale_i is below this.
        xtol: stop when the accepted step's metric length sqrt(δᵀWδ) is below this.
        ftol: stop when an accepted step lowers the cost by less than ftol · (1 + |f|).
        lambda0: initial damping λ (the metric W sets the units).
        lambda_max: stop (status ``lambda_max``) when λ exceeds this.
        accept: minimum ratio of actual to predicted decrease to accept a step.
        trial_scales: the trial steps of each iteration, as multiples of the damped Newton step
            δ(λ). The default ``(1.0,)`` is the one step of eq. 11. With several, e.g.
            ``(1.0, 0.5)``, all of them are linearised in one batched call and each hypothesis
            takes the accepted one of least cost: a parallel backtracking line search, which
            costs one call of T·B rows instead of up to T calls of B rows. The problem's
            ``linearize`` must then take ``rows`` (each row's hypothesis, see
            ``BodyProblem.linearize``). λ shrinks (Nielsen) when the first scale's step is
            taken and doubles when another one is.
        trial_pick: which accepted trial a hypothesis takes: ``least`` (the least cost) or
            ``first`` (the first in ``trial_scales``' order: a backtracking line search that
            shortens the step only where the longer ones were rejected).
    """

    max_iter: int = 20
    gtol: float = 1e-8
    xtol: float = 1e-9
    ftol: float = 1e-12
    lambda0: float = 1e-3
    lambda_max: float = 1e12
    accept: float = 1e-4
    trial_scales: tuple = (1.0,)
    trial_pick: str = "least"


@dataclass
class OptimResult:
    """Per hypothesis: x (B, D), cost (B,), gradient g (B, F) and Hessian H (B, F, F) over the free
    columns at x (what the tracker eigen-decomposes, Fig. 4), iterations (B,), status (B,) long
    (``STATUS`` names it), final λ (B,); ``free`` (D,) bool."""

    x: torch.Tensor
    cost: torch.Tensor
    g: torch.Tensor
    H: torch.Tensor
    iterations: torch.Tensor
    status: torch.Tensor
    lam: torch.Tensor
    free: torch.Tensor
    history: list = field(default_factory=list)

    def status_names(self) -> list[str]:
        return [STATUS[int(s)] for s in self.status]


def _sanitize(x, lower, upper):
    mid = torch.where(torch.isfinite(lower) & torch.isfinite(upper), 0.5 * (lower + upper),
                      torch.where(torch.isfinite(lower), lower, torch.where(torch.isfinite(upper), upper, 0.0)))
    x = torch.where(torch.isfinite(x), x, mid.expand_as(x))
    return torch.maximum(torch.minimum(x, upper), lower)


def _finite_rows(f, g, H):
    """(B,) bool: rows whose f (B,), g (B, F) and H (B, F, F) are all finite, by one sum per row (a
    NaN or an infinity anywhere makes it non-finite; so would entries so large that it overflows)."""
    return torch.isfinite(f + g.sum(1) + H.sum((1, 2)))


def minimize(problem, x0: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor, metric: torch.Tensor | None = None,
             free: torch.Tensor | None = None, options: OptimOptions | None = None,
             callback: Callable | None = None) -> OptimResult:
    """Minimise B bounded problems at once.

    Args:
        problem: has ``cost(x) → (B,)`` and ``linearize(x, free) → (f, g (B, F), H (B, F, F))``;
            a problem whose class sets ``autograd_free = True`` (``BodyProblem``: analytic
            derivatives only) is solved under ``torch.inference_mode()``, which skips autograd's
            per-operation bookkeeping (most of a small pool's cost); its result is returned as
            ordinary tensors (not when x0 requires grad).
        x0: (B, D) starting points (NaN/inf allowed: replaced by the box midpoint).
        lower, upper: (D,) bounds (±inf allowed).
        metric: (D,) diagonal of W (default ones); ``scale = 1/sqrt(W)``.
        free: (D,) bool, the columns to optimise (default all); the others stay at x0.
        options: ``OptimOptions``. callback: called as ``callback(iteration, x, f)``.

    Returns:
        ``OptimResult``.
    """
    if getattr(problem, "autograd_free", False) and not torch.is_inference_mode_enabled() and not (
            isinstance(x0, torch.Tensor) and x0.requires_grad):
        with torch.inference_mode():
            res = _minimize(problem, x0, lower, upper, metric, free, options, callback)
        # clones made outside inference mode are ordinary tensors (in-place ops allowed on them)
        return OptimResult(*(getattr(res, f.name).clone() for f in fields(OptimResult) if f.name != "history"),
                           [h.clone() for h in res.history])
    return _minimize(problem, x0, lower, upper, metric, free, options, callback)


def _minimize(problem, x0, lower, upper, metric, free, options, callback) -> OptimResult:
    opt = options or OptimOptions()
    x0 = torch.atleast_2d(x0)
    B, D = x0.shape
    dt, dev = x0.dtype, x0.device
    lower = lower.to(dtype=dt, device=dev).expand(D)
    upper = upper.to(dtype=dt, device=dev).expand(D)
    free = torch.ones(D, dtype=torch.bool, device=dev) if free is None else free.to(dev)
    W = (torch.ones(D, dtype=dt, device=dev) if metric is None else metric.to(dtype=dt, device=dev))[free]
    scale = W.rsqrt()
    lo, hi = lower[free], upper[free]
    F = int(free.sum())
    fidx = torch.nonzero(free).squeeze(1)                # the free columns (an index: no mask per use)
    x = _sanitize(x0.clone(), lower, upper)
    f, g, H = problem.linearize(x, free)
    ok = _finite_rows(f, g, H)
    status = torch.where(ok, RUNNING, NONFINITE).to(torch.long)
    f = torch.where(ok, f, torch.zeros_like(f))
    g = torch.where(ok[:, None], g, torch.zeros_like(g))
    H = torch.where(ok[:, None, None], H, torch.eye(F, dtype=dt, device=dev).expand(B, F, F))
    lam = torch.full((B,), opt.lambda0, dtype=dt, device=dev)
    nu = torch.full((B,), 2.0, dtype=dt, device=dev)
    iters = torch.zeros(B, dtype=torch.long, device=dev)
    eye = torch.eye(F, dtype=dt, device=dev)
    history = []
    tiny = 1e-12
    n_trials = len(opt.trial_scales)
    if n_trials < 1 or not all(math.isfinite(float(t)) and float(t) > 0 for t in opt.trial_scales):
        raise ValueError(f"OptimOptions.trial_scales must be positive numbers, got {opt.trial_scales!r}")
    if n_trials > 1 and not getattr(problem, "takes_rows", False):
        raise ValueError(f"OptimOptions.trial_scales {opt.trial_scales!r}: several trials need a problem whose "
                         "linearize takes rows (as BodyProblem's)")
    if n_trials > 1:
        trial_scales = torch.tensor([float(t) for t in opt.trial_scales], dtype=dt, device=dev)
        trial_rows = torch.arange(B, device=dev).repeat(n_trials)           # each trial row's hypothesis
        trial_order = torch.arange(n_trials, dtype=dt, device=dev).repeat_interleave(B)
    if opt.trial_pick not in ("least", "first"):
        raise ValueError(f"OptimOptions.trial_pick must be 'least' or 'first', got {opt.trial_pick!r}")
    for it in range(opt.max_iter):
        run = status == RUNNING
        if not bool(run.any()):
            break
        xf = x.index_select(1, fidx)
        held = ((xf <= lo + tiny) & (g > 0)) | ((xf >= hi - tiny) & (g < 0))        # active set
        pg = torch.where(held, 0.0, g)
        conv_g = (pg.abs() * scale).amax(1) < opt.gtol
        status = torch.where(run & conv_g, GTOL, status)
        run = status == RUNNING
        if not bool(run.any()):
            break
        keep = (~held).to(dt)
        A = H * keep[:, :, None] * keep[:, None, :] + torch.diag_embed(lam[:, None] * W + torch.rsub(keep, 1))
        Lc, info = torch.linalg.cholesky_ex(A)
        good = info == 0
        delta = torch.cholesky_solve(-pg.unsqueeze(-1), torch.where(good[:, None, None], Lc, eye)).squeeze(-1)
        delta = torch.where(good[:, None], delta, 0.0)
        if n_trials == 1:
            xtf = torch.maximum(torch.minimum(xf + delta, hi), lo)
            xt = x.index_copy(1, fidx, xtf)
            dp = xtf - xf
            pred = -((g * dp).sum(1) + 0.5 * (dp.unsqueeze(1) @ H @ dp.unsqueeze(-1)).reshape(B))
            ft, gt, Ht = problem.linearize(xt, free)   # the trial's derivatives serve the next step if accepted
        else:                                        # T trials per hypothesis, rows t · B + b
            xtf = torch.maximum(torch.minimum((xf + delta * trial_scales[:, None, None]).reshape(-1, F), hi), lo)
            xt = x.repeat(n_trials, 1).index_copy(1, fidx, xtf)
            dp = xtf - xf.repeat(n_trials, 1)
            Hr = H.repeat(n_trials, 1, 1)
            pred = -((g.repeat(n_trials, 1) * dp).sum(1) + 0.5 * (dp.unsqueeze(1) @ Hr @ dp.unsqueeze(-1)).reshape(-1))
            ft, gt, Ht = problem.linearize(xt, free, rows=trial_rows)
        actual = f.repeat(n_trials) - ft if n_trials > 1 else f - ft
        ratio = actual / torch.where(pred.abs() > 0, pred, tiny)
        step_ok = good.repeat(n_trials) & torch.isfinite(ft) & (pred > 0) & (ratio > opt.accept) & run.repeat(n_trials)
        if n_trials > 1:                             # each hypothesis's accepted trial of least cost (or first)
            key = ft if opt.trial_pick == "least" else trial_order
            score = torch.where(step_ok, key, float("inf")).view(n_trials, B)
            pick = torch.argmin(score, 0) * B + torch.arange(B, device=dev)     # row of the trial taken
            full = pick < B                                                     # the first scale's step
            xt, dp, ft, gt, Ht, actual, ratio, step_ok = (t.index_select(0, pick) for t in (
                xt, dp, ft, gt, Ht, actual, ratio, step_ok))
        step_len = torch.sqrt((dp * dp * W).sum(1))
        # λ update (Nielsen): shrink on success, grow on failure
        shrink = torch.clamp(torch.rsub((2 * ratio.clamp(max=1.0) - 1) ** 3, 1), min=1 / 3)
        if n_trials > 1:                             # another step taken: the first was rejected or costlier
            shrink = torch.where(full, shrink, 2.0)
        lam = torch.where(step_ok, lam * shrink, torch.where(run, lam * nu, lam))
        nu = torch.where(step_ok, 2.0, torch.where(run, nu * 2, nu))
        iters = iters + run.long()
        if bool(step_ok.any()):
            fn, gn, Hn = ft, gt, Ht
            fin = _finite_rows(fn, gn, Hn)
            upd = step_ok & fin
            status = torch.where(step_ok & ~fin, NONFINITE, status)
            small_f = upd & (actual < opt.ftol * (1 + f.abs()))
            x = torch.where(upd[:, None], xt, x)
            f = torch.where(upd, fn, f)
            g = torch.where(upd[:, None], gn, g)
            H = torch.where(upd[:, None, None], Hn, H)
            status = torch.where(upd & (step_len < opt.xtol), XTOL, status)
            status = torch.where((status == RUNNING) & small_f, FTOL, status)
        status = torch.where((status == RUNNING) & (lam > opt.lambda_max), LAMBDA_MAX, status)
        history.append(f.detach().clone())
        if callback:
            callback(it, x, f)
    status = torch.where(status == RUNNING, MAX_ITER, status)
    return OptimResult(x, f, g, H, iters, status, lam, free, history)


# ---------------------------------------------------------------------------- problems
def _per_sample_jacobian(fn, x):
    """∂fn(x)/∂x per row, (B, M, D), by forward mode over a shared offset (rows are independent)."""
    z = torch.zeros(x.shape[1], dtype=x.dtype, device=x.device)
    return torch.func.jacfwd(lambda zz: fn(x + zz))(z)


class LeastSquares:
    """Robust least squares ``f(x) = ½ Σ_k ρ(r_k(x)²)`` (eqs. 8–10), batched.

    Args:
        residual: ``x (B, D) → r (B, M)``.
        jacobian: optional ``x → (r (B, M), J (B, M, D))``; default forward-mode autodiff.
        robust: ``gaussian``, ``lorentzian`` or ``leclerc``; sigma, nu: its σ and ν.
        prior: optional ``x → (f_p (B,), ∇f_p (B, D), diag ∇²f_p (B, D))``.
        ties: (T, 2) long, pairs (master, follower): the follower column always takes the
            master's value (mirrored left/right proportions); only masters may be free.
        autograd_free: residual, jacobian and prior use no autograd (analytic derivatives, or
            forward mode only): ``minimize`` then solves it in inference mode (faster).
        takes_rows: residual, jacobian and prior take a second argument ``rows`` (B,) long or
            None: the problem each row of x belongs to, when x is not the batch itself (several
            trial steps per problem, ``OptimOptions.trial_scales``); None means row b is problem b.
    """

    def __init__(self, residual, jacobian=None, robust="gaussian", sigma=1.0, nu=1.0, prior=None, ties=None,
                 autograd_free: bool = False, takes_rows: bool = False):
        self.residual, self.jacobian = residual, jacobian
        self.autograd_free, self.takes_rows = autograd_free, takes_rows
        self.rho = robust_fn(robust)
        self.sigma, self.nu, self.prior = sigma, nu, prior
        self.ties = None if ties is None or len(ties) == 0 else torch.as_tensor(ties, dtype=torch.long)

    def tie(self, x: torch.Tensor) -> torch.Tensor:
        if self.ties is None:
            return x
        x = x.clone()
        x[:, self.ties[:, 1]] = x[:, self.ties[:, 0]]
        return x

    def _call(self, fn, x, rows):
        return fn(x, rows) if self.takes_rows else fn(x)

    def cost(self, x: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        x = self.tie(x)
        r = self._call(self.residual, x, rows)
        f = 0.5 * self.rho(r * r, self.sigma, self.nu, derivatives=False).rho.sum(1)
        if self.prior is not None:
            f = f + self._call(self.prior, x, rows)[0]
        return f

    def linearize(self, x: torch.Tensor, free: torch.Tensor, rows: torch.Tensor | None = None):
        x = self.tie(x)
        if self.jacobian is not None:
            r, J = self._call(self.jacobian, x, rows)
        else:
            r = self._call(self.residual, x, rows)
            J = _per_sample_jacobian(lambda xx: self._call(self.residual, xx, rows), x)
        if self.ties is not None:                                   # the follower moves with its master
            J = J.clone()
            J[..., self.ties[:, 0]] += J[..., self.ties[:, 1]]
        J = J[..., free]
        R = self.rho(r * r, self.sigma, self.nu)
        f = 0.5 * R.rho.sum(1)
        g = (J * (R.d1 * r).unsqueeze(-1)).sum(1)                   # eq. 8
        w2 = (R.d1 + 2 * R.d2 * r * r).clamp_min(0)                  # eq. 9, clamped
        H = J.transpose(1, 2) @ (J * w2.unsqueeze(-1))
        if self.prior is not None:
            fp, gp, hp = self._call(self.prior, x, rows)
            if self.ties is not None:
                gp = gp.clone()
                gp[:, self.ties[:, 0]] += gp[:, self.ties[:, 1]]
                hp = hp.clone()
                hp[:, self.ties[:, 0]] += hp[:, self.ties[:, 1]]
            f = f + fp
            g = g + gp[:, free]
            H = H + torch.diag_embed(hp[:, free])
        return f, g, H


def weighted_gram(batch: torch.Tensor, rows: torch.Tensor, w: torch.Tensor, B: int) -> torch.Tensor:
    """Σ_k w_k r_k r_kᵀ per hypothesis, (B, F, F), for rows (K, F) of hypotheses ``batch`` (K,),
    sorted by hypothesis: rows are laid out padded per hypothesis and multiplied in one bmm."""
    K, F = rows.shape
    if K == 0:
        return rows.new_zeros(B, F, F)
    counts = torch.bincount(batch, minlength=B)
    R = int(counts.max())
    start = torch.cumsum(counts, 0) - counts
    pos = torch.arange(K, device=rows.device) - start[batch]
    P = rows.new_zeros(B, R, F)
    P[batch, pos] = rows
    Pw = rows.new_zeros(B, R, F)
    Pw[batch, pos] = rows * w[:, None]
    return P.transpose(1, 2) @ Pw


def _robust_weights(coeff: torch.Tensor, R, e: torch.Tensor):
    """The gradient and Gauss-Newton weights (K,), (K,) of scalar residuals e (K,) under
    ``½ c ρ(e²)``: c ρ' e and c (ρ' + 2 ρ'' e²)₊ (the Triggs correction clamped at 0), R the
    ``Rho`` of ρ at e² with its derivatives."""
    return coeff * R.d1 * e, coeff * (R.d1 + 2 * R.d2 * e * e).clamp_min(0)


def _add_scalar_rows(g: torch.Tensor, H: torch.Tensor, rows, batch: torch.Tensor, gw: torch.Tensor,
                     hw: torch.Tensor, B: int):
    """g (B, F) and H (B, F, F) plus Σ_k gw_k r_k and Σ_k hw_k r_k r_kᵀ per hypothesis, for rows r
    (K, F) of hypotheses ``batch`` (K,), or ``RigidRows`` (assembled per part in 6-space first)."""
    if isinstance(rows, RigidRows):
        gr, Hr = rows.gradient_hessian(gw, hw)
        return g + gr, H + Hr
    return g.index_add(0, batch, rows * gw[:, None]), H + weighted_gram(batch, rows, hw, B)


class BodyProblem:
    """The image cost of ``torchtrack.cost.Objective`` as an optimisation problem.

    g and H are assembled from the objective's linearised blocks (eqs. 8–10): per edge candidate
    ``½ π ρ(e²)`` with the rim point's Jacobian, per interior node ``½ κ ρ_f(|Δr|²)`` (and, with
    ``CostConfig.spill_weight``, ``½ w_b ρ_b(D²)``), plus the prior; the association is re-made at every linearisation and held fixed in between.
    """

    autograd_free = True                       # analytic derivatives: ``minimize`` runs it in inference mode
    takes_rows = True                          # linearize(x, free, rows): ``OptimOptions.trial_scales``

    def __init__(self, objective, edge_only: bool = False, flow_only: bool = False):
        self.obj, self.edge_only, self.flow_only = objective, edge_only, flow_only
        self._fidx = None                      # (free mask, its version, its index), made once

    def _free_index(self, free: torch.Tensor, device) -> torch.Tensor:
        c = self._fidx
        if c is None or c[0] is not free or c[1] != version(free):
            c = self._fidx = (free, version(free), torch.nonzero(free.to(device)).squeeze(1))
        return c[2]

    def cost(self, x):
        return self.obj.evaluate(x, edge_only=self.edge_only, flow_only=self.flow_only).cost

    def linearize(self, x, free, rows: torch.Tensor | None = None):
        """f (B,), g (B, F) and H (B, F, F) at x (B, D) over the columns ``free``. ``rows`` (B,)
        long: the hypothesis of the objective's pool that each row of x belongs to (its previous
        pose for the flow term, its prior mean), when x is not that pool itself (several trial
        steps per hypothesis, ``OptimOptions.trial_scales``)."""
        obj = self.obj
        res = obj.evaluate(x, edge_only=self.edge_only, linearize=True, cols=free, flow_only=self.flow_only, rows=rows)
        B, F, N = x.shape[0], int(free.sum()), res.n_nodes
        g = x.new_zeros(B, F)
        H = x.new_zeros(B, F, F)
        E = res.edge
        if E.rows is not None and E.rows.shape[0]:
            a = E.assoc
            R = E.robust                                            # ρ, ρ', ρ'' at e² (linearised)
            e = E.residual
            gc, hc = _robust_weights(E.coeff, R, e)
            gk, hk = a.per_node(gc), a.per_node(hc)                 # Σ_a π ρ' e, per rim point
            if E.outline is not None:                               # the outline's ½ c ρ_s(e_s²), same rows
                es, cs, Rs = E.outline
                go, ho = _robust_weights(cs, Rs, es)
                gk, hk = gk + go, hk + ho
            if E.chamfer is not None and E.chamfer[0].numel():      # outline points on their rim points' rows
                kc, ec, cc, Rc = E.chamfer
                gc, hc = _robust_weights(cc, Rc, ec)
                gk, hk = gk.index_add(0, kc, gc), hk.index_add(0, kc, hc)
            g, H = _add_scalar_rows(g, H, E.rows, a.batch, gk, hk, B)
        Fl = res.flow
        if Fl is not None and Fl.rows is not None and Fl.batch.numel():
            r = Fl.residual
            R = Fl.robust                                           # ρ_f, ρ_f', ρ_f'' at |r|² (linearised)
            # κ [ρ' JᵀJ + 2 ρ''₊ (Jᵀr)(Jᵀr)ᵀ]: three rows per node (the two of J, and Jᵀr), the
            # gradient κ ρ' Jᵀr on the third
            w1, w3 = Fl.coeff * R.d1, 2 * Fl.coeff * R.d2.clamp_min(0)
            if isinstance(Fl.rows, RigidRows):
                Mf = Fl.rows.M                                      # (M, 2, 6)
                Mr = (Mf * r.unsqueeze(-1)).sum(1)                  # (M, 6): Jᵀ r's factor
                rows3 = Fl.rows.combine(torch.stack([Mf[:, 0], Mf[:, 1], Mr], 1).reshape(-1, 6),
                                        Fl.rows.group.repeat_interleave(3))
                _, Hf = rows3.gradient_hessian(None, torch.stack([w1, w1, w3], 1).reshape(-1))
                g, H = g + Fl.rows.combine(Mr).gradient(w1), H + Hf
            else:
                Jf = Fl.rows
                Jr = (Jf * r.unsqueeze(-1)).sum(1)                  # (M, F): Jᵀ r
                g.index_add_(0, Fl.batch, Jr * w1[:, None])
                rows = torch.stack([Jf[:, 0], Jf[:, 1], Jr], 1).reshape(-1, F)
                w = torch.stack([w1, w1, w3], 1).reshape(-1)
                H = H + weighted_gram(Fl.batch.repeat_interleave(3), rows, w, B)
        Sb = res.spill
        if Sb is not None and Sb.rows is not None and Sb.batch.numel():
            gs, hs = _robust_weights(Sb.coeff, Sb.robust, Sb.residual)    # ½ w ρ_b(D²): scalar rows ∂D/∂x
            g, H = _add_scalar_rows(g, H, Sb.rows, Sb.batch, gs, hs, B)
        g, H = g / N, H / N
        gp, hp = res.prior_derivatives
        fidx = self._free_index(free, x.device)
        return res.cost, g + gp.index_select(1, fidx), H + torch.diag_embed(hp.index_select(1, fidx))
