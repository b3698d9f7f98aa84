"""Inverse kinematics on the bounded optimiser: fit the body model to 3D joint positions, or to
2D joint positions through a camera, with joint limits and mirrored left/right proportions.

Initialisation (§5) and retargeting of motion capture use these. Residuals are the model's
joints minus the targets; their Jacobian is the closed-form derivative of the joint frames'
positions (the same geometric Jacobian as ``BodyModel.part_jacobian``), so a fit costs a few
forward-kinematics passes per iteration.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch

from .camera import Camera
from .errors import InputError
from .model import BodyModel
from .model.kinematics import ROOT_ROTATION, TILT
from .optim import LeastSquares, OptimOptions, OptimResult, minimize


def _joint_index(model: BodyModel, names: Sequence[str] | None) -> list[int]:
    if names is None:
        return list(range(len(model.joint_names)))
    out = []
    for n in names:
        if n not in model.joint_names:
            raise InputError(f"unknown joint name '{n}' (the {model.name} model has: {', '.join(model.joint_names)})")
        out.append(model.joint_names.index(n))
    return out


def _targets(model: BodyModel, target, J: int, k: int, weights):
    """Targets as (B, J, k) with NaN (missing) rows zeroed, their validity (B, J) and the square
    roots of the per-joint weights (B, J, 1), zero where missing."""
    target = torch.as_tensor(target, dtype=model.dtype, device=model.device)
    if target.ndim == 2:
        target = target.unsqueeze(0)
    if target.shape[1:] != (J, k):
        raise InputError(f"targets must be (B, {J}, {k}), got {tuple(target.shape)}")
    valid = torch.isfinite(target).all(-1)
    tgt = torch.where(valid.unsqueeze(-1), target, torch.zeros_like(target))
    w = torch.ones(J, dtype=model.dtype, device=model.device) if weights is None else \
        torch.as_tensor(weights, dtype=model.dtype, device=model.device)
    return target.shape[0], valid, tgt, (w * valid).sqrt().unsqueeze(-1)


def mirror_ties(model: BodyModel, free: torch.Tensor, groups=("x_i", "x_d")) -> torch.Tensor:
    """(T, 2) (left, right) column pairs of the given groups to tie, both free; right follows left."""
    L = model.layout
    g = L.mask(*groups)
    pairs = [(i, j) for i, j in L.mirror_pairs.tolist() if g[i] and free[i] and free[j]]
    return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2)


def free_mask(model: BodyModel, free) -> torch.Tensor:
    """A (D,) bool mask from a mask or from group/kind names (e.g. ``("x_a",)``, ``("x_a", "x_i")``)."""
    if isinstance(free, torch.Tensor):
        return free.to(torch.bool).cpu()
    return model.layout.mask(*free)


def _joint_jacobian(model: BodyModel, x: torch.Tensor, idx: list[int] | None = None,
                    frames: torch.Tensor | None = None):
    """Joints (B, J, 3) and their Jacobian (B, J, 3, D): of the model's joints ``idx``, or of
    chain frames ``frames`` (indices into the pytorch-kinematics frames)."""
    T = model.frames(x)
    frames = model._joint_frame[idx] if frames is None else frames
    S = model._spatial_jacobian(T, frames)                               # (B, J, 6, Dk)
    J = model._to_columns(S[..., :3, :], None)                           # (B, J, 3, D)
    return T[frames, :, :3, 3].transpose(0, 1), J


def _jacobian_3d(model, idx, t, w, frames=None):
    """Residuals (j − t)·w flattened (B, 3J) and their Jacobian (B, 3J, D) of 3D targets t."""
    def jac(x):
        j, J = _joint_jacobian(model, x, idx, frames)
        r = ((j - t) * w).reshape(x.shape[0], -1)
        return r, (J * w.unsqueeze(-1)).reshape(x.shape[0], -1, model.dim)
    return jac


def _jacobian_2d(model, cam, idx, t, w):
    """Residuals (π(j) − t)·w flattened (B, 2J) and their Jacobian (B, 2J, D) of 2D targets t."""
    def jac(x):
        j, J = _joint_jacobian(model, x, idx)
        uv, _ = cam.project(j)
        A = cam.project_jacobian(j)                                        # (B, J, 2, 3)
        r = ((uv - t) * w).reshape(x.shape[0], -1)
        return r, ((A @ J) * w.unsqueeze(-1)).reshape(x.shape[0], -1, model.dim)
    return jac


def fit_joints_3d(model: BodyModel, target: torch.Tensor, joint_names: Sequence[str] | None = None,
                  x0: torch.Tensor | None = None, free=("x_a",), mirror: bool = True, weights=None,
                  robust: str = "gaussian", sigma: float = 0.02, prior_weight: float = 1.0,
                  options: OptimOptions | None = None) -> OptimResult:
    """Fit x so that the model's joints match 3D targets (world coordinates, metres).

    Args:
        model: the body model.
        target: (B, J, 3) or (J, 3) joint positions, in the order of ``joint_names`` (default the
            model's ``joint_names``). NaN targets are ignored (missing joints).
        x0: (B, D) or (D,) start (default: the layout's default, rooted at the targets' first joint).
        free: the columns to fit (mask or group names); mirrored x_i/x_d stay equal left and right
            when ``mirror``.
        weights: (J,) per-joint weights.
        robust, sigma: error distribution of the residuals (metres).
        prior_weight: weight of the soft box keeping x_i, x_d in their prior intervals.

    Returns:
        ``OptimResult`` (``x`` has the mirrored followers filled in).
    """
    idx = _joint_index(model, joint_names)
    B, valid, tgt, wv = _targets(model, target, len(idx), 3, weights)
    if x0 is None:
        x0 = model.layout.vector(batch=B, dtype=model.dtype, device=model.device)
        root = tgt[:, 0] if valid[:, 0].all() else model.joints(x0)[:, 0]
        for k, name in enumerate(("root_tx", "root_ty", "root_tz")):
            x0[:, model.layout.index(name)] = root[:, k]
    x0 = torch.atleast_2d(torch.as_tensor(x0, dtype=model.dtype, device=model.device)).expand(B, -1).clone()

    def make(wts, reps=1):
        return _jacobian_3d(model, idx, tgt.repeat(reps, 1, 1), wts)

    return _staged(model, idx, make, wv, x0, free, mirror, robust, sigma, prior_weight, options)


def fit_joints_2d(model: BodyModel, camera: Camera, target: torch.Tensor, joint_names: Sequence[str] | None = None,
                  x0: torch.Tensor | None = None, free=("x_a",), mirror: bool = True, weights=None,
                  robust: str = "gaussian", sigma: float = 2.0, prior_weight: float = 1.0,
                  options: OptimOptions | None = None, pose_prior: float | None = None,
                  headings: int = 4, all_starts: bool = False, restarts: int = 16,
                  proportion_prior: float | None = None, upright_sigma: float | None = None,
                  pose_robust: float = 0.0) -> OptimResult:
    """Fit x so that the model's joints project onto 2D targets (pixels) through ``camera``.

    Arguments as ``fit_joints_3d``, with ``target`` (B, J, 2) or (J, 2) pixels and sigma in
    pixels. Monocular: depth along each limb is ambiguous; the start ``x0`` picks the branch.
    Without ``x0`` the fit starts from the default pose placed by the clicks, facing ``headings``
    directions, and keeps the best (``all_starts``: returns all of them, heading-major,
    (headings·B, D)). ``pose_prior`` σ (radians): a weak pull of the joint angles towards the
    rest pose, which picks the natural one among poses the clicks cannot tell apart; with it the
    proportions x_i are pulled to their defaults with relative σ ``proportion_prior`` (default
    ``PROPORTION_SIGMA``). ``upright_sigma`` (rad): σ of the pull of the root's pitch and roll to
    upright (``rest_prior``; None: its default). ``pose_robust`` c > 0: the joint angles' pull is
    Cauchy rather than quadratic (``rest_prior``).
    ``restarts``: fits from scratch whose worst joint is off by more than 0.05 px are retried from
    random perturbations of their joint angles, root rotation and root position (basin hopping,
    ``_hop``), up to ``HOP_ROUNDS`` rounds with ``restarts``, 2 ×, 3 ×, ... that many, until a
    round helps no fit by 0.01 px (with noisy clicks, after the first); 0 turns it off.
    """
    idx = _joint_index(model, joint_names)
    cam = camera.to(dtype=model.dtype, device=model.device)
    B, valid, tgt, wv = _targets(model, target, len(idx), 2, weights)
    yaw_starts = 1
    if x0 is None:
        x0 = initial_root_2d(model, cam, tgt, valid, idx)
        yaw_starts = headings
    x0 = torch.atleast_2d(torch.as_tensor(x0, dtype=model.dtype, device=model.device)).expand(B, -1).clone()

    def make(wts, reps=1):
        return _jacobian_2d(model, cam, idx, tgt.repeat(reps, 1, 1), wts)

    if yaw_starts == 1:
        return _staged(model, idx, make, wv, x0, free, mirror, robust, sigma, prior_weight, options, pose_prior,
                       upright_sigma, proportion_prior, pose_robust)
    # the body may face the camera or not: start from four headings, keep the best fit
    L = model.layout
    xs = x0.repeat(yaw_starts, 1)
    for k in range(yaw_starts):
        xs[k * B:(k + 1) * B, L.index("root_yaw")] = k * 2 * math.pi / yaw_starts
    res = _staged(model, idx, lambda w, reps=1: make(w, reps * yaw_starts), wv.repeat(yaw_starts, 1, 1), xs, free,
                  mirror, robust, sigma, prior_weight, options, pose_prior, upright_sigma, proportion_prior, pose_robust)
    if all_starts:
        return res
    best = res.cost.view(yaw_starts, B).argmin(0) * B + torch.arange(B, device=res.cost.device)
    res = OptimResult(res.x[best], res.cost[best], res.g[best], res.H[best], res.iterations[best], res.status[best],
                      res.lam[best], res.free)
    for rnd in range(HOP_ROUNDS):                    # rounds of basin hopping, more restarts each round,
        res, gained = _hop(model, cam, idx, tgt, valid, wv, res, free, mirror, robust, sigma, prior_weight,
                           options, pose_prior, restarts * (rnd + 1), seed=rnd, proportion_prior=proportion_prior,
                           upright_sigma=upright_sigma, pose_robust=pose_robust)
        if not gained:                               # until a round helps no fit (noisy clicks: at once)
            break
    return res


TRANSLATION_HOP = 0.3      # root translation perturbation of a hop, metres per radian of spread
HOP_ROUNDS = 4


def _hop(model, cam, idx, tgt, valid, wv, res, free, mirror, robust, sigma, prior_weight, options, pose_prior,
         restarts: int, tol: float = 0.05, spread: float = 0.35, seed: int = 0,
         proportion_prior: float | None = None, upright_sigma: float | None = None,
         pose_robust: float = 0.0) -> tuple[OptimResult, bool]:
    """Basin hopping for the 2D fits that stop in a local minimum (a joint off by more than
    ``tol`` px): ``restarts`` random perturbations of their joint angles and the root's rotation
    (σ = ``spread`` rad for half of them, 2.5 × that for the others) and of the root's position
    (σ = ``TRANSLATION_HOP`` m per radian of that), all refitted in one batch; a restart replaces a
    fit whose worst joint it improves. Returns the result and whether some fit gained 0.01 px."""
    def worst(x, t, v):
        return ((cam.project(model.joints(x)[:, idx])[0] - t).norm(dim=-1) * v).amax(1)

    if not restarts:
        return res, False
    e = worst(res.x, tgt, valid)
    bad = torch.nonzero(e > tol).flatten()
    if not len(bad):
        return res, False
    L = model.layout
    n = len(bad)
    g = torch.Generator().manual_seed(seed)
    t = tgt[bad].repeat(restarts, 1, 1)
    v = valid[bad].repeat(restarts, 1)
    w = wv[bad].repeat(restarts, 1, 1)
    x0 = res.x[bad].repeat(restarts, 1)                                    # restart-major
    rot = torch.tensor([p in ROOT_ROTATION for p in L.names])
    tr = L.root_translation()
    fm = free_mask(model, free)
    jm = ((L.mask("joint") | rot) & fm).to(x0) + TRANSLATION_HOP * (tr & fm).to(x0)
    # half the restarts near the fit, half further away
    sp = torch.where(torch.arange(restarts * n, device=x0.device) < (restarts // 2) * n, spread, 2.5 * spread)
    x0 = L.clamp(x0 + sp.to(x0)[:, None] * torch.randn(x0.shape, generator=g, dtype=x0.dtype).to(x0.device) * jm)

    r2 = _fit(model, _jacobian_2d(model, cam, idx, t, w), x0, free, mirror, robust, sigma, prior_weight, options, pose_prior,
              upright_sigma, proportion_prior, pose_robust)
    e2, k = worst(r2.x, t, v).view(restarts, n).min(0)
    better = e2 < e[bad]
    pick = (k * n + torch.arange(n, device=k.device))[better]
    rows = bad[better]
    res.x[rows] = r2.x[pick]
    res.cost[rows] = r2.cost[pick]
    return res, bool((e2 < e[bad] - 0.01).any())

TRUNK = ("pelvis", "thorax", "head", "l_shoulder", "r_shoulder", "l_hip", "r_hip")


def spread_frames(n: int, k: int) -> torch.Tensor:
    """Up to k frame indices (long) spread evenly over n frames, first and last included."""
    return torch.linspace(0, n - 1, min(k, n)).round().long().unique()


def fit_proportions(model: BodyModel, joints: torch.Tensor, joint_names: Sequence[str] | None = None,
                    frames: int = 6) -> dict:
    """The proportions x_i (name → value; left and right mirrored) of ``model`` that best fit 3D
    joint positions ``joints`` (T, J, 3) metres (any rigid frame with y down, e.g. camera
    coordinates; ``joint_names``: the J names, default the model's; names the model lacks are
    ignored), from up to ``frames`` frames spread over T: one staged 3D IK fit
    (``fit_joints_3d``, x_a per frame and x_i free), the median of the frames' x_i. Proportions no
    joint depends on (a hand's or a foot's length) keep their defaults. For an oracle (ground
    truth → ``BodyModel.set_proportions``) or a subject measured once."""
    J = torch.as_tensor(joints, dtype=model.dtype, device=model.device)
    if J.ndim == 2:
        J = J.unsqueeze(0)
    if joint_names is not None:
        keep = [i for i, n in enumerate(joint_names) if n in model.joint_names]
        J, joint_names = J[:, keep], [joint_names[i] for i in keep]
    r = fit_joints_3d(model, J[spread_frames(J.shape[0], frames)], joint_names, free=("x_a", "x_i"), mirror=True)
    L = model.layout
    xi = L.mask("x_i")
    v = r.x[:, xi].median(0).values
    return {n: float(a) for n, a in zip([n for n, k in zip(L.names, xi) if k], v)}


def initial_root_2d(model: BodyModel, camera: Camera, target: torch.Tensor, valid: torch.Tensor, idx) -> torch.Tensor:
    """A start for a 2D fit: the default pose placed so that its trunk's image size and position
    match the targets' (depth from the ratio of the model's to the clicks' trunk extent)."""
    L = model.layout
    B = target.shape[0]
    x0 = L.vector(batch=B, dtype=model.dtype, device=model.device)
    j0 = model.joints(x0)[:, idx]                                          # default pose, root at 4 m
    uv0, z0 = camera.project(j0)
    trunk = torch.tensor([model.joint_names[i] in TRUNK for i in idx], device=valid.device)
    if int((valid & trunk).sum(1).min()) >= 3:                            # the trunk's extent hardly
        valid = valid & trunk                                             # depends on the pose
    v = valid.to(target.dtype)
    cnt = v.sum(1).clamp_min(1)
    def spread(u):
        mu = (u * v[..., None]).sum(1) / cnt[:, None]
        return mu, (((u - mu[:, None]) ** 2).sum(-1) * v).sum(1).div(cnt).sqrt()
    mt, st = spread(target)
    m0, s0 = spread(uv0)
    depth = z0.mean(1) * (s0 / st.clamp_min(1e-6)).clamp(0.2, 20)
    if not bool(trunk.any()) and len(idx) >= 2:
        # no trunk (an arm): the depth at which the clicked bones, parallel to the image, have
        # their image lengths (foreshortening only shortens them: the nearest plausible depth)
        L3 = (j0[0, 1:] - j0[0, :-1]).norm(dim=-1).sum()
        l2 = ((target[:, 1:] - target[:, :-1]).norm(dim=-1) * (v[:, 1:] * v[:, :-1])).sum(1)
        depth = (float(camera.K[0, 0]) * L3 / l2.clamp_min(1e-6)).clamp(0.3, 50)
    p_world = camera.unproject(mt, depth)                                 # the clicks' centre
    centre0 = (j0 * v[..., None]).sum(1) / cnt[:, None] - x0[:, [L.index("root_tx"), L.index("root_ty"),
                                                                 L.index("root_tz")]]
    for k, n in enumerate(("root_tx", "root_ty", "root_tz")):
        x0[:, L.index(n)] = p_world[:, k] - centre0[:, k]
    return L.clamp(x0)


LIMB_STARTS = {"shoulder": [(0.0, 0.2), (2.6, 0.0), (0.0, 2.6), (1.4, 0.0)],   # (flex, abd) radians
               "hip": [(0.0, 0.0), (1.4, 0.0), (-0.4, 0.0), (0.7, 0.6)]}


def _staged(model, idx, make, wv, x0, free, mirror, robust, sigma, prior_weight, options,
            pose_prior: float | None = None, upright_sigma: float | None = None,
            proportion_prior: float | None = None, pose_robust: float = 0.0) -> OptimResult:
    """Three stages: (1) the root and spine on the trunk joints, so the limbs do not twist to make
    up for a wrongly turned body; (2) the limbs, from several starting configurations of each
    shoulder and hip (batched), since a 3-DOF Euler joint started hanging down cannot always reach
    a raised target within its limits; each limb then takes the start that fits its own joints
    best; (3) everything from that composite."""
    free = free_mask(model, free)
    names = [model.joint_names[i] for i in idx]
    trunk = torch.tensor([n in TRUNK for n in names], dtype=wv.dtype, device=wv.device)
    L = model.layout
    B = x0.shape[0]
    stage1 = free & (L.mask("root") | torch.tensor([n.startswith(("spine_", "neck_")) for n in L.names]))
    if stage1.any() and (trunk > 0).sum() >= 3:
        j1 = make(wv * trunk[None, :, None])
        x0 = _fit(model, j1, x0, stage1, mirror, robust, sigma, prior_weight, options, pose_prior, upright_sigma,
                  proportion_prior, pose_robust).x
    limbs = [(side, joint, part) for side in "lr" for joint, part in (("shoulder", ("elbow", "wrist")),
                                                                       ("hip", ("knee", "ankle")))
             if f"{side}_{joint}_flex" in L._index and free[L.index(f"{side}_{joint}_flex")]
             and any(f"{side}_{p}" in names for p in part)]
    S = max((len(LIMB_STARTS[j]) for _, j, _ in limbs), default=1)
    if S > 1:
        starts = x0.repeat(S, 1)                                           # (S·B, D), start-major
        for side, joint, _ in limbs:
            cfgs = LIMB_STARTS[joint]
            for k in range(S):
                flex, abd = cfgs[k % len(cfgs)]
                starts[k * B:(k + 1) * B, L.index(f"{side}_{joint}_flex")] = flex
                starts[k * B:(k + 1) * B, L.index(f"{side}_{joint}_abd")] = abd
        starts = L.clamp(starts)
        jS = make(wv.repeat(S, 1, 1), S)
        limbs_only = free & ~stage1 if stage1.any() else free               # the trunk stays as stage 1 put it
        xs = _fit(model, jS, starts, limbs_only, mirror, robust, sigma, prior_weight, options, pose_prior,
                  upright_sigma, proportion_prior, pose_robust).x.view(S, B, -1)
        r = jS(xs.reshape(S * B, -1))[0].view(S, B, len(idx), -1).pow(2).sum(-1)   # (S, B, J) residual²
        best = r.sum(-1).argmin(0)                                          # (B,)
        x0 = xs[best, torch.arange(B)].clone()
        for side, joint, part in limbs:
            cols = [i for i, n in enumerate(L.names) if n.startswith(f"{side}_") and L.kinds[i] == "joint"
                    and (n.startswith(f"{side}_{joint}") or any(n.startswith(f"{side}_{p}") for p in
                                                              {"shoulder": ("elbow", "wrist", "forearm"),
                                                               "hip": ("knee", "ankle")}[joint]))]
            js = [names.index(f"{side}_{p}") for p in part if f"{side}_{p}" in names]
            k = r[:, :, js].sum(-1).argmin(0)                              # this limb's best start
            x0[:, cols] = xs[k, torch.arange(B)][:, cols]
    j2 = make(wv)
    return _fit(model, j2, x0, free, mirror, robust, sigma, prior_weight, options, pose_prior, upright_sigma,
                proportion_prior, pose_robust)


PROPORTION_SIGMA = 0.05    # relative σ of the proportions' pull to their defaults, with a pose prior


def rest_prior(model: BodyModel, pose_prior: float | None = None, upright_sigma: float | None = None,
               prior_weight: float = 1.0, dtype=None, device=None, proportion_prior: float | None = None,
               pose_robust: float = 0.0):
    """The IK fits' prior, ``x (B, D) → (f (B,), ∇f (B, D), diag ∇²f (B, D))``: the layout's soft
    prior box (weight ``prior_weight``), a weak pull of the root's pitch and roll to upright
    (σ ``upright_sigma`` rad; default 5 for a body, 0.3 for an arm's torso), and with
    ``pose_prior`` σ (rad) a pull of the joint angles towards the rest pose and of the proportions
    x_i to their defaults (relative σ ``proportion_prior``, default ``PROPORTION_SIGMA``): among
    poses the clicks cannot tell apart (a limb's depth, a turned body or narrower shoulders) it
    picks the least extreme.

    ``pose_robust`` c > 0 makes the joint angles' pull robust: ``½ c² log(1 + (θ/σ)²/c²)`` per
    angle instead of ``½ (θ/σ)²`` (a Cauchy / Lorentzian prior, quadratic within about c σ of
    rest, logarithmic beyond; its gradient and the Gauss-Newton Hessian carry the IRLS weight
    1 / (1 + (θ/σ)²/c²)). Arms raised sideways (abduction 1.5 rad: 12.5 units quadratic at
    σ = 0.3, 4.0 with c = 2) then no longer cost more than a torso leaned back 40° and bent
    knees, which reproduce the same clicks: README, *Session 23*."""
    L = model.layout
    kw = dict(dtype=dtype or model.dtype, device=device or model.device)
    upright = torch.zeros(L.dim, **kw)                                  # weak: resolves pelvis pitch vs spine
    arm = model.is_arm
    for n in TILT:                                                      # and hips, which joints cannot see
        upright[L.index(n)] = 1.0 / (upright_sigma or (0.3 if arm else 5.0)) ** 2   # an arm's torso: upright
    centre = torch.zeros(L.dim, **kw)
    joint = torch.zeros(L.dim, **kw)                                    # the joint angles' precision
    if pose_prior:
        joint = L.mask("joint").to(upright) / pose_prior ** 2
        xi = L.mask("x_i").to(upright)
        d0 = L.default.to(upright)
        ps = PROPORTION_SIGMA if proportion_prior is None else proportion_prior
        upright = upright + xi / (ps * d0.abs().clamp_min(0.02)) ** 2
        centre = centre + xi * d0
    c2 = float(pose_robust) ** 2
    if not c2:                                                          # quadratic: one precision
        upright, joint = upright + joint, torch.zeros_like(joint)

    def prior(x):
        f, g, h = L.prior_box(x, prior_weight)
        d = x - centre
        f, g, h = f + 0.5 * (upright * d * d).sum(-1), g + upright * d, h + upright
        if c2:
            u2 = joint * d * d                                          # (θ/σ)², 0 off the joints
            w = torch.reciprocal(1.0 + u2 / c2)
            f = f + 0.5 * c2 * torch.log1p(u2 / c2).sum(-1)
            g, h = g + w * joint * d, h + w * joint
        return f, g, h

    return prior


def _fit(model, jacobian, x0, free, mirror, robust, sigma, prior_weight, options,
         pose_prior: float | None = None, upright_sigma: float | None = None,
         proportion_prior: float | None = None, pose_robust: float = 0.0) -> OptimResult:
    L = model.layout
    free = free_mask(model, free)
    ties = mirror_ties(model, free) if mirror else torch.zeros(0, 2, dtype=torch.long)
    if len(ties):
        free = free.clone()
        free[ties[:, 1]] = False

    prior = rest_prior(model, pose_prior, upright_sigma, prior_weight, dtype=x0.dtype, device=x0.device,
                       proportion_prior=proportion_prior, pose_robust=pose_robust)
    prob = LeastSquares(lambda x: jacobian(x)[0], jacobian, robust=robust, sigma=sigma, prior=prior, ties=ties,
                        autograd_free=True)
    opt = options or OptimOptions(max_iter=100, gtol=1e-10)
    res = minimize(prob, x0, L.lower.to(x0), L.upper.to(x0), L.metric(dtype=x0.dtype, device=x0.device), free, opt)
    res.x = prob.tie(res.x)
    return res
