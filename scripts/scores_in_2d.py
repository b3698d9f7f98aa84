#!/usr/bin/env python
"""Would mht's sample scores pick the person's limb? The tracked pose against the same pose with a
limb fitted to the true 2D joints, under the scores mht ranks its samples by.

    python scripts/track_set.py --out DIR --set S --keep
    python scripts/scores_in_2d.py DIR NAME --frames 4,5,6 [--joints r_shoulder,r_elbow,r_wrist]

For each frame t: the tracked pose (DIR/result/NAME.json), and a *2D fit*: that pose with the
degrees of freedom of ``--joints`` (those whose parameter names start with a joint's name) fitted
by ``ik.fit_joints_2d`` so that the watched joints project onto the ground truth's 2D joints and
the other joints stay where the tracked pose puts them. Both are scored as ``track`` scores
samples: the edge-only cost and the silhouette mismatch (``Objective.silhouette_of``) against the
foreground map of the empty scene ``track --background auto`` takes (the frames' median where the
camera is still; pixels where it holds the body at frame 0 left out, ``still_body``), and mht's
score, edge-only + ``SILHOUETTE`` × mismatch; also the full cost against the tracked previous
pose, and the watched joints' 2D error (px). A 2D fit that scores worse says the image cost, not
the search, holds the tracker where it is (session 26: the foreign raise's right arm).
Prints one line per pose and frame.
"""
from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="track_set.py's --out DIR, run with --keep")
    ap.add_argument("name", help="a sequence of the set (DIR/result/NAME.json)")
    ap.add_argument("--frames", required=True, help="comma-separated frames (each > 0)")
    ap.add_argument("--joints", default="r_shoulder,r_elbow,r_wrist",
                    help="the joints whose DOF the 2D fit moves and whose 2D error is shown")
    args = ap.parse_args()
    import torch

    from kept_run import load_kept

    from torchtrack.cost import Objective
    from torchtrack.ik import fit_joints_2d
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.optim import OptimOptions
    from torchtrack.track.run import FLOW_DEFAULTS, SILHOUETTE, scene_background, still_body, tracking_cost
    run = load_kept(args.dir, args.name)
    res, seq, gt, m, L, kind, X, cam = run.res, run.seq, run.gt, run.model, run.layout, run.kind, run.X, run.cam
    first = res["frames"][0]
    frames = [int(f) for f in args.frames.split(",")]
    watch = args.joints.split(",")
    cols = torch.tensor([any(j.startswith(n + "_") for n in watch) for j in L.names]) & L.mask("x_a")
    rng = range(res["settings"]["frames"][0], res["settings"]["frames"][1])
    scene, used = scene_background(seq, rng, "auto")
    fc = FeatureConfig(flow_preset=FLOW_DEFAULTS[kind][0], flow_refinement=FLOW_DEFAULTS[kind][1])
    still = None
    if scene is not None:
        still = still_body(m, cam, X[0], compute_features(seq.frame(rng.start), None, fc, background=scene).foreground)
    cost = tracking_cost(kind)
    G2 = np.array(gt["joints2d"])
    wi = [m.joint_names.index(n) for n in watch]
    gi = [gt["joints"].index(n) for n in watch]
    print(f"{args.name}: background {used}; 2D fit of {[n for n, c in zip(L.names, cols) if c]}")
    for f in frames:
        xt, xp = X[f - first], X[f - 1 - first]
        feats = compute_features(seq.frame(f), seq.frame(f - 1), fc, background=scene).prepare().with_still(still)
        target, _ = cam.project(m.joints(xt[None]))
        target = target[0].clone()
        target[wi] = torch.tensor(G2[f][gi], dtype=m.dtype)
        fit = fit_joints_2d(m, cam, target[None], x0=xt[None], free=cols, mirror=False, restarts=0,
                            options=OptimOptions(max_iter=50)).x[0]
        obj = Objective(m, cam, feats, cost, x_prev=xp[None])
        P = torch.stack([xt, fit])
        ev = obj.evaluate(P, edge_only=True)
        sil = obj.silhouette_of(ev)
        full = obj.evaluate(P).cost
        uv, _ = cam.project(m.joints(P))
        for k, label in enumerate(("tracked", "2D fit")):
            e = np.linalg.norm(uv[k].double().numpy()[wi] - G2[f][gi], axis=-1)
            s = float("nan") if sil is None else float(sil[k])
            score = float(ev.cost[k]) + (0.0 if sil is None else SILHOUETTE[kind] * s)
            print(f"frame {f:3d} {label:8s} edge-only {float(ev.cost[k]):.4f} silhouette {s:.4f} "
                  f"mht score {score:.4f} full cost {float(full[k]):.4f} |",
                  " ".join(f"{n} {v:.1f} px" for n, v in zip(watch, e)), flush=True)


if __name__ == "__main__":
    main()
