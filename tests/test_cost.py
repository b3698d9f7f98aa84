"""The robust cost (§3): ρ functions, visibility on known scenes, motion boundaries, association,
and the objective's minimum at the true pose of rendered frames."""
import math

import cv2

import numpy as np
import pytest
import torch

from torchtrack import BodyModel, Camera
from torchtrack.cost import CostConfig, Objective, back_facing, gaussian, leclerc, lorentzian, occluding_contour
from torchtrack.cost.visibility import occlusion
from torchtrack.data.synth import Renderer, load_background, procedural_background
from torchtrack.image import compute_features
from torchtrack.model.superquadric import grid_faces, omega_grid, surface
from torchtrack.optim import BodyProblem

D = math.pi / 180


# ----------------------------------------------------------------------------- robust ρ
@pytest.mark.parametrize("fn", [lorentzian, leclerc, gaussian])
def test_rho_derivatives_and_limits(fn):
    sigma, nu = 1.7, 2.5
    s = torch.linspace(0, 30, 61, dtype=torch.float64)
    r = fn(s, sigma, nu)
    assert float(r.rho[0]) == 0.0
    assert abs(float(r.d1[0]) - nu / sigma**2) < 1e-12            # ρ'(0) = ν/σ²
    h = 1e-6
    sp = s[1:]
    fd1 = (fn(sp + h, sigma, nu).rho - fn(sp - h, sigma, nu).rho) / (2 * h)
    fd2 = (fn(sp + h, sigma, nu).d1 - fn(sp - h, sigma, nu).d1) / (2 * h)
    assert torch.allclose(r.d1[1:], fd1, atol=1e-7) and torch.allclose(r.d2[1:], fd2, atol=1e-7)
    assert (r.d1 > 0).all()                                      # increasing


@pytest.mark.parametrize("fn", [lorentzian, leclerc, gaussian])
def test_rho_without_derivatives_is_the_same_rho(fn):
    s = torch.linspace(0, 30, 61)
    r, r0 = fn(s, 1.7, 2.5), fn(s, 1.7, 2.5, derivatives=False)
    assert torch.equal(r0.rho, r.rho) and r0.d1 is None and r0.d2 is None


def test_robust_shapes():
    s = torch.tensor([0.0, 1.0, 100.0, 1e6], dtype=torch.float64)
    le = leclerc(s, 1.0, 1.0).rho
    assert le[-1] <= 1.0 and abs(float(le[-1]) - 1.0) < 1e-9     # Leclerc saturates at ν
    lo = lorentzian(s, 1.0, 1.0).rho
    assert torch.allclose(lo, torch.log1p(s))                    # eq. 2
    assert (lorentzian(s, 1.0).d2 < 0).all() and (leclerc(s, 1.0).d2 <= 0).all()


# ---------------------------------------------------------------------------- visibility
def _part(params, centre, ne=24, no=32):
    eo = omega_grid(ne, no, dtype=torch.float64)
    p, n = surface(torch.tensor(params, dtype=torch.float64), eo)
    faces = grid_faces(ne, no)
    return p + torch.tensor(centre, dtype=torch.float64), n, faces[(faces < ne * no).all(1)]


def test_sphere_in_front_of_a_box():
    r, d_s, d_b = 0.6, 3.0, 5.0
    ps, ns, fs = _part([r, r, r, 1, 1, 0, 0, 0, 0], [0, 0, d_s])
    pb, nb, fb = _part([1.2, 0.9, 0.3, 0.5, 0.5, 0, 0, 0, 0], [0, 0, d_b])
    nodes = torch.cat([ps, pb])[None]
    normals = torch.cat([ns, nb])[None]
    part = torch.cat([torch.zeros(len(ps), dtype=torch.long), torch.ones(len(pb), dtype=torch.long)])
    faces = torch.cat([fs, fb + len(ps)])
    cam = Camera.default(320, 240, fov_deg=60, dtype=torch.float64)
    uv, depth = cam.project(nodes)
    back = back_facing(nodes, normals, cam.center)
    front = ~back
    occ = occlusion(uv, depth, front, part, faces, 320, 240, scale=0.5, tol=0.02)[0]
    f = float(cam.K[0, 0])
    R = f * r / math.sqrt(d_s**2 - r**2)                        # silhouette radius of the sphere
    rad = (uv[0] - cam.K[:2, 2]).norm(dim=-1)
    box_front = (part == 1) & front[0]
    assert not occ[part == 0].any()                               # nothing hides the sphere
    inside, outside = box_front & (rad < 0.85 * R), box_front & (rad > 1.15 * R)
    assert inside.sum() > 5 and outside.sum() > 20
    assert occ[inside].all() and not occ[outside].any()
    # the box's back face is back-facing, its front face is not
    assert back[0][(part == 1) & (normals[0, :, 2] > 0.9)].all() and not back[0][(part == 1) & (normals[0, :, 2] < -0.9)].any()
    # contour nodes of the sphere: normals perpendicular to the ray, on the silhouette circle
    idx = torch.arange(24 * 32).reshape(24, 32)
    nb_ = torch.stack([torch.roll(idx, 1, 1), torch.roll(idx, -1, 1), torch.cat([idx[:1], idx[:-1]]),
                       torch.cat([idx[1:], idx[-1:]])], -1).reshape(-1, 4)
    rim = occluding_contour(front[:, :len(ps)], nb_)[0]
    ray = ps[rim] - cam.center
    cosang = (ns[rim] * ray).sum(-1) / ray.norm(dim=-1)
    assert rim.sum() >= 24 and cosang.abs().max() < math.sin(2 * math.pi / 32) + 0.02
    assert ((rad[:len(ps)][rim] - R).abs() < 0.05 * R).all()


def test_arm_across_the_torso_occludes_torso_nodes():
    cam = Camera.default(320, 240)
    m = BodyModel("human")
    r = Renderer("human", cam, noise=0, blur=0, resolution_scale=1.5)
    L = m.layout
    x = L.vector({"r_shoulder_flex": 60 * D, "r_shoulder_abd": -40 * D, "r_elbow_flex": 30 * D, "root_tz": 3.5})
    names = m.part_names
    arm = [names.index(p) for p in ("r_upper_arm", "r_forearm", "r_hand")]
    torso = names.index("torso")
    for pose, expect_some in ((x, True), (L.vector({"root_tz": 3.5}), False)):
        st = m(pose[None])
        uv, depth = cam.project(st.nodes)
        front = ~back_facing(st.nodes, st.normals, cam.center)
        occ = occlusion(uv, depth, front, m.node_part, m.occluder_faces, 320, 240)[0]
        rend = r.render(pose)
        pu = uv[0].round().long().numpy()
        ok = (pu[:, 0] > 1) & (pu[:, 0] < 318) & (pu[:, 1] > 1) & (pu[:, 1] < 238)
        win = np.stack([rend.part[np.clip(pu[:, 1] + dy, 0, 239), np.clip(pu[:, 0] + dx, 0, 319)]
                        for dy in (-2, 0, 2) for dx in (-2, 0, 2)], 1)
        is_torso_node = ((m.node_part == torso) & front[0]).numpy() & ok

        under_arm = torch.from_numpy(np.isin(win, arm).all(1) & is_torso_node)
        clear = torch.from_numpy((win == torso).all(1) & is_torso_node)
        assert clear.sum() > 10 and not occ[clear].any()
        if expect_some:
            assert under_arm.sum() >= 5 and occ[under_arm].float().mean() > 0.9
        else:
            assert under_arm.sum() == 0


