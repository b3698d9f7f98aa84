"""Initialisation from 2D joint clicks on the first frame (§5), and the initial hypothesis pool.

Three stages, each on the bounded optimiser (§4.1):

1. x_a and x_i from the clicks (reprojection error), within the bounds and the prior intervals,
   left and right proportions mirrored (``torchtrack.ik.fit_joints_2d``).
2. The limbs' cross-section sizes (a1, a2 of every part: the "remaining volumetric sizes" of x_d)
   from the image contours, the rest held (``BodyProblem`` on the first frame's edges plus the
   clicks).
3. Everything (x_a, x_i and those sizes) refined together on the same cost.

Monocular depth ambiguity: each clicked limb (upper and lower bone) may point towards or away
from the camera with the same image. Every single-bone depth flip of the stage-1 pose is refitted
(3D IK onto the flipped joints, then the 2D clicks), scored, and the plausible ones (reprojection
within ``flip_tolerance`` px) seed the pool with the best of stage 3; the pool is filled up to k
with samples along the uncertain directions of the best hypothesis's covariance.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..cost import CostConfig, Objective
from ..errors import InputError
from ..ik import TRUNK, _joint_index, _targets, fit_joints_2d, fit_joints_3d, initial_root_2d
from ..model import BodyModel
from ..model.kinematics import ROOT_ROTATION
from ..optim import BodyProblem, LeastSquares, OptimOptions, minimize
from .hypotheses import prune, uncertain_directions
from .jumps import depth_flips


# σ (rad) of a body initialisation's pull of the root's pitch and roll to upright in stage 1
# (``InitConfig.upright_sigma``'s default for a body; before session 11, ``torchtrack.ik.rest_prior``'s
# 5 rad, hardly any pull).
# Session 11 (scripts/track_set.py, one run per sequence, this machine): seen from 9 m (--set far,
# six clips; weak perspective, where the clicks hardly fix the body's lean in depth) the 5 rad fit
# leaned whole bodies back by up to 40° (the punch 293 mm); σ = 0.5 took the six from 184.6 to
# 149.8 mm mean, every one better (frame 0, scripts/init_check.py: 145.2 -> 113.1 mm); at the
# usual distance (--set ten and heldout, 15 bodies) 136.0 -> 136.4 mm, 2D 8.48 -> 7.98 px (frame 0:
# 109.5 -> 109.6 mm). σ = 0.3: far 153.8, usual 141.0 mm (c1615 lost). 1 rad: far frame 0 141.1.
# The body experiment's four seeds, three runs each: 70.0 ± 2.4 -> 71.5 ± 0.3 mm (within the noise).
BODY_UPRIGHT_SIGMA = 0.5

# The size of the body the initialisation's proportion prior pulls to, as a fraction of the model's
# defaults (``InitConfig.size``'s default for a body). A monocular view fixes proportions, not size
# (a larger body further away projects the same), so the prior alone sets the body's size, and with
# it the depth and the root-relative 3D error. The defaults are Drillis and Contini's segment
# ratios for a stature of 1.75 m; the joint-centre skeletons of the 23 motion-capture clips in
# ../shared/data/mocap (``torchtrack.ik.fit_proportions`` on each) are 0.76–0.97 of them (median
# of each clip's median over spine, upper arm, forearm, thigh, shin, neck, clavicle and hip
# width: 0.89; per family Bandai Namco 0.79, CMU 0.81–0.89, FAIR 0.94). Session 14, frame 0
# (scripts/init_check.py --size S): the eight foreign bodies (--set foreign) 115.1 mm at 1.0,
# 106.3 at 0.9, 108.5 at 0.85, 108.7 at 0.8; the same clips on the tracker's own body retargeted to
# each clip's skeleton (--set foreign_own) 116.9 -> 102.2 at 0.9; the body experiment's four seeds
# (rendered at the defaults, with ±mismatch; --set bodies) 37.5 -> 56.1, so the experiment now
# renders its body at this size (``torchtrack.data.experiments``). README, "Body size".
BODY_SIZE = 0.9

# c of stage 1's robust (Cauchy) pull of a body's joint angles to rest (``InitConfig.pose_robust``'s
# default for a body; ``torchtrack.ik.rest_prior``; 0: quadratic, as before session 23). With the
# quadratic pull at σ = 0.3 rad a pose far from rest costs more than other ways to reproduce its
# clicks: FAIR's wave (arms raised sideways) as a body not the tracker's came out with the torso
# leaned back 37° at its extension limit and the knees bent. Session 23 (scripts/init_check.py,
# frame 0, 35 sequences of four sets): c = 2 fixes that lean (4°) and takes the eight foreign
# bodies from 106.2 to 82.5 mm, but the proportions test's body (±2 px clicks) then comes out
# 5.2 % off, over the 5 % asked; c = 3 keeps it at 4.1 % and still takes the foreign bodies to
# 87.7 mm (the wave's lean stays: 35°). README, *Session 23*.
BODY_POSE_ROBUST = 3.0

# the weights of a body's clicked joints in the initialisation's fits (``InitConfig.click_weights``'s
# default; joints not named weigh 1). Where a skeleton or an annotator puts the thorax and the head
# varies (CMU's thorax sits lower on the spine than the model's; a head joint is the head's centre,
# its top or the nose), while the limbs' joints are joint centres everywhere: a thorax clicked low
# leaned the fit's trunk back to its extension limit (the foreign jumping jacks and wave, about 43°).
# Session 27 (scripts/init_check.py, frame 0): weights 1 / 0.1 / 0.01 gave the foreign bodies 87.3 /
# 80.4 / 75.3 mm, the body experiment's seeds 44.8 / 50.2 / 49.6 (seed 1's arm in its other depth
# branch), 15 clips on our own body 84.2 / — / 69.3; tracked (scripts/track_set.py, jittered clicks)
# foreign 121.6 -> 108.7 mm but 6.67 -> 7.61 px, bodies 59.9 -> 72.1 mm but 3.54 -> 3.16 px.
# README, *Session 27*.
CLICK_WEIGHTS: dict = {"thorax": 0.01, "head": 0.01}

# σ of the initialisation's prior on each part's cross-section aspect (``InitConfig.aspect_sigma``,
# ``aspect_problem``; 0: none, the paper)
ASPECT_SIGMA = 0.0


@dataclass
class InitConfig:
    click_sigma: float = 3.0        # px, the clicks' error distribution in stages 2–3
    stage_iterations: int = 6
    flip_tolerance: float = 6.0     # px: a flip whose refit reprojects worse is implausible
    fit_shape: bool = True          # stages 2–3
    # stage 1's pull of the joint angles towards the rest pose (σ, rad) and of the proportions x_i to
    # the defaults (relative σ); None: 0.3 rad and 20 % for a body, whose 15 clicks with left and right
    # mirrored fix its proportions (up to scale), 1 rad and 5 % for an arm, whose three clicks cannot
    pose_prior: float | None = None
    proportion_prior: float | None = None
    # stage 1's joint-angle pull made robust: c of ``torchtrack.ik.rest_prior``'s Cauchy form (0:
    # quadratic); None: ``BODY_POSE_ROBUST`` for a body, 0 for an arm
    pose_robust: float | None = None
    # stage 1's pull of the root's pitch and roll to upright (σ, rad; ``torchtrack.ik.rest_prior``);
    # None: ``BODY_UPRIGHT_SIGMA``; a body's only (an arm's torso is held upright)
    upright_sigma: float | None = None
    # hold the proportions x_i at the model's defaults throughout (known proportions: set them with
    # ``BodyModel.set_proportions``); False: stages 1 and 3 fit them
    hold_proportions: bool = False
    # the size of the body stage 1's proportion prior pulls to and the fits start from, a fraction of
    # the model's default proportions; None: ``BODY_SIZE`` for a body, 1 for an arm (ignored when
    # the proportions are held)
    size: float | None = None
    # σ (relative) of stages 2–3's prior keeping each part's cross-section aspect a2 / a1 at the
    # model's default (``aspect_problem``); None: ``ASPECT_SIGMA`` (0: off, the paper)
    aspect_sigma: float | None = None
    # weights of the clicked joints in a body's fits (joint name → w; a click's squared error is
    # multiplied by w, i.e. its σ divided by √w; joints not named weigh 1); None: ``CLICK_WEIGHTS``
    click_weights: dict | None = None

    def weights(self, model, names) -> list[float]:
        """Per-click weights (J,) for the clicked joints ``names`` of ``model`` (an arm's: all 1)."""
        if model.is_arm:
            return [1.0] * len(names)
        w = CLICK_WEIGHTS if self.click_weights is None else self.click_weights
        return [float(w.get(n, 1.0)) for n in names]

    def aspect(self, model) -> float:
        """σ of the aspect prior for ``model`` (0: none)."""
        return float(ASPECT_SIGMA if self.aspect_sigma is None else self.aspect_sigma)

    def body_size(self, model) -> float:
        """The fraction of the default proportions the initialisation's prior centres on."""
        if self.hold_proportions:
            return 1.0
        if self.size is not None:
            return float(self.size)
        return 1.0 if model.is_arm else BODY_SIZE

    def priors(self, model) -> tuple[float, float]:
        """(pose_prior, proportion_prior) for ``model``."""
        pp = self.pose_prior if self.pose_prior is not None else (1.0 if model.is_arm else 0.3)
        ps = self.proportion_prior if self.proportion_prior is not None else (0.05 if model.is_arm else 0.2)
        return pp, ps

    def robust_pose(self, model, body_fit: bool = False) -> float:
        """c of stage 1's robust joint-angle prior for ``model`` (0: quadratic); ``body_fit``: for
        the full-body fit that places an arm's torso (``arm_from_body``), which takes a body's c."""
        if self.pose_robust is not None:
            return float(self.pose_robust)
        return 0.0 if model.is_arm and not body_fit else BODY_POSE_ROBUST

    def upright(self, model) -> float | None:
        """σ (rad) of stage 1's pull to upright for a body ``model``; None (``rest_prior``'s
        default) for an arm, whose torso the initialisation holds upright itself."""
        if model.is_arm:
            return None
        return BODY_UPRIGHT_SIGMA if self.upright_sigma is None else self.upright_sigma


class SumProblem:
    """The sum of problems (e.g. the image cost, the click reprojection and the aspect prior);
    None among them is left out (a prior that is off)."""

    def __init__(self, *problems):
        self.problems = [p for p in problems if p is not None]

    def cost(self, x):
        return sum(p.cost(x) for p in self.problems)

    def linearize(self, x, free):
        parts = [p.linearize(x, free) for p in self.problems]
        return tuple(sum(q[i] for q in parts) for i in range(3))


def aspect_problem(model, sigma: float) -> LeastSquares | None:
    """A prior keeping each part's cross-section aspect a2 / a1 at the model's default (beyond the
    paper): residuals ``(log a2 − log a1 − log(a2₀ / a1₀)) / σ``, one per part, analytic Jacobian.

    From one view a part's width across the viewing ray (a1 of a torso seen from the front or
    back) is seen and its depth (a2) is not; fitted alone, the seen size grows to fit a wider body
    and the unseen one stays at its default, so the part comes out too flat. With the prior the
    unseen size follows the seen one. (Session 21 suspected the flat torso of the body
    experiment's lag behind the body's turn; with σ = 0.1 the lag did not shrink and the
    experiment's seeds were level, so it is off by default: README, *Session 21*.) ``sigma`` is
    relative (0.1: a 10 % change of the aspect costs as much as a click 1 σ off); returns None for
    σ ≤ 0."""
    if sigma <= 0:
        return None
    L = model.layout
    parts = [p for p in model.part_names if f"{p}.a1" in L.names and f"{p}.a2" in L.names]
    i1 = torch.tensor([L.index(f"{p}.a1") for p in parts], device=model.device)
    i2 = torch.tensor([L.index(f"{p}.a2") for p in parts], device=model.device)
    d = L.default.to(dtype=model.dtype, device=model.device)
    ref = (d[i2] / d[i1]).log()
    rows = torch.arange(len(parts), device=model.device)

    def jac(x):
        a1, a2 = x[:, i1].clamp_min(1e-6), x[:, i2].clamp_min(1e-6)
        r = ((a2 / a1).log() - ref) / sigma                                 # (B, P)
        J = x.new_zeros(x.shape[0], len(parts), x.shape[1])
        J[:, rows, i2] = 1.0 / (sigma * a2)
        J[:, rows, i1] = -1.0 / (sigma * a1)
        return r, J

    return LeastSquares(lambda x: jac(x)[0], jac, autograd_free=True)


def click_targets(model, init, camera):
    """(names, (1, J, 2) targets) from an ``Init``; unknown names raise ``InputError``."""
    names = [n for n in init.joints2d]
    for n in names:
        if n not in model.joint_names:
            raise InputError(f"joint '{n}' is not one of the {model.name} model's joints "
                             f"({', '.join(model.joint_names)})", None, f"joints2d.{n}")
    t = torch.tensor([init.joints2d[n] for n in names], dtype=model.dtype, device=model.device)
    return names, t.unsqueeze(0)


def face_camera(model, camera, x: torch.Tensor) -> torch.Tensor:
    """x (B, D) with the root turned level (pitch and roll 0) and its heading towards the camera
    centre: at zero root angles the body faces −z, so the heading ψ = atan2(−d_x, −d_z) of
    d = centre − root (world, y down) turns its front to the camera."""
    L = model.layout
    x = x.clone()
    p = x[:, [L.index("root_tx"), L.index("root_ty"), L.index("root_tz")]]
    d = camera.center.to(p) - p
    x[:, L.index("root_yaw")] = torch.atan2(-d[:, 0], -d[:, 2])
    x[:, L.index("root_pitch")] = 0.0
    x[:, L.index("root_roll")] = 0.0
    return x


def on_click_ray(model, camera, x: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """x (B, D) with the root moved, at its depth in the camera, onto the viewing ray of pixel uv (2,)."""
    L = model.layout
    x = x.clone()
    cols = [L.index("root_tx"), L.index("root_ty"), L.index("root_tz")]
    depth = camera.to_camera(x[:, cols])[:, 2]                                   # (B,)
    x[:, cols] = camera.unproject(uv.to(x).expand(len(x), 2), depth)
    return x


def euler_yxz(R: torch.Tensor) -> torch.Tensor:
    """(B, 3) (yaw, pitch, roll) of rotations R (B, 3, 3) = R_y(yaw) R_x(pitch) R_z(roll), the
    root's joint order (yaw about the world vertical, then pitch, then roll)."""
    pitch = torch.asin((-R[:, 1, 2]).clamp(-1, 1))
    return torch.stack([torch.atan2(R[:, 0, 2], R[:, 2, 2]), pitch, torch.atan2(R[:, 1, 0], R[:, 1, 1])], -1)


def arm_from_body(model, camera, body_clicks: dict, pose_prior: float = 0.3, proportion_prior: float = 0.2,
                  pose_robust: float = BODY_POSE_ROBUST):
    """A start (1, D) for the arm ``model`` from clicks of the whole body (``body_clicks``: name →
    (u, v), at least three trunk joints and the arm's shoulder): the full body model fitted to them
    (2D IK, four headings, the body's priors) gives the torso's orientation (the thorax frame, in
    which the shoulder's angles act), the shoulder's place, the arm's angles and its bone lengths
    (fixed by the whole skeleton, which the arm's own three clicks cannot do)."""
    body = BodyModel("human", dtype=model.dtype, device=model.device)
    names = [n for n in body_clicks if n in body.joint_names]
    t = torch.tensor([body_clicks[n] for n in names], dtype=model.dtype, device=model.device)[None]
    fit = fit_joints_2d(body, camera, t, names, free=("x_a", "x_i"), mirror=True, pose_prior=pose_prior,
                        proportion_prior=proportion_prior, pose_robust=pose_robust)
    return arm_pose_from_body(model, body, fit.x[:1])


def arm_pose_from_body(model, body, xb: torch.Tensor) -> torch.Tensor:
    """The arm ``model``'s x (B, D) that puts its arm where the full ``body`` model at xb (B, Db) has
    it: the root at the shoulder, turned as the thorax (in whose frame the shoulder's angles act),
    the arm's angles and bone lengths copied by name (joints the body lacks stay at rest)."""
    T = body.frames(xb)
    R = T[body._joint_frame[body.joint_names.index("thorax")], :, :3, :3]          # (B, 3, 3) world
    # the root's frame: the body frames are y up, the world y down (the URDFs turn the first link
    # by π about x), so the thorax's orientation is R_root · diag(1, −1, −1)
    R = R * torch.tensor([1.0, -1.0, -1.0], dtype=R.dtype, device=R.device)
    L, Lb = model.layout, body.layout
    x = L.vector(batch=xb.shape[0], dtype=model.dtype, device=model.device)
    for i, n in enumerate(L.names):                      # the arm's angles and lengths, as the body has them
        if n in Lb._index and L.kinds[i] in ("joint", "proportion"):
            x[:, i] = xb[:, Lb.index(n)]
    sh = T[body._joint_frame[body.joint_names.index(model.joint_names[0])], :, :3, 3]   # the arm's shoulder
    for k, n in enumerate(("root_tx", "root_ty", "root_tz")):
        x[:, L.index(n)] = sh[:, k]
    e = euler_yxz(R)
    for k, n in enumerate(ROOT_ROTATION):
        x[:, L.index(n)] = e[:, k]
    return L.clamp(x)


def _click_problem(model, camera, names, target, sigma, weights=None):
    idx = _joint_index(model, names)
    from ..ik import _joint_jacobian
    cam = camera.to(dtype=model.dtype, device=model.device)
    s = torch.full((len(idx), 1), 1.0 / sigma, dtype=model.dtype, device=model.device)
    if weights is not None:                  # a click's residual scaled by √w
        s = s * torch.as_tensor(weights, dtype=model.dtype, device=model.device).sqrt().unsqueeze(-1)

    def jac(x):
        j, J = _joint_jacobian(model, x, idx)
        uv, _ = cam.project(j)
        A = cam.project_jacobian(j)
        r = ((uv - target) * s).reshape(x.shape[0], -1)
        return r, ((A @ J) * s.unsqueeze(-1)).reshape(x.shape[0], -1, model.dim)

    return LeastSquares(lambda x: jac(x)[0], jac, autograd_free=True)


def initialize_from_clicks(model, camera, features, init, k: int = 7, config: InitConfig | None = None,
               cost: CostConfig | None = None, body_clicks: dict | None = None):
    """The initial pool (≤ k, D) from 2D clicks, and diagnostics.

    Args:
        model, camera: the body model and camera. features: the first frame's ``FrameFeatures``.
        init: ``torchtrack.data.sequence.Init`` (clicked joints, any subset of the model's).
        k: pool size.
        body_clicks: for an arm model, clicks of other body joints (name → (u, v); the 15 joints'
            names). An arm's torso is held upright and facing the camera (``face_camera``); with
            three trunk joints among all the clicks, the shoulder's depth comes from the full body
            fitted to them, and the body's torso orientation and bone lengths (``arm_from_body``)
            make a second set of candidates.

    Returns:
        pool (k', D) sorted by cost (the first is the initial estimate), and a dict of the stage
        results (reprojection errors, number of flips kept).
    """
    cfg = config or InitConfig()
    size = cfg.body_size(model)
    if size == 1.0:
        return _initialize(model, camera, features, init, k, cfg, cost, body_clicks)
    L = model.layout                     # the prior's centre and the fits' start: the defaults × size
    saved = L.default
    L.default = torch.where(L.mask("x_i").to(saved.device), saved * size, saved)
    try:
        return _initialize(model, camera, features, init, k, cfg, cost, body_clicks)
    finally:
        L.default = saved


def _initialize(model, camera, features, init, k, cfg, cost, body_clicks):
    pose_prior, proportion_prior = cfg.priors(model)
    L = model.layout
    names, target = click_targets(model, init, camera)
    weights = cfg.weights(model, names)     # of the clicks, in every fit below
    idx = _joint_index(model, names)
    cam = camera.to(dtype=model.dtype, device=model.device)
    pose = L.mask("x_a")                    # the pose columns the initialisation fits
    lengths = L.mask("x_i")                 # and the proportions
    if cfg.hold_proportions:                # known: held at the model's defaults
        lengths = torch.zeros_like(lengths)
    tops = None                             # the stage-1 fits whose depth flips are tried (default: the best)
    if model.is_arm:
        # an arm's three clicks say nothing of the torso it hangs from: left free, its orientation
        # soaks up the arm's direction (the joint angles' pull to the rest pose makes that cheaper
        # than bending the shoulder), and the shoulder's limits then act about a wrongly turned
        # torso. It is held instead, one torso per start, which tracking keeps: upright and facing
        # the camera, and, with three trunk joints clicked, also as the full body fitted to the
        # clicks has it (whose heading the clicks fix only loosely: narrow shoulders look like a
        # turned trunk), with the body's bone lengths; the image picks among them.
        pose &= ~torch.tensor([n in ROOT_ROTATION for n in L.names])
        clicks = {**(body_clicks or {}), **init.joints2d}
        sh = names.index(model.joint_names[0]) if model.joint_names[0] in names else None
        if sum(n in clicks for n in TRUNK) >= 3 and sh is not None:
            # the shoulder at the body's depth, on its click's viewing ray, and held: how far along
            # the ray it lies the arm's clicks cannot say (left free, the fit slides it towards the
            # camera, where the arm can point at the camera and keep its angles near rest)
            xb = on_click_ray(model, cam, arm_from_body(model, cam, clicks, pose_robust=cfg.robust_pose(model, True)),
                              target[0, sh])
            if cfg.hold_proportions:        # the given proportions, not the body fit's bone lengths
                xi = L.mask("x_i").to(xb.device)
                xb[:, xi] = L.default.to(xb)[xi]
            pose = L.mask("joint")
            starts = [(face_camera(model, cam, xb), pose | lengths), (xb, pose)]
        else:                                # from the depth at which the arm's bones have their image lengths
            _, valid, tgt, _ = _targets(model, target, len(idx), 2, None)
            starts = [(face_camera(model, cam, initial_root_2d(model, cam, tgt, valid, idx)), pose | lengths)]
        s1x = torch.cat([fit_joints_2d(model, cam, target, names, x0=x0, free=free, mirror=True, pose_prior=pose_prior,
                                       proportion_prior=proportion_prior).x for x0, free in starts])
        tops = list(range(len(s1x)))
    else:
        # stage 1: pose and proportions from the clicks, from four headings (all kept: the clicks
        # rarely tell them apart, the image will)
        s1x = fit_joints_2d(model, cam, target, names, free=pose | lengths, mirror=True, all_starts=True,
                            weights=weights, pose_prior=pose_prior, proportion_prior=proportion_prior,
                            upright_sigma=cfg.upright(model), pose_robust=cfg.robust_pose(model)).x
    r1 = (cam.project(model.joints(s1x)[:, idx])[0] - target).norm(dim=-1).mean(1)
    best1 = int(torch.argmin(r1))
    # depth flips of each clicked bone of the best stage-1 fit (an arm: of each torso's), refitted
    cands, n_flips = [s1x], 0
    for b1 in (tops if tops is not None else [best1]):
        x1 = s1x[b1:b1 + 1]
        flips = depth_flips(model, cam, x1, names)
        n_flips += len(flips)
        if len(flips):
            f3 = fit_joints_3d(model, flips, x0=x1.expand(len(flips), -1), free=pose, mirror=False)
            f2 = fit_joints_2d(model, cam, target.expand(len(flips), -1, -1), names, x0=f3.x, free=pose,
                               weights=weights, pose_prior=pose_prior, proportion_prior=proportion_prior,
                               upright_sigma=cfg.upright(model), pose_robust=cfg.robust_pose(model))
            cands.append(f2.x)
    X = torch.cat(cands)
    reproj = (cam.project(model.joints(X)[:, idx])[0] - target).norm(dim=-1).mean(1)
    X = X[reproj <= max(cfg.flip_tolerance, float(reproj.min()) + 1.0)]
    clicks = _click_problem(model, cam, names, target, cfg.click_sigma, weights)
    obj = Objective(model, cam, features, cost or CostConfig())
    prob = SumProblem(BodyProblem(obj, edge_only=True), clicks, aspect_problem(model, cfg.aspect(model)))
    kw = dict(dtype=model.dtype, device=model.device)
    lo, hi, W = L.lower.to(**kw), L.upper.to(**kw), L.metric(**kw)
    sizes = torch.tensor([n.endswith((".a1", ".a2")) for n in L.names])
    opts = OptimOptions(max_iter=cfg.stage_iterations)
    if cfg.fit_shape:
        X = minimize(prob, X, lo, hi, W, sizes, opts).x                        # stage 2
        free3 = pose | lengths | sizes
        r3 = minimize(prob, X, lo, hi, W, free3, opts)                          # stage 3
    else:
        free3 = pose
        r3 = minimize(prob, X, lo, hi, W, free3, opts)
    X, c = L.canonical(r3.x), r3.cost                     # headings modulo 2π: duplicates merge
    keep = prune(X, c, k, W, 0.5, L.periodic)
    pool, pc = X[keep], c[keep]
    if len(pool) < k:                                                        # fill along uncertain directions
        b = int(torch.argmin(c))
        lam, V = uncertain_directions(r3.H[b:b + 1] * model.n_nodes, W[free3.to(W.device)], k)
        sig = lam.clamp_min(1e-12).rsqrt().clamp(max=3.0)[0]
        extra = []
        for j in range(V.shape[1]):
            for sgn in (-1.0, 1.0):
                y = X[b].clone()
                y[free3.to(y.device)] += sgn * sig[j] * V[0, j]
                extra.append(y)
        extra = L.clamp(torch.stack(extra))
        ec = obj.edge_cost(extra) + clicks.cost(extra)
        allx, allc = torch.cat([pool, extra]), torch.cat([pc, ec])
        keep = prune(allx, allc, k, W, 0.5, L.periodic)
        pool, pc = allx[keep], allc[keep]
    err = (cam.project(model.joints(pool[:1])[:, idx])[0] - target).norm(dim=-1)
    info = {"clicked": names, "flips_tried": int(n_flips), "candidates": int(X.shape[0]),
            "reprojection_px": float(err.mean()), "stage1_reprojection_px": float(r1[best1])}
    return pool, info
