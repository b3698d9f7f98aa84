#!/usr/bin/env python
"""How far in 3D is the initialisation from the truth? Prints one JSON object.

    python scripts/init_check.py --out DIR [--pose-prior 0.3] [--proportion-prior 0.2] [--upright-sigma 0.5]
                                  [--true-proportions] [--size 0.9] [--pose-robust 2]
                                  [--set ten|heldout|far|...] [--frames 40] [--click-weight thorax=0.1 ...]

Makes (once, under DIR/seq, as ``scripts/track_set.py`` does) the body sequences of
``track_set``'s ``ten`` and ``heldout`` sets, runs ``initialize_from_clicks`` on each first frame
(k = 7) and reports, per sequence and as means: the root-relative MPJPE (mm) of the initial
estimate (the pool's first hypothesis) on frame 0, the least MPJPE of any pool member (what a
perfect choice among them would give), and the 2D joint error (px). Session 7 found that the
tracked sequences' MPJPE is mostly this frame-0 error (README, "Tracking").
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from track_set import SETS, make, pool_mpjpe  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the sequences (made once, reused)")
    ap.add_argument("--pose-prior", type=float, default=None, help="InitConfig.pose_prior (rad; default 0.3)")
    ap.add_argument("--proportion-prior", type=float, default=None,
                    help="InitConfig.proportion_prior (relative; default 0.2)")
    ap.add_argument("--upright-sigma", type=float, default=None,
                    help="InitConfig.upright_sigma (rad; default: InitConfig's, 0.5 for a body since session 11)")
    ap.add_argument("--pose-robust", type=float, default=None,
                    help="InitConfig.pose_robust: c of the joint angles' Cauchy pull to rest (default: InitConfig's, "
                         "3 for a body since session 23; 0: quadratic)")
    ap.add_argument("--set", default=None, help="a track_set set (default: the bodies of ten and heldout)")
    ap.add_argument("--frames", type=int, default=40, help="frames of the sequences it makes")
    ap.add_argument("--true-proportions", action="store_true",
                    help="an oracle: hold the proportions fitted to the ground-truth joints of the sequence "
                         "(torchtrack.ik.fit_proportions) instead of fitting them to the clicks")
    ap.add_argument("--size", type=float, default=None,
                    help="InitConfig.size: the body size the proportion prior pulls to, a fraction of the "
                         "defaults (default: InitConfig's, 0.9 for a body since session 14)")
    ap.add_argument("--click-weight", action="append", default=[], metavar="JOINT=W",
                    help="InitConfig.click_weights: the weight of a clicked joint in the fits (repeatable; "
                         "default: InitConfig's, CLICK_WEIGHTS)")
    args = ap.parse_args()
    from torchtrack.cli import _click_weights
    from torchtrack.errors import InputError
    try:
        weights = _click_weights(args.click_weight or None)
    except InputError as e:
        sys.exit(f"init_check: {e}")
    from torchtrack import BodyModel
    from torchtrack.data.sequence import Sequence, load_init
    from torchtrack.image import compute_features
    from torchtrack.track.initialize import InitConfig, initialize_from_clicks
    cfg = InitConfig(pose_prior=args.pose_prior, proportion_prior=args.proportion_prior, upright_sigma=args.upright_sigma,
                     size=args.size, pose_robust=args.pose_robust, click_weights=weights)
    names = [n for n in (SETS[args.set] if args.set else SETS["ten"] + SETS["heldout"]) if not n.startswith("arm")]
    rows = {}
    for name in names:
        path = make(name, Path(args.out) / "seq", args.frames)
        seq = Sequence(path)
        cam = seq.camera.gravity_aligned()[0]
        m = BodyModel("human")
        ini = load_init(path / "init.json", m.joint_names, cam)
        gt = seq.gt()
        if args.true_proportions:
            from dataclasses import replace

            from torchtrack.ik import fit_proportions
            m.set_proportions(fit_proportions(m, gt.joints3d, gt.joints))
            pool, _ = initialize_from_clicks(m, cam, compute_features(seq.frame(0)), ini, k=7,
                                             config=replace(cfg, hold_proportions=True))
        else:
            pool, _ = initialize_from_clicks(m, cam, compute_features(seq.frame(0)), ini, k=7, config=cfg)
        e3 = pool_mpjpe(m, cam, pool, gt, 0)
        uv, _ = cam.project(m.joints(pool[:1]))
        e2 = np.linalg.norm(uv[0].double().numpy() - gt.joints2d[0][[gt.joints.index(n) for n in m.joint_names]],
                            axis=-1).mean()
        rows[name] = {"mpjpe_mm": round(float(e3[0]), 1), "best_in_pool_mm": round(float(e3.min()), 1),
                      "error_2d_px": round(float(e2), 2)}
        print(f"{name:12s} {rows[name]['mpjpe_mm']:7.1f} mm (pool best {rows[name]['best_in_pool_mm']:6.1f})",
              file=sys.stderr, flush=True)
    mean = {k: round(float(np.mean([r[k] for r in rows.values()])), 2) for k in next(iter(rows.values()))}
    print(json.dumps({"pose_prior": args.pose_prior, "proportion_prior": args.proportion_prior,
                      "upright_sigma": args.upright_sigma, "true_proportions": args.true_proportions,
                      "size": args.size, "pose_robust": args.pose_robust, "click_weights": weights,
                      "sequences": rows, "mean": mean}))


if __name__ == "__main__":
    main()
