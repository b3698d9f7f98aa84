"""The multiple-hypothesis tracker's parts, the initialisation, `track` and `evaluate`."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from torchtrack import BodyModel, Camera, InputError
from torchtrack.data.sequence import GroundTruth
from torchtrack.eval.metrics import evaluate, procrustes_align
from torchtrack.track import depth_flips, initialize_from_clicks, prune, uncertain_directions
from torchtrack.track.initialize import BODY_UPRIGHT_SIGMA
from torchtrack.track.run import FLOW_SIGMA_DEFAULTS, OCCLUSION_DEFAULTS

D = math.pi / 180


def test_generalised_eigendirections_match_scipy():
    sl = pytest.importorskip("scipy.linalg")
    g = torch.Generator().manual_seed(0)
    A = torch.randn(3, 6, 6, generator=g, dtype=torch.float64)
    H = A @ A.transpose(1, 2) + 0.1 * torch.eye(6, dtype=torch.float64)
    w = torch.rand(6, generator=g, dtype=torch.float64) + 0.5
    lam, V = uncertain_directions(H, w, 2)
    for b in range(3):
        ev, evec = sl.eigh(H[b].numpy(), np.diag(w.numpy()))
        assert np.allclose(lam[b].numpy(), ev[:2])
        for j in range(2):                                            # H v = λ W v, vᵀ W v = 1
            v = V[b, j]
            assert torch.allclose(H[b] @ v, lam[b, j] * w * v, atol=1e-9)
            assert abs(float((v * w * v).sum()) - 1) < 1e-9



def test_generalised_eigendirections_with_a_full_metric_match_scipy():
    """W as (B, F, F) matrices (``joint_metric``): H v = λ W v against scipy's generalised eigh."""
    sl = pytest.importorskip("scipy.linalg")
    g = torch.Generator().manual_seed(1)
    A = torch.randn(3, 5, 5, generator=g, dtype=torch.float64)
    H = A @ A.transpose(1, 2) + 0.1 * torch.eye(5, dtype=torch.float64)
    C = torch.randn(3, 5, 5, generator=g, dtype=torch.float64)
    W = C @ C.transpose(1, 2) + 0.5 * torch.eye(5, dtype=torch.float64)
    lam, V = uncertain_directions(H, W, 3)
    for b in range(3):
        ev, _ = sl.eigh(H[b].numpy(), W[b].numpy())
        assert np.allclose(lam[b].numpy(), ev[:3])
        for j in range(3):
            v = V[b, j]
            assert torch.allclose(H[b] @ v, lam[b, j] * (W[b] @ v), atol=1e-9)
            assert abs(float(v @ W[b] @ v) - 1) < 1e-9


def test_joint_metric_measures_joint_motion():
    """δᵀWδ of ``joint_metric`` is the mean squared displacement of the 3D joints under a small
    step δ (finite differences), plus the floor; a hand's flex moves no joint and gets the floor."""
    from torchtrack.track.hypotheses import joint_metric
    m = BodyModel("human", dtype=torch.float64)
    L = m.layout
    g = torch.Generator().manual_seed(2)
    x = L.clamp(L.vector(batch=2, dtype=m.dtype) + 0.3 * torch.randn(2, L.dim, generator=g, dtype=m.dtype)
                * L.mask("joint").to(m.dtype))
    free = L.mask("x_a").bool()
    wl = L.metric(dtype=m.dtype)[free]
    W = joint_metric(m, x, free, wl, floor=1e-6)
    assert W.shape == (2, int(free.sum()), int(free.sum()))
    d = 1e-4 * torch.randn(2, int(free.sum()), generator=g, dtype=m.dtype)
    step = torch.zeros_like(x)
    step[:, free] = d
    moved = ((m.joints(x + step) - m.joints(x)) ** 2).sum(-1).mean(-1)           # (2,)
    quad = torch.einsum("bi,bij,bj->b", d, W, d) - (1e-6 * wl * d * d).sum(-1)
    assert torch.allclose(quad, moved, rtol=1e-3)
    roll = int(torch.nonzero(torch.tensor([n == "r_wrist_flex" for n in L.names])[free]))
    assert torch.allclose(W[:, roll, roll], 1e-6 * wl[roll].expand(2))
    knee = int(torch.nonzero(torch.tensor([n == "r_knee_flex" for n in L.names])[free]))
    assert bool((W[:, knee, knee] > 100 * W[:, roll, roll]).all())

def test_prune_keeps_best_and_skips_duplicates():
    x = torch.tensor([[0.0, 0], [0.01, 0], [1.0, 0], [2.0, 0], [2.001, 0]])
    c = torch.tensor([0.1, 0.05, 0.3, 0.2, 0.25])
    keep = prune(x, c, 3, torch.ones(2), 0.5)
    assert keep.tolist() == [1, 3, 2]                                # 0 and 4 are near-duplicates
    assert prune(x, c, 10, torch.ones(2), 0.5).numel() == 3
    # rows apart in x whose points (say, their 3D joints) coincide are duplicates too
    pts = torch.tensor([[[0.0, 0, 0]], [[0.0, 0, 0]], [[1.0, 0, 0]], [[0.005, 0, 0]], [[2.0, 0, 0]]])
    assert prune(x, c, 10, torch.ones(2), 0.5, points=pts, min_point_separation=0.02).tolist() == [1, 4, 2]
    assert prune(x, c, 10, torch.ones(2), 0.5, points=pts, min_point_separation=0.0).numel() == 3


def test_depth_flips_keep_the_image():
    m = BodyModel("human", dtype=torch.float64)
    cam = Camera.default(640, 480, dtype=torch.float64)
    L = m.layout
    x = L.vector({"r_shoulder_flex": 50 * D, "r_elbow_flex": 60 * D, "l_hip_flex": 40 * D, "l_knee_flex": 50 * D,
                  "root_tz": 4.0}, batch=1, dtype=torch.float64)
    flips = depth_flips(m, cam, x, m.joint_names)
    assert len(flips) >= 4
    uv, _ = cam.project(m.joints(x))
    j = m.joints(x)[0]
    for f in flips:
        fu, _ = cam.project(f[None])
        moved = (f - j).norm(dim=-1) > 0.02
        same = (fu[0] - uv[0]).norm(dim=-1) < 1e-6
        assert (moved & same).any()                                    # the flipped joint: same image, other depth
        parent_kept = [(a, b) for a, b in zip(range(15), range(15)) if not moved[a]]
        assert len(parent_kept) >= 12                                  # one bone's child and what hangs on it


def test_kinematic_jumps_flip_a_limb_in_depth_within_the_bounds():
    """Each jump of a hypothesis keeps its joints' image (the flipped bone's child lies on the
    same viewing ray) but moves the child in depth, stays within the joint limits, and names its
    parent hypothesis."""
    from torchtrack.track.jumps import kinematic_jumps
    m = BodyModel("human", dtype=torch.float64)
    cam = Camera.default(640, 480, dtype=torch.float64)
    L = m.layout
    x = torch.cat([L.vector({"r_shoulder_flex": 40 * D, "r_shoulder_abd": 30 * D, "r_elbow_flex": 50 * D,
                             "l_hip_flex": 30 * D, "l_knee_flex": 60 * D, "root_tz": 4.0}, batch=1, dtype=torch.float64),
                   L.vector({"l_shoulder_flex": 60 * D, "l_elbow_flex": 40 * D, "root_tz": 4.0, "root_yaw": 30 * D},
                            batch=1, dtype=torch.float64)])
    jx, parent = kinematic_jumps(m, cam, x, L.mask("x_a"))
    assert len(jx) >= 6 and set(parent.tolist()) == {0, 1}
    assert bool(((jx >= L.lower) & (jx <= L.upper)).all())
    uv0, _ = cam.project(m.joints(x))
    uv, _ = cam.project(m.joints(jx))
    j0, j = m.joints(x)[parent], m.joints(jx)
    d2 = (uv - uv0[parent]).norm(dim=-1).amax(1)                     # worst joint's image shift (px)
    dz = (j - j0).norm(dim=-1).amax(1)                               # worst joint's 3D move (m)
    good = (d2 < 3.0) & (dz > 0.05)
    assert int(good.sum()) >= 4                                      # most flips reachable within the limits
    assert bool((jx[:, ~L.mask("x_a")] == x[parent][:, ~L.mask("x_a")]).all())   # only x_a moves


def test_tracker_with_jumps_runs_within_bounds(body_seq):
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    seq = Sequence(body_seq)
    m = BodyModel("human")
    poses = json.loads((body_seq / "poses.json").read_text())
    L = m.layout
    x0 = torch.tensor(poses["poses"][1], dtype=m.dtype)[None]          # the rendered pose and proportions
    x0[:, L.mask("x_d")] = L.default.to(m.dtype)[L.mask("x_d")]         # our limbs' widths
    feats = compute_features(seq.frame(1), seq.frame(0))
    plain = MultipleHypothesisTracker(m, seq.camera, MHTConfig(hypotheses=3, directions=1, iterations=2))
    jumpy = MultipleHypothesisTracker(m, seq.camera, MHTConfig(hypotheses=3, directions=1, iterations=2, jumps=1))
    a = plain.step(x0.expand(3, -1).clone(), feats)
    b = jumpy.step(x0.expand(3, -1).clone(), feats)
    assert b.extra["samples"] > a.extra["samples"]                  # the flips joined the samples
    assert bool(((b.next_pool >= L.lower) & (b.next_pool <= L.upper)).all())
    assert torch.isfinite(b.next_cost).all() and len(b.next_pool) == 3
    # the joints' metric for the sampled directions: σ's in metres, capped, within the bounds
    def joints_step(sep):
        cfg = MHTConfig(hypotheses=3, directions=2, iterations=2, sample_metric="joints", max_joint_sigma=0.05,
                        min_joint_separation=sep)
        return MultipleHypothesisTracker(m, seq.camera, cfg).step(x0.expand(3, -1).clone(), feats)
    c = joints_step(0.005)
    assert c.sigmas.shape == (3, 2) and bool((c.sigmas > 0).all()) and bool((c.sigmas <= 0.05 + 1e-6).all())
    assert bool(((c.next_pool >= L.lower) & (c.next_pool <= L.upper)).all()) and torch.isfinite(c.next_cost).all()
    # the kept pool differs in its joints: every pair at least the separation (RMS) apart; three
    # equal starts optimise to one pose, so the others are samples at ±σ where σ exceeds it
    j = m.joints(c.next_pool)
    rms = ((j.unsqueeze(0) - j.unsqueeze(1)) ** 2).sum(-1).mean(-1).sqrt()
    assert len(c.next_pool) >= 2 and bool((rms + torch.eye(len(j)) >= 0.005).all())
    # this frame pins the joints to within 2 cm (every σ below it): at a 2 cm separation every
    # sample is a duplicate of the optimum, and the pool is that one pose
    assert bool((c.sigmas < 0.02).all())
    assert len(joints_step(0.02).next_pool) == 1


