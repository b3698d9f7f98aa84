"""Does the cost prefer the truth? The cost terms of a tracked pose against the truth's, frame by frame.

    python scripts/track_set.py --out DIR --set S --keep
    python scripts/truth_vs_tracked.py DIR NAME --frames 3,4,5 [--joints l_shoulder,l_elbow,r_shoulder,r_elbow]
                                       [--cost-kw flow_weight=0.0 ...]

For each frame t: the truth in the tracker's shape (its proportions and volumes, the ground truth's
3D joints fitted by ``ik.fit_joints_3d`` with x_a free) optimised on frame t as the tracker would
(6 iterations, its previous pose the truth's at t − 1), and a *hybrid*: the tracked pose with the
columns of ``--joints`` (their DOF, e.g. both arms) taken from that optimised truth, optimised
again with the tracked previous pose (what the tracker would have to reach from where it was), and
the tracked pose optimised the same way; and the optimised truth itself, scored with its own
previous pose (``truth``: the cost's minimum near the truth, had the tracker followed it; its edge
term against the tracked pose's says whether the image prefers it).
Prints the cost and its terms (``Objective.evaluate``), and the 2D error of the ``--joints``
(px), of the tracked pose and of the hybrid, all under the tracker's own cost
(``run.tracking_cost``, with ``--cost-kw`` overrides) and flow (``run.FLOW_DEFAULTS``). A hybrid
whose edge term is lower but whose total is higher says the image prefers the truth and another
term holds the tracker back.
"""
from __future__ import annotations

import argparse
import ast

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="track_set.py's --out DIR, run with --keep")
    ap.add_argument("name", help="a sequence of the set (DIR/result/NAME.json)")
    ap.add_argument("--frames", required=True, help="comma-separated frames (each > 0)")
    ap.add_argument("--joints", default="l_shoulder,l_elbow,l_wrist,r_shoulder,r_elbow,r_wrist",
                    help="the joints whose DOF the hybrid takes from the truth (and whose 2D error is shown)")
    ap.add_argument("--cost-kw", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    import torch

    from kept_run import load_kept

    from torchtrack.cost import Objective
    from torchtrack.image import FeatureConfig, compute_features
    from torchtrack.ik import fit_joints_3d
    from torchtrack.optim import BodyProblem, OptimOptions, minimize
    from torchtrack.track.run import FLOW_DEFAULTS, tracking_cost
    run = load_kept(args.dir, args.name)
    seq, gt, m, L, kind, X = run.seq, run.gt, run.model, run.layout, run.kind, run.X
    frames = [int(f) for f in args.frames.split(",")]
    names = [n for n in m.joint_names if n in gt["joints"]]
    cam = run.cam
    J = torch.tensor(np.array(gt["joints3d"])[:, [gt["joints"].index(n) for n in names]], dtype=m.dtype)
    J = (J - cam.t.to(J)) @ cam.R.to(J)                          # camera coordinates → the tracking world
    need = sorted(set(frames + [f - 1 for f in frames]))
    truth = dict(zip(need, fit_joints_3d(m, J[need], names, x0=X[need], free=("x_a",), mirror=False).x))
    cost = tracking_cost(kind, **{k: ast.literal_eval(v) for k, v in (a.split("=", 1) for a in args.cost_kw)})
    fc = FeatureConfig(flow_preset=FLOW_DEFAULTS[kind][0], flow_refinement=FLOW_DEFAULTS[kind][1])
    watch = args.joints.split(",")
    cols = torch.tensor([any(j.startswith(n + "_") for n in watch) for j in L.names]) & L.mask("x_a")   # their DOF
    lo, hi, W, free = L.lower.to(m.dtype), L.upper.to(m.dtype), L.metric(dtype=m.dtype), L.mask("x_a")
    G2 = np.array(gt["joints2d"])
    print(f"{args.name}: hybrid columns {[n for n, c in zip(L.names, cols) if c]}")
    for f in frames:
        feats = compute_features(seq.frame(f), seq.frame(f - 1), fc)
        opt = lambda x0, xp: minimize(BodyProblem(Objective(m, cam, feats, cost, x_prev=xp[None])), x0[None],  # noqa: E731
                                      lo, hi, W, free, OptimOptions(max_iter=6)).x[0]
        hybrid = X[f].clone()
        t_opt = opt(truth[f], truth[f - 1])
        hybrid[cols] = t_opt[cols]
        obj = Objective(m, cam, feats, cost, x_prev=X[f - 1][None])
        truth_obj = Objective(m, cam, feats, cost, x_prev=truth[f - 1][None])
        for label, x, o in (("tracked", opt(X[f], X[f - 1]), obj), ("hybrid", opt(hybrid, X[f - 1]), obj),
                            ("truth", t_opt, truth_obj)):
            ev = o.evaluate(x[None])
            uv, _ = cam.project(m.joints(x[None]))
            e = np.linalg.norm(uv[0].double().numpy()[[m.joint_names.index(n) for n in watch]]
                               - G2[f][[gt["joints"].index(n) for n in watch]], axis=-1)
            e_all = np.linalg.norm(uv[0].double().numpy()[[m.joint_names.index(n) for n in names]]
                                   - G2[f][[gt["joints"].index(n) for n in names]], axis=-1).mean()
            print(f"frame {f:3d} {label:8s} cost {float(ev.cost[0]):.4f}",
                  " ".join(f"{k} {float(v[0]):.4f}" for k, v in ev.terms.items()),
                  f"| 2D px all {e_all:.1f}", " ".join(f"{n} {v:.1f}" for n, v in zip(watch, e)), flush=True)


if __name__ == "__main__":
    main()