def test_flow_seen_drops_nodes_hidden_in_the_previous_pose():
    """``CostConfig.flow_seen``: with the previous pose's arm across the torso, the torso nodes
    the renderer shows under the arm get no flow weight (their previous image point shows the
    arm's motion), the torso nodes in the clear keep the weight they have without the option,
    and back-facing nodes get none."""
    cam = Camera.default(320, 240)
    m = BodyModel("human")
    r = Renderer("human", cam, noise=0, blur=0, resolution_scale=1.5)
    L = m.layout
    xp = L.vector({"r_shoulder_flex": 60 * D, "r_shoulder_abd": -40 * D, "r_elbow_flex": 30 * D, "root_tz": 3.5})
    x = L.vector({"r_shoulder_flex": 64 * D, "r_shoulder_abd": -40 * D, "r_elbow_flex": 30 * D, "root_tz": 3.5})
    f = compute_features(r.render(x).image, r.render(xp).image)
    plain = Objective(m, cam, f, x_prev=xp[None])
    seen = Objective(m, cam, f, CostConfig(flow_seen=True), x_prev=xp[None])
    names = m.part_names
    arm = [names.index(p) for p in ("r_upper_arm", "r_forearm", "r_hand")]
    st = m(xp[None])
    uv, _ = cam.project(st.nodes)
    front = ~back_facing(st.nodes, st.normals, cam.center)[0]
    pu = uv[0].round().long().numpy()
    ok = (pu[:, 0] > 1) & (pu[:, 0] < 318) & (pu[:, 1] > 1) & (pu[:, 1] < 238)
    part = r.render(xp).part
    win = np.stack([part[np.clip(pu[:, 1] + dy, 0, 239), np.clip(pu[:, 0] + dx, 0, 319)]
                    for dy in (-2, 0, 2) for dx in (-2, 0, 2)], 1)
    torso = ((m.node_part == names.index("torso")) & front).numpy() & ok
    under = torch.from_numpy(np.isin(win, arm).all(1) & torso)
    clear = torch.from_numpy((win == names.index("torso")).all(1) & torso)
    assert under.sum() >= 5 and clear.sum() > 10
    cp, cs = plain.flow_conf[0], seen.flow_conf[0]
    assert float(cp[under].mean()) > 0.5                       # without the option they read the arm's flow
    assert float(cs[under].max()) == 0.0
    assert torch.equal(cs[clear], cp[clear])
    assert float(cs[~front].abs().max()) == 0.0


# ------------------------------------------------------------------------ motion boundary
def test_motion_boundary_of_a_moving_textured_square():
    rng = np.random.default_rng(0)
    import cv2
    bg = cv2.GaussianBlur(rng.integers(0, 255, (240, 320)).astype(np.uint8), (0, 0), 1.5)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (80, 80)).astype(np.uint8), (0, 0), 1.0)
    frames = []
    for dx, dy in ((0, 0), (5, 3)):
        f = bg.copy()
        f[80 + dy:160 + dy, 100 + dx:180 + dx] = tex
        frames.append(f)
    feat = compute_features(frames[1], frames[0])
    mb = feat.motion_boundary.numpy()
    ring = np.zeros_like(mb, bool)
    ring[83 - 3:163 + 3, 105 - 3:185 + 3] = True
    ring[83 + 4:163 - 4, 105 + 4:185 - 4] = False
    interior = np.zeros_like(mb, bool)
    interior[83 + 18:163 - 18, 105 + 18:185 - 18] = True
    far = np.ones_like(mb, bool)
    far[40:200, 60:230] = False
    assert mb[ring].mean() > 0.5
    assert mb[interior].mean() < 0.25 and mb[far].mean() < 0.1
    fl = feat.flow_bw.numpy()                                    # this frame → previous: (−5, −3) on the square
    assert np.allclose(np.median(fl[interior], 0), [-5, -3], atol=0.5)
    assert np.abs(np.median(fl[far], 0)).max() < 0.3


def test_colour_edges_match_the_structure_tensor():
    """Colour edges (Di Zenzo): on a colour ramp I_c = a_c u + b_c v every interior pixel's
    gradient is √(λ₊/3) e of S = Σ_c g_c g_cᵀ (numpy's eigh); a grey frame gives the grey
    gradient; an edge between two colours of equal brightness, which the grey image lacks,
    is found, with one sign across its profile."""
    from torchtrack.image import FeatureConfig
    H, W = 60, 80
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    a, b = np.array([0.9, -0.6, 0.3]), np.array([0.2, 0.5, -0.5])      # channel 0 dominant
    img = np.stack([40 + a[c] * u + b[c] * v for c in range(3)], -1)
    col = FeatureConfig(colour_edges=True)
    f = compute_features(np.clip(img, 0, 255).round().astype(np.uint8), config=col)
    g = np.stack([a, b], 1) / 255                                        # (3, 2) per-channel gradients
    lam, vec = np.linalg.eigh(g.T @ g)
    e = vec[:, 1] * np.sign(vec[:, 1] @ g[np.argmax((g * g).sum(1))])
    want = np.sqrt(lam[1] / 3) * e
    got = np.stack([f.gx.numpy(), f.gy.numpy()], -1)[15:-15, 15:-15]
    assert np.abs(got - want).max() < 0.1 * np.linalg.norm(want)         # the uint8 rounding of the ramp
    assert np.abs(np.median(got.reshape(-1, 2), 0) - want).max() < 0.01 * np.linalg.norm(want)
    rng = np.random.default_rng(0)
    grey = (rng.random((H, W)) * 255).astype(np.uint8)
    fc = compute_features(np.repeat(grey[..., None], 3, 2), config=col)
    fg = compute_features(np.repeat(grey[..., None], 3, 2))                # the default: grey edges
    assert torch.allclose(fc.gx, fg.gx, atol=1e-6) and torch.allclose(fc.gy, fg.gy, atol=1e-6)
    iso = np.zeros((H, W, 3), np.uint8)
    iso[:, :40] = (0, 0, 200)                  # BGR red, grey 60
    iso[:, 40:] = (0, 118, 0)                  # green, grey 69
    fc, fg = compute_features(iso, config=col), compute_features(iso)
    row_c, row_g = fc.gx[30, 34:46], fg.gx[30, 34:46]
    assert float(fc.magnitude[30].max()) > 10 * float(fg.magnitude[30].max())
    assert bool((row_c <= 0).all() | (row_c >= 0).all())                 # one sign across the edge
    assert float(fc.gy[30].abs().max()) < 1e-6


def test_relative_forward_backward_threshold():
    """``fb_relative`` α: the outlier map is 1 − exp(−|d|² / (thr² + α (|w|² + |ŵ|²))) (numpy
    here), so a fast flow with a 1.5 px round-trip error is an outlier at a fixed 1 px threshold
    and mostly not with α = 0.01; α = 0 is the fixed threshold; and the flow term's confidence
    at a point (``flow_consistency``) is 1 − the map there."""
    from torchtrack.image import FeatureConfig, FrameFeatures, _inconsistency
    H, W = 40, 60
    a = np.zeros((H, W, 2), np.float32)
    a[..., 0] = 10.0                                                      # this frame → previous
    b = -a.copy()
    b[..., 1] = 1.5                                                       # round trip off by 1.5 px
    fixed = _inconsistency(a, b, 1.0)
    rel = _inconsistency(a, b, 1.0, 0.01)
    want = 1 - np.exp(-1.5 ** 2 / (1.0 + 0.01 * (100 + 100 + 1.5 ** 2)))
    assert np.allclose(fixed[5:-5, 5:-15], 1 - np.exp(-2.25), atol=1e-5)
    assert np.allclose(rel[5:-5, 5:-15], want, atol=1e-5) and want < 0.6 < 0.85 < 1 - np.exp(-2.25)
    assert np.array_equal(_inconsistency(a, b, 1.0, 0.0), fixed)
    z = torch.zeros(H, W)
    f = FrameFeatures(z, z, z, z, torch.tensor(1.0), torch.from_numpy(rel), z, torch.from_numpy(b.copy()),
                      torch.from_numpy(a.copy()), FeatureConfig(fb_relative=0.01))
    _, conf = f.flow_consistency(torch.tensor([[30.0, 20.0]]))            # the previous frame's point
    assert abs(float(conf[0]) - (1 - want)) < 1e-4


def test_sobel_matches_kornia():
    """The separable Sobel (image.sobel) gives kornia's normalised 3×3 Sobel maps, border
    included, for one grey image and a batch of channels; and the exact derivative of a ramp."""
    import kornia
    from torchtrack.image import sobel
    g = torch.Generator().manual_seed(0)
    for shape in ((1, 1, 37, 53), (2, 3, 20, 31)):
        img = torch.rand(shape, generator=g)
        want = kornia.filters.spatial_gradient(img, mode="sobel", normalized=True)
        got = sobel(img)
        assert got.shape == want.shape and torch.allclose(got, want, atol=1e-6), (got - want).abs().max()
    v, u = torch.meshgrid(torch.arange(20.0), torch.arange(30.0), indexing="ij")
    gr = sobel(0.3 * u - 0.7 * v)[..., 1:-1, 1:-1]
    assert torch.allclose(gr[0], torch.tensor(0.3)) and torch.allclose(gr[1], torch.tensor(-0.7))