def _distinct_starts(body_seq, m, n: int, scale: float, seed: int) -> torch.Tensor:
    """(n, D) poses around frame 1's rendered pose (its x_a, the model's default shape), each
    joint and root column moved by scale · N(0, 1), within the bounds."""
    L = m.layout
    poses = json.loads((body_seq / "poses.json").read_text())
    x0 = L.vector(batch=1, dtype=m.dtype)
    xa = L.mask("x_a")
    x0[:, xa] = torch.tensor(poses["poses"][1], dtype=m.dtype)[xa]
    g = torch.Generator().manual_seed(seed)
    return L.clamp(x0 + scale * torch.randn(n, L.dim, generator=g, dtype=m.dtype) * xa)


def test_flow_proposal_replaces_the_last_row(body_seq):
    """``flow_proposal``: the pool's last row is the first row fitted to the flow alone; the
    result says where each row came from (``source``), carry predicts it by its own motion from
    that row's start, and the pool stays within the bounds."""
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    from torchtrack.track.hypotheses import carry
    seq = Sequence(body_seq)
    m = BodyModel("human")
    L = m.layout
    start = _distinct_starts(body_seq, m, 3, 0.03, seed=1)
    feats = compute_features(seq.frame(2), seq.frame(1))
    cfg = MHTConfig(hypotheses=3, directions=1, iterations=2, velocity=0, flow_proposal=2)
    r = MultipleHypothesisTracker(m, seq.camera, cfg).step(start.clone(), feats, prev_pool=start.clone())
    assert r.extra["source"].tolist() == [0, 1, 0] and len(r.x) == 3
    assert not torch.allclose(r.x[2], r.x[0])                       # the proposal optimised to its own pose
    pool, prev, vel = carry(L, r, start)
    own = L.difference(r.x, start[r.extra["source"]])
    assert torch.allclose(vel, own[r.extra["parent"]])
    assert bool(((pool >= L.lower - 1e-6) & (pool <= L.upper + 1e-6)).all())
    plain = MultipleHypothesisTracker(m, seq.camera, MHTConfig(hypotheses=3, directions=1, iterations=2, velocity=0))
    assert "source" not in plain.step(start.clone(), feats, prev_pool=start.clone()).extra
    # without a previous pose (the first frame) there is no flow to fit: no proposal
    assert "source" not in MultipleHypothesisTracker(m, seq.camera, cfg).step(start.clone(), feats).extra


def test_flow_support_gates_the_next_frame(body_seq):
    """``flow_support`` γ: after a frame the tracker holds, per kept row, the edge support of the
    optimum it was drawn from (``Objective.part_support``) to the power γ; the next frame's flow
    term is weighed by it (a different optimum than without it); a first frame (no previous
    pose) uses none, and γ = 0 keeps none."""
    from torchtrack.cost import Objective
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    from torchtrack.track.hypotheses import carry
    from torchtrack.track.run import track_sequence
    seq = Sequence(body_seq)
    m = BodyModel("human")
    start = _distinct_starts(body_seq, m, 3, 0.03, seed=1)
    f1, f2 = compute_features(seq.frame(1), seq.frame(0)), compute_features(seq.frame(2), seq.frame(1))
    cfg = dict(hypotheses=3, directions=1, iterations=2, velocity=0)
    gated = MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg, flow_support=2.0))
    plain = MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg))
    with pytest.raises(InputError, match="--flow-support"):
        track_sequence(body_seq, frames="0:2", flow_support=-1.0, progress=False)
    r = gated.step(start.clone(), f1, prev_pool=start.clone())
    want = Objective(m, seq.camera, f1).part_support(r.x)[r.extra["parent"]] ** 2
    assert gated.flow_gate.shape == (3, len(m.part_names)) and torch.allclose(gated.flow_gate, want)
    assert plain.step(start.clone(), f1, prev_pool=start.clone()).x.shape == r.x.shape and plain.flow_gate is None
    pool, prev, _ = carry(m.layout, r, start)
    assert float(gated.flow_gate.min()) < 1          # some part is weighed down
    a = gated.step(pool.clone(), f2, prev_pool=prev.clone())
    b = plain.step(pool.clone(), f2, prev_pool=prev.clone())
    assert not torch.allclose(a.x, b.x)
    assert gated.flow_gate is not None              # held from that frame, but a frame without a
    c, d = gated.step(pool.clone(), f2), plain.step(pool.clone(), f2)      # previous pose has no flow term
    assert torch.allclose(c.x, d.x)


def test_track_cli_flow_options(body_seq, tmp_path):
    """``track --flow-seen --flow-support G`` and ``--no-flow-seen`` reach the tracker and are
    recorded in the result's settings (``flow_seen`` defaults per model kind, ``run.FLOW_SEEN``: on
    for an arm, off for a body); a negative G is one clear error, exit status 2, no result written."""
    from torchtrack.cli import main
    from torchtrack.track.run import tracking_cost
    assert tracking_cost("arm").flow_seen and not tracking_cost("human").flow_seen
    out = tmp_path / "r.json"
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:3",
                 "--flow-seen", "--flow-support", "1.5"]) == 0
    st = json.loads(out.read_text())["settings"]
    assert st["flow_seen"] is True and st["flow_support"] == 1.5
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:2"]) == 0
    assert json.loads(out.read_text())["settings"]["flow_seen"] is False
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:2",
                 "--model", "arm", "--no-flow-seen"]) == 0
    assert json.loads(out.read_text())["settings"]["flow_seen"] is False
    bad = tmp_path / "bad.json"
    assert main(["track", str(body_seq), "--out", str(bad), "--quiet", "--frames", "0:2", "--flow-support", "-1"]) == 2
    assert not bad.exists()


def test_track_cli_trial_scales(body_seq, tmp_path, capsys):
    """``track --trial-scales 1,0.5`` reaches the optimiser and is recorded (default per model kind,
    ``run.TRIAL_SCALES``); a scale that is not a positive number is one clear error, exit status 2,
    no traceback, no result written."""
    from torchtrack.cli import main
    from torchtrack.track.run import TRIAL_SCALES
    out = tmp_path / "r.json"
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:2"]) == 0
    assert json.loads(out.read_text())["settings"]["trial_scales"] == list(TRIAL_SCALES["human"])
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:2",
                 "--model", "arm"]) == 0
    assert json.loads(out.read_text())["settings"]["trial_scales"] == list(TRIAL_SCALES["arm"])
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "2", "--frames", "0:3",
                 "--trial-scales", "1,0.5,0.25", "--trial-pick", "first"]) == 0
    st = json.loads(out.read_text())["settings"]
    assert st["trial_scales"] == [1.0, 0.5, 0.25] and st["trial_pick"] == "first"
    bad = tmp_path / "bad.json"
    for value in ("1,0", "1,x", "nan"):
        capsys.readouterr()
        with pytest.raises(SystemExit) as e:
            main(["track", str(body_seq), "--out", str(bad), "--quiet", "--frames", "0:2", "--trial-scales", value])
        assert e.value.code == 2 and "--trial-scales" in capsys.readouterr().err
        assert not bad.exists()


def test_track_cli_ftol(body_seq, tmp_path, capsys):
    """``track --ftol f`` reaches the optimiser: with f = 1 every hypothesis stops at its first
    accepted step, so a frame evaluates fewer hypotheses than with the default (every iteration,
    ``run.FTOL``); the value is recorded; a negative or NaN one is one clear error, exit 2, no result."""
    from torchtrack.cli import main
    from torchtrack.track.run import FTOL
    out = tmp_path / "r.json"
    base = ["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "4", "--frames", "0:3",
            "--model", "arm"]
    assert main(base) == 0
    r0 = json.loads(out.read_text())
    assert r0["settings"]["ftol"] == FTOL["arm"]
    assert main(base + ["--ftol", "1"]) == 0
    r1 = json.loads(out.read_text())
    assert r1["settings"]["ftol"] == 1.0
    assert sum(r1["evaluations_per_frame"][1:]) < sum(r0["evaluations_per_frame"][1:])
    _rejects_bad_values(body_seq, tmp_path, capsys, "--ftol", ("-1", "nan"))


def _rejects_bad_values(body_seq, tmp_path, capsys, option, values):
    """``track OPTION value`` is one clear error naming the option, exit 2, no result, for each value."""
    from torchtrack.cli import main
    bad = tmp_path / "bad.json"
    for value in values:
        capsys.readouterr()
        assert main(["track", str(body_seq), "--out", str(bad), "--quiet", "--frames", "0:2", option, value]) == 2
        err = capsys.readouterr().err
        assert option in err and "Traceback" not in err
        assert not bad.exists()


def test_flow_refinement_reaches_dis(body_seq):
    """``flow_refinement`` sets DIS's variational refinement: 0 leaves the medium preset's patch
    flow unsmoothed (a different field), None keeps the preset's own (the same field as before)."""
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import FeatureConfig, flow_maps
    seq = Sequence(body_seq)
    a, b = seq.frame(0), seq.frame(1)
    own = flow_maps(b, a, FeatureConfig(flow_preset="medium"))["flow_fw"]
    again = flow_maps(b, a, FeatureConfig(flow_preset="medium", flow_refinement=None))["flow_fw"]
    raw = flow_maps(b, a, FeatureConfig(flow_preset="medium", flow_refinement=0))["flow_fw"]
    assert np.array_equal(own, again)
    assert np.abs(raw - own).max() > 0.1
    # the refinement smooths: the unrefined field is rougher (larger mean flow gradient)
    rough = lambda f: float(np.abs(np.diff(f, axis=1)).mean() + np.abs(np.diff(f, axis=0)).mean())
    assert rough(raw) > rough(own)


def test_carry_follows_each_lineage(body_seq):
    """The next pool's rows know the optimum they came from: a sample is that optimum plus a step
    along one of its sampled directions, its flow-term pose is that optimum, and its velocity
    is that hypothesis's own motion over the frame (not the estimate's)."""
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    from torchtrack.track.hypotheses import carry
    seq = Sequence(body_seq)
    m = BodyModel("human")
    L = m.layout
    start = _distinct_starts(body_seq, m, 4, 0.05, seed=0)
    tr = MultipleHypothesisTracker(m, seq.camera, MHTConfig(hypotheses=4, directions=2, iterations=2, velocity=0))
    r = tr.step(start.clone(), compute_features(seq.frame(1), seq.frame(0)))
    pool, prev, vel = carry(L, r, start)
    parent = r.extra["parent"]
    assert len(pool) == len(prev) == len(vel) == len(parent) == 4
    assert torch.equal(prev, r.x[parent])
    own = L.difference(r.x, start)                                   # each hypothesis's motion
    assert torch.allclose(vel, own[parent])
    if len(set(parent.tolist())) > 1:                                # lineages keep their own motions
        assert not torch.allclose(vel, own[r.best].expand_as(vel))
    step = L.difference(pool, r.x[parent])                           # zero (an optimum) or one σ-step
    length = (step ** 2 * tr.metric).sum(-1).sqrt()
    assert bool((length <= tr.cfg.max_sigma * tr.cfg.factor + 1e-4).all())
    assert bool(((pool >= L.lower - 1e-6) & (pool <= L.upper + 1e-6)).all())


