"""BodyModel: shapes, batching, and Jacobians against autograd of the full map and finite differences."""
import pytest
import torch
from helpers import random_pose

from torchtrack import BodyModel, Camera, InputError
from torchtrack.model.body import RigidRows


def camera64():
    return Camera.default(640, 480, dtype=torch.float64)


def full_map(model, cam):
    return lambda x: cam.project(model(x, cache=False).nodes)[0]


@pytest.mark.parametrize("name", ["human", "arm"])
def test_image_jacobian_matches_autograd_of_full_map(name, human64, arm64):
    m = human64 if name == "human" else arm64
    cam = camera64()
    g = torch.Generator().manual_seed(11)
    for trial in range(2):
        x = random_pose(m, g)[None]
        uv, depth, J, _ = m.image_jacobian(x, cam)
        Ja = torch.autograd.functional.jacobian(full_map(m, cam), x, strategy="forward-mode",
                                                vectorize=True)[0, :, :, 0, :]
        assert torch.allclose(J[0], Ja, atol=1e-9, rtol=1e-9)
        assert torch.allclose(uv, full_map(m, cam)(x))


@pytest.mark.parametrize("name", ["human", "arm"])
def test_image_jacobian_matches_finite_differences(name, human64, arm64):
    m = human64 if name == "human" else arm64
    cam = camera64()
    g = torch.Generator().manual_seed(5)
    x = random_pose(m, g)[None]
    _, _, J, _ = m.image_jacobian(x, cam)
    f = full_map(m, cam)
    h = 1e-6
    cols = torch.randperm(m.dim, generator=g)[:40] if m.dim > 40 else torch.arange(m.dim)
    for c in cols.tolist():
        e = torch.zeros_like(x)
        e[0, c] = h
        fd = (f(x + e) - f(x - e)) / (2 * h)
        assert torch.allclose(J[0, :, :, c], fd[0], atol=2e-5), m.layout.names[c]


def test_column_selection_and_batch_match_full(human64):
    m = human64
    cam = camera64()
    g = torch.Generator().manual_seed(2)
    x = random_pose(m, g, batch=3)
    uv, depth, J, st = m.image_jacobian(x, cam)
    cols = m.layout.mask("x_a")
    _, _, Ja, _ = m.image_jacobian(x, cam, cols=cols)
    assert torch.allclose(Ja, J[..., cols])
    cols2 = m.layout.mask("x_i") | m.layout.mask("root")
    _, _, Jb, _ = m.image_jacobian(x, cam, cols=cols2)
    assert torch.allclose(Jb, J[..., cols2])
    for b in range(3):
        uv1, _, J1, _ = m.image_jacobian(x[b:b + 1], cam)
        assert torch.allclose(uv1[0], uv[b]) and torch.allclose(J1[0], J[b], atol=1e-12)