def test_cpu_descriptors_match_kornia():
    """The CPU path of the smoothed image and its gradient (OpenCV) gives the kornia path's maps
    (``gaussian_blur2d`` with reflected borders, then ``sobel``) to float rounding, borders
    included; and the flow maps hold DIS's forward and backward fields."""
    import kornia
    from torchtrack.image import FeatureConfig, _dis, _kernel, _smooth_gradient, flow_maps
    cfg = FeatureConfig()
    grey = (np.random.default_rng(0).random((37, 53)) * 255).astype(np.uint8)
    k = _kernel(cfg.sigma)
    got = _smooth_gradient(grey, cfg, dict(device="cpu", dtype=torch.float32), k)
    t = torch.from_numpy(grey.astype(np.float64) / 255)[None, None]
    s = kornia.filters.gaussian_blur2d(t, (k, k), (cfg.sigma, cfg.sigma))
    gr = kornia.filters.spatial_gradient(s, mode="sobel", normalized=True)[0, 0]
    want = (s[0, 0], gr[0], gr[1], gr.norm(dim=0))
    for a, b in zip(got, want):
        assert a.dtype == torch.float32 and a.shape == (37, 53)
        assert torch.allclose(a.double(), b, atol=2e-6), (a.double() - b).abs().max()
    ref = _smooth_gradient(grey, cfg, dict(device="cpu", dtype=torch.float64), k)   # the kornia path
    for a, b in zip(ref, want):
        assert torch.allclose(a, b, atol=1e-6)
    for dtype in (torch.float32, torch.float64):                 # the smoothed image alone (colour edges)
        alone = _smooth_gradient(grey, cfg, dict(device="cpu", dtype=dtype), k, gradient=False)
        assert alone[1:] == (None, None, None) and torch.allclose(alone[0].double(), want[0], atol=2e-6)
    a, b = procedural_background(160, 120, 1), procedural_background(160, 120, 2)
    m = flow_maps(b, a, cfg)
    ga, gb = (cv2.cvtColor(i, cv2.COLOR_BGR2GRAY) for i in (a, b))
    assert np.array_equal(m["flow_fw"], _dis("ultrafast").calc(ga, gb, None))
    assert np.array_equal(m["flow_bw"], _dis("ultrafast").calc(gb, ga, None))


def _child_flow(q):
    from torchtrack.image import flow_maps
    a, b = procedural_background(64, 48, 1), procedural_background(64, 48, 2)
    q.put(float(np.abs(flow_maps(b, a)["flow_fw"]).sum()))


def test_flow_in_a_forked_child():
    """A child forked after the parent computed flow computes flow too, the parent's field (no
    state of the parent's, a thread or a lock, that the fork did not copy, leaves it waiting)."""
    import multiprocessing as mp
    from torchtrack.image import flow_maps
    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork start method on this platform")
    a, b = procedural_background(64, 48, 1), procedural_background(64, 48, 2)
    want = float(np.abs(flow_maps(b, a)["flow_fw"]).sum())
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child_flow, args=(q,))
    p.start()
    p.join(60)
    alive = p.is_alive()
    if alive:
        p.kill()
    assert not alive and p.exitcode == 0
    assert abs(q.get(timeout=5) - want) < 1e-3 * max(1.0, want)


def test_features_without_flow():
    img = procedural_background(160, 120, 2)
    f = compute_features(img)
    assert not f.has_flow and bool((f.motion_boundary == 1).all()) and float(f.outlier.sum()) == 0
    assert f.magnitude.shape == (120, 160) and float(f.edge_scale) > 0


# ------------------------------------------------------------------------------ the cost
POSE = {"root_tz": 4.0, "root_yaw": 20 * D, "l_elbow_flex": 45 * D, "r_elbow_flex": 30 * D, "r_shoulder_abd": 30 * D,
        "l_shoulder_flex": 20 * D, "l_hip_flex": 20 * D, "r_knee_flex": 25 * D, "spine_rot": 5 * D}
PREV = {**POSE, "l_elbow_flex": 40 * D, "r_shoulder_abd": 27 * D, "root_tx": -0.02, "l_hip_flex": 17 * D}


def _scene(background):
    cam = Camera.default(640, 480)
    r = Renderer("human", cam, background=background, noise=2.0, seed=3)
    L = r.model.layout
    xp, x = L.vector(PREV), L.vector(POSE)
    f = compute_features(r.render(x).image, r.render(xp).image)
    m = BodyModel("human")
    return m, cam, f, xp, x


@pytest.fixture(scope="module")
def scene():
    return _scene(procedural_background(640, 480, seed=5))


@pytest.fixture(scope="module")
def real_scene(shared_data):
    return _scene(load_background(shared_data / "backgrounds" / "skimage_coffee.png", 640, 480))


def _joint_names(m):
    return [n for n, k in zip(m.layout.names, m.layout.kinds) if k == "joint"]


MAJOR = ["spine_flex", "spine_lat", "spine_rot", "l_shoulder_flex", "l_shoulder_abd", "l_elbow_flex",
         "r_shoulder_flex", "r_shoulder_abd", "r_elbow_flex", "l_hip_flex", "l_hip_abd", "r_hip_flex", "r_hip_abd"]


def _perturbed_costs(obj, m, x, names, deg):
    L = m.layout
    pert = []
    for n in names:
        for dd in (-deg, deg):
            y = x.clone()
            y[L.index(n)] += dd * D
            pert.append(y)
    P = L.clamp(torch.stack(pert))
    moved = (P - x).abs().amax(1) > 1e-6                      # a perturbation clipped away at a limit is no test
    return obj(x[None])[0], obj(P), moved


@pytest.mark.parametrize("robust", ["lorentzian", "leclerc"])
@pytest.mark.parametrize("which", ["procedural", "real"])
def test_true_pose_beats_single_joint_perturbations(request, robust, which):
    """At least 85 % of the ±4° perturbations of each single joint (all 26 and the root angles)
    cost more than the true pose, and every ±8° perturbation of the major joints and the root
    does. (The exceptions at 4° are near-unobservable rotations: axial shoulder and hip rotation,
    neck rotation, wrist flexion; see the README.)"""
    m, cam, f, xp, x = request.getfixturevalue("scene" if which == "procedural" else "real_scene")
    obj = Objective(m, cam, f, CostConfig(robust=robust), x_prev=xp[None])
    names = _joint_names(m) + ["root_yaw", "root_pitch", "root_roll"]
    c0, c, moved = _perturbed_costs(obj, m, x, names, 4)
    beats = (c > c0)[moved]
    assert float(beats.float().mean()) >= 0.85
    major = MAJOR + ["root_yaw", "root_pitch", "root_roll"]
    c0, c, moved = _perturbed_costs(obj, m, x, major, 8)
    for i, n in enumerate(major):
        for j in (2 * i, 2 * i + 1):
            assert bool(c[j] > c0) or not bool(moved[j]), f"{n}: {c[2 * i:2 * i + 2].tolist()} vs {float(c0)}"


def test_hiding_a_limb_costs_more_than_showing_it(scene):
    """Eq. 5's k: poses that swing the right arm mostly (> 50 % of its front-facing nodes) behind the
    body cost more than the true pose, whose arm is in view on its own edges, with the body tracker's
    k = 0.4 (``run.OCCLUSION_DEFAULTS``). With the cost's default k = 0.1 nearly all of them cost
    less: the tracker then drew fast limbs into hiding (one leg over the other)."""
    import itertools

    from torchtrack.track.run import OCCLUSION_DEFAULTS
    m, cam, f, xp, x = scene
    L = m.layout
    rows = []
    for fl, ab, rot in itertools.product(range(-60, 61, 15), range(-30, 31, 10), (-40, 0, 40)):
        y = x.clone()
        y[L.index("r_shoulder_flex")], y[L.index("r_shoulder_abd")], y[L.index("r_shoulder_rot")] = fl * D, ab * D, rot * D
        rows.append(y)
    X = L.clamp(torch.stack(rows))
    arm = torch.zeros(m.n_nodes, dtype=torch.bool)
    for i, n in enumerate(m.part_names):
        if n in ("r_upper_arm", "r_forearm", "r_hand"):
            arm |= m.node_part == i
    cheaper = {}
    for k in (0.1, OCCLUSION_DEFAULTS["human"]):
        obj = Objective(m, cam, f, CostConfig(k_occ=k), x_prev=xp[None])
        c0, r = obj(x[None]), obj.evaluate(X)
        vis = r.visibility
        hidden = vis.occluded[:, arm].sum(1) > 0.5 * (~vis.back[:, arm] & ~vis.buried[:, arm]).sum(1)
        assert int(hidden.sum()) >= 10
        cheaper[k] = float((r.cost[hidden] < c0).float().mean())
    assert cheaper[OCCLUSION_DEFAULTS["human"]] == 0.0
    assert cheaper[0.1] > 0.5


