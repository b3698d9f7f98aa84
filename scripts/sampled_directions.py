#!/usr/bin/env python
"""Which directions does mht sample? The most uncertain directions of a tracked pose, frame by frame.

    python scripts/sampled_directions.py SEQ RESULT.json --frames 12,24,30 [--directions 3]
                                         [--watch root_yaw,spine_rot]

For each frame t: the tracked pose of RESULT.json (a body's ``track`` output on SEQ) optimised on
frame t as the tracker does (6 iterations, its previous pose the tracked one at t − 1, the
tracker's cost ``run.tracking_cost`` and flow), then the generalised eigenproblem of Fig. 4 in
the tracker's sample metric for a body (``hypotheses.joint_metric``: the motion of the 3D joints).
Prints, per direction, σ, its four largest components (in the layout's metric, normalised) and the
share of its squared length on the ``--watch`` columns (session 21: a torso turn, root yaw and
spine twist, was 0–16 % of each of the three directions sampled on the body experiment's draw).
"""
import argparse
import json
import sys
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seq")
    ap.add_argument("result")
    ap.add_argument("--frames", required=True, help="comma-separated frames (each > 0)")
    ap.add_argument("--directions", type=int, default=3)
    ap.add_argument("--watch", default="root_yaw,spine_rot", help="columns whose share of each direction is printed")
    args = ap.parse_args()
    import torch

    from torchtrack import BodyModel
    from torchtrack.cost import Objective
    from torchtrack.data.sequence import Sequence
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.optim import BodyProblem, OptimOptions, minimize
    from torchtrack.track.hypotheses import joint_metric, uncertain_directions
    from torchtrack.track.run import FB_RELATIVE, FLOW_DEFAULTS, tracking_cost
    try:
        res = json.loads(Path(args.result).read_text())
        frames = [int(f) for f in args.frames.split(",")]
        seq = Sequence(args.seq)
        m = BodyModel(res["model"])
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"sampled_directions: {e}")
    if m.is_arm:
        sys.exit("sampled_directions: an arm samples in the layout's metric; this script shows a body's")
    L = m.layout
    X = torch.tensor(res["parameters"]["values"], dtype=m.dtype)
    if any(f < 1 or f >= len(X) for f in frames):
        sys.exit(f"sampled_directions: --frames must lie in 1..{len(X) - 1}")
    cam, _ = seq.camera.gravity_aligned()
    fc = FeatureConfig(flow_preset=FLOW_DEFAULTS["human"][0], flow_refinement=FLOW_DEFAULTS["human"][1],
                       fb_relative=FB_RELATIVE)
    lo, hi, W, free = L.lower.to(m.dtype), L.upper.to(m.dtype), L.metric(dtype=m.dtype), L.mask("x_a")
    names = [n for n, f in zip(L.names, free) if f]
    watch = [names.index(n) for n in args.watch.split(",") if n in names]
    rows = []
    for f in frames:
        feats = compute_features(seq.frame(f), seq.frame(f - 1), fc)
        obj = Objective(m, cam, feats, tracking_cost("human"), x_prev=X[f - 1][None])
        r = minimize(BodyProblem(obj), X[f][None], lo, hi, W, free, OptimOptions(max_iter=6))
        lam, V = uncertain_directions(r.H * m.n_nodes, joint_metric(m, r.x, free, W[free]), args.directions)
        for j in range(V.shape[1]):
            v = V[0, j] * W[free].sqrt()
            v = v / v.norm()
            top = torch.argsort(v.abs(), descending=True)[:4].tolist()
            rows.append({"frame": f, "direction": j, "sigma": round(float(lam[0, j].clamp_min(1e-12).rsqrt()), 4),
                         "top": {names[i]: round(float(v[i]), 3) for i in top},
                         "watch_share": round(float((v[watch] ** 2).sum()), 3)})
            print(json.dumps(rows[-1]), flush=True)


if __name__ == "__main__":
    main()