@pytest.mark.parametrize("cols", ["x_a", "joint", "x_i", None])
def test_image_jacobian_rows_match_full_and_finite_differences(human64, cols):
    """Rows at chosen (hypothesis, node) pairs and at points between grid-edge nodes: equal to the
    full J's rows (kinematic columns: their own path; shape columns: the full J indexed), and the
    blended rows to finite differences of the blended image points."""
    m = human64
    cam = camera64()
    g = torch.Generator().manual_seed(4)
    x = random_pose(m, g, batch=3)
    mask = None if cols is None else m.layout.mask(cols)
    _, _, J, _ = m.image_jacobian(x, cam, cols=mask)
    st = m(x)
    R = 200
    b = torch.randint(0, 3, (R,), generator=g)
    n = torch.randint(0, m.n_nodes, (R,), generator=g)
    rows = m.image_jacobian_rows(x, st, cam, b, n, mask)
    assert isinstance(rows, RigidRows) == (cols in ("x_a", "joint"))     # kinematic columns: factored
    dense = rows.dense() if isinstance(rows, RigidRows) else rows
    assert torch.allclose(dense, J[b, n], atol=1e-12)
    ea, eb = m.rim_edges
    e = torch.randint(0, ea.numel(), (R,), generator=g)
    na, nb = ea[e], eb[e]
    assert bool((m.node_part[na] == m.node_part[nb]).all())       # a grid edge lies on one part
    t = torch.rand(R, generator=g, dtype=x.dtype)
    Jt = m.image_jacobian_rows(x, st, cam, b, na, mask, nb, t)
    if isinstance(Jt, RigidRows):
        # g and H gathered per part in 6-space equal Σ gw Jᵀ and Σ hw J Jᵀ of the dense scalar rows
        d = torch.randn(R, 2, generator=g, dtype=x.dtype)
        scalar = Jt.combine((d.unsqueeze(1) @ Jt.M).squeeze(1))
        gw, hw = torch.randn(R, generator=g, dtype=x.dtype), torch.rand(R, generator=g, dtype=x.dtype)
        gg, HH = scalar.gradient_hessian(gw, hw)
        Js = scalar.dense()                                          # (R, Dc)
        for k in range(3):
            sel = b == k
            assert torch.allclose(gg[k], (gw[sel, None] * Js[sel]).sum(0), atol=1e-9)
            assert torch.allclose(HH[k], Js[sel].T @ (hw[sel, None] * Js[sel]), atol=1e-9)
        # kinematic columns scattered among others (kpos): zero elsewhere, the same values
        k = Jt.S.shape[-1]
        kpos = torch.randperm(k + 3, generator=g)[:k]
        spread = RigidRows(scalar.M, scalar.group, scalar.S, 3, kpos, k + 3)
        Jsp = spread.dense()
        assert torch.equal(Jsp[:, kpos], Js) and int((Jsp != 0).sum()) == int((Js != 0).sum())
        g2, H2 = spread.gradient_hessian(gw, hw)
        assert torch.allclose(g2[:, kpos], gg) and torch.allclose(H2[:, kpos.unsqueeze(-1), kpos], HH)
        assert float(H2.abs().sum()) == pytest.approx(float(HH.abs().sum()))
        Jt = Jt.dense()
    assert torch.allclose(Jt, (1 - t)[:, None, None] * J[b, na] + t[:, None, None] * J[b, nb], atol=1e-12)
    if cols == "x_a":                                             # against the map itself
        colidx = torch.nonzero(mask).squeeze(1)
        h = 1e-6

        def pts(xx):
            uv = cam.project(m(xx, cache=False).nodes)[0]
            return (1 - t)[:, None] * uv[b, na] + t[:, None] * uv[b, nb]
        for j in range(0, len(colidx), 5):
            d = torch.zeros_like(x)
            d[:, colidx[j]] = h
            fd = (pts(x + d) - pts(x - d)) / (2 * h)
            assert torch.allclose(Jt[..., j], fd, atol=2e-5), m.layout.names[int(colidx[j])]


def test_part_jacobian_matches_finite_differences(human64):
    m = human64
    g = torch.Generator().manual_seed(8)
    x = random_pose(m, g)[None]
    S = m.part_jacobian(x)                             # (1, P, 6, D)
    T0 = m(x).part_poses[0]
    h = 1e-6
    for c in range(0, m.dim, 3):
        e = torch.zeros_like(x)
        e[0, c] = h
        Tp, Tm = m(x + e).part_poses[0], m(x - e).part_poses[0]
        dt = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        dR = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h)
        W = dR @ T0[:, :3, :3].transpose(-1, -2)       # [ω]×
        w = torch.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
        assert torch.allclose(S[0, :, :3, c], dt, atol=1e-6), m.layout.names[c]
        assert torch.allclose(S[0, :, 3:, c], w, atol=1e-6), m.layout.names[c]