@pytest.mark.parametrize("k_occ", [0.1, 0.4])     # the cost's default, and the body tracker's (run.OCCLUSION_DEFAULTS)
@pytest.mark.parametrize("joint", ["l_elbow_flex", "r_shoulder_abd", "l_hip_flex", "r_knee_flex", "spine_rot",
                                   "root_yaw", "l_shoulder_flex"])
def test_cost_along_a_joint_is_smooth_with_minimum_at_truth(scene, joint, k_occ):
    m, cam, f, xp, x = scene
    obj = Objective(m, cam, f, CostConfig(k_occ=k_occ), x_prev=xp[None])
    L = m.layout
    deg = torch.arange(-12, 12.5, 1.0)
    X = x.expand(len(deg), -1).clone()
    X[:, L.index(joint)] += deg * D
    c = obj(X).double()
    i0 = int(torch.argmin(c))
    assert abs(float(deg[i0])) <= 3.0
    span = float(c.max() - c.min())
    assert span > 0
    assert float((c[1:] - c[:-1]).abs().max()) < 0.35 * span           # no jumps
    left, right = c[:i0 + 1].flip(0), c[i0:]                            # rising away from the minimum
    assert float((left[:-1] - left[1:]).clamp_min(0).max()) < 0.1 * span
    assert float((right[:-1] - right[1:]).clamp_min(0).max()) < 0.1 * span


def test_flow_only_cost_and_fit(scene):
    """``flow_only``: the flow and prior terms of the full cost, nothing else; the bounded optimiser
    on it moves the previous pose's image points along the observed flow, towards the rendered
    pose's (the flow between the two rendered frames)."""
    from torchtrack.optim import BodyProblem, OptimOptions, minimize
    m, cam, f, xp, x = scene
    obj = Objective(m, cam, f, x_prev=xp[None])
    L = m.layout
    full, fo = obj.evaluate(x[None]), obj.evaluate(x[None], flow_only=True)
    assert set(fo.terms) == {"flow", "prior"} and fo.edge.rows is None
    assert torch.allclose(fo.cost, full.terms["flow"] + full.terms["prior"], atol=1e-7)
    with pytest.raises(ValueError):
        obj.evaluate(x[None], edge_only=True, flow_only=True)
    res = minimize(BodyProblem(obj, flow_only=True), xp[None], L.lower, L.upper, L.metric(), L.mask("x_a"),
                   OptimOptions(max_iter=6))
    assert float(res.cost[0]) < float(obj.evaluate(xp[None], flow_only=True).cost[0])
    assert bool(((res.x >= L.lower - 1e-6) & (res.x <= L.upper + 1e-6)).all())
    uv = lambda p: cam.project(m(p).nodes)[0][0]  # noqa: E731
    truth = uv(x[None])
    before = (uv(xp[None]) - truth).norm(dim=-1).mean()
    after = (uv(res.x) - truth).norm(dim=-1).mean()
    assert float(after) < 0.5 * float(before), (float(before), float(after))


def test_part_support_and_flow_gate(scene):
    """``part_support``: on the rendered pose the parts are seen in the edges (relative support
    near 1 for most), and a forearm turned 40° off its limb loses much of its support while the
    other parts keep theirs. ``flow_gate`` weighs each previous part's nodes in the flow term: all ones is the
    ungated term, zeros on one part give the term of the other parts' nodes alone (the term
    summed by hand over the nodes of the other parts)."""
    m, cam, f, xp, x = scene
    L, P = m.layout, len(m.part_names)
    obj = Objective(m, cam, f, x_prev=xp[None])
    off = x.clone()
    off[L.names.index("l_elbow_flex")] += 40 * D
    s = obj.part_support(torch.stack([x, off]))
    fa = m.part_names.index("l_forearm")
    assert s.shape == (2, P) and bool(((s >= 0) & (s <= 1)).all())
    assert float(s[0].median()) > 0.9 and float(s[0, fa]) > 0.6, s[0]
    assert float(s[1, fa]) < 0.6 * float(s[0, fa]), s[:, fa]
    others = [i for i in range(P) if i not in (fa, m.part_names.index("l_hand"))]
    assert float((s[1, others] - s[0, others]).abs().max()) < 0.25
    plain = obj.evaluate(x[None]).terms["flow"]
    ones = Objective(m, cam, f, x_prev=xp[None], flow_gate=torch.ones(1, P)).evaluate(x[None]).terms["flow"]
    assert torch.allclose(plain, ones)
    gate = torch.ones(1, P)
    gate[0, fa] = 0
    gated = Objective(m, cam, f, x_prev=xp[None], flow_gate=gate).evaluate(x[None])
    ev = obj.evaluate(x[None])
    keep = m.node_part != fa
    uv, _ = cam.project(m(x[None]).nodes)
    vis = ev.visibility.interior[0] & keep
    res = obj.flow_target[0, vis] - uv[0, vis]
    rho = obj.rho_f((res * res).sum(-1), obj.cfg.sigma_flow, obj.cfg.nu).rho
    want = (0.5 * obj.cfg.flow_weight * obj.flow_conf[0, vis] * rho).sum() / m.n_nodes
    assert float(gated.terms["flow"][0]) < float(plain[0])
    assert torch.allclose(gated.terms["flow"][0], want, rtol=1e-5)


def test_batch_edge_only_and_terms(scene):
    m, cam, f, xp, x = scene
    obj = Objective(m, cam, f, x_prev=xp[None])
    L = m.layout
    X = x.expand(3, -1).clone()
    X[1, L.index("l_elbow_flex")] += 5 * D
    X[2, L.index("root_tx")] += 0.03
    res = obj.evaluate(X)
    for b in range(3):
        assert abs(float(obj(X[b:b + 1])[0]) - float(res.cost[b])) < 1e-5
    e = obj.edge_cost(X)
    assert torch.allclose(e, res.cost - res.terms["flow"], atol=1e-6)
    assert set(res.terms) == {"edge", "back", "occluded", "outside", "flow", "prior"}
    assert float(res.terms["prior"].abs().max()) == 0.0                  # defaults lie inside the priors
    v = res.visibility
    assert v.contour[0].sum() > 100 and v.interior[0].sum() > 300 and v.back[0].sum() > 500
    assert not (v.contour & v.interior).any() and not (v.back & (v.contour | v.interior)).any()


def test_prior_soft_box_and_gaussian(scene):
    m, cam, f, xp, x = scene
    L = m.layout
    mu = x.clone()
    prec = torch.zeros(L.dim)
    prec[L.index("l_elbow_flex")] = 100.0
    obj = Objective(m, cam, f, prior_mean=mu, prior_precision=prec)
    y = x.clone()
    j = L.index("l_thigh_length")
    y[j] = float(L.prior_upper[j]) + 0.02
    y[L.index("l_elbow_flex")] += 0.1
    fp = obj.prior(y[None])[0]
    want = 0.5 * (0.02 / float(L.scale[j])) ** 2 + 0.5 * 100 * 0.01
    assert abs(float(fp) - want) < 1e-4
    g, h = obj.prior_gradient_hessian(y[None])
    yy = y[None].double().requires_grad_(True)
    obj64 = Objective(BodyModel("human", dtype=torch.float64), cam, f, prior_mean=mu.double(), prior_precision=prec.double())
    ga, = torch.autograd.grad(obj64.prior(yy).sum(), yy)
    assert torch.allclose(g.double(), ga, atol=1e-4)


