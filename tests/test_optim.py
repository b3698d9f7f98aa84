"""The bounded robust optimiser against scipy, robustness to outliers and bad input, and IK."""
import math

import numpy as np
import pytest
import torch

from torchtrack import BodyModel, Camera
from torchtrack.cost import Objective
from torchtrack.data.synth import Renderer, procedural_background
from torchtrack.ik import fit_joints_2d, fit_joints_3d
from torchtrack.image import compute_features
from torchtrack.optim import STATUS, BodyProblem, LeastSquares, OptimOptions, minimize

so = pytest.importorskip("scipy.optimize")
f64 = torch.float64


def _random_smooth(B, M, D, seed):
    g = torch.Generator().manual_seed(seed)
    A = torch.randn(B, M, D, generator=g, dtype=f64)
    c = torch.randn(B, M, generator=g, dtype=f64)

    def res(x, rows=None):                    # rows: the problem of each row of x (trial steps)
        a, cc = (A, c) if rows is None else (A[rows], c[rows])
        y = (a @ x.unsqueeze(-1)).squeeze(-1)
        return torch.sin(y) + 0.5 * y - cc

    def res_np(b):
        a, cc = A[b].numpy(), c[b].numpy()
        return lambda x: np.sin(a @ x) + 0.5 * (a @ x) - cc
    return res, res_np


def _rosenbrock(B, seed):
    g = torch.Generator().manual_seed(seed)
    a = 1 + torch.rand(B, generator=g, dtype=f64)
    b = 5 + 10 * torch.rand(B, generator=g, dtype=f64)

    def res(x, rows=None):
        ar, br = (a, b) if rows is None else (a[rows], b[rows])
        return torch.stack([ar - x[:, 0], br.sqrt() * (x[:, 1] - x[:, 0] ** 2),
                            ar - x[:, 2], br.sqrt() * (x[:, 3] - x[:, 2] ** 2)], 1)

    def res_np(k):
        ak, bk = float(a[k]), float(b[k])
        return lambda x: np.array([ak - x[0], math.sqrt(bk) * (x[1] - x[0] ** 2), ak - x[2],
                                   math.sqrt(bk) * (x[3] - x[2] ** 2)])
    return res, res_np


@pytest.mark.parametrize("trials,pick", [((1.0,), "least"), ((1.0, 0.5), "least"), ((1.0, 0.3, 0.1), "least"),
                                         ((1.0, 0.5, 0.25), "first")])