def test_forward_shapes_dtype_and_batch_rows(human64):
    m = human64
    g = torch.Generator().manual_seed(1)
    x = random_pose(m, g, batch=4)
    s = m(x)
    P, N = m.n_parts, m.n_nodes
    assert s.part_poses.shape == (4, P, 4, 4) and s.nodes.shape == (4, N, 3) and s.normals.shape == (4, N, 3)
    assert s.joints.shape == (4, 15, 3)
    assert s.nodes.dtype == torch.float64
    assert torch.allclose(s.normals.norm(dim=-1), torch.ones(4, N, dtype=torch.float64))
    for b in range(4):
        sb = m(x[b:b + 1])
        assert torch.allclose(sb.nodes[0], s.nodes[b]) and torch.allclose(sb.joints[0], s.joints[b])
    assert torch.allclose(m.joints(x), s.joints)
    with pytest.raises(ValueError):
        m(torch.zeros(2, m.dim + 1, dtype=torch.float64))


def test_shared_shape_cache_follows_changes():
    m = BodyModel("human")
    L = m.layout
    x = L.vector(batch=3)
    a = m(x).nodes.clone()
    x2 = x.clone()
    x2[:, L.index("torso.a1")] += 0.05
    b = m(x2).nodes
    fresh = BodyModel("human")(x2).nodes
    assert torch.allclose(b, fresh) and not torch.allclose(a, b)
    x3 = x2.clone()
    x3[1, L.index("l_thigh_length")] += 0.05            # rows differ: no sharing
    c = m(x3).nodes
    assert torch.allclose(c[0], b[0]) and not torch.allclose(c[1], b[1])


def test_default_pose_geometry():
    m = BodyModel("human")
    j = dict(zip(m.joint_names, m.joints(m.layout.vector(batch=1))[0]))
    assert j["head"][1] < j["thorax"][1] < j["pelvis"][1] < j["l_knee"][1] < j["l_ankle"][1]  # y down
    height = float(j["l_ankle"][1] - j["head"][1])
    assert 1.55 < height < 1.85
    assert j["l_shoulder"][0] > 0 > j["r_shoulder"][0]  # facing the camera: subject's left is image right
    nodes = m(m.layout.vector(batch=1)).nodes[0]
    assert (nodes[:, 2] > 3.5).all()                    # all in front of the camera at the default 4 m


def test_layout_helpers(human64):
    L = human64.layout
    x = L.vector({"l_elbow_flex": 1.0}, batch=2)
    assert x.shape == (2, L.dim) and float(x[0, L.index("l_elbow_flex")]) == 1.0
    big = torch.full((L.dim,), 1e3, dtype=torch.float64)
    assert torch.equal(L.clamp(big), L.upper)
    W = L.metric()
    assert W.shape == (L.dim,) and (W > 0).all()
    assert L.mask("x_a").sum() + L.mask("x_d").sum() + L.mask("x_i").sum() == L.dim
    with pytest.raises(InputError, match="unknown parameter name 'nope'"):
        L.index("nope")
    d = L.to_dict()
    assert d["dim"] == L.dim and len(d["parameters"]) == L.dim


def test_dtype_mismatch_is_a_clear_error():
    m = BodyModel("arm")                                   # float32
    x = m.layout.vector(batch=1, dtype=torch.float64)
    with pytest.raises(ValueError, match="float64.*float32"):
        m.joints(x)
    with pytest.raises(ValueError, match="float64.*float32"):
        m(x)


def _inside_reference(m, x, state, node, other):
    """Naive reference of ``BodyModel.inside_neighbours`` over the (node, part) pairs given: each
    node moved into the other part's canonical frame on its own, F < 1."""
    out = torch.zeros(x.shape[0], m.n_nodes, dtype=torch.bool)
    sp = m._shape_params(x)
    c = m._canonical_in(x, state, node, other)
    a1, a2, a3, e1, e2, tx, ty = (sp[:, other, i] for i in range(7))
    z = c[..., 2]
    fx = (1 + tx * z / a3).clamp_min(1e-3)
    fy = (1 + ty * z / a3).clamp_min(1e-3)
    X, Y, Z = (c[..., 0] / (fx * a1)).abs(), (c[..., 1] / (fy * a2)).abs(), (z / a3).abs()
    F = (X.pow(2 / e2) + Y.pow(2 / e2)).pow(e2 / e1) + Z.pow(2 / e1)
    for q in range(node.numel()):
        out[:, node[q]] |= F[:, q] < 1
    return out