def test_upright_prior(scene):
    """CostConfig.upright_sigma adds ½ (pitch² + roll²) / (σ² N) to the prior (root pitch and
    roll only), with its gradient and Hessian, and adds to the pose pull, not replaces it."""
    m, cam, f, xp, x = scene
    L = m.layout
    y = x.clone()
    y[L.index("root_pitch")] += 0.2
    y[L.index("root_roll")] -= 0.1
    y[L.index("root_yaw")] += 0.3
    y[L.index("l_elbow_flex")] += 0.4
    N = m.n_nodes
    for ps in (0.0, 1.0):
        base = Objective(m, cam, f, CostConfig(pose_sigma=ps))
        up = Objective(m, cam, f, CostConfig(pose_sigma=ps, upright_sigma=0.5))
        dp = y - L.default
        want = 0.5 * (float(dp[L.index("root_pitch")]) ** 2 + float(dp[L.index("root_roll")]) ** 2) / (0.25 * N)
        assert abs(float(up.prior(y[None])[0] - base.prior(y[None])[0]) - want) < 1e-6
        (g0, h0), (g1, h1) = base.prior_gradient_hessian(y[None]), up.prior_gradient_hessian(y[None])
        dg, dh = (g1 - g0)[0], (h1 - h0)[0]
        for n in L.names:
            i = L.index(n)
            if n in ("root_pitch", "root_roll"):
                assert abs(float(dh[i]) - 1 / (0.25 * N)) < 1e-9 and abs(float(dg[i] - dp[i] / (0.25 * N))) < 1e-8
            else:
                assert float(dg[i]) == 0.0 and float(dh[i]) == 0.0, n


def test_linearised_residual_jacobians_match_finite_differences(scene):
    m64 = BodyModel("human", dtype=torch.float64)
    _, cam, f, xp, x = scene
    cam = cam.to(dtype=torch.float64)
    obj = Objective(m64, cam, f, x_prev=xp[None].double())
    x = x.double()
    cols = m64.layout.mask("x_a")
    res = obj.evaluate(x[None], linearize=True, cols=cols)
    E, Fl = res.edge, res.flow
    a = E.assoc
    assert E.jacobian.shape == (a.batch.numel(), int(cols.sum())) and Fl.jacobian.shape[1:] == (2, int(cols.sum()))
    tgt = a.targets                                                     # fixed during an iteration
    rim = E.rim
    t = rim.t.unsqueeze(-1)

    def rim_uv(xx):
        uvn = cam.project(m64(xx[None]).nodes)[0][0]
        return (1 - t) * uvn[rim.node_a] + t * uvn[rim.node_b]

    assert torch.allclose(rim_uv(x), a.uv, atol=1e-9)
    h = 1e-6
    for c in torch.nonzero(cols).squeeze(1)[::4].tolist():
        k = int(cols[:c].sum())
        xp_, xm_ = x.clone(), x.clone()
        xp_[c] += h
        xm_[c] -= h
        de = -(a.direction * (rim_uv(xp_) - rim_uv(xm_))).sum(-1) / (2 * h)   # e = d·(target − uv)
        assert torch.allclose(E.jacobian[:, k], de, atol=1e-6)
        up = cam.project(m64(xp_[None]).nodes)[0][0]
        um = cam.project(m64(xm_[None]).nodes)[0][0]
        df = -(up[Fl.node] - um[Fl.node]) / (2 * h)
        assert torch.allclose(Fl.jacobian[:, :, k], df, atol=1e-6)
    # residuals at the linearisation point are the candidate offsets
    assert torch.allclose(E.residual, (a.direction[a.owner] * (tgt - a.uv[a.owner])).sum(-1), atol=1e-9)


def test_per_part_normal_equations_match_the_dense_jacobian(scene):
    """BodyProblem.linearize's g and H from the factored rows (gathered per part in 6-space)
    equal those from the dense Jacobian rows, float64, for a pool of perturbed poses."""
    from torchtrack.model.body import RigidRows
    from torchtrack.optim import BodyProblem
    m64 = BodyModel("human", dtype=torch.float64)
    _, cam, f, xp, x = scene
    cam = cam.to(dtype=torch.float64)
    obj = Objective(m64, cam, f, x_prev=xp[None].double())
    g = torch.Generator().manual_seed(3)
    L = m64.layout
    X = L.clamp(x.double().expand(4, -1) + 0.05 * torch.randn(4, L.dim, generator=g, dtype=torch.float64)
                * L.mask("joint"))
    free = L.mask("x_a")
    prob = BodyProblem(obj)
    res = obj.evaluate(X, linearize=True, cols=free)
    assert isinstance(res.edge.rows, RigidRows) and isinstance(res.flow.rows, RigidRows)
    c1, g1, H1 = prob.linearize(X, free)
    ev = obj.evaluate

    def dense(*a, **k):
        r = ev(*a, **k)
        r.edge.rows, r.flow.rows = r.edge.jacobian, r.flow.jacobian
        return r
    obj.evaluate = dense
    c2, g2, H2 = prob.linearize(X, free)
    assert torch.equal(c1, c2)
    assert torch.allclose(g1, g2, rtol=1e-10, atol=1e-12) and torch.allclose(H1, H2, rtol=1e-10, atol=1e-12)


def test_cost_of_a_frame_without_edges_is_finite():
    """A blank frame (no edge candidate anywhere, e.g. a limb over a plain wall): every contour
    node takes the outlier option; the cost and its linearisation stay finite (this used to fail
    building the outlier costs from an empty candidate list)."""
    cam = Camera.default(160, 120, fov_deg=50)
    m = BodyModel("arm")
    f = compute_features(np.full((120, 160, 3), 128, np.uint8))
    obj = Objective(m, cam, f)
    x = m.layout.vector({"root_tz": 2.0}, batch=2)
    res = obj.evaluate(x, linearize=True, cols=m.layout.mask("joint"))
    assert res.edge.assoc.offset.numel() == 0
    assert torch.isfinite(res.cost).all() and (res.terms["edge"] > 0).all()
    assert torch.isfinite(res.edge.jacobian).all()


def test_contour_of_small_and_large_masks():
    """``occluding_contour`` (gathered through ``mask_columns``, the transposed mask) agrees with a
    direct loop over the neighbours, on a tracker's small pool and on a large one, whole and in
    pieces; ``mask_columns`` is ``mask[:, idx]`` transposed."""
    from torchtrack.cost import visibility as V
    g = torch.Generator().manual_seed(0)
    N = 2000
    nb = torch.randint(0, N, (N, 4), generator=g)
    front = torch.rand(12, N, generator=g) > 0.4
    want = front.clone()
    for b in range(front.shape[0]):
        want[b] = front[b] & ~torch.stack([front[b, nb[:, j]] for j in range(4)]).all(0)
    got = occluding_contour(front, nb)
    assert got.is_contiguous() and torch.equal(got, want)
    assert torch.equal(torch.cat([occluding_contour(front[i:i + 2], nb) for i in range(0, 12, 2)]), want)
    idx = torch.randint(0, N, (777,), generator=g)
    assert torch.equal(V.mask_columns(front, idx), front[:, idx].t())


def test_linearised_blocks_keep_rho_and_prior_derivatives(scene):
    """A linearisation keeps the edge and flow terms' ρ with ρ' and ρ'' at its residuals and the
    prior's gradient and Hessian diagonal: what the optimiser would otherwise recompute."""
    m, cam, f, xp, x = scene
    L = m.layout
    mu = x + 0.05 * L.mask("joint").to(x)
    obj = Objective(m, cam, f, CostConfig(pose_sigma=1.0), x_prev=xp[None], prior_mean=mu,
                    prior_precision=torch.full((L.dim,), 3.0))
    X = x.expand(2, -1).clone()
    X[1, L.index("l_elbow_flex")] += 5 * D
    res = obj.evaluate(X, linearize=True, cols=L.mask("x_a"))
    e = res.edge.residual
    want = obj.rho(e * e, obj.cfg.sigma_edge, obj.cfg.nu)
    assert all(torch.equal(a, b) for a, b in zip(res.edge.robust, want))
    r = res.flow.residual
    want = obj.rho_f((r * r).sum(-1), obj.cfg.sigma_flow, obj.cfg.nu)
    assert all(torch.equal(a, b) for a, b in zip(res.flow.robust, want))
    g, h = obj.prior_gradient_hessian(X)
    assert torch.equal(res.prior_derivatives[0], g) and torch.equal(res.prior_derivatives[1], h)
    assert float(g.abs().max()) > 0
    plain = obj.evaluate(X)
    assert plain.prior_derivatives is None and plain.edge.robust.d1 is None
    assert torch.equal(plain.cost, res.cost)