@pytest.fixture(scope="module")
def body_seq(tmp_path_factory):
    from torchtrack.data.experiments import make_sequence
    out = tmp_path_factory.mktemp("exp") / "body"
    make_sequence("body", out, frames=6, seed=0)
    return out


def test_initialisation_from_noisy_clicks(body_seq):
    from torchtrack.data.sequence import Sequence, load_init
    from torchtrack.image import compute_features
    seq = Sequence(body_seq)
    m = BodyModel("human")
    ini = load_init(body_seq / "init.json", m.joint_names, seq.camera)
    gt = seq.gt()
    clicks = np.array([ini.joints2d[n] for n in gt.joints])
    assert 0.5 < np.abs(clicks - gt.joints2d[0]).max() <= 2.0 + 1e-6          # ±2 px noise
    pool, info = initialize_from_clicks(m, seq.camera, compute_features(seq.frame(0)), ini, k=7)
    assert 1 <= len(pool) <= 7
    uv, _ = seq.camera.project(m.joints(pool[:1]))
    err = np.linalg.norm(uv[0].double().numpy() - gt.joints2d[0], axis=-1)
    assert err.mean() < 3.0                                           # the rendered pose's 2D joints
    truth = torch.tensor(json.loads((body_seq / "poses.json").read_text())["poses"][0])
    L = m.layout
    for n in ("l_upper_arm_length", "l_forearm_length", "l_thigh_length", "l_shin_length"):
        i = L.index(n)
        assert abs(float(pool[0, i]) / float(truth[i]) - 1) < 0.05, n  # limb lengths within 5 % (see README)


def test_trunk_clicks_weigh_less(body_seq):
    """``InitConfig.click_weights`` (default ``CLICK_WEIGHTS``: the thorax and head at 0.01): with
    the thorax click moved 15 px sideways, the default initialisation keeps its limbs on their
    clicks (under 3 px) and its thorax nearer the rendered one (measured 7.5 px off) than a fit with
    every click at weight 1 (11.2 px: it follows the moved click); an arm's clicks all weigh 1."""
    from torchtrack.data.sequence import Sequence, load_init
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import CLICK_WEIGHTS, InitConfig
    assert CLICK_WEIGHTS == {"thorax": 0.01, "head": 0.01}
    assert InitConfig().weights(BodyModel("arm"), ["r_shoulder", "r_elbow", "r_wrist"]) == [1.0, 1.0, 1.0]
    assert InitConfig().weights(BodyModel("human"), ["thorax", "l_knee"]) == [0.01, 1.0]
    seq = Sequence(body_seq)
    m = BodyModel("human")
    ini = load_init(body_seq / "init.json", m.joint_names, seq.camera)
    gt = seq.gt()
    true_uv = gt.joints2d[0][[gt.joints.index(n) for n in m.joint_names]]
    ini.joints2d["thorax"] = (ini.joints2d["thorax"][0] + 15.0, ini.joints2d["thorax"][1])
    feats = compute_features(seq.frame(0))
    t = m.joint_names.index("thorax")
    limbs = [i for i, n in enumerate(m.joint_names) if n not in ("thorax", "head", "pelvis")]
    err = {}
    for name, cfg in (("default", InitConfig()), ("equal", InitConfig(click_weights={}))):
        pool, _ = initialize_from_clicks(m, seq.camera, feats, ini, k=3, config=cfg)
        uv = seq.camera.project(m.joints(pool[:1]))[0][0].double().numpy()
        e = np.linalg.norm(uv - true_uv, axis=-1)
        err[name] = (float(e[t]), float(e[limbs].mean()))
    assert err["default"][1] < 3.0, err
    assert err["default"][0] < 10.0 and err["equal"][0] > err["default"][0] + 2.5, err


def test_track_and_evaluate_cli(body_seq, tmp_path):
    out = tmp_path / "result.json"
    ov = tmp_path / "overlay.avi"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(out), "--frames", "0:4",
                        "--overlay", str(ov), "--quiet", "--iterations", "3"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    T = 4
    assert res["joints"][:3] == ["pelvis", "thorax", "head"] and len(res["joints3d"]) == T
    assert np.array(res["joints3d"]).shape == (T, 15, 3) and np.array(res["joints2d"]).shape == (T, 15, 2)
    assert len(res["parameters"]["values"]) == T and len(res["parameters"]["names"]) == len(res["parameters"]["values"][0])
    assert len(res["hypotheses"]) == T and len(res["hypotheses"][1]["cost"]) == 7
    assert res["settings"]["method"] == "mht" and len(res["time_per_frame"]) == T
    assert (res["settings"]["flow_preset"], res["settings"]["flow_refinement"]) == ("medium", 0)   # a body's flow
    assert res["settings"]["k_occ"] == OCCLUSION_DEFAULTS["human"]                                   # a body's eq. 5 k
    assert res["settings"]["sigma_flow"] == FLOW_SIGMA_DEFAULTS["human"] == 3.0                      # and flow σ
    assert (res["settings"]["sample_metric"], res["settings"]["min_joint_separation"]) == ("joints", 0.02)  # and pool
    assert (res["settings"]["upright_sigma"], res["settings"]["track_upright_sigma"]) == (BODY_UPRIGHT_SIGMA, 0.0)
    assert (res["settings"]["fb_relative"], res["settings"]["estimate"]) == (0.03, "frame")          # the flow test
    assert (res["settings"]["background"], res["settings"]["background_used"]) == \
        ("auto", "auto: none (4 frames, fewer than 10)")                                             # the empty scene
    assert res["settings"]["init_pose_robust"] == 3.0                                                 # a body's robust pose prior
    assert (res["settings"]["joint_offsets"], res["settings"]["offset_floor"], res["settings"]["max_offset"]) == \
        (True, 1.0, 0.1)                                                                           # the joints' offsets
    assert max(res["joint_offsets"]["after_px"]) <= 1.0 + 1e-3 and len(res["joint_offsets"]["offsets_m"]) == 15
    assert res["settings"]["silhouette"] == 0.1                                                        # mht's sample scores
    assert ov.is_file() and ov.stat().st_size > 1000
    r = subprocess.run([sys.executable, "-m", "torchtrack", "evaluate", str(out), str(body_seq / "gt.json"),
                        "--plot", str(tmp_path / "err.png")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    for k in ("mpjpe_mm", "pa_mpjpe_mm", "error_2d_px", "frames_under_10px", "per_joint"):
        assert k in ev
    assert ev["error_2d_px"] < 10 and (tmp_path / "err.png").is_file()


def test_evaluate_metrics_on_known_errors():
    g = np.random.default_rng(0)
    G3 = g.normal(size=(5, 4, 3)) + [0, 0, 4]
    names = ["pelvis", "l_hip", "r_hip", "thorax"]
    G2 = G3[..., :2] / G3[..., 2:] * 500 + 320
    gt = GroundTruth(25.0, names, G3, G2)
    res = {"joints": names, "joints3d": G3.tolist(), "joints2d": G2.tolist()}
    ev = evaluate(res, gt)
    assert ev["mpjpe_mm"] == 0 and ev["pa_mpjpe_mm"] < 1e-6 and ev["error_2d_px"] == 0
    shifted = G3 + [0.1, 0, 0]                                         # a translation: root-relative error 0
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    rotated = (G3 - G3.mean(1, keepdims=True)) @ R.T * 1.3 + 2.0       # similarity: PA error 0
    ev = evaluate({"joints": names, "joints3d": shifted.tolist(), "joints2d": (G2 + 3).tolist()}, gt)
    assert ev["mpjpe_mm"] < 1e-9 and abs(ev["error_2d_px"] - 3 * math.sqrt(2)) < 1e-3 and ev["frames_under_10px"] == 1
    ev = evaluate({"joints": names, "joints3d": rotated.tolist(), "joints2d": G2.tolist()}, gt)
    assert ev["pa_mpjpe_mm"] < 1e-6 and ev["mpjpe_mm"] > 100
    assert np.allclose(procrustes_align(rotated[0], G3[0]), G3[0])


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d["init"].update({"joints2d": {"pelvis": [10, 10], "nose": [20, 20], "thorax": [30, 30]}}),
     "unknown joint name 'nose'"),
    (lambda d: d["init"]["joints2d"].update({"pelvis": [900.0, 10.0]}), "outside the 640x480 image"),
    (lambda d: d["camera"].update({"width": 320}), "but the camera says 320x480"),
])
def test_track_bad_inputs(body_seq, tmp_path, mutate, match):
    import shutil
    seq = tmp_path / "seq"
    shutil.copytree(body_seq, seq)
    d = {"init": json.loads((seq / "init.json").read_text()), "camera": json.loads((seq / "camera.json").read_text())}
    mutate(d)
    (seq / "init.json").write_text(json.dumps(d["init"]))
    (seq / "camera.json").write_text(json.dumps(d["camera"]))
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(seq), "--out", str(out), "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()