@pytest.mark.parametrize("name", ["human", "arm"])
def test_inside_neighbours_matches_reference(name, human64, arm64):
    """The fast test finds exactly the buried nodes of the near pairs (the model's pair list)."""
    m = human64 if name == "human" else arm64
    g = torch.Generator().manual_seed(3)
    x = random_pose(m, g, batch=24)              # random joint angles, sizes, squareness, tapering
    st = m(x, cache=False)
    got = m.inside_neighbours(x, st)
    near = _inside_reference(m, x, st, m._pair_node, m._pair_other)
    allp = [(n, o) for p, o in m.part_adjacency.tolist() for n in range(*m.part_slices[p])]
    full = _inside_reference(m, x, st, torch.tensor([a for a, _ in allp]), torch.tensor([b for _, b in allp]))
    assert near.sum() > 20 and (full & ~near).any()      # some buried nodes lie outside the near pairs
    assert torch.equal(got, near) and not (got & ~full).any()


@pytest.mark.parametrize("name", ["human", "arm"])
def test_tree_kinematics_matches_pytorch_kinematics(name, human64, arm64):
    """The pointer-doubling forward kinematics gives pytorch-kinematics' frames, and their
    forward- and reverse-mode derivatives, for joint values inside and far outside the limits."""
    m = human64 if name == "human" else arm64
    g = torch.Generator().manual_seed(3)
    q = (torch.rand(6, len(m._pk_cols), generator=g, dtype=torch.float64) - 0.5) * 6
    ref = m.chain.forward_kinematics_tensor(q, analytical_grad=False)
    assert len(m._fk.rounds) <= 5 and torch.allclose(m._fk(q), ref, atol=1e-12)
    z = torch.zeros_like(q[:2])
    J = torch.func.jacfwd(lambda d: m._fk(q[:2] + d))(z)
    Jr = torch.func.jacfwd(lambda d: m.chain.forward_kinematics_tensor(q[:2] + d, analytical_grad=False))(z)
    assert torch.allclose(J, Jr, atol=1e-10)
    w = torch.randn(ref.shape, generator=g, dtype=torch.float64)
    a, b = q.clone().requires_grad_(), q.clone().requires_grad_()
    (m._fk(a) * w).sum().backward()
    (m.chain.forward_kinematics_tensor(b, analytical_grad=False) * w).sum().backward()
    assert torch.allclose(a.grad, b.grad, atol=1e-10)


def test_shape_cache_serves_a_pool_of_several_shapes():
    """A pool whose hypotheses have two shapes (x_d) gets each one's surfaces, built once and
    reused (the same nodes as a model without a cache, row by row), and a forward-mode Jacobian
    through the model still sees the shape."""
    m, fresh = BodyModel("human"), BodyModel("human")
    L = m.layout
    x = L.vector(batch=4)
    x[[1, 3], L.index("torso.a1")] += 0.05
    x[:, L.index("l_elbow_flex")] = torch.tensor([0.1, 0.4, 0.7, 1.0])
    a = m(x).nodes
    for b in range(4):
        assert torch.allclose(a[b], fresh(x[b:b + 1], cache=False).nodes[0], atol=1e-6)
    assert len(m._shape_cache) == 2
    import torchtrack.model.body as body
    built = []
    orig = body.surface
    body.surface = lambda sp, eo: (built.append(sp.shape[0]), orig(sp, eo))[1]
    try:
        again = m(x.flip(0)).nodes                      # the same two shapes, other rows: no rebuild
    finally:
        body.surface = orig
    assert built == [] and torch.allclose(again, a.flip(0))
    col = L.index("torso.a1")
    J = torch.func.jacfwd(lambda v: m(x[:1] + v * torch.nn.functional.one_hot(torch.tensor(col), L.dim)).nodes)(
        torch.zeros((), dtype=x.dtype))
    assert float(J.abs().max()) > 0                     # the torso's nodes move with its size
