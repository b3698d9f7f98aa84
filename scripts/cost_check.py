#!/usr/bin/env python
"""How often does the true pose beat single-joint perturbations? Prints one JSON object.

    python scripts/cost_check.py [--poses 6] [--deg 4] [--robust lorentzian] [--seed 0]
                                 [--background IMAGE ...]

Renders ``--poses`` random poses of the human model (and, for the flow term, a previous frame a
few degrees away) over the given backgrounds (default: ``../shared/data/backgrounds/skimage_coffee.png``
where present, alternating with procedural clutter), perturbs every joint by ±deg, one at a time,
and reports the share of perturbations whose cost exceeds the true pose's, and the joints that
fail most often.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from torchtrack import BodyModel, Camera
from torchtrack.cost import CostConfig, Objective
from torchtrack.data.synth import Renderer, load_background, procedural_background
from torchtrack.image import compute_features

D = math.pi / 180


def random_pose(L, g):
    x = L.vector({"root_tz": 4.0})
    ja = L.mask("joint")
    span = (L.upper - L.lower).float().clamp(max=1.2)
    r = torch.rand(L.dim, generator=g)
    y = torch.where(ja, x + (r - 0.5) * span * 0.5, x)
    y[L.index("root_yaw")] = float((torch.rand(1, generator=g) - 0.5) * 3)
    return L.clamp(y)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=6)
    ap.add_argument("--deg", type=float, default=4.0)
    ap.add_argument("--robust", default="lorentzian", choices=["lorentzian", "leclerc", "gaussian"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--background", nargs="*", help="background images (cycled)")
    args = ap.parse_args()
    cam = Camera.default(640, 480)
    m = BodyModel("human")
    L = m.layout
    g = torch.Generator().manual_seed(args.seed)
    default = Path(__file__).resolve().parents[2] / "shared" / "data" / "backgrounds" / "skimage_coffee.png"
    if args.background:
        bgs = [load_background(p, 640, 480) for p in args.background]
    else:
        bgs = [procedural_background(640, 480, seed=5)] + ([load_background(default, 640, 480)] if default.is_file() else [])
    joints = [n for n, k in zip(L.names, L.kinds) if k == "joint"]
    wins = total = 0
    fails: dict[str, int] = {}
    for i in range(args.poses):
        x = random_pose(L, g)
        xp = x.clone()
        xp[L.mask("joint")] += (torch.rand(int(L.mask("joint").sum()), generator=g) - 0.5) * 4 * D
        xp = L.clamp(xp)
        r = Renderer("human", cam, background=bgs[i % len(bgs)], noise=2.0, seed=i)
        f = compute_features(r.render(x).image, r.render(xp).image)
        obj = Objective(m, cam, f, CostConfig(robust=args.robust), x_prev=xp[None])
        P = []
        for n in joints:
            for dd in (-args.deg, args.deg):
                y = x.clone()
                y[L.index(n)] += dd * D
                P.append(y)
        P = L.clamp(torch.stack(P))
        moved = (P - x).abs().amax(1) > 1e-6
        c0, c = obj(x[None])[0], obj(P)
        w = (c > c0) & moved
        wins += int(w.sum())
        total += int(moved.sum())
        for j in torch.nonzero(moved & ~w).squeeze(1).tolist():
            fails[joints[j // 2]] = fails.get(joints[j // 2], 0) + 1
    print(json.dumps({"poses": args.poses, "deg": args.deg, "robust": args.robust, "perturbations": total,
                      "true_pose_lower": round(wins / max(total, 1), 4),
                      "failures_by_joint": dict(sorted(fails.items(), key=lambda t: -t[1]))}))


if __name__ == "__main__":
    main()