def test_track_missing_frames_and_empty_video(tmp_path, body_seq):
    seq = tmp_path / "seq"
    seq.mkdir()
    (seq / "camera.json").write_text((body_seq / "camera.json").read_text())
    (seq / "init.json").write_text((body_seq / "init.json").read_text())
    for setup, match in ((lambda: None, "no frames"), (lambda: (seq / "video.avi").write_bytes(b""), "empty or unreadable")):
        setup()
        r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(seq), "--out", str(tmp_path / "r.json"),
                            "--quiet"], capture_output=True, text=True)
        assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(tmp_path / "r.json"),
                        "--model", "arm", "--init", str(tmp_path / "arm_init.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "init file not found" in r.stderr
    (tmp_path / "arm_init.json").write_text(json.dumps({"frame": 0, "joints2d": {"pelvis": [300, 300]}}))
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(tmp_path / "r.json"),
                        "--model", "arm", "--init", str(tmp_path / "arm_init.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "needs clicks of a shoulder, an elbow and a wrist" in r.stderr


def test_background_descriptors_change_nothing(body_seq, tmp_path):
    """The next frame's descriptors computed in a background thread (the arm's default) track
    exactly as computed in turn, and leave torch's thread count as it was; a frame of the wrong
    size met in the background thread is the same one clear error."""
    from torchtrack.track.run import track_sequence
    threads = torch.get_num_threads()
    a = track_sequence(body_seq, model="arm", frames="0:4", iterations=2, progress=False)
    b = track_sequence(body_seq, model="arm", frames="0:4", iterations=2, progress=False, pipeline=False)
    assert a["settings"]["pipeline"] and not b["settings"]["pipeline"]
    assert np.array_equal(np.array(a["joints3d"]), np.array(b["joints3d"]))
    assert torch.get_num_threads() == threads
    # every frame's rows name the row of the previous frame's pool they descend from
    H = a["hypotheses"]
    assert H[0]["parent"] is None
    for prev, cur in zip(H[:-1], H[1:]):
        assert len(cur["parent"]) == len(cur["x"]) and all(0 <= p < len(prev["x"]) for p in cur["parent"])
    seq = tmp_path / "seq"
    shutil.copytree(body_seq, seq)
    frames = sorted((seq / "frames").iterdir())
    cv2.imwrite(str(frames[2]), np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(InputError, match="100x100"):
        track_sequence(seq, model="arm", frames="0:4", iterations=2, progress=False, pipeline=True)
    assert torch.get_num_threads() == threads


def test_headings_compare_modulo_a_full_turn():
    """The root's heading spans ±4π: x and x + 2π are one pose. Pruning merges them, the
    velocity between them is zero, the canonical form stays within the bounds. (A hypothesis at
    yaw −8° and its twin at 352° once made the constant-velocity prediction add 0.8 · 360°.)"""
    from torchtrack.track.hypotheses import prune
    from torchtrack.track.run import _parents
    m = BodyModel("human", dtype=torch.float64)
    L = m.layout
    iy = L.index("root_yaw")
    assert L.periodic.nonzero().flatten().tolist() == [iy]
    a = L.vector({"root_yaw": -8 * D, "l_elbow_flex": 0.5}, dtype=torch.float64)
    b = a.clone()
    b[iy] += 2 * math.pi
    c = a.clone()
    c[iy] += 30 * D
    assert torch.allclose(L.difference(b, a), torch.zeros_like(a), atol=1e-12)
    assert abs(float(L.difference(c, b)[iy]) - 30 * D) < 1e-12
    X = torch.stack([a, b, c])
    keep = prune(X, torch.tensor([0.1, 0.05, 0.2]), 3, L.metric(), 0.5, L.periodic)
    assert keep.tolist() == [1, 2]                                   # a is b's twin
    assert prune(X, torch.tensor([0.1, 0.05, 0.2]), 3, L.metric(), 0.5).numel() == 3   # without: kept
    can = L.canonical(torch.stack([b, b + 0 * b, a]))
    assert torch.allclose(can[0], a) and bool(((can >= L.lower) & (can <= L.upper)).all())
    assert torch.equal(_parents(a[None], torch.stack([c, b]), L), b[None])   # nearest modulo 2π


def test_initialisation_recovers_proportions_unlike_the_default(tmp_path):
    """A body proportioned like the motion-capture subjects retargeted to our skeleton (upper arms
    and clavicles ~0.8 of the model's defaults, thighs 0.89, shins 1.07), standing with its limbs
    near the image plane: the clicks (±2 px) recover its proportions (limb lengths up to the overall
    scale), not the defaults'. (A limb bent towards the camera is the monocular ambiguity between
    a joint angle and a bone length, which the initialisation settles towards straighter limbs.)"""
    from torchtrack.data.sequence import Sequence, load_init
    from torchtrack.data.synth import Renderer
    from torchtrack.image import compute_features
    cam = Camera.default(640, 480)
    r = Renderer("human", cam, seed=3)
    L = r.model.layout
    x = L.vector({"root_tz": 4.0, "root_yaw": 15 * D, "l_shoulder_abd": 35 * D, "r_shoulder_abd": 25 * D,
                  "l_elbow_flex": 10 * D, "r_elbow_flex": 12 * D, "l_knee_flex": 8 * D, "l_hip_abd": 10 * D,
                  "r_hip_abd": 8 * D})
    ratios = {"clavicle_width": 0.8, "upper_arm_length": 0.82, "forearm_length": 0.94, "thigh_length": 0.89,
              "shin_length": 1.07}
    for side in "lr":
        for n, f in ratios.items():
            x[L.index(f"{side}_{n}")] *= f
    x[L.index("neck_length")] *= 0.84
    r.write_sequence(tmp_path, x[None])
    ini = json.loads((tmp_path / "init.json").read_text())
    g = np.random.default_rng(0)
    ini["joints2d"] = {k: [v[0] + float(g.uniform(-2, 2)), v[1] + float(g.uniform(-2, 2))]
                       for k, v in ini["joints2d"].items()}
    (tmp_path / "init.json").write_text(json.dumps(ini))
    seq = Sequence(tmp_path)
    m = BodyModel("human")
    pool, _ = initialize_from_clicks(m, seq.camera, compute_features(seq.frame(0)),
                                     load_init(tmp_path / "init.json", m.joint_names, seq.camera), k=7)
    uv, _ = seq.camera.project(m.joints(pool[:1]))
    assert np.linalg.norm(uv[0].double().numpy() - seq.gt().joints2d[0], axis=-1).mean() < 3.0
    # a monocular view fixes proportions, not size (a larger body further away looks the same): the
    # limb lengths are compared after the estimate's overall scale, their median ratio to the truth
    names = [f"l_{n}" for n in ("upper_arm_length", "forearm_length", "thigh_length", "shin_length")] + ["spine_length"]
    ratio = np.array([float(pool[0, L.index(n)]) / float(x[L.index(n)]) for n in names])
    scaled = ratio / np.median(ratio)
    assert np.abs(scaled - 1).max() < 0.05, dict(zip(names, scaled.round(3)))


def test_size_prior_sets_the_body_size(tmp_path):
    """A monocular view fixes a body's proportions up to its size (a larger body further away looks
    the same), so the initialisation's size prior (``InitConfig.size``) decides the size. A body at
    0.9 of the model's default proportions, its limbs near the image plane, exact clicks: with the
    prior at 0.9 (the body default) its limb lengths come out within 4 % and its depth within 4 %;
    with the prior at 1 the same clicks give a body over 4 % too big and too far away (measured:
    0.98 / 0.98 against 1.056 / 1.053). The model's defaults are as they were afterwards."""
    from torchtrack.data.sequence import Sequence, load_init
    from torchtrack.data.synth import Renderer
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import BODY_SIZE, InitConfig
    assert InitConfig().body_size(BodyModel("human")) == BODY_SIZE == 0.9
    assert InitConfig().body_size(BodyModel("arm")) == 1.0
    assert InitConfig(hold_proportions=True, size=0.8).body_size(BodyModel("human")) == 1.0
    from torchtrack.track.run import track_sequence
    for bad in (0.1, float("nan")):                                  # checked before any work
        with pytest.raises(InputError, match="size-prior"):
            track_sequence(tmp_path / "none", size_prior=bad)
    cam = Camera.default(640, 480)
    r = Renderer("human", cam, seed=5)
    L = r.model.layout
    x = L.vector({"root_tz": 4.0, "root_yaw": 10 * D, "l_shoulder_abd": 40 * D, "r_shoulder_abd": 30 * D,
                  "l_elbow_flex": 15 * D, "r_elbow_flex": 10 * D, "l_hip_abd": 8 * D, "r_hip_abd": 6 * D})
    xi = L.mask("x_i")
    x[xi] *= 0.9
    r.write_sequence(tmp_path, x[None])
    seq = Sequence(tmp_path)
    m = BodyModel("human")
    before = m.layout.default.clone()
    ini = load_init(tmp_path / "init.json", m.joint_names, seq.camera)
    feats = compute_features(seq.frame(0))
    names = [f"{s}_{n}" for s in "lr" for n in ("upper_arm_length", "forearm_length", "thigh_length",
                                                 "shin_length")] + ["spine_length"]
    out = {}
    for size in (0.9, 1.0):
        pool, _ = initialize_from_clicks(m, seq.camera, feats, ini, k=3, config=InitConfig(size=size))
        ratio = np.median([float(pool[0, L.index(n)]) / float(x[L.index(n)]) for n in names])
        depth = float(seq.camera.to_camera(m.joints(pool[:1]))[0, 0, 2]) / float(
            seq.camera.to_camera(m.joints(x[None].to(m.dtype)))[0, 0, 2])
        out[size] = (ratio, depth)
    assert torch.equal(m.layout.default, before)
    assert abs(out[0.9][0] - 1) < 0.04 and abs(out[0.9][1] - 1) < 0.04, out
    assert out[1.0][0] > 1.04 and out[1.0][1] > 1.04 and out[1.0][0] > out[0.9][0] + 0.05, out


def _wave_skeleton_frame(shared_data, out):
    """FAIR's wave_hello clip (arms raised sideways) at frame 200, one frame, rendered as a body that
    is not the tracker's (``synth --body skeleton``; the truth is the clip's own skeleton)."""
    bvh = shared_data / "mocap/fair_animated_drawings/wave_hello.bvh"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "synth", "--bvh", str(bvh), "--out", str(out),
                        "--frames", "1", "--start", "200", "--azimuth", "20", "--body", "skeleton", "--seed", "2",
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from torchtrack.data.sequence import Sequence, load_init
    seq = Sequence(out)
    cam = seq.camera.gravity_aligned()[0]
    m = BodyModel("human")
    gt = seq.gt()
    G = torch.tensor(gt.joints3d[0][[gt.joints.index(n) for n in m.joint_names]], dtype=torch.float64)
    return seq, cam, m, load_init(out / "init.json", m.joint_names, cam), G


def _lean_degrees(m, cam, x, G):
    """Degrees between the pelvis → thorax of the model at x (1, D) and of the true joints G (J, 3)."""
    p, t = m.joint_names.index("pelvis"), m.joint_names.index("thorax")
    J = cam.to_camera(m.joints(x[:1])).double()[0]
    a, b = J[t] - J[p], G[t] - G[p]
    return math.degrees(math.acos(float((a @ b) / (a.norm() * b.norm()))))


def test_robust_pose_prior_keeps_a_foreign_body_with_raised_arms_upright(shared_data, tmp_path, capsys):
    """Stage 1 of the initialisation (the 2D fit to the clicks from four headings, the body's
    priors and size) on FAIR's wave_hello, arms raised sideways, as a body that is not the
    tracker's (``_wave_skeleton_frame``): with the quadratic joint-angle prior (``pose_robust=0``,
    before session 23) the cheapest way to reproduce the clicks leans the torso back by over 30°
    (the spine at its extension limit) and lowers the arms; with the robust one at c = 2 the torso
    stands within 6° of the truth (measured: 37.0° and 4.1°). (The default, c = 3, chosen because
    c = 2 takes the proportions test's body over its 5 %, keeps this lean: 34.6°; README, *Session
    23*.) ``track --init-pose-robust`` rejects a negative or NaN c with one clear error."""
    from torchtrack.ik import fit_joints_2d
    from torchtrack.track.initialize import BODY_POSE_ROBUST, BODY_SIZE, InitConfig, click_targets
    assert InitConfig().robust_pose(BodyModel("human")) == BODY_POSE_ROBUST == 3.0
    assert InitConfig().robust_pose(BodyModel("arm")) == 0.0
    assert InitConfig(pose_robust=0.5).robust_pose(BodyModel("arm")) == 0.5
    seq, cam, m, ini, G = _wave_skeleton_frame(shared_data, tmp_path / "wave")
    L = m.layout
    L.default = torch.where(L.mask("x_i"), L.default * BODY_SIZE, L.default)      # as the initialisation
    names, target = click_targets(m, ini, cam)
    cfg = InitConfig()
    pose_prior, proportion_prior = cfg.priors(m)
    lean = {}
    for c in (0.0, 2.0):
        fit = fit_joints_2d(m, cam, target, names, free=L.mask("x_a") | L.mask("x_i"), mirror=True,
                            pose_prior=pose_prior, proportion_prior=proportion_prior, upright_sigma=cfg.upright(m),
                            pose_robust=c, restarts=0)
        lean[c] = _lean_degrees(m, cam, fit.x, G)
    assert lean[2.0] < 6.0 < 30.0 < lean[0.0], lean
    _rejects_bad_values(tmp_path / "wave", tmp_path, capsys, "--init-pose-robust", ("-1", "nan"))


@pytest.mark.slow
def test_robust_pose_prior_through_the_whole_initialisation(shared_data, tmp_path):
    """The same frame through ``initialize_from_clicks`` (stages 1–3, depth flips; about a minute
    each here): the first hypothesis's torso within 6° of the truth with c = 2, over 30° off with
    ``pose_robust=0``; ``track --init-pose-robust`` reaches it and is recorded."""
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import InitConfig
    seq, cam, m, ini, G = _wave_skeleton_frame(shared_data, tmp_path / "wave")
    feats = compute_features(seq.frame(0))
    lean = {c: _lean_degrees(m, cam, initialize_from_clicks(m, cam, feats, ini, k=3,
                                                             config=InitConfig(pose_robust=c))[0], G)
            for c in (0.0, 2.0)}
    assert lean[2.0] < 6.0 < 30.0 < lean[0.0], lean
    from torchtrack.cli import main
    out = tmp_path / "r.json"
    assert main(["track", str(tmp_path / "wave"), "--out", str(out), "--quiet", "--init-pose-robust", "0"]) == 0
    r = json.loads(out.read_text())
    assert r["settings"]["init_pose_robust"] == 0.0
    assert _lean_degrees(m, cam, torch.tensor(r["parameters"]["values"][:1], dtype=m.dtype), G) > 30.0


def test_arm_pose_from_body_puts_the_arm_where_the_body_has_it():
    """The arm model's root (the shoulder's place, the thorax's orientation), angles and lengths
    taken from the full body: both arms' joints coincide with the body's."""
    from torchtrack.track.initialize import arm_pose_from_body
    body = BodyModel("human")
    for side, name in (("r", "arm"), ("l", "arm_left")):
        arm = BodyModel(name)
        xb = torch.stack([body.layout.vector({"root_tz": 4.0, "root_yaw": 0.7, "root_pitch": 0.2, "root_roll": -0.1,
                                              "spine_rot": 0.3, "spine_flex": 0.2, f"{side}_shoulder_flex": 0.8,
                                              f"{side}_shoulder_abd": 0.4, f"{side}_elbow_flex": 1.0,
                                              f"{side}_upper_arm_length": 0.3}),
                          body.layout.vector({"root_tx": 0.5, "root_yaw": -2.5, f"{side}_shoulder_flex": 2.0,
                                              f"{side}_shoulder_rot": -0.5, f"{side}_elbow_flex": 0.3})])
        x = arm_pose_from_body(arm, body, xb)
        ja, jb = arm.joints(x), body.joints(xb)
        for n in arm.joint_names:
            assert float((ja[:, arm.joint_names.index(n)] - jb[:, body.joint_names.index(n)]).norm(dim=-1).max()) < 1e-5, n


def test_arm_initialisation_takes_the_torso_from_the_clicks(body_seq):
    """--model arm: the torso the arm hangs from is held upright and facing the camera, and, with
    the body's other joints clicked, also turned as the full body fitted to the clicks has it
    (close to the rendered one); the pool reproduces the arm's clicks either way."""
    from torchtrack.data.sequence import Init, Sequence, load_init
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import arm_from_body, arm_pose_from_body
    seq = Sequence(body_seq)
    cam = seq.camera
    arm, body = BodyModel("arm"), BodyModel("human")
    L = arm.layout
    ini = load_init(body_seq / "init.json", body.joint_names, cam)
    own = {k: v for k, v in ini.joints2d.items() if k in arm.joint_names}
    others = {k: v for k, v in ini.joints2d.items() if k not in arm.joint_names}
    feats = compute_features(seq.frame(0))
    truth = torch.tensor(json.loads((body_seq / "poses.json").read_text())["poses"][0])[None]
    true_root = arm_pose_from_body(arm, body, truth)
    rot = [L.index(n) for n in ("root_yaw", "root_pitch", "root_roll")]
    from_body = arm_from_body(arm, cam, ini.joints2d)
    assert float((from_body[0, rot] - true_root[0, rot]).abs().max()) < 10 * D        # 6° here
    gt = seq.gt()
    for clicks in (others, None):
        pool, info = initialize_from_clicks(arm, cam, feats, Init(0, dict(own)), k=3, body_clicks=clicks)
        uv, _ = cam.project(arm.joints(pool[:1]))
        assert info["reprojection_px"] < 1.0
        assert np.linalg.norm(uv[0].double().numpy() - gt.joints2d[0][[gt.joints.index(n) for n in arm.joint_names]],
                              axis=-1).mean() < 3.0
        for x in pool:
            facing = float(x[rot[1]]) == 0.0 and float(x[rot[2]]) == 0.0
            if facing:                                                      # upright, front to the camera
                p = x[[L.index("root_tx"), L.index("root_ty"), L.index("root_tz")]]
                to_cam = cam.center.to(p) - p
                to_cam[1] = 0
                yaw = float(x[rot[0]])
                front = torch.tensor([-math.sin(yaw), 0.0, -math.cos(yaw)])       # the body faces −z at yaw 0
                assert float(front @ (to_cam / to_cam.norm())) > 0.9999
            else:                                                           # the body's torso
                assert clicks is not None and torch.allclose(x[rot], from_body[0, rot], atol=1e-3)


def test_track_arm_from_body_clicks_cli(body_seq, tmp_path):
    """`track --model arm` on a sequence whose init.json clicks the whole body: follows the right
    arm (the other clicks place its torso), with the arm's rest pull, eq. 5's k and flow σ recorded
    in the settings; a bad --pose-sigma, --k-occ, --sigma-flow or --min-joint-separation is one clear
    error and no result."""
    out = tmp_path / "arm.json"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(out), "--model", "arm",
                        "--frames", "0:3", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["joints"] == ["r_shoulder", "r_elbow", "r_wrist"] and res["settings"]["pose_sigma"] == 0.3
    assert res["settings"]["k_occ"] == OCCLUSION_DEFAULTS["arm"]
    assert res["settings"]["sigma_flow"] == FLOW_SIGMA_DEFAULTS["arm"] == 9.0
    assert (res["settings"]["sample_metric"], res["settings"]["min_joint_separation"]) == ("layout", 0.0)
    gt = json.loads((body_seq / "gt.json").read_text())
    g2 = np.array(gt["joints2d"])[:2][:, [gt["joints"].index(n) for n in res["joints"]]]
    assert np.linalg.norm(np.array(res["joints2d"])[:2] - g2, axis=-1).mean() < 3.0   # (this 6-frame copy moves fast after)
    bad = tmp_path / "bad.json"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(bad), "--model", "arm",
                        "--pose-sigma", "-1", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "--pose-sigma" in r.stderr and "Traceback" not in r.stderr and not bad.exists()
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(bad), "--model", "arm",
                        "--k-occ", "nan", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "--k-occ" in r.stderr and "Traceback" not in r.stderr and not bad.exists()
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(bad), "--model", "arm",
                        "--sigma-flow", "0", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "--sigma-flow" in r.stderr and "Traceback" not in r.stderr and not bad.exists()
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(bad), "--model", "arm",
                        "--min-joint-separation", "-0.01", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "--min-joint-separation" in r.stderr and "Traceback" not in r.stderr and not bad.exists()


def test_tracking_does_not_depend_on_the_world_convention(body_seq, tmp_path):
    """The same frames with camera.json in a z-up world (as motion capture and many renderers
    have it) track exactly as in the y-down one: the body model's upright is the world's up."""
    from torchtrack.track.run import track_sequence
    zup = tmp_path / "zup"
    shutil.copytree(body_seq, zup)
    cam = json.loads((zup / "camera.json").read_text())
    Q0 = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])                  # y-down world point → z-up
    cam["R"] = (np.array(cam["R"]) @ Q0.T).tolist()
    (zup / "camera.json").write_text(json.dumps(cam))
    for model in ("human", "arm"):                  # an arm's torso is held upright: also the world's
        a = track_sequence(body_seq, model=model, frames="0:2", iterations=2, progress=False)
        b = track_sequence(zup, model=model, frames="0:2", iterations=2, progress=False)
        assert np.abs(np.array(a["joints3d"]) - np.array(b["joints3d"])).max() < 2e-3, model
        assert np.abs(np.array(a["joints2d"]) - np.array(b["joints2d"])).max() < 0.5, model
        assert np.allclose(np.array(b["settings"]["world_rotation"]) @ Q0, np.eye(3))


def test_track_resampled_reports_full_size_pixels(body_seq, tmp_path):
    """--max-size tracks a smaller copy of the frames; joints2d and the overlay are in the frames'
    own pixels, and the clicks' frame-0 fit lands on the rendered joints there."""
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(out), "--frames", "0:2",
                        "--max-size", "320", "--iterations", "2", "--quiet", "--overlay", str(tmp_path / "o.avi")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["settings"]["work_size"] == [320, 240] and res["settings"]["max_size"] == 320
    gt = json.loads((body_seq / "gt.json").read_text())
    err = np.linalg.norm(np.array(res["joints2d"][0]) - np.array(gt["joints2d"][0]), axis=-1)
    assert err.mean() < 4.0                                     # full-size pixels (clicks carry ±2 px noise)
    cap = cv2.VideoCapture(str(tmp_path / "o.avi"))
    ok, frame = cap.read()
    assert ok and frame.shape[:2] == (480, 640)
    r = subprocess.run([sys.executable, "-m", "torchtrack", "track", str(body_seq), "--out", str(tmp_path / "bad.json"),
                        "--max-size", "-1", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "--max-size" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "bad.json").exists()


def test_lineage_choices_follow_the_parents():
    """scripts/lineages.py's choices on a hand-made pool history: the per-frame estimate, the
    last frame's best followed back, the least summed cost, and a fixed lag."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("lineages", Path(__file__).resolve().parents[1] / "scripts" / "lineages.py")
    lin = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lin)
    H = [{"cost": [1.0, 2.0], "parent": None},
         {"cost": [5.0, 1.0], "parent": [1, 0]},           # row 0 descends from row 1, row 1 from row 0
         {"cost": [3.0, 0.5, 9.0], "parent": [0, 1, 1]}]
    assert lin.choices(H, "estimate") == [0, 1, 1]
    assert lin.choices(H, "final") == [0, 1, 1]           # frame 2 row 1 ← frame 1 row 1 ← frame 0 row 0
    # sums: frame 1 [5 + 2, 1 + 1] = [7, 2]; frame 2 [3 + 7, 0.5 + 2, 9 + 2]: row 1, the same lineage
    assert lin.choices(H, "sum") == [0, 1, 1]
    H[2]["cost"] = [0.1, 0.5, 9.0]                         # now frame 2's best is row 0, from frame 1's row 0
    assert lin.choices(H, "final") == [1, 0, 0]
    assert lin.choices(H, "sum") == [0, 1, 1]             # 0.1 + 7 > 0.5 + 2
    # frame t: the ancestor of frame t + 1's best (frame 1: row 1, from row 0; frame 2: row 0, from row 0)
    assert lin.choices(H, "lag", 1) == [0, 0, 0]


def test_lineage_estimate(body_seq):
    """``estimate="lineage"``: the same tracking, and an estimate that is one history: each
    frame's chosen row is the parent of the next frame's, the last is the last frame's least
    cost, and joints3d / parameters are those rows' (against the model's own joints); the
    particle filters and css have no lineages and say so."""
    from torchtrack.track.hypotheses import lineage_rows
    from torchtrack.track.run import track_sequence
    a = track_sequence(body_seq, frames="0:4", iterations=2, progress=False)
    b = track_sequence(body_seq, frames="0:4", iterations=2, progress=False, estimate="lineage")
    assert [h["x"] for h in a["hypotheses"]] == [h["x"] for h in b["hypotheses"]]
    rows, H = b["estimate_rows"], b["hypotheses"]
    assert rows == lineage_rows([h["cost"] for h in H], [h["parent"] for h in H])
    assert rows[-1] == int(np.argmin(H[-1]["cost"])) and b["settings"]["estimate"] == "lineage"
    assert all(H[t + 1]["parent"][rows[t + 1]] == rows[t] for t in range(len(rows) - 1))
    m = BodyModel("human")
    X = torch.tensor([H[t]["x"][i] for t, i in enumerate(rows)], dtype=m.dtype)
    assert np.allclose(b["parameters"]["values"], X.numpy(), atol=1e-4)
    cam = Camera.load(body_seq / "camera.json").gravity_aligned()[0]
    # the reported joints: the rows' joints with the offsets calibrated on the lineage's first row
    from torchtrack.track.offsets import fit_joint_offsets, offset_joints
    clicks = json.loads((body_seq / "init.json").read_text())["joints2d"]
    o, _ = fit_joint_offsets(m, cam, X[0], clicks)
    assert np.allclose(b["joint_offsets"]["offsets_m"], o.numpy(), atol=2e-5)
    assert np.allclose(b["joints3d"], cam.to_camera(offset_joints(m, X, o)).numpy(), atol=1e-3)
    assert b["estimate_cost"] == [H[t]["cost"][i] for t, i in enumerate(rows)]
    with pytest.raises(InputError, match="lineage"):
        track_sequence(body_seq, frames="0:2", method="css", estimate="lineage", progress=False)
    with pytest.raises(InputError, match="--estimate"):
        track_sequence(body_seq, frames="0:2", estimate="best", progress=False)


@pytest.mark.parametrize("score", ["silhouette", "chamfer_score"])
def test_mht_foreground_scores(score):
    """``MHTConfig.silhouette`` and ``chamfer_score`` w: the kept samples' scores are their
    edge-only costs plus w times their silhouette mismatch (``Objective.silhouette_of``) or their
    chamfer term (``Objective.chamfer_of``, which equals the cost's own chamfer term at
    ``CostConfig.chamfer_weight`` 1) where the frame has a foreground map, the edge-only costs
    alone without one."""
    from helpers import body_beside_scene

    from torchtrack.cost import CostConfig, Objective
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.02, 0.7)
    pool = x0.expand(3, -1).clone()
    for bg in (r.background, None):
        feats = compute_features(f1, f0, background=bg)
        res = MultipleHypothesisTracker(m, cam, MHTConfig(hypotheses=3, directions=2, iterations=1, **{score: 0.5})
                                        ).step(pool.clone(), feats, prev_pool=pool.clone())
        obj = Objective(m, cam, feats)
        ev = obj.evaluate(res.next_pool, edge_only=True)
        extra = obj.silhouette_of(ev) if score == "silhouette" else obj.chamfer_of(ev)
        assert (extra is None) == (bg is None)
        want = ev.cost if extra is None else ev.cost + 0.5 * extra
        assert torch.allclose(res.next_cost, want, atol=1e-5), (res.next_cost, want)
        if extra is not None and score == "chamfer_score":
            on = Objective(m, cam, feats, CostConfig(chamfer_weight=1.0)).evaluate(res.next_pool, edge_only=True)
            assert torch.allclose(on.terms["chamfer"], extra, atol=1e-7) and float(extra.min()) > 0


def test_joint_offsets_report_a_body_at_its_own_joints(body_seq, tmp_path, capsys):
    """A body whose joint centres are not the model's: the body experiment's frames with its
    ground-truth joints (and the clicks with them) moved 6 cm, in a direction fixed in the part
    that carries each joint, from where the rendered body's joints are. With ``joint_offsets``
    (the default) the reported joints follow the moved joints through the sequence; the poses
    tracked are the same as without; off, the reported joints are the model's. Bad values of
    ``--offset-floor``, ``--max-offset`` and ``--silhouette`` are one clear error each."""
    from torchtrack.data.sequence import load_gt
    from torchtrack.track.offsets import offset_frames
    from torchtrack.track.run import track_sequence
    seq = tmp_path / "seq"
    shutil.copytree(body_seq, seq)
    m = BodyModel("human", dtype=torch.float64)
    cam = Camera.load(seq / "camera.json").gravity_aligned()[0].to(dtype=torch.float64)
    poses = json.loads((seq / "poses.json").read_text())
    X = torch.tensor(poses["poses"], dtype=torch.float64)                        # (T, D) the truth
    g = torch.Generator().manual_seed(5)
    o = torch.randn(len(m.joint_names), 3, generator=g, dtype=torch.float64)
    o = 0.06 * o / o.norm(dim=-1, keepdim=True)                                  # in the carriers' frames
    R = m.frames(X)[offset_frames(m), :, :3, :3].transpose(0, 1)                # (T, J, 3, 3)
    delta = (R @ o.unsqueeze(-1)).squeeze(-1) @ cam.R.T                         # camera frame, (T, J, 3)
    gt = json.loads((seq / "gt.json").read_text())
    order = [gt["joints"].index(n) for n in m.joint_names]
    j3 = np.asarray(gt["joints3d"])
    j3[:, order] += delta.numpy()
    uv = cam.project_camera(torch.tensor(j3))
    ini = json.loads((seq / "init.json").read_text())
    for n, c in ini["joints2d"].items():                                       # the clicks' noise kept
        k = gt["joints"].index(n)
        ini["joints2d"][n] = (np.asarray(c) - np.asarray(gt["joints2d"][0][k]) + uv[0, k].numpy()).tolist()
    gt["joints3d"], gt["joints2d"] = j3.tolist(), uv.numpy().tolist()
    (seq / "gt.json").write_text(json.dumps(gt))
    (seq / "init.json").write_text(json.dumps(ini))
    cache = {}
    on = track_sequence(seq, frames="0:3", iterations=3, progress=False, init_cache=cache)
    off = track_sequence(seq, frames="0:2", iterations=3, progress=False, init_cache=cache, joint_offsets=False)
    assert on["settings"]["joint_offsets"] and not off["settings"]["joint_offsets"] and "joint_offsets" not in off
    assert np.allclose(on["parameters"]["values"][:2], off["parameters"]["values"], atol=1e-9)  # same tracking
    mo = BodyModel("human")
    Xo = torch.tensor(off["parameters"]["values"], dtype=mo.dtype)
    assert np.allclose(off["joints2d"], cam.to(dtype=mo.dtype).project(mo.joints(Xo))[0].numpy(), atol=1e-2)
    rec = on["joint_offsets"]
    assert rec["clicked"] == list(ini["joints2d"]) and max(rec["after_px"]) <= 1.0 + 1e-3       # the floor
    # against the moved truth: the model's joints miss by the offsets (less what the initialisation's
    # fit to the moved clicks took up), the reported ones by the tracking's error alone
    truth = load_gt(seq / "gt.json")
    Xt = torch.tensor(on["parameters"]["values"], dtype=torch.float64)
    model_uv = cam.project(m.joints(Xt))[0].numpy()
    e_on = np.linalg.norm(np.asarray(on["joints2d"]) - truth.joints2d[:3][:, order], axis=-1).mean(-1)
    e_model = np.linalg.norm(model_uv - truth.joints2d[:3][:, order], axis=-1).mean(-1)
    assert (e_on < e_model - 1.0).all() and e_on[0] < 2.0 and e_model[0] > 3.0, (e_on, e_model)
    ev_model = evaluate({**on, "joints3d": cam.to_camera(m.joints(Xt)).tolist(), "joints2d": model_uv.tolist()}, truth)
    assert evaluate(on, truth)["mpjpe_mm"] < ev_model["mpjpe_mm"]
    _rejects_bad_values(body_seq, tmp_path, capsys, "--offset-floor", ("-1", "nan"))
    _rejects_bad_values(body_seq, tmp_path, capsys, "--max-offset", ("-0.1", "inf"))
    _rejects_bad_values(body_seq, tmp_path, capsys, "--silhouette", ("-1", "nan"))


def test_weight_options(body_seq, tmp_path, capsys):
    """``track --outline``, ``--chamfer``, ``--chamfer-score``, ``--spill`` and ``--click-weight``
    reach the cost, mht's settings and the initialisation, and are recorded (the click weights'
    default too); a negative or NaN weight, an unknown joint or a malformed item is one clear
    error each."""
    from torchtrack.track.initialize import CLICK_WEIGHTS
    from torchtrack.track.run import track_sequence
    res = track_sequence(body_seq, frames="0:2", iterations=2, progress=False, spill=0.5, outline=0.0,
                         chamfer=0.0, chamfer_score=0.5, click_weights={"thorax": 0.5})
    st = res["settings"]
    assert (st["spill"], st["outline"], st["chamfer"], st["chamfer_score"]) == (0.5, 0.0, 0.0, 0.5)
    assert st["click_weights"] == {"thorax": 0.5}
    assert track_sequence(body_seq, frames="0:1", progress=False)["settings"]["click_weights"] == CLICK_WEIGHTS
    for option in ("--outline", "--chamfer", "--chamfer-score", "--spill"):
        _rejects_bad_values(body_seq, tmp_path, capsys, option, ("-1", "nan"))
    _rejects_bad_values(body_seq, tmp_path, capsys, "--click-weight", ("neck=1", "thorax=-1", "thorax=nan", "thorax"))


def test_arm_root_options(body_seq, tmp_path, capsys):
    """``track --model arm --arm-root``: ``fixed`` (the paper's 7-DOF arm) holds the root after the
    initialisation, ``translate`` tracks the shoulder's position but not the torso's orientation,
    ``free`` both; an unknown value is one clear error (exit 2, no result)."""
    from torchtrack.cli import main
    out = tmp_path / "r.json"
    moved = {}
    for root in ("fixed", "translate", "free"):
        assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--iterations", "3", "--frames", "0:4",
                     "--model", "arm", "--arm-root", root]) == 0
        r = json.loads(out.read_text())
        assert r["settings"]["arm_root"] == root
        names, H = r["parameters"]["names"], r["hypotheses"]
        # how far each optimised hypothesis's root moved from the pool row it descends from
        # (the pool may hold several roots, the initialisation's flips: compare along lineages)
        step = np.zeros(len(names))
        for prev, cur in zip(H[:-1], H[1:]):
            px, cx = np.array(prev["x"]), np.array(cur["x"])
            step = np.maximum(step, np.abs(cx - px[cur["parent"]]).max(0))
        moved[root] = {n: float(step[names.index(n)]) for n in ("root_tx", "root_ty", "root_tz", "root_yaw",
                                                                 "root_pitch", "root_roll")}
    rot, trans = ("root_yaw", "root_pitch", "root_roll"), ("root_tx", "root_ty", "root_tz")
    assert all(s < 1e-4 for s in moved["fixed"].values()), moved["fixed"]
    assert max(moved["translate"][n] for n in trans) > 1e-3 and all(moved["translate"][n] < 1e-4 for n in rot)
    assert max(moved["free"][n] for n in rot) > 1e-3
    bad = tmp_path / "bad.json"
    with pytest.raises(SystemExit) as e:
        main(["track", str(body_seq), "--out", str(bad), "--quiet", "--model", "arm", "--arm-root", "loose"])
    assert e.value.code == 2 and "--arm-root" in capsys.readouterr().err and not bad.exists()


def test_dynamics_precision_root_sigma():
    """The dynamical prior's precision: metric / (σ² N) on the free columns, zero elsewhere;
    ``root_sigma`` replaces σ on the root columns it names (an arm's tracked shoulder), and alone
    (σ = 0) makes a prior on those columns only."""
    from torchtrack.track.hypotheses import dynamics_precision
    metric = torch.tensor([400.0, 400.0, 100.0, 4.0, 9.0])
    free = torch.tensor([True, True, True, True, False])
    root = torch.tensor([True, True, False, False, False])
    p = dynamics_precision(metric, free, 1.0, 10)
    assert torch.allclose(p, torch.tensor([40.0, 40.0, 10.0, 0.4, 0.0]))
    q = dynamics_precision(metric, free, 1.0, 10, root, 0.1)
    assert torch.allclose(q, torch.tensor([4000.0, 4000.0, 10.0, 0.4, 0.0]))
    r = dynamics_precision(metric, free, 0.0, 10, root, 0.5)
    assert torch.allclose(r, torch.tensor([160.0, 160.0, 0.0, 0.0, 0.0]))
    assert dynamics_precision(metric, free, 0.0, 10) is None and dynamics_precision(metric, free, 0.0, 10, root, 0.0) is None


def test_torso_yaw_script_measures_a_known_turn(tmp_path):
    """scripts/torso_yaw.py on hand-made joints: the truth's shoulders and hips turned by 30° about
    the vertical, the tracked shoulders by 10° only: a shoulder lag of 20°, a hip lag of 0, a wider
    tracked shoulder span; and a missing file exits non-zero with one line."""
    names = ["l_shoulder", "r_shoulder", "l_hip", "r_hip"]
    base = np.array([[0.2, -0.4, 0.0], [-0.2, -0.4, 0.0], [0.1, 0.4, 0.0], [-0.1, 0.4, 0.0]])

    def turned(deg):                                   # about the camera's y axis, around the body at z = 4
        a = math.radians(deg)
        R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        return base @ R.T + [0.0, 0.0, 4.0]
    truth = np.concatenate([turned(30.0)[:2], turned(30.0)[2:]])
    tracked = np.concatenate([turned(10.0)[:2], turned(30.0)[2:]])
    proj = lambda j: (500 * j[:, :2] / j[:, 2:] + 320).tolist()       # noqa: E731
    (tmp_path / "r.json").write_text(json.dumps({"joints": names, "joints3d": [tracked.tolist()],
                                                 "joints2d": [proj(tracked)]}))
    (tmp_path / "gt.json").write_text(json.dumps({"joints": names, "joints3d": [truth.tolist()],
                                                  "joints2d": [proj(truth)]}))
    script = str(Path(__file__).resolve().parents[1] / "scripts" / "torso_yaw.py")
    r = subprocess.run([sys.executable, script, str(tmp_path / "r.json"), str(tmp_path / "gt.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    row = out["frames"][0]
    assert abs(row["shoulder_yaw"][1] - row["shoulder_yaw"][0]) == pytest.approx(20.0, abs=0.2)
    assert abs(row["shoulder_lag"]) == pytest.approx(20.0, abs=0.2) and abs(row["hip_lag"]) < 0.1
    assert out["max_abs_shoulder_lag"] == pytest.approx(20.0, abs=0.2)
    assert row["shoulder_span_px"][0] > row["shoulder_span_px"][1]      # less turned: wider in the image
    r = subprocess.run([sys.executable, script, str(tmp_path / "none.json"), str(tmp_path / "gt.json")],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "none.json" in r.stderr and "Traceback" not in r.stderr


def test_aspect_prior_derivatives_and_what_it_fixes():
    """``initialize.aspect_problem``: zero residuals at the model's default shape; the analytic
    Jacobian against central differences; and minimised over the a2 columns alone from a body whose
    widths a1 were scaled, each part's a2 follows its a1 to the default aspect (what stage 2 does
    with a depth the first view cannot see)."""
    from torchtrack.optim import OptimOptions, minimize
    from torchtrack.track.initialize import SumProblem, aspect_problem
    m = BodyModel("human", dtype=torch.float64)
    L = m.layout
    assert aspect_problem(m, 0.0) is None
    prob = aspect_problem(m, 0.1)
    x0 = L.default.to(torch.float64)[None].clone()
    r, J = prob.jacobian(x0)
    assert r.shape == (1, len([p for p in m.part_names if f"{p}.a1" in L.names])) and r.abs().max() < 1e-12
    a1 = torch.tensor([n.endswith(".a1") for n in L.names])
    a2 = torch.tensor([n.endswith(".a2") for n in L.names])
    g = torch.Generator().manual_seed(3)
    x = x0.clone()
    x[:, a1] *= 1.0 + 0.3 * torch.rand(int(a1.sum()), generator=g, dtype=torch.float64)
    r, J = prob.jacobian(x)
    for c in torch.nonzero(a1 | a2).squeeze(1)[::5].tolist():
        h = 1e-6
        xp, xm = x.clone(), x.clone()
        xp[0, c] += h
        xm[0, c] -= h
        fd = (prob.residual(xp) - prob.residual(xm)) / (2 * h)
        assert torch.allclose(J[0, :, c], fd[0], atol=1e-6)
    assert float(SumProblem(prob, prob).cost(x)[0]) == pytest.approx(2 * float(prob.cost(x)[0]))
    lo, hi, W = L.lower.to(torch.float64), L.upper.to(torch.float64), L.metric(dtype=torch.float64)
    fit = minimize(prob, x, lo, hi, W, a2, OptimOptions(max_iter=20)).x
    ratio0 = x0[0, a2] / x0[0, a1]
    assert torch.allclose(fit[0, a2] / fit[0, a1], ratio0, rtol=1e-6)
    assert torch.equal(fit[0, a1], x[0, a1])                      # the held widths did not move


def test_track_cli_aspect_sigma(body_seq, tmp_path, capsys):
    """``track --aspect-sigma σ`` reaches the initialisation: recorded in the settings, and the first
    frame's parts keep nearer the default aspect a2 / a1 than without it (the default, 0); a negative
    or NaN value is one clear error, exit 2, no result."""
    from torchtrack.cli import main
    from torchtrack.track.initialize import aspect_problem
    deviation = aspect_problem(BodyModel("human", dtype=torch.float64), 1.0).residual   # log(a2/a1) − default's
    spread = {}
    for label, extra in (("off", []), ("on", ["--aspect-sigma", "0.02"])):
        out = tmp_path / f"{label}.json"
        assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--frames", "0:1"] + extra) == 0
        r = json.loads(out.read_text())
        assert r["settings"]["aspect_sigma"] == (0.02 if extra else 0.0)
        x = torch.tensor(r["parameters"]["values"][:1], dtype=torch.float64)
        spread[label] = float(deviation(x).abs().max())
    assert spread["on"] < 0.5 * spread["off"], spread
    _rejects_bad_values(body_seq, tmp_path, capsys, "--aspect-sigma", ("-1", "nan"))


def test_track_cli_background(body_seq, tmp_path, capsys):
    """``track --background median|FILE``: recorded in the settings (the default ``auto``:
    ``test_track_and_evaluate_cli``) and the file read as the empty scene
    (``run.scene_background``); a missing file, an unreadable one or one of another size is one
    clear error naming the file, exit 2, no result."""
    from torchtrack.cli import main
    from torchtrack.data.sequence import Sequence
    from torchtrack.track.run import scene_background
    seq = Sequence(body_seq)
    scene = tmp_path / "scene.png"
    cv2.imwrite(str(scene), seq.frame(0))
    bg, used = scene_background(seq, range(2), str(scene))
    assert used == str(scene) and np.array_equal(bg, seq.frame(0))
    half = scene_background(seq, range(2), str(scene), (seq.camera.width // 2, seq.camera.height // 2))[0]
    assert half.shape == (seq.camera.height // 2, seq.camera.width // 2, 3)       # at the working size
    out = tmp_path / "median.json"
    assert main(["track", str(body_seq), "--out", str(out), "--quiet", "--frames", "0:2", "--background", "median"]) == 0
    r = json.loads(out.read_text())
    assert r["settings"]["background"] == r["settings"]["background_used"] == "median"
    assert "still_pixels" in r
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 12, 3), np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    bad = tmp_path / "bad.json"
    for path, match in ((tmp_path / "missing.png", "no such background image"),
                        (junk, "cannot read the background"), (small, "background is 12x10")):
        capsys.readouterr()
        assert main(["track", str(body_seq), "--out", str(bad), "--quiet", "--frames", "0:2",
                     "--background", str(path)]) == 2
        err = capsys.readouterr().err
        assert match in err and str(path) in err and "Traceback" not in err
        assert not bad.exists()


def test_still_body_keeps_its_flow():
    """A body that stood still while the background was taken (the background holds it): the
    foreground map on it is 0, so the flow term would drop every node of it. ``still_body``
    finds those pixels (inside the body's rasterised silhouette, where the foreground is under ½),
    and ``FrameFeatures.with_still`` gives the flow term its weights back there, while a pose
    beside the body, on the true background, stays gated."""
    from helpers import body_beside_scene
    from torchtrack.cost import Objective
    from torchtrack.image import compute_features
    from torchtrack.track.run import still_body
    cam, r, m, x0, f0, f1, aside = body_beside_scene(0.01, 0.65)
    held = compute_features(f1, f0, background=f0)                       # the background holds the body
    clean = compute_features(f1, f0, background=r.background)
    still = still_body(m, cam, x0, compute_features(f0, background=f0).foreground)
    sil = still_body(m, cam, x0, torch.zeros(240, 320))                  # the whole silhouette
    assert still.shape == (240, 320) and 1000 < int(sil.sum())
    assert not bool((still & ~sil).any()) and int(still.sum()) > 0.9 * int(sil.sum())
    assert not bool(still_body(m, cam, x0, compute_features(f0, background=r.background).foreground).sum() > 0.1 * sil.sum())
    conf = lambda f, xp: float(Objective(m, cam, f, x_prev=xp[None]).flow_conf.sum())   # noqa: E731
    plain = conf(compute_features(f1, f0), x0)
    assert conf(held, x0) < 0.1 * plain                                   # gated off: the map says background
    assert conf(held.with_still(still), x0) > 0.8 * plain                 # given back
    assert conf(clean.with_still(still), aside) < 0.05 * conf(compute_features(f1, f0), aside)
    assert held.with_still(None) is held


def test_auto_background_only_for_a_still_camera(tmp_path):
    """``--background auto``: the median of the frames where the camera stands still (a body moving
    over a fixed background), none where it pans (the whole background shifting by 3 px a frame,
    measured by ``camera_motion``) or where there are too few frames to take a median over."""
    from torchtrack.data.sequence import Sequence
    from torchtrack.track.run import BACKGROUND_MIN_FRAMES, camera_motion, scene_background
    rng = np.random.default_rng(4)
    wide = cv2.GaussianBlur(rng.integers(0, 255, (120, 260, 3)).astype(np.uint8), (0, 0), 2.0)
    blob = np.full((30, 20, 3), 20, np.uint8)
    for label, pan in (("still", 0), ("pan", 3)):
        d = tmp_path / label / "frames"
        d.mkdir(parents=True)
        for i in range(12):
            f = wide[:, pan * i:pan * i + 160].copy()
            f[40:70, 10 + 10 * i:30 + 10 * i] = blob
            cv2.imwrite(str(d / f"{i:04d}.png"), f)
        Camera.default(160, 120).save(tmp_path / label / "camera.json")
    still, pan = Sequence(tmp_path / "still"), Sequence(tmp_path / "pan")
    assert camera_motion(list(still.frames())) < 0.2 and 2.0 < camera_motion(list(pan.frames())) < 4.0
    bg, used = scene_background(still, range(12), "auto")
    assert used == "auto: median" and np.abs(bg.astype(float) - wide[:, :160]).mean() < 2.0
    assert scene_background(pan, range(12), "auto")[0] is None
    assert "camera moves" in scene_background(pan, range(12), "auto")[1]
    assert scene_background(pan, range(12), "median")[1] == "median"          # asked for: taken anyway
    few = range(BACKGROUND_MIN_FRAMES - 1)
    assert scene_background(still, few, "auto") == (None, f"auto: none ({len(few)} frames, fewer than 10)")
    assert scene_background(still, range(12), None) == (None, None)


def test_limb_samples_redraw_one_limb_within_the_bounds():
    """``limb_columns``: a body's four limbs, each its shoulder and elbow (hip and knee) columns;
    an arm model's one. ``limb_samples``: each block of n rows changes its own limb's columns only,
    within the bounds, the Gaussian half near the pose and the uniform half spread over the
    range, and the same generator seed draws the same rows."""
    from torchtrack.track.hypotheses import limb_columns, limb_samples
    m = BodyModel("human")
    L = m.layout
    free = L.mask("x_a")
    limbs = limb_columns(L, free)
    names = [sorted(L.names[i] for i in c.tolist()) for c in limbs]
    assert names == [sorted(f"l_{j}" for j in ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow_flex")),
                     sorted(f"l_{j}" for j in ("hip_flex", "hip_abd", "hip_rot", "knee_flex")),
                     sorted(f"r_{j}" for j in ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow_flex")),
                     sorted(f"r_{j}" for j in ("hip_flex", "hip_abd", "hip_rot", "knee_flex"))]
    arm = BodyModel("arm")
    assert len(limb_columns(arm.layout, arm.layout.mask("x_a"))) == 1
    x = L.clamp(L.vector({"root_tz": 4.0, "l_elbow_flex": 0.5, "r_knee_flex": 0.3}))
    n, sigma = 40, 0.1
    S = limb_samples(x, limbs, n, L.lower, L.upper, sigma, torch.Generator().manual_seed(3))
    assert S.shape == (4 * n, L.dim)
    assert bool(((S >= L.lower) & (S <= L.upper)).all())
    for k, c in enumerate(limbs):
        block = S[k * n:(k + 1) * n]
        other = torch.ones(L.dim, dtype=torch.bool)
        other[c] = False
        assert torch.equal(block[:, other], x.expand(n, -1)[:, other])          # one limb moved
        near, spread = block[:n // 2, c], block[n // 2:, c]
        assert float((near - x[c]).abs().max()) <= 5 * sigma + 1e-6
        span = (spread.amax(0) - spread.amin(0)) / (L.upper[c] - L.lower[c])
        assert bool((span > 0.5).all()), span
    again = limb_samples(x, limbs, n, L.lower, L.upper, sigma, torch.Generator().manual_seed(3))
    assert torch.equal(S, again)


def test_tracker_limb_search_and_estimate_by_score(body_seq):
    """``MHTConfig.limb_search`` n adds n samples per limb to the scored samples (kept within the
    bounds); ``estimate_by="score"`` makes the frame's estimate the optimised hypothesis of least
    sample score (here, without foreground maps: the edge-only cost), ``"cost"`` the one of least
    full cost."""
    from torchtrack.cost import Objective
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import compute_features
    from torchtrack.track import MHTConfig, MultipleHypothesisTracker
    seq = Sequence(body_seq)
    m = BodyModel("human")
    L = m.layout
    pool = _distinct_starts(body_seq, m, 4, 0.15, seed=5)
    feats = compute_features(seq.frame(1), seq.frame(0))
    cfg = dict(hypotheses=4, directions=1, iterations=1, velocity=0)
    plain = MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg)).step(pool.clone(), feats)
    limbs = MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg, limb_search=5)).step(pool.clone(), feats)
    assert limbs.extra["samples"] == plain.extra["samples"] + 4 * 5
    lo, hi = L.lower.to(m.dtype), L.upper.to(m.dtype)                       # the tracker works in the model dtype
    assert bool(((limbs.next_pool >= lo) & (limbs.next_pool <= hi)).all())
    assert torch.isfinite(limbs.next_cost).all()
    by_score = MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg, estimate_by="score")).step(pool.clone(), feats)
    assert torch.equal(by_score.x, plain.x)                                  # the same optimisation
    score = Objective(m, seq.camera, feats).evaluate(plain.x, edge_only=True).cost
    assert by_score.best == int(torch.argmin(score))
    assert plain.best == int(torch.argmin(plain.cost))
    with pytest.raises(ValueError, match="estimate_by"):
        MultipleHypothesisTracker(m, seq.camera, MHTConfig(**cfg, estimate_by="lineage"))


def test_limb_search_and_estimate_by_options(body_seq, tmp_path, capsys):
    """``track --limb-search N --limb-sigma S --estimate-by cost|score`` reach mht and are recorded
    (the defaults too); a negative count, a NaN or non-positive σ, an unknown rule: one clear error each."""
    from torchtrack.track.run import ESTIMATE_BY, LIMB_SEARCH, LIMB_SIGMA, track_sequence
    st = track_sequence(body_seq, frames="0:2", iterations=1, progress=False, limb_search=3, limb_sigma=0.2,
                        estimate_by="score")["settings"]
    assert (st["limb_search"], st["limb_sigma"], st["estimate_by"]) == (3, 0.2, "score")
    st = track_sequence(body_seq, frames="0:1", progress=False)["settings"]
    assert (st["limb_search"], st["limb_sigma"], st["estimate_by"]) == (LIMB_SEARCH["human"], LIMB_SIGMA,
                                                                          ESTIMATE_BY["human"])
    _rejects_bad_values(body_seq, tmp_path, capsys, "--limb-search", ("-1",))
    _rejects_bad_values(body_seq, tmp_path, capsys, "--limb-sigma", ("0", "nan"))
    from torchtrack.cli import main
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:                 # argparse's choices: its own usage error
        main(["track", str(body_seq), "--out", str(tmp_path / "bad.json"), "--estimate-by", "lineage"])
    assert e.value.code == 2 and "--estimate-by" in capsys.readouterr().err
    assert not (tmp_path / "bad.json").exists()