def test_rows_map_trial_points_to_their_hypotheses(scene):
    """``evaluate(x, rows=...)`` scores each row of x against the previous pose and the
    Gaussian prior of the hypothesis ``rows`` names (the optimiser's trial steps, T per
    hypothesis), exactly as evaluating that hypothesis's own row; and the linearisation too."""
    m, cam, f, xp, x = scene
    L = m.layout
    XP = xp.expand(2, -1).clone()
    XP[1, L.index("r_elbow_flex")] += 20 * D                         # two different previous poses
    X = x.expand(2, -1).clone()
    X[1, L.index("root_tx")] += 0.02
    prec = torch.full((2, L.dim), 0.0)
    prec[:, L.index("l_knee_flex")] = torch.tensor([10.0, 300.0])
    mu = X.clone()
    mu[:, L.index("l_knee_flex")] += torch.tensor([0.1, -0.2])
    obj = Objective(m, cam, f, x_prev=XP, prior_mean=mu, prior_precision=prec)
    own = obj.evaluate(X)
    assert float((own.terms["flow"][0] - own.terms["flow"][1]).abs()) > 1e-4    # the two rows differ
    Y = torch.cat([X[[1]], X[[0]], X[[1]]])                           # trials of hypotheses 1, 0, 1
    rows = torch.tensor([1, 0, 1])
    got = obj.evaluate(Y, rows=rows)
    for key in ("flow", "prior", "edge"):
        assert torch.allclose(got.terms[key], own.terms[key][rows], atol=1e-7), key
    free = L.mask("x_a")
    f0, g0, H0 = BodyProblem(obj).linearize(X, free)
    f1, g1, H1 = BodyProblem(obj).linearize(Y, free, rows=rows)
    assert torch.allclose(f1, f0[rows], atol=1e-7)
    assert torch.allclose(g1, g0[rows], rtol=1e-4, atol=1e-7) and torch.allclose(H1, H0[rows], rtol=1e-4, atol=1e-6)


def test_median_background_and_foreground_map_of_a_moving_square():
    """A textured square crossing a textured background: the median of the frames is the
    background wherever the square covered a pixel in fewer than half of them; the foreground
    map is near 1 on the square and near 0 elsewhere, with the threshold following the frame's
    noise (σ 4 and σ 12 grey levels alike); a background of another size is one clear error."""
    from torchtrack.image import foreground_map, median_background
    rng = np.random.default_rng(1)
    bg = cv2.GaussianBlur(rng.integers(0, 255, (120, 200, 3)).astype(np.uint8), (0, 0), 1.5)
    tex = 20 + cv2.GaussianBlur(rng.integers(0, 255, (40, 40, 3)).astype(np.uint8), (0, 0), 1.0) // 2   # darker
    for noise in (4.0, 12.0):
        frames = []
        for i in range(9):
            f = bg.copy()
            f[40:80, 10 + 18 * i:50 + 18 * i] = tex
            f = np.clip(f + rng.normal(0, noise, f.shape), 0, 255).astype(np.uint8)
            frames.append(f)
        med = median_background(frames)
        assert med.shape == bg.shape and med.dtype == np.uint8
        assert np.abs(med.astype(float) - bg).mean() < 0.5 * noise      # the square is gone
        fg = foreground_map(frames[4], med)
        square = np.zeros(fg.shape, bool)
        square[44:76, 86:118] = True                                   # frame 4's square, 4 px in
        away = np.ones(fg.shape, bool)
        away[34:86, 76:132] = False
        assert fg.dtype == np.float32 and fg.min() >= 0 and fg.max() <= 1
        assert fg[square].mean() > 0.9, noise
        assert fg[away].mean() < 0.1 and (fg[away] > 0.5).mean() < 0.02, noise
    with pytest.raises(ValueError, match="background is 100x120"):
        foreground_map(frames[0], bg[:, :100])


def test_flow_term_ignores_previous_points_on_the_background():
    """``CostConfig.flow_foreground``: with a background image, a node whose previous image point
    lay on the background gets no flow weight (a previous pose beside the body: its nodes on the
    static background, whose zero flow would hold the pose there), while a previous pose on the
    body keeps its weights; without a background the weights are the flow's own."""
    from helpers import body_beside_scene
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.02, 0.7)       # aside: beside the body, on the background
    plain = compute_features(f1, f0)
    gated = compute_features(f1, f0, background=r.background)
    assert plain.foreground_prev is None and gated.foreground_prev.shape == (240, 320)
    conf = {}
    for label, feats in (("plain", plain), ("gated", gated)):
        for pose, xp in (("on", x0), ("aside", aside)):
            conf[label, pose] = Objective(m, cam, feats, x_prev=xp[None]).flow_conf
    seen = lambda c: float(c.sum())                                      # noqa: E731
    assert seen(conf["plain", "aside"]) > 0.5 * seen(conf["plain", "on"])  # the flow alone trusts both
    assert seen(conf["gated", "aside"]) < 0.05 * seen(conf["plain", "aside"])
    assert seen(conf["gated", "on"]) > 0.7 * seen(conf["plain", "on"])
    off = Objective(m, cam, gated, CostConfig(flow_foreground=False), x_prev=aside[None]).flow_conf
    assert torch.equal(off, conf["plain", "aside"])


def test_silhouette_mismatch_against_the_rendered_silhouette():
    """``Objective.silhouette_of``: against the foreground of a frame rendered over a known empty
    scene, the true pose's mismatch (foreground uncovered plus background covered, per unit of
    foreground) is the least, a pose with the left arm raised costs more and one moved sideways
    much more (all of the body uncovered and as much background covered); it follows the z-buffer's coverage exactly; without a
    background there is no mismatch to score; pixels marked still are left out."""
    from helpers import body_beside_scene

    from torchtrack.raster import EMPTY_KEY
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.0, 0.6)
    feats = compute_features(f0, None, background=r.background)
    L = m.layout
    arm = x0.clone()
    arm[L.index("l_shoulder_abd")] += 1.2
    X = torch.stack([x0, arm, aside])
    obj = Objective(m, cam, feats)
    ev = obj.evaluate(X, edge_only=True)
    sil = obj.silhouette_of(ev)
    assert sil.shape == (3,)
    # (measured 0.44 / 0.54 / 1.56: at a quarter of 320 x 240 the outline's pixels are much of the
    # silhouette, and the foreground map is a probability, below 1 inside the body)
    assert float(sil[0]) < 0.6 and float(sil[1]) > float(sil[0]) + 0.05 and float(sil[2]) > 2.5 * float(sil[0]), sil
    # by hand: the foreground averaged over each z-buffer pixel against the pixels each pose covers
    cov = (ev.visibility.zkeys != EMPTY_KEY).float()
    h, w = cov.shape[1:]
    fg = torch.from_numpy(cv2.resize(feats.foreground.numpy(), (w, h), interpolation=cv2.INTER_AREA))
    ref = ((fg * (1 - cov)).sum((1, 2)) + ((1 - fg) * cov).sum((1, 2))) / fg.sum()
    assert torch.allclose(sil, ref, atol=1e-4)
    assert Objective(m, cam, compute_features(f0)).silhouette_of(
        Objective(m, cam, compute_features(f0)).evaluate(X, edge_only=True)) is None
    # a background that holds the body (the frame itself): its pixels say nothing, and once marked
    # still (``FrameFeatures.with_still``) covering them no longer counts as covering background
    from torchtrack.track.run import still_body
    held = compute_features(f0, None, background=f0)
    still = still_body(m, cam, x0, held.foreground)
    plain = Objective(m, cam, held)
    marked = Objective(m, cam, held.with_still(still))
    a, b = plain.silhouette_of(plain.evaluate(X, edge_only=True)), marked.silhouette_of(marked.evaluate(X, edge_only=True))
    assert float(b[0]) < 0.2 * float(a[0]) and float(b[0]) < 0.2 * float(b[2]), (a, b)


