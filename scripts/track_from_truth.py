#!/usr/bin/env python
"""Diagnostics of the tracker on the body experiment rendered without shape mismatch; prints JSON.

    python scripts/track_from_truth.py [--frames 30] [--out DIR]

* ``from_truth``: the multiple-hypothesis tracker started from the true first pose (no
  initialisation), with and without the constant-velocity prediction: mean 2D joint error (px).
* ``stay_at_truth``: on each of a few frames, the optimiser started at the true pose: how far
  (mean 2D joint distance, px) it moves away — the bias of the cost itself.
"""
import argparse
import json
import tempfile

import numpy as np
import torch

import torchtrack.data.experiments as E
from torchtrack import BodyModel
from torchtrack.cost import Objective
from torchtrack.data.sequence import Sequence
from torchtrack.image import FeatureConfig, compute_features
from torchtrack.optim import BodyProblem, OptimOptions, minimize
from torchtrack.track.hypotheses import MHTConfig, MultipleHypothesisTracker, carry
from torchtrack.track.run import FLOW_DEFAULTS

FLOW = FeatureConfig(flow_preset=FLOW_DEFAULTS["human"][0], flow_refinement=FLOW_DEFAULTS["human"][1])   # as track


def track_from(seq, x0, velocity, T):
    m = BodyModel("human")
    L = m.layout
    cam = seq.camera
    gt = seq.gt()
    tr = MultipleHypothesisTracker(m, cam, MHTConfig(velocity=velocity))
    pool, prev_pool, prev, vel, errs = x0, None, None, None, []
    for t, img in enumerate(seq.frames(0, T)):
        f = compute_features(img, prev, FLOW)
        start = pool
        if velocity and vel is not None:
            pool = L.clamp(pool + velocity * vel)
        r = tr.step(pool, f, prev_pool)
        best = r.x[r.best]
        uv, _ = cam.project(m.joints(best[None]))
        errs.append(float(np.linalg.norm(uv[0].double().numpy() - gt.joints2d[t], axis=-1).mean()))
        pool, prev_pool, vel = carry(L, r, start)
        prev = img
    return errs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--out", help="where to render the sequence (default: a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = args.out or f"{d}/seq"
        orig = E.mismatch
        E.mismatch = lambda layout, poses, seed=0: poses          # the tracker's own body
        try:
            E.make_sequence("body", out, 40, seed=0)
        finally:
            E.mismatch = orig
        seq = Sequence(out)
        poses = torch.tensor(json.loads((seq.path / "poses.json").read_text())["poses"], dtype=torch.float32)
        T = min(args.frames, len(poses))
        res = {"frames": T}
        for v in (1.0, 0.0):
            e = track_from(seq, poses[:1].clone(), v, T)
            res[f"from_truth_velocity_{v}"] = {"mean_px": round(float(np.mean(e)), 2), "max_px": round(max(e), 2)}
        m = BodyModel("human")
        L = m.layout
        frames = list(seq.frames(0, T))
        drift = {}
        for t in range(5, T, 5):
            f = compute_features(frames[t], frames[t - 1], FLOW)
            obj = Objective(m, seq.camera, f, x_prev=poses[t - 1:t])
            r = minimize(BodyProblem(obj), poses[t:t + 1], L.lower.float(), L.upper.float(),
                         L.metric(dtype=torch.float32), L.mask("x_a"), OptimOptions(max_iter=10))
            a, _ = seq.camera.project(m.joints(poses[t:t + 1]))
            b, _ = seq.camera.project(m.joints(r.x))
            drift[t] = round(float((a - b).norm(dim=-1).mean()), 2)
        res["stay_at_truth_px"] = drift
    print(json.dumps(res))


if __name__ == "__main__":
    main()