@pytest.mark.parametrize("kind,lo,hi", [
    ("smooth", -0.3, 0.5),        # bounds active at the solution
    ("smooth", -5.0, 5.0),        # bounds inactive
    ("rosen", -2.0, 0.8),         # Rosenbrock valley cut by the upper bound
    ("rosen", -3.0, 3.0),
])
def test_matches_scipy_least_squares_trf(kind, lo, hi, trials, pick):
    """One trial step per iteration (eq. 11), and several in one batched call (each problem
    takes its accepted trial of least cost, or its first accepted): the same optima as scipy's trf."""
    B, D = 6, 4
    res, res_np = _random_smooth(B, 12, D, 1) if kind == "smooth" else _rosenbrock(B, 2)
    lower, upper = torch.full((D,), lo, dtype=f64), torch.full((D,), hi, dtype=f64)
    x0 = torch.zeros(B, D, dtype=f64) if kind == "smooth" else torch.full((B, D), -1.0, dtype=f64)
    prob = LeastSquares(res, takes_rows=len(trials) > 1)
    r = minimize(prob, x0, lower, upper, options=OptimOptions(max_iter=300, ftol=1e-15, xtol=1e-14,
                                                              trial_scales=trials, trial_pick=pick))
    assert ((r.x >= lower) & (r.x <= upper)).all()
    active = 0
    for b in range(B):
        s = so.least_squares(res_np(b), x0[b].numpy(), bounds=(lower.numpy(), upper.numpy()), method="trf",
                             xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert abs(s.cost - float(r.cost[b])) < 1e-9 * (1 + s.cost)
        assert np.abs(s.x - r.x[b].numpy()).max() < 1e-5
        active += int(np.any(np.isclose(s.x, lo) | np.isclose(s.x, hi)))
    assert (active > 0) == (kind == "smooth" and lo == -0.3) or kind == "rosen"


@pytest.mark.parametrize("robust,ok", [("lorentzian", True), ("leclerc", True), ("gaussian", False)])
def test_gross_outliers(robust, ok):
    g = torch.Generator().manual_seed(0)
    B, M = 4, 200
    t = torch.linspace(-1, 1, M, dtype=f64)
    true = torch.tensor([0.7, -0.4, 1.3], dtype=f64)                 # y = a t² + b t + c
    y = true[0] * t**2 + true[1] * t + true[2] + 0.02 * torch.randn(B, M, generator=g, dtype=f64)
    bad = torch.rand(B, M, generator=g) < 0.3
    y = torch.where(bad, y + 3 + 10 * torch.rand(B, M, generator=g, dtype=f64), y)
    basis = torch.stack([t**2, t, torch.ones_like(t)], -1)           # (M, 3)

    def res(x):
        return x @ basis.T - y

    prob = LeastSquares(res, robust=robust, sigma=0.1)
    lim = torch.full((3,), 10.0, dtype=f64)
    # robust fits start from the median-level line (the usual robust initialisation)
    x0 = torch.zeros(B, 3, dtype=f64)
    x0[:, 2] = y.median(1).values
    r = minimize(prob, x0, -lim, lim, options=OptimOptions(max_iter=200))
    err = (r.x - true).abs().amax(1)
    if ok:
        assert (err < 0.05).all(), err
    else:
        assert (err > 0.3).all(), err


def test_never_violates_bounds_or_returns_nan():
    g = torch.Generator().manual_seed(3)
    B, D = 64, 5
    A = torch.randn(B, 9, D, generator=g, dtype=f64)
    c = torch.randn(B, 9, generator=g, dtype=f64)
    c[::7, 2] = float("nan")                                         # NaN in the data
    c[3::11, :] = float("inf")

    def res(x):
        y = (A @ x.unsqueeze(-1)).squeeze(-1)
        return torch.tanh(y) * 3 + y ** 3 * 0.1 - c

    lower = -torch.rand(D, generator=g, dtype=f64)
    upper = torch.rand(D, generator=g, dtype=f64)
    x0 = torch.randn(B, D, generator=g, dtype=f64) * 3               # many outside the bounds
    x0[::5, 1] = float("nan")
    x0[1::9, 0] = float("inf")
    for robust in ("gaussian", "lorentzian", "leclerc"):
        r = minimize(LeastSquares(res, robust=robust), x0, lower, upper, options=OptimOptions(max_iter=30))
        for t in (r.x, r.cost, r.g, r.H):
            assert torch.isfinite(t).all()
        assert ((r.x >= lower) & (r.x <= upper)).all()                # never, not even by 1e-9
        names = r.status_names()
        assert all(n in STATUS.values() for n in names)
        bad_rows = ~torch.isfinite(c).all(1)
        assert all(names[i] == "nonfinite" for i in torch.nonzero(bad_rows).squeeze(1).tolist())


def test_finite_rows_catches_any_nan_or_infinity():
    from torchtrack.optim import _finite_rows
    f, g, H = torch.zeros(5, dtype=f64), torch.ones(5, 3, dtype=f64), torch.ones(5, 3, 3, dtype=f64)
    f[1] = float("nan")
    g[2, 0] = float("inf")
    H[3, 0, 1], H[3, 2, 2] = float("inf"), -float("inf")              # infinities of both signs
    H[4, 1, 0] = float("nan")
    assert _finite_rows(f, g, H).tolist() == [True, False, False, False, False]


def test_body_problem_under_inference_mode_with_masks_made_there():
    """A caller may build everything under ``torch.inference_mode()``: the free-column mask and
    the camera are then inference tensors, which keep no version counter; the caches keyed on
    them (``BodyProblem``'s free index, the model's column plan, the camera's K, R, t) take them."""
    from torchtrack import BodyModel, Camera
    from torchtrack.cost import Objective
    from torchtrack.data.synth import Renderer
    from torchtrack.image import compute_features
    from torchtrack.optim import BodyProblem
    cam = Camera.default(160, 120)
    r = Renderer("arm", cam, seed=0)
    m = r.model
    x = m.layout.vector({"root_tz": 2.5})
    img = r.render(x).image
    with torch.inference_mode():
        m2 = BodyModel("arm")
        cam2 = Camera.default(160, 120, dtype=torch.float64).to(dtype=torch.float32)
        L = m2.layout
        free = L.mask("x_a")
        obj = Objective(m2, cam2, compute_features(img, None))
        x0 = x.expand(2, -1).clone()
        res = minimize(BodyProblem(obj), x0, L.lower.float(), L.upper.float(), L.metric().float(), free,
                       OptimOptions(max_iter=3))
        assert torch.isfinite(res.cost).all() and res.H.shape == (2, int(free.sum()), int(free.sum()))


def test_degenerate_problems_stay_finite():
    x0 = torch.randn(3, 4, dtype=f64)
    lim = torch.full((4,), 2.0, dtype=f64)
    zero = LeastSquares(lambda x: torch.zeros(x.shape[0], 5, dtype=f64))          # zero residuals and J
    r = minimize(zero, x0, -lim, lim)
    assert torch.isfinite(r.x).all() and (r.cost == 0).all() and r.status_names() == ["gtol"] * 3
    flat = LeastSquares(lambda x: x[:, :1] - 1.0)                                    # rank-1 H
    r = minimize(flat, x0, -lim, lim, options=OptimOptions(max_iter=50))
    assert torch.allclose(r.x[:, 0], torch.ones(3, dtype=f64), atol=1e-6) and torch.allclose(r.x[:, 1:], x0[:, 1:].clamp(-2, 2))


def test_free_columns_and_held_bounds():
    """Columns not free never move; a variable pushed against its bound stops exactly on it."""
    lim = torch.ones(3, dtype=f64)

    def res(x):
        return torch.stack([x[:, 0] - 5.0, x[:, 1] + 0.3, x[:, 2] - 0.2], 1)

    x0 = torch.zeros(2, 3, dtype=f64)
    x0[:, 2] = 0.9
    free = torch.tensor([True, True, False])
    r = minimize(LeastSquares(res), x0, -lim, lim, free=free)
    assert torch.equal(r.x[:, 0], torch.ones(2, dtype=f64))          # at the upper bound, gradient outward
    assert torch.allclose(r.x[:, 1], torch.full((2,), -0.3, dtype=f64))
    assert torch.equal(r.x[:, 2], x0[:, 2])
    assert r.g.shape == (2, 2) and r.H.shape == (2, 2, 2)


# ------------------------------------------------------------------------------------ IK
def _random_poses(model, B, seed, spread=1.0):
    L = model.layout
    g = torch.Generator().manual_seed(seed)
    x = L.vector(batch=B, dtype=model.dtype)
    mid = 0.5 * (L.lower + L.upper)
    half = 0.5 * (L.upper - L.lower) * spread
    r = torch.rand(B, L.dim, generator=g, dtype=model.dtype) * 2 - 1
    ja = L.mask("joint")
    x = torch.where(ja, (mid + half * r).to(model.dtype), x)
    x[:, L.index("root_yaw")] = (torch.rand(B, generator=g, dtype=model.dtype) - 0.5) * 2
    x[:, L.index("root_tz")] = 4.0
    return L.clamp(x)


def test_ik_from_3d_joints(human64):
    m = human64
    x = _random_poses(m, 10, 0)
    tgt = m.joints(x)
    res = fit_joints_3d(m, tgt)
    err = (m.joints(res.x) - tgt).norm(dim=-1)
    assert float(err.max()) < 1e-3                                   # under 1 mm, every joint
    L = m.layout
    assert ((res.x >= L.lower) & (res.x <= L.upper)).all()


def test_ik_proportions_are_mirrored(human64):
    m = human64
    L = m.layout
    x = _random_poses(m, 3, 1, spread=0.5)
    for n in ("upper_arm_length", "thigh_length"):
        x[:, L.index("l_" + n)] *= 1.1
        x[:, L.index("r_" + n)] *= 1.1
    tgt = m.joints(x)
    res = fit_joints_3d(m, tgt, free=("x_a", "x_i"))
    for i, j in L.mirror_pairs.tolist():
        if L.groups[i] == "x_i":
            assert torch.equal(res.x[:, i], res.x[:, j])
    assert float((m.joints(res.x) - tgt).norm(dim=-1).max()) < 2e-3
    assert torch.allclose(res.x[:, L.index("l_thigh_length")], x[:, L.index("l_thigh_length")], atol=2e-3)


def test_ik_from_2d_joints(human64):
    """From the default pose (placed by the clicks' image extent, four headings, basin hopping):
    over three seeds of six random poses, every fit reproduces every joint to under 0.5 px;
    without the hopping some get stuck; started near the truth, as when tracking, every
    fit is under 0.5 px."""
    m = human64
    cam = Camera.default(640, 480, dtype=f64)
    worst, plain = [], []
    for seed in (2, 5, 7):
        xs = _random_poses(m, 6, seed, spread=0.5)
        uvs, _ = cam.project(m.joints(xs))
        res = fit_joints_2d(m, cam, uvs)
        worst.append((cam.project(m.joints(res.x))[0] - uvs).norm(dim=-1).amax(1))
        r0 = fit_joints_2d(m, cam, uvs, restarts=0)
        plain.append((cam.project(m.joints(r0.x))[0] - uvs).norm(dim=-1).amax(1))
    e = torch.cat(worst)
    assert float(e.max()) < 0.5
    assert float(torch.cat(plain).max()) > 1.0          # without hopping some fits get stuck (4 of 18 over 1 px)
    x = _random_poses(m, 6, 2, spread=0.5)
    uv, _ = cam.project(m.joints(x))
    # started near the truth (as when tracking), the fit is exact
    x0 = x.clone()
    x0[:, m.layout.mask("joint")] += 0.05
    res = fit_joints_2d(m, cam, uv, x0=m.layout.clamp(x0))
    assert float((cam.project(m.joints(res.x))[0] - uv).norm(dim=-1).max()) < 0.5


def test_ik_2d_upright_prior_reaches_the_fit(human64):
    """``upright_sigma`` is the σ of the 2D fit's pull of the root's pitch and roll to upright
    (``rest_prior``): a body leaning back by 0.4 rad, seen from 9 m, is fitted exactly with the
    default (5 rad, hardly any pull), and held near upright by a tight one (the spine takes up
    the lean)."""
    m = human64
    L = m.layout
    cam = Camera.default(640, 480, dtype=f64)
    x = L.vector(batch=1, dtype=m.dtype)
    x[:, L.index("root_tz")] = 9.0
    x[:, L.index("root_pitch")] = -0.4
    x[:, L.index("l_shoulder_abd")] = 0.8
    x[:, L.index("r_shoulder_abd")] = -0.8
    uv, _ = cam.project(m.joints(x))
    i = L.index("root_pitch")
    kw = dict(free=("x_a", "x_i"), pose_prior=0.3, proportion_prior=0.2, headings=1, restarts=0)
    loose = fit_joints_2d(m, cam, uv, **kw)
    tight = fit_joints_2d(m, cam, uv, upright_sigma=0.01, **kw)
    assert float((cam.project(m.joints(loose.x))[0] - uv).norm(dim=-1).mean()) < 0.5
    assert abs(float(tight.x[0, i])) < 0.02 < 0.2 < abs(float(loose.x[0, i]))


def test_robust_pose_prior_value_derivatives_and_growth(human64):
    """``rest_prior(..., pose_robust=c)``: the joint angles' pull ``½ c² log(1 + (θ/σ)²/c²)`` has
    the gradient of central differences, a Gauss-Newton Hessian diagonal that is the IRLS weight
    times the quadratic's (positive, the quadratic's at rest), the quadratic's value near rest, and
    grows only logarithmically: an arm raised sideways (1.5 rad) costs 4.0 units instead of the
    quadratic's 12.5. ``pose_robust=0`` is the quadratic, to the bit; the proportions' and the upright
    pulls stay quadratic either way."""
    from torchtrack.ik import rest_prior
    m = human64
    L = m.layout
    sigma, c = 0.3, 2.0
    quad = rest_prior(m, sigma, 0.5, proportion_prior=0.2)
    rob = rest_prior(m, sigma, 0.5, proportion_prior=0.2, pose_robust=c)
    x = _random_poses(m, 3, 11, spread=0.6)
    x[:, L.mask("x_i")] *= 1.07
    f, g, h = rob(x)
    eps = 1e-6
    for col in torch.nonzero(L.mask("joint") | L.mask("x_i") | L.mask("root")).squeeze(1)[::3].tolist():
        xp, xm = x.clone(), x.clone()
        xp[:, col] += eps
        xm[:, col] -= eps
        fd = (rob(xp)[0] - rob(xm)[0]) / (2 * eps)
        assert torch.allclose(g[:, col], fd, rtol=1e-6, atol=1e-6), L.names[col]
    jm = L.mask("joint")
    d = x[:, jm]
    w = 1 / (1 + (d / sigma) ** 2 / c ** 2)
    assert torch.allclose(h[:, jm], w / sigma ** 2 + quad(x)[2][:, jm] - 1 / sigma ** 2)
    assert torch.allclose(h[:, ~jm], quad(x)[2][:, ~jm]) and torch.allclose(g[:, ~jm], quad(x)[1][:, ~jm])
    # one joint at a time from rest: the quadratic's value near rest, logarithmic growth far from it
    i = L.index("l_shoulder_abd")
    x0 = L.vector(batch=1, dtype=m.dtype)
    base_q, base_r = float(quad(x0)[0]), float(rob(x0)[0])
    assert base_q == pytest.approx(base_r, abs=1e-12)
    for theta, expect_q in ((0.01, 0.5 * (0.01 / sigma) ** 2), (1.5, 12.5)):
        y = x0.clone()
        y[0, i] = theta
        q, r = float(quad(y)[0]) - base_q, float(rob(y)[0]) - base_r
        assert q == pytest.approx(expect_q, rel=1e-9)
        assert r == pytest.approx(0.5 * c ** 2 * math.log1p((theta / sigma) ** 2 / c ** 2), rel=1e-9)
    assert 3.9 < r < 4.0 and r < 0.33 * q
    f0, g0, h0 = rest_prior(m, sigma, 0.5, proportion_prior=0.2, pose_robust=0.0)(x)
    fq, gq, hq = quad(x)
    assert torch.equal(f0, fq) and torch.equal(g0, gq) and torch.equal(h0, hq)


def test_ik_missing_joints_and_errors(human64):
    m = human64
    x = _random_poses(m, 2, 4, spread=0.4)
    tgt = m.joints(x).clone()
    tgt[:, 2] = float("nan")                                         # no head
    res = fit_joints_3d(m, tgt)
    err = (m.joints(res.x) - m.joints(x)).norm(dim=-1)
    assert float(err[:, [i for i in range(15) if i != 2]].max()) < 1e-3
    from torchtrack import InputError
    with pytest.raises(InputError, match="unknown joint name 'nose'"):
        fit_joints_3d(m, tgt[:, :1], joint_names=["nose"])


# ------------------------------------------------------------------- the image cost
def test_body_problem_improves_a_perturbed_pose():
    cam = Camera.default(640, 480)
    r = Renderer("human", cam, background=procedural_background(640, 480, 7), seed=2)
    L = r.model.layout
    D = math.pi / 180
    truth = L.vector({"root_tz": 4.0, "root_yaw": 15 * D, "l_elbow_flex": 40 * D, "r_shoulder_abd": 35 * D,
                      "l_hip_flex": 20 * D})
    f = compute_features(r.render(truth).image)
    m = BodyModel("human")
    g = torch.Generator().manual_seed(0)
    x0 = truth.expand(7, -1).clone()
    ja = L.mask("joint")
    x0[:, ja] += (torch.rand(7, int(ja.sum()), generator=g) - 0.5) * 8 * D
    x0[:, L.index("root_tx")] += 0.03
    x0 = L.clamp(x0)
    obj = Objective(m, cam, f)
    prob = BodyProblem(obj)
    free = L.mask("x_a")
    res = minimize(prob, x0, L.lower.float(), L.upper.float(), L.metric(dtype=torch.float32), free,
                   OptimOptions(max_iter=10))
    assert (res.cost <= obj(x0) + 1e-6).all()
    assert ((res.x >= L.lower.float()) & (res.x <= L.upper.float())).all()
    uv_t, _ = cam.project(m.joints(truth[None]))
    e0 = (cam.project(m.joints(x0))[0] - uv_t).norm(dim=-1).mean(1)
    e1 = (cam.project(m.joints(res.x))[0] - uv_t).norm(dim=-1).mean(1)
    assert float(e1.mean()) < 0.7 * float(e0.mean())                 # joints move towards the truth
    assert res.H.shape == (7, int(free.sum()), int(free.sum()))
    ev = torch.linalg.eigvalsh(res.H.double())
    assert (ev > -1e-6 * ev.abs().amax(-1, keepdim=True)).all()      # H positive semi-definite
    # solved in inference mode (BodyProblem.autograd_free), returned as ordinary tensors, and the
    # same as the plain run
    assert not any(t.is_inference() for t in (res.x, res.cost, res.g, res.H, res.status))
    res.x.add_(0.0)                                                   # in-place allowed
    from torchtrack.optim import _minimize
    plain = _minimize(prob, x0, L.lower.float(), L.upper.float(), L.metric(dtype=torch.float32), free,
                      OptimOptions(max_iter=10), None)
    assert torch.equal(plain.x, res.x) and torch.equal(plain.H, res.H)


def test_trial_steps_options_and_rows():
    """Several trial steps need a problem that takes rows, positive scales and a known pick; and
    on a valley where the Gauss-Newton step overshoots, a shorter trial taken in the same call
    saves iterations: the batched Rosenbrock problems converge in fewer iterations with
    (1, 0.5, 0.25), either pick, than with the one step (16.2 on average against 8.8 and 7.5)."""
    res, _ = _rosenbrock(6, 2)
    lower, upper = torch.full((4,), -3.0, dtype=f64), torch.full((4,), 3.0, dtype=f64)
    x0 = torch.full((6, 4), -1.0, dtype=f64)
    with pytest.raises(ValueError, match="rows"):
        minimize(LeastSquares(res), x0, lower, upper, options=OptimOptions(trial_scales=(1.0, 0.5)))
    for bad in ((), (1.0, 0.0), (1.0, float("nan"))):
        with pytest.raises(ValueError, match="trial_scales"):
            minimize(LeastSquares(res, takes_rows=True), x0, lower, upper, options=OptimOptions(trial_scales=bad))
    with pytest.raises(ValueError, match="trial_pick"):
        minimize(LeastSquares(res, takes_rows=True), x0, lower, upper,
                 options=OptimOptions(trial_scales=(1.0, 0.5), trial_pick="best"))
    opts = dict(max_iter=300, ftol=1e-15, xtol=1e-14)
    one = minimize(LeastSquares(res), x0, lower, upper, options=OptimOptions(**opts))
    three = minimize(LeastSquares(res, takes_rows=True), x0, lower, upper,
                     options=OptimOptions(trial_scales=(1.0, 0.5, 0.25), **opts))
    first = minimize(LeastSquares(res, takes_rows=True), x0, lower, upper,
                     options=OptimOptions(trial_scales=(1.0, 0.5, 0.25), trial_pick="first", **opts))
    for r in (three, first):
        assert torch.allclose(one.x, r.x, atol=1e-6)
        assert float(r.iterations.double().mean()) < float(one.iterations.double().mean())