def test_foreground_edges_mark_a_still_outline():
    """``FeatureConfig.foreground_edges``: a square that does not move has no motion boundary of
    its own, but differs from the empty scene; with the option its outline is marked in the
    motion-boundary map (the edge weights), its interior and the far background are not, and
    without a background the option changes nothing."""
    from torchtrack.image import FeatureConfig
    rng = np.random.default_rng(2)
    bg = cv2.GaussianBlur(rng.integers(0, 255, (120, 160)).astype(np.uint8), (0, 0), 1.5)
    f = bg.copy()
    f[30:90, 50:110] = 30 + cv2.GaussianBlur(rng.integers(0, 255, (60, 60)).astype(np.uint8), (0, 0), 1.0) // 3
    on = FeatureConfig(foreground_edges=True)
    plain = compute_features(f, f).motion_boundary.numpy()
    marked = compute_features(f, f, on, background=bg).motion_boundary.numpy()
    ring = np.zeros(plain.shape, bool)
    ring[28:92, 48:112] = True
    ring[32:88, 52:108] = False
    inside = np.zeros(plain.shape, bool)
    inside[45:75, 65:95] = True
    far = np.ones(plain.shape, bool)
    far[15:105, 35:125] = False
    assert plain[ring].mean() < 0.1                                     # a still square: no motion boundary
    assert marked[ring].mean() > 0.8 and marked[inside].max() < 0.1 and marked[far].max() < 0.1
    assert np.array_equal(compute_features(f, f, on).motion_boundary.numpy(), plain)


# ------------------------------------------------------------- the foreground's outline (session 26)
def test_outline_search_finds_a_disc_boundary_and_skips_gaps_and_unknown_pixels():
    """``match_silhouette`` on a foreground disc of radius 40 px: from points on circles of radius
    r inside and outside it, along the outward radial normal, the outline lies at 40 − r (to a
    quarter pixel, the map's own blur), weight 1 well inside the window and tapered near its end;
    with a background ring between the point and the disc's edge (another part's far side) there is
    no match; nor where the line touches a pixel marked unknown; nor on a line that never leaves the
    foreground."""
    from torchtrack.cost.association import match_silhouette
    W, H, c, R = 200, 160, (100.0, 80.0), 40.0
    yy, xx = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    rr = ((xx - c[0]) ** 2 + (yy - c[1]) ** 2).sqrt()
    fg = (R - rr + 0.5).clamp(0, 1)                          # a disc with a one-pixel ramp: ½ at r = R
    known = torch.ones_like(fg)
    maps = torch.stack([fg, known]).unsqueeze(0)
    ang = torch.linspace(0, 2 * math.pi, 13, dtype=torch.float64)[:-1]
    d = torch.stack([ang.cos(), ang.sin()], -1)
    for r in (30.0, 38.0, 45.0, 52.0):
        uv = torch.tensor(c, dtype=torch.float64) + r * d
        sm = match_silhouette(maps, uv, d, (W, H), window=24.0, samples=25)
        assert torch.allclose(sm.offset, torch.full_like(sm.offset, R - r), atol=0.25), (r, sm.offset)
        want = 1.0 if abs(R - r) <= 0.6 * 24 else None
        assert (sm.weight > 0).all() and (want is None or torch.allclose(sm.weight, torch.ones_like(sm.weight)))
    # a background ring at 20-25 px: from r = 15 the line crosses it before the disc's edge
    ring = fg * ((rr < 20) | (rr > 25)).double()
    uv = torch.tensor(c, dtype=torch.float64) + 15.0 * d
    sm = match_silhouette(torch.stack([ring, known]).unsqueeze(0), uv, d, (W, H), window=24.0, samples=25)
    assert float(sm.weight.abs().max()) == 0.0
    # from r = 30 it does not (the ring is behind the point), and the edge is found
    uv = torch.tensor(c, dtype=torch.float64) + 30.0 * d
    sm = match_silhouette(torch.stack([ring, known]).unsqueeze(0), uv, d, (W, H), window=24.0, samples=25)
    assert (sm.weight > 0).all() and torch.allclose(sm.offset, torch.full_like(sm.offset, 10.0), atol=0.25)
    # unknown pixels on the line, or a line inside the foreground all along: no match
    hole = known.clone()
    hole[:, 115:] = 0.0                                     # the right of the image unknown
    sm = match_silhouette(torch.stack([fg, hole]).unsqueeze(0), uv, d, (W, H), window=24.0, samples=25)
    right = d[:, 0] > 0.25                                  # the lines that reach x = 115 (up to 100 + 54 cos)
    assert float(sm.weight[right].abs().max()) == 0.0 and (sm.weight[~right] > 0).all()
    big = torch.stack([(200 - rr).clamp(0, 1), known]).unsqueeze(0)
    assert float(match_silhouette(big, uv, d, (W, H)).weight.abs().max()) == 0.0
    # keep=False points are left out
    keep = torch.arange(12) % 2 == 0
    sm = match_silhouette(maps, uv, d, (W, H), keep=keep)
    assert (sm.weight[keep] > 0).all() and float(sm.weight[~keep].abs().max()) == 0.0


def _term_rows(edge, term: str):
    """The rows of a foreground term's block (``EdgeBlock.outline`` or ``.chamfer``): the rim
    point of each (k), its signed distance e, coefficient c and ρ."""
    if term == "outline":
        e, c, R = edge.outline
        return torch.arange(e.shape[0]), e, c, R
    return edge.chamfer


@pytest.mark.parametrize("term", ["outline", "chamfer"])
def test_foreground_term_and_its_gradient(term):
    """``CostConfig.outline_weight`` and ``chamfer_weight``: off (0, the default) the cost has no
    such term and is what it was; on, over a frame rendered against a known empty scene, it adds
    ½ w τ ρ(e²) per matched rim point (outline) or outline point (chamfer), a pose with the left
    arm swung out costs more in it than the true pose, and its share of BodyProblem.linearize's
    gradient equals the finite differences of ½ Σ c ρ(e(x)²) / N with e(x) = dᵀ(target − uv(x)),
    the targets and matches held (as the optimiser holds every association within an
    iteration); float64."""
    from helpers import body_beside_scene
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.0, 0.6)
    feats = compute_features(f0, None, background=r.background)
    L = m.layout
    arm = x0.clone()
    arm[L.index("l_shoulder_abd")] += 0.4
    X = torch.stack([x0, arm])
    weight = f"{term}_weight"
    off = Objective(m, cam, feats).evaluate(X, edge_only=True)
    on_obj = Objective(m, cam, feats, CostConfig(**{weight: 1.0}))
    on = on_obj.evaluate(X, edge_only=True)
    assert term not in off.terms and getattr(off.edge, term) is None
    assert torch.allclose(on.cost - on.terms[term], off.cost, atol=1e-6)
    t = on.terms[term]
    assert float(t[1]) > float(t[0]) > 0, t
    k, e, c, R = _term_rows(on.edge, term)
    by_hand = torch.zeros(2).index_add_(0, on.edge.rim.batch[k], 0.5 * c * R.rho) / m.n_nodes
    assert torch.allclose(by_hand, t, atol=1e-7)
    if term == "chamfer":
        assert on_obj.chamfer_points().shape[0] > 20
    # the gradient, float64, associations held
    m64 = BodyModel("human", dtype=torch.float64)
    cam64 = cam.to(dtype=torch.float64)
    free = L.mask("x_a")
    x = arm.double()[None]
    objs = [Objective(m64, cam64, feats, CostConfig(**{weight: w})) for w in (0.0, 1.0)]
    (_, g0, _), (_, g1, _) = (BodyProblem(o).linearize(x, free) for o in objs)
    res = objs[1].evaluate(x, linearize=True, cols=free)
    rim, a = res.edge.rim, res.edge.assoc
    k, e, c, R = _term_rows(res.edge, term)
    tgt = a.uv[k] + e.unsqueeze(-1) * a.direction[k]
    tt = rim.t.unsqueeze(-1)
    rho, cfg = objs[1].rho, objs[1].cfg
    sigma = getattr(cfg, f"{term}_sigma")

    def held(xx):
        uvn = cam64.project(m64(xx).nodes)[0][0]
        uvr = ((1 - tt) * uvn[rim.node_a] + tt * uvn[rim.node_b])[k]
        ee = (a.direction[k] * (tgt - uvr)).sum(-1)
        return float((0.5 * c * rho(ee * ee, sigma, cfg.nu, derivatives=False).rho).sum()) / m64.n_nodes

    assert float(c.abs().sum()) > 0
    h = 1e-6
    idx = torch.nonzero(free).squeeze(1)
    for j in range(0, idx.numel(), 3):
        xp, xm = x.clone(), x.clone()
        xp[0, idx[j]] += h
        xm[0, idx[j]] -= h
        fd = (held(xp) - held(xm)) / (2 * h)
        assert abs(float(g1[0, j] - g0[0, j]) - fd) < 1e-6 + 1e-4 * abs(fd), (L.names[int(idx[j])], float(g1[0, j] - g0[0, j]), fd)


