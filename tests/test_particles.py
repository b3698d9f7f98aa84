"""Particle filters against the Kalman filter on a linear-Gaussian model, then on the body;
covariance scaled sampling; `torchtrack compare`."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from torchtrack.track.particles import (PFState, anneal_beta, annealed_step, condensation_step, reflect_clamp,
                                        survival_rate, systematic_resample)


def _linear_gaussian(T=12, D=2, q=0.3, r=0.5, seed=0):
    g = np.random.default_rng(seed)
    x = np.zeros(D)
    xs, ys = [], []
    for _ in range(T):
        x = x + g.normal(0, q, D)
        xs.append(x.copy())
        ys.append(x + g.normal(0, r, D))
    return np.array(xs), np.array(ys)


def _kalman(ys, q, r, p0):
    m, P = np.zeros(ys.shape[1]), p0
    means, vars_ = [], []
    for y in ys:
        P = P + q * q
        K = P / (P + r * r)
        m = m + K * (y - m)
        P = (1 - K) * P
        means.append(m.copy())
        vars_.append(P)
    return np.array(means), np.array(vars_)


def test_condensation_matches_kalman():
    """x_t = x_{t-1} + N(0, q²), y_t = x_t + N(0, r²): CONDENSATION with f = |y − x|²/2r² (a
    negative log-likelihood) and diffusion q is the bootstrap filter, whose posterior mean and
    variance the Kalman filter gives exactly."""
    q, r, D, N = 0.3, 0.5, 2, 20000
    xs, ys = _linear_gaussian(q=q, r=r, D=D)
    km, kv = _kalman(ys, q, r, p0=0.0)
    g = torch.Generator().manual_seed(0)
    st = PFState(torch.zeros(N, D, dtype=torch.float64), torch.zeros(N, dtype=torch.float64))
    lo, hi = torch.full((D,), -50.0, dtype=torch.float64), torch.full((D,), 50.0, dtype=torch.float64)
    sig = torch.full((D,), q, dtype=torch.float64)
    for t, y in enumerate(ys):
        yt = torch.tensor(y)
        st, est, f = condensation_step(st, lambda x: 0.5 * ((x - yt) ** 2).sum(-1) / r ** 2, sig, lo, hi, 1.0, g)
        w = torch.softmax(st.logw, 0)
        var = (w[:, None] * (st.x - est) ** 2).sum(0).numpy()
        sd = math.sqrt(kv[t])
        assert np.abs(est.numpy() - km[t]).max() < 0.05 * sd + 0.01, t
        assert np.abs(var / kv[t] - 1).max() < 0.1, t


def test_annealed_pf_on_linear_gaussian():
    """The annealed filter is a search, not a posterior: its estimate lies between the Kalman
    mean (optimal) and the raw observations (it leans towards the current frame's data), and each
    layer's β gives the survival rate α."""
    q, r, D, N = 0.3, 0.5, 2, 2000
    xs, ys = _linear_gaussian(T=30, q=q, r=r, D=D, seed=1)
    km, _ = _kalman(ys, q, r, p0=0.0)
    g = torch.Generator().manual_seed(1)
    st = PFState(torch.zeros(N, D, dtype=torch.float64), torch.zeros(N, dtype=torch.float64))
    lo, hi = torch.full((D,), -50.0, dtype=torch.float64), torch.full((D,), 50.0, dtype=torch.float64)
    sig = torch.full((D,), q, dtype=torch.float64)
    ests = []
    for y in ys:
        yt = torch.tensor(y)
        f = lambda x: 0.5 * ((x - yt) ** 2).sum(-1) / r ** 2
        st, est, c, betas = annealed_step(st, f, sig, lo, hi, layers=4, alpha=0.5, generator=g)
        assert abs(float(survival_rate(-betas[-1] * (c - c.min()))) - 0.5) < 0.02
        ests.append(est.numpy())
    mse_apf = ((np.array(ests) - xs) ** 2).mean()
    mse_kf = ((km - xs) ** 2).mean()
    raw = ((ys - xs) ** 2).mean()
    assert 0.9 * mse_kf < mse_apf < 0.95 * raw, (mse_apf, mse_kf, raw)


def test_resampling_and_bounds():
    g = torch.Generator().manual_seed(2)
    logw = torch.log(torch.tensor([0.1, 0.6, 0.3], dtype=torch.float64))
    idx = systematic_resample(logw, 1000, g)
    counts = torch.bincount(idx, minlength=3).double() / 1000
    assert torch.allclose(counts, torch.tensor([0.1, 0.6, 0.3], dtype=torch.float64), atol=0.002)
    x = torch.randn(5000, 3, generator=g, dtype=torch.float64) * 5
    lo, hi = torch.tensor([-1.0, 0.0, 2.0], dtype=torch.float64), torch.tensor([1.0, 0.5, 2.5], dtype=torch.float64)
    y = reflect_clamp(x, lo, hi)
    assert torch.all(y >= lo) and torch.all(y <= hi)
    inside = ((x >= lo) & (x <= hi)).all(-1)
    assert torch.equal(y[inside], x[inside])                   # particles inside stay put
    f = torch.tensor([0.0, 1.0, 2.0, 5.0], dtype=torch.float64)
    b = anneal_beta(f, 0.5)
    assert abs(float(survival_rate(-b * f)) - 0.5) < 1e-3


@pytest.fixture(scope="module")
def body_seq(tmp_path_factory):
    from torchtrack.data.experiments import make_sequence
    out = tmp_path_factory.mktemp("pf") / "body"
    make_sequence("body", out, frames=40, seed=0)              # the experiment's speed; the tests track 2-3 frames
    return out


@pytest.mark.parametrize("method,kw", [("condensation", {"particles": 60}), ("apf", {"particles": 20, "layers": 3}),
                                       ("css", {"samples": 1})])
def test_filters_on_the_body(body_seq, method, kw):
    from torchtrack.data.sequence import load_gt
    from torchtrack.eval.metrics import evaluate
    from torchtrack.model import BodyModel
    from torchtrack.track.run import track_sequence
    cache = {}
    res = track_sequence(body_seq, method=method, frames="0:3", progress=False, init_cache=cache, iterations=3,
                         diffusion=0.25, **kw)
    ev = evaluate(res, load_gt(body_seq / "gt.json"))
    assert ev["error_2d_px"] < 8, ev["error_2d_px"]
    L = BodyModel("human").layout
    for h in res["hypotheses"]:
        assert h["parent"] is None                              # no lineages: resampled particles
        x = torch.tensor(h["x"])
        assert torch.isfinite(x).all()
        assert torch.all(x >= L.lower - 1e-5) and torch.all(x <= L.upper + 1e-5)
    e = res["evaluations_per_frame"]
    if method in ("condensation", "apf"):                       # mht's sampling settings are not theirs
        assert not {"directions", "factor", "sample_metric", "min_joint_separation"} & set(res["settings"])
    if method == "condensation":
        assert all(v == 61 for v in e)                          # N particles + the estimate
    if method == "apf":
        assert all(v == 61 for v in e)                          # N per layer × 3 + the estimate
    if method == "css":
        assert all(v > 7 * 4 for v in e[1:])
    assert res["settings"]["method"] == method


def test_compare_cli(body_seq, tmp_path):
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "torchtrack", "compare", str(body_seq), "--methods", "mht,condensation",
                        "--seeds", "2", "--frames", "0:2", "--iterations", "2", "--out", str(out), "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    rows = s["results"]["body"]
    # equal budgets: condensation gets mht's evaluations per frame, as particles
    mht_e = rows["mht"]["evaluations_per_frame"][0]
    assert abs(rows["condensation"]["evaluations_per_frame"][0] - mht_e) <= 2
    assert rows["mht"]["mpjpe_mm"][1] == 0                      # deterministic
    for m in ("mht", "condensation"):
        for k in (0, 1):
            res = json.loads((out / "body" / f"{m}-seed{k}.json").read_text())
            assert np.array(res["joints3d"]).shape == (2, 15, 3)
    assert "| condensation |" in (out / "summary.md").read_text()
    assert (out / "body" / "error_over_time.png").is_file() and (out / "accuracy_vs_time.png").is_file()
    r = subprocess.run([sys.executable, "-m", "torchtrack", "compare", str(body_seq), "--methods", "mht,magic",
                        "--out", str(tmp_path / "c2"), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and "magic" in r.stderr and "Traceback" not in r.stderr


def test_compare_time_budget(body_seq, tmp_path):
    """--budget time: the particle filter gets the particles that mht's time per frame buys."""
    from torchtrack.compare import compare
    s = compare([body_seq], methods=("mht", "apf"), seeds=1, out=tmp_path / "c", budget="time", frames="0:2",
                iterations=2, layers=2, progress=False)
    rows = s["results"]["body"]
    n = rows["apf"]["settings"]["particles"]
    assert n >= 8
    assert rows["apf"]["evaluations_per_frame"][0] == 2 * n + 1          # N per layer × 2 layers + the estimate
    assert s["budget"] == "time" and (tmp_path / "c" / "body" / "apf-seed0.json").is_file()


def test_compare_on_the_arm(tmp_path):
    """--model arm: every method tracks the clicked arm (3 joints, k = 3 for mht), same budget."""
    from torchtrack.compare import compare
    from torchtrack.data.experiments import make_sequence
    seq = tmp_path / "arm"
    make_sequence("arm", seq, frames=3, seed=0)
    s = compare([seq], methods=("mht", "condensation"), seeds=1, out=tmp_path / "c", frames="0:3", iterations=2,
                progress=False, model="arm")
    rows = s["results"]["arm"]
    assert s["model"] == "arm" and rows["mht"]["settings"]["hypotheses"] == 3
    assert abs(rows["condensation"]["evaluations_per_frame"][0] - rows["mht"]["evaluations_per_frame"][0]) <= 2
    res = json.loads((tmp_path / "c" / "arm" / "condensation-seed0.json").read_text())
    assert res["joints"] == ["r_shoulder", "r_elbow", "r_wrist"] and np.array(res["joints3d"]).shape == (3, 3, 3)