def test_nearest_rim_matches_brute_force_and_outline_points_follow_the_blob():
    """``nearest_rim``: for every hypothesis and outline point, the nearest of that hypothesis's
    rim points (a brute-force search agrees, also with the distances chunked), the signed distance
    along its normal and a weight that is 1 near and 0 beyond the radius; ``outline_points`` lie on
    a square's outline, about ``spacing`` apart, and not next to still pixels."""
    from torchtrack.cost.association import nearest_rim
    from torchtrack.image import outline_points
    g = torch.Generator().manual_seed(1)
    B, Q = 5, 40
    counts = torch.tensor([7, 0, 12, 3, 9])
    batch = torch.arange(B).repeat_interleave(counts)
    uv = torch.rand(int(counts.sum()), 2, generator=g, dtype=torch.float64) * 100
    d = torch.nn.functional.normalize(torch.randn(uv.shape[0], 2, generator=g, dtype=torch.float64), dim=-1)
    pts = torch.rand(Q, 2, generator=g, dtype=torch.float64) * 100
    for chunk in (1 << 24, 50):
        k, e, w = nearest_rim(pts, uv, d, batch, B, 30.0, chunk=chunk)
        got = {}
        for kk, ee, ww in zip(k.tolist(), e.tolist(), w.tolist()):
            got.setdefault(int(batch[kk]), []).append((kk, ee, ww))
        for b in range(B):
            rows = torch.nonzero(batch == b).squeeze(1)
            want = []
            for q in range(Q):
                if rows.numel() == 0:
                    continue
                dist = (uv[rows] - pts[q]).norm(dim=-1)
                j = int(dist.argmin())
                if float(dist[j]) < 30.0:
                    kk = int(rows[j])
                    want.append((kk, float((d[kk] * (pts[q] - uv[kk])).sum()), float(dist[j])))
            have = got.get(b, [])
            assert len(have) == len(want), (b, len(have), len(want))
            for (k1, e1, w1), (k2, e2, dd) in zip(have, want):
                assert k1 == k2 and abs(e1 - e2) < 1e-9
                assert (w1 == 1.0) if dd <= 18.0 else (0.0 <= w1 < 1.0)
    # an outline: a 40 x 30 square
    fg = np.zeros((80, 100), np.float32)
    fg[20:50, 30:70] = 1.0
    p = outline_points(fg, None, spacing=4.0)
    on_edge = (np.isclose(p[:, 0], 30) | np.isclose(p[:, 0], 69) | np.isclose(p[:, 1], 20) | np.isclose(p[:, 1], 49))
    assert on_edge.all() and 30 <= len(p) <= 40, len(p)
    still = np.zeros((80, 100), bool)
    still[:, :40] = True
    ps = outline_points(fg, still, spacing=4.0)
    assert len(ps) < len(p) and (ps[:, 0] >= 43).all()
    assert outline_points(np.zeros((80, 100), np.float32)).shape == (0, 2)


def test_background_distance_is_the_distance_to_the_filled_foreground():
    """``image.background_distance``: off a square foreground with a hole, the exact Euclidean
    distance to the square (0 on it and in its hole: the outline is filled), its central
    differences a unit vector pointing away from the square's side; still pixels count as
    foreground; no foreground at all gives zeros."""
    from torchtrack.image import background_distance
    H, W = 60, 80
    fg = np.zeros((H, W), np.float32)
    fg[20:40, 30:50] = 0.9
    fg[27:33, 37:43] = 0.1                                     # a hole inside the person
    d = background_distance(fg)
    assert d.shape == (H, W, 3) and d.dtype == np.float32
    yy, xx = np.mgrid[0:H, 0:W]
    dx = np.maximum(np.maximum(30 - xx, xx - 49), 0)
    dy = np.maximum(np.maximum(20 - yy, yy - 39), 0)
    truth = np.sqrt(dx ** 2 + dy ** 2)
    assert np.abs(d[..., 0] - truth).max() < 0.05
    assert d[27:33, 37:43, 0].max() == 0.0
    # left of the square, away from its corners: the gradient is (−1, 0)
    assert np.allclose(d[25:35, 5:25, 1], -1.0, atol=1e-5) and np.allclose(d[25:35, 5:25, 2], 0.0, atol=1e-5)
    still = np.zeros((H, W), bool)
    still[20:40, 0:10] = True
    ds = background_distance(fg, still)
    assert ds[20:40, 0:10, 0].max() == 0.0 and ds[30, 15, 0] == pytest.approx(6.0, abs=0.05)
    assert not background_distance(np.zeros((H, W), np.float32)).any()


def test_spill_term_and_its_gradient():
    """``CostConfig.spill_weight``: off (0, the default) the cost has no spill term; on, over a
    frame rendered against a known empty scene, it adds ½ w ρ(D²) / N over the visible interior
    nodes (D sampled from ``Objective.spill_maps``), the left arm swung out onto the background
    costs more than the true pose, the pose moved aside much more, and the edge-only cost is
    unchanged. Its share of BodyProblem.linearize's gradient equals the finite differences of
    ½ Σ w ρ(D̃(uv(x))²) / N, D̃ the distance map's first-order expansion about each node's image
    point (the maps' own gradient, as the optimiser linearises it), the node set held; float64."""
    from helpers import body_beside_scene
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.0, 0.6)
    feats = compute_features(f0, None, background=r.background)
    L = m.layout
    arm = x0.clone()
    arm[L.index("l_shoulder_abd")] += 0.5
    X = torch.stack([x0, arm, aside])
    off = Objective(m, cam, feats).evaluate(X)
    on_obj = Objective(m, cam, feats, CostConfig(spill_weight=1.0))
    on = on_obj.evaluate(X)
    assert "spill" not in off.terms and off.spill is None
    assert torch.allclose(on.cost - on.terms["spill"], off.cost, atol=1e-6)
    assert torch.equal(on_obj.evaluate(X, edge_only=True).cost, Objective(m, cam, feats).evaluate(X, edge_only=True).cost)
    t = on.terms["spill"]
    assert float(t[2]) > float(t[1]) > float(t[0]) >= 0, t
    assert float(t[0]) < 0.2 * float(t[1])
    S = on.spill
    uv = cam.project(m(X).nodes)[0]
    D = feats.sample(on_obj.spill_maps(), uv[S.batch, S.node])[:, 0]
    assert torch.allclose(S.residual, D)
    rho, cfg = on_obj.rho, on_obj.cfg
    by_hand = torch.zeros(3).index_add_(0, S.batch, 0.5 * rho(D * D, cfg.spill_sigma, cfg.nu).rho) / m.n_nodes
    assert torch.allclose(by_hand, t, atol=1e-7)
    # the gradient, float64, the nodes and the map's linearisation held
    m64 = BodyModel("human", dtype=torch.float64)
    cam64 = cam.to(dtype=torch.float64)
    free = L.mask("x_a")
    x = arm.double()[None]
    objs = [Objective(m64, cam64, feats, CostConfig(spill_weight=w)) for w in (0.0, 1.0)]
    (_, g0, _), (_, g1, _) = (BodyProblem(o).linearize(x, free) for o in objs)
    S = objs[1].evaluate(x, linearize=True, cols=free).spill
    assert S.batch.numel() > 100 and float(S.residual.max()) > 5
    uv0 = cam64.project(m64(x).nodes)[0][0][S.node]
    smp = feats.sample(objs[1].spill_maps(), uv0)
    D0, G0 = smp[:, 0], smp[:, 1:]

    def held(xx):
        uvn = cam64.project(m64(xx).nodes)[0][0][S.node]
        Dl = D0 + ((uvn - uv0) * G0).sum(-1)
        return float((0.5 * rho(Dl * Dl, cfg.spill_sigma, cfg.nu, derivatives=False).rho).sum()) / m64.n_nodes

    h = 1e-6
    idx = torch.nonzero(free).squeeze(1)
    moved = 0
    for j in range(0, idx.numel(), 2):
        xp, xm = x.clone(), x.clone()
        xp[0, idx[j]] += h
        xm[0, idx[j]] -= h
        fd = (held(xp) - held(xm)) / (2 * h)
        moved += abs(fd) > 1e-6
        assert abs(float(g1[0, j] - g0[0, j]) - fd) < 1e-7 + 1e-4 * abs(fd), (L.names[int(idx[j])], float(g1[0, j] - g0[0, j]), fd)
    assert moved >= 3
